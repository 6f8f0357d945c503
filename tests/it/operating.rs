//! Operating several instances: a load balancer's `x-request-id` reaches the JSON log lines,
//! the answer's header and its problem bodies; `/metrics` counts requests by route and status,
//! fits by model and upload bytes; liveness and readiness answer apart.

use serde_json::Value;

use crate::harness::process::{self, pendulum_register};
use crate::harness::{pendulum_csv, wait_until};

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn request_ids_metrics_and_health_for_operators() {
    let dir = tempfile::tempdir().expect("dir");
    let database = dir.path().join("ops.sqlite");
    let server = process::start_with(
        env!("CARGO_BIN_EXE_rrlab"),
        &database,
        &["--log-format", "json"],
        "info",
    )
    .await;
    server.register(&pendulum_register()).await;
    let csv = pendulum_csv(2000);
    let url = format!(
        "{}/api/v1/traces?kind=pendulum&tyre_id=T1&rig_id=P1&contact_patch_m=0.22",
        server.base
    );
    let stored = server
        .client
        .post(&url)
        .header("content-type", "text/csv")
        .header("x-request-id", "lb-0001")
        .body(csv.clone())
        .send()
        .await
        .expect("upload");
    assert_eq!(stored.status(), 201);
    assert_eq!(
        stored
            .headers()
            .get("x-request-id")
            .and_then(|v| v.to_str().ok()),
        Some("lb-0001"),
        "the balancer's id comes back"
    );
    let refused = server
        .client
        .post(&url)
        .header("content-type", "text/csv")
        .header("x-request-id", "lb-0002")
        .body("t_s,angle_rad\n0,0.5\n0.01,oops\n")
        .send()
        .await
        .expect("bad upload");
    assert_eq!(refused.status(), 422);
    let problem: Value = refused.json().await.expect("problem");
    assert_eq!(
        problem["request_id"], "lb-0002",
        "the problem names the request: {problem}"
    );
    let made = server
        .client
        .get(format!("{}/api/v1/traces", server.base))
        .send()
        .await
        .expect("list");
    let made_id = made
        .headers()
        .get("x-request-id")
        .and_then(|v| v.to_str().ok())
        .unwrap_or_default()
        .to_owned();
    assert_eq!(
        made_id.len(),
        36,
        "an id is made when none comes: {made_id:?}"
    );

    // Every log line is JSON; the line of the stored trace carries the request's id.
    let log = process::server_log(&database);
    let line = wait_until(
        "the trace's log line",
        std::time::Duration::from_secs(20),
        || {
            let log = log.clone();
            async move {
                std::fs::read_to_string(&log)
                    .ok()?
                    .lines()
                    .find(|l| l.contains("trace stored"))
                    .map(str::to_owned)
            }
        },
    )
    .await;
    let line: Value = serde_json::from_str(&line).expect("a JSON log line");
    assert_eq!(line["span"]["request_id"], "lb-0001", "{line}");
    assert_eq!(line["span"]["path"], "/api/v1/traces");

    let metrics = reqwest::get(format!("{}/metrics", server.base))
        .await
        .expect("metrics");
    assert_eq!(metrics.status(), 200);
    assert!(
        metrics
            .headers()
            .get("content-type")
            .and_then(|v| v.to_str().ok())
            .is_some_and(|t| t.starts_with("application/openmetrics-text"))
    );
    let text = metrics.text().await.expect("text");
    let value = |series: &str| -> i64 {
        text.lines()
            .find(|l| l.starts_with(series))
            .and_then(|l| l.rsplit(' ').next())
            .and_then(|v| v.parse().ok())
            .unwrap_or_else(|| panic!("no {series} in\n{text}"))
    };
    assert_eq!(
        value(r#"rrlab_http_requests_total{method="POST",route="/api/v1/traces",status="201"}"#),
        1
    );
    assert_eq!(
        value(r#"rrlab_http_requests_total{method="POST",route="/api/v1/traces",status="422"}"#),
        1
    );
    assert_eq!(
        value(r#"rrlab_fit_duration_seconds_count{model="pendulum"}"#),
        1,
        "the upload's default fit"
    );
    assert_eq!(value("rrlab_upload_bytes_total"), csv.len() as i64);
    assert_eq!(value("rrlab_fits_waiting"), 0);
    assert!(value("rrlab_db_connections") >= 1);
    assert!(
        !text.contains("/api/v1/traces/1\""),
        "routes are templates, not paths with ids"
    );

    for (path, status) in [
        ("/api/v1/health/live", "live"),
        ("/api/v1/health/ready", "ready"),
    ] {
        let answer: Value = reqwest::get(format!("{}{path}", server.base))
            .await
            .expect("health")
            .json()
            .await
            .expect("json");
        assert_eq!(answer["status"], status, "{path}: {answer}");
    }
}
