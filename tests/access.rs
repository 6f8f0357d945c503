//! Access control and pipeline-safe writes: the role matrix over every route, revoked tokens,
//! idempotent retries (sequential and concurrent), the first-start token, and that no token
//! value ever reaches the log.

mod common;

use std::sync::{Arc, Mutex};

use common::{TestApp, pendulum_csv};
use serde_json::{Value, json};

/// Everything logged by this test binary, for the "no token in the log" check.
#[derive(Clone, Default)]
struct Captured(Arc<Mutex<Vec<u8>>>);

impl std::io::Write for Captured {
    fn write(&mut self, buf: &[u8]) -> std::io::Result<usize> {
        if let Ok(mut log) = self.0.lock() {
            log.extend_from_slice(buf);
        }
        Ok(buf.len())
    }
    fn flush(&mut self) -> std::io::Result<()> {
        Ok(())
    }
}

fn capture_logs() -> Captured {
    static LOG: std::sync::OnceLock<Captured> = std::sync::OnceLock::new();
    LOG.get_or_init(|| {
        let captured = Captured::default();
        let writer = captured.clone();
        let _ = tracing_subscriber::fmt()
            .with_env_filter("trace")
            .with_writer(move || writer.clone())
            .try_init();
        captured
    })
    .clone()
}

#[derive(Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Debug)]
enum Need {
    Public,
    Reader,
    Technician,
    Admin,
}

/// One request of the matrix. `{fresh_trace}`, `{fresh_fit}`, `{fresh_token}` and `{n}` in the
/// path or body are replaced per attempt (an admin makes the object first), so every attempt
/// can succeed on its own.
struct Route {
    method: &'static str,
    path: &'static str,
    body: Option<(&'static str, String)>,
    need: Need,
}

fn route(method: &'static str, path: &'static str, need: Need) -> Route {
    Route {
        method,
        path,
        body: None,
        need,
    }
}

fn with_json(method: &'static str, path: &'static str, body: Value, need: Need) -> Route {
    Route {
        method,
        path,
        body: Some(("application/json", body.to_string())),
        need,
    }
}

async fn seed(app: &TestApp) -> (i64, i64, i64) {
    app.seed_register().await;
    let (status, _, body) = app
        .upload_csv("kind=pendulum&tyre_id=T1&rig_id=P1", pendulum_csv(400))
        .await;
    assert_eq!(status, 201, "{body}");
    let trace = body["trace"]["trace_id"].as_i64().unwrap_or_default();
    let sim =
        rrlab::sim::pendulum::simulate(&rrlab::sim::pendulum::PendulumSimConfig::reference(5))
            .expect("sim");
    let (status, _, body) = app
        .upload_csv(
            "kind=pendulum&tyre_id=T1&rig_id=P1&contact_patch_m=0.22",
            rrlab::sim::to_csv("t_s", "angle_rad", &sim.t_s, &sim.angle_rad),
        )
        .await;
    assert_eq!(status, 201);
    let fit = body["fit"]["fit_id"].as_i64().unwrap_or_default();
    let set = rrlab::sim::drum_reference_set(3).expect("sim");
    let mut skim = set[3].1.clone();
    skim["tyre_id"] = json!("T1");
    skim["rig_id"] = json!("D1");
    let (status, body) = app.post_json("/api/v1/traces", &skim).await;
    assert_eq!(status, 201, "{body}");
    (
        trace,
        fit,
        body["trace"]["trace_id"].as_i64().unwrap_or_default(),
    )
}

#[tokio::test]
async fn every_route_answers_401_403_or_success_by_role() {
    let log = capture_logs();
    let app = TestApp::spawn().await;
    let (trace, fit, skim) = seed(&app).await;
    let reader = app.token("reader", "designer").await;
    let technician = app.token("technician", "DAQ bench 3").await;
    let admin = app.admin_token.clone();
    let revoked = app.token("admin", "old laptop").await;
    let (_, tokens) = app.get_json("/api/v1/tokens").await;
    let revoked_id = tokens
        .as_array()
        .and_then(|t| t.iter().find(|t| t["name"] == "old laptop"))
        .map(|t| t["token_id"].clone())
        .unwrap_or_default();
    let response = app
        .client
        .delete(app.url(&format!("/api/v1/tokens/{revoked_id}")))
        .send()
        .await
        .expect("revoke");
    assert_eq!(response.status(), 204);

    let csv = pendulum_csv(100);
    let routes = vec![
        route("GET", "/api/v1/health", Need::Public),
        route("GET", "/api/v1/openapi.json", Need::Public),
        route("GET", "/api/v1/tyres", Need::Reader),
        with_json(
            "POST",
            "/api/v1/tyres",
            json!({"tyre_id": "NEW-{n}", "class": "C1"}),
            Need::Technician,
        ),
        route("GET", "/api/v1/tyres/T1", Need::Reader),
        route("GET", "/api/v1/tyres/T1/history", Need::Reader),
        route("GET", "/api/v1/tyres/T1/history.svg", Need::Reader),
        route("GET", "/api/v1/rigs", Need::Reader),
        with_json(
            "POST",
            "/api/v1/rigs",
            json!({"rig_id": "R-{n}", "kind": "drum", "drum_radius_m": 1.0, "drum_inertia_kg_m2": 900.0}),
            Need::Admin,
        ),
        route("GET", "/api/v1/rigs/P1", Need::Reader),
        with_json(
            "POST",
            "/api/v1/rigs/D1/parasitic-calibration",
            json!({"trace_ids": [skim]}),
            Need::Admin,
        ),
        route("GET", "/api/v1/rigs/D1/parasitic-calibration", Need::Reader),
        route("GET", "/api/v1/traces", Need::Reader),
        Route {
            method: "POST",
            path: "/api/v1/traces?kind=pendulum&tyre_id=T1&rig_id=P1",
            body: Some(("text/csv", csv.clone())),
            need: Need::Technician,
        },
        route("GET", "/api/v1/traces/{trace}", Need::Reader),
        route("GET", "/api/v1/traces/{trace}/samples", Need::Reader),
        route("GET", "/api/v1/traces/{trace}/raw", Need::Reader),
        route("GET", "/api/v1/traces/{trace}/plot.svg", Need::Reader),
        route("DELETE", "/api/v1/traces/{fresh_trace}", Need::Admin),
        with_json(
            "POST",
            "/api/v1/fits",
            json!({"trace_ids": [trace], "options": {"contact_patch_m": 0.22}}),
            Need::Technician,
        ),
        route("GET", "/api/v1/fits/{fit}", Need::Reader),
        route("GET", "/api/v1/fits/{fit}/plots/trace.svg", Need::Reader),
        route("DELETE", "/api/v1/fits/{fresh_fit}", Need::Admin),
        with_json(
            "POST",
            "/api/v1/results",
            json!({"tyre_id": "T1", "method": "other", "cr": 0.006, "cr_std_error": 0.0001, "source_system": "lab B"}),
            Need::Technician,
        ),
        route("GET", "/api/v1/compare?tyre_ids=T1,T1", Need::Reader),
        route("GET", "/api/v1/tokens", Need::Admin),
        with_json(
            "POST",
            "/api/v1/tokens",
            json!({"name": "pipeline {n}", "role": "reader"}),
            Need::Admin,
        ),
        route("DELETE", "/api/v1/tokens/{fresh_token}", Need::Admin),
    ];
    // The matrix test must cover every documented route.
    let doc: Value = serde_json::from_str(&rrlab::openapi::document()).expect("doc");
    let documented: usize = doc["paths"].as_object().map_or(0, |p| {
        p.values()
            .map(|ops| ops.as_object().map_or(0, |o| o.len()))
            .sum()
    });
    assert_eq!(
        routes.len(),
        documented,
        "one matrix row per documented operation"
    );

    let callers: [(&str, Option<&str>, Need); 5] = [
        ("no token", None, Need::Public),
        ("revoked", Some(revoked.as_str()), Need::Public),
        ("reader", Some(reader.as_str()), Need::Reader),
        ("technician", Some(technician.as_str()), Need::Technician),
        ("admin", Some(admin.as_str()), Need::Admin),
    ];
    let plain = reqwest::Client::new();
    let mut n = 0;
    for route in &routes {
        for (who, token, level) in &callers {
            n += 1;
            let mut path = route
                .path
                .replace("{trace}", &trace.to_string())
                .replace("{fit}", &fit.to_string());
            if path.contains("{fresh_trace}") {
                let (_, _, body) = app
                    .upload_csv("kind=pendulum&tyre_id=T1&rig_id=P1", pendulum_csv(50))
                    .await;
                path = path.replace("{fresh_trace}", &body["trace"]["trace_id"].to_string());
            }
            if path.contains("{fresh_fit}") {
                let (_, body) = app
                    .post_json(
                        "/api/v1/fits",
                        &json!({"trace_ids": [trace], "options": {"contact_patch_m": 0.22}}),
                    )
                    .await;
                path = path.replace("{fresh_fit}", &body["fit_id"].to_string());
            }
            if path.contains("{fresh_token}") {
                let (_, body) = app
                    .post_json(
                        "/api/v1/tokens",
                        &json!({"name": format!("temp {n}"), "role": "reader"}),
                    )
                    .await;
                path = path.replace("{fresh_token}", &body["token_id"].to_string());
            }
            let method = reqwest::Method::from_bytes(route.method.as_bytes()).expect("method");
            let mut request = plain.request(method, app.url(&path));
            if let Some(token) = token {
                request = request.bearer_auth(token);
            }
            if let Some((content_type, body)) = &route.body {
                request = request
                    .header("content-type", *content_type)
                    .body(body.replace("{n}", &n.to_string()));
            }
            let status = request.send().await.expect("request").status().as_u16();
            let expected = match (route.need, *who, level) {
                (Need::Public, _, _) => "success",
                (_, "no token" | "revoked", _) => "401",
                (need, _, level) if *level < need => "403",
                _ => "success",
            };
            let ok = match expected {
                "401" => status == 401,
                "403" => status == 403,
                _ => (200..300).contains(&status),
            };
            assert!(
                ok,
                "{} {path} as {who}: expected {expected}, got {status}",
                route.method
            );
        }
    }

    // Sign in through the page too, so the session path is in the log.
    let signin = plain
        .post(app.url("/signin"))
        .form(&[("token", technician.as_str()), ("next", "/")])
        .send()
        .await
        .expect("signin");
    assert!(signin.status().is_success() || signin.status().is_redirection());

    let text =
        String::from_utf8_lossy(&log.0.lock().map(|l| l.clone()).unwrap_or_default()).into_owned();
    assert!(
        text.len() > 1000,
        "the log captured the run ({} bytes)",
        text.len()
    );
    for token in [&reader, &technician, &admin, &revoked] {
        assert!(
            !text.contains(token.as_str()),
            "a token value appeared in the log"
        );
        assert!(
            !text.contains(&token[6..]),
            "a token's secret part appeared in the log"
        );
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn retries_with_one_idempotency_key_store_one_trace() {
    let app = TestApp::spawn().await;
    app.seed_register().await;
    let csv = pendulum_csv(300);
    let post = |key: &'static str, body: String| {
        app.client
            .post(app.url("/api/v1/traces?kind=pendulum&tyre_id=T1&rig_id=P1"))
            .header("content-type", "text/csv")
            .header("idempotency-key", key)
            .body(body)
            .send()
    };
    let first = post("run-0042", csv.clone()).await.expect("first");
    assert_eq!(first.status(), 201);
    let first_body: Value = first.json().await.expect("json");
    let again = post("run-0042", csv.clone()).await.expect("retry");
    assert_eq!(again.status(), 201, "the retry gets the original status");
    assert_eq!(
        again
            .headers()
            .get("idempotent-replayed")
            .and_then(|v| v.to_str().ok()),
        Some("true")
    );
    let again_body: Value = again.json().await.expect("json");
    assert_eq!(
        again_body["trace"]["trace_id"], first_body["trace"]["trace_id"],
        "same ids"
    );
    assert_eq!(app.stored_rows().await, [1, 1, 1]);

    let other = post("run-0042", pendulum_csv(301))
        .await
        .expect("other body");
    assert_eq!(other.status(), 422);
    let problem: Value = other.json().await.expect("json");
    assert!(
        problem["detail"]
            .as_str()
            .unwrap_or_default()
            .contains("different request")
    );
    assert_eq!(app.stored_rows().await, [1, 1, 1]);

    // Eight concurrent retries of a new request: one trace.
    let csv2 = pendulum_csv(250);
    let mut tasks = Vec::new();
    for _ in 0..8 {
        let (client, url, body) = (
            app.client.clone(),
            app.url("/api/v1/traces?kind=pendulum&tyre_id=T1&rig_id=P1"),
            csv2.clone(),
        );
        tasks.push(tokio::spawn(async move {
            let response = client
                .post(url)
                .header("content-type", "text/csv")
                .header("idempotency-key", "run-0043")
                .body(body)
                .send()
                .await
                .expect("request");
            assert_eq!(response.status(), 201);
            response.json::<Value>().await.expect("json")
        }));
    }
    let mut ids = std::collections::BTreeSet::new();
    for task in tasks {
        ids.insert(task.await.expect("task")["trace"]["trace_id"].to_string());
    }
    assert_eq!(
        ids.len(),
        1,
        "every concurrent retry names the same trace: {ids:?}"
    );
    assert_eq!(app.stored_rows().await, [2, 2, 2]);

    // Fits take keys too.
    let trace_id = first_body["trace"]["trace_id"].as_i64().unwrap_or_default();
    let fit = |key: &'static str| {
        app.client
            .post(app.url("/api/v1/fits"))
            .header("idempotency-key", key)
            .json(&json!({"trace_ids": [trace_id], "options": {"contact_patch_m": 0.22}}))
            .send()
    };
    let a = fit("fit-1").await.expect("fit").status();
    let b = fit("fit-1").await.expect("fit").status();
    assert_eq!(a, b, "a refused fit is refused the same way on retry");
}

#[tokio::test]
async fn first_start_writes_an_owner_only_token_and_refuses_open_binds_without_one() {
    let app = TestApp::spawn().await;
    let file = rrlab::app::admin_token_file(&rrlab::config::Config::for_database(&app.database));
    #[cfg(unix)]
    {
        use std::os::unix::fs::PermissionsExt;
        let mode = std::fs::metadata(&file)
            .expect("token file")
            .permissions()
            .mode()
            & 0o777;
        assert_eq!(mode, 0o600, "owner-only");
    }
    let (status, tokens) = app.get_json("/api/v1/tokens").await;
    assert_eq!(status, 200);
    assert_eq!(tokens[0]["name"], "bootstrap admin");
    assert!(
        tokens.to_string().find(&app.admin_token).is_none(),
        "listings never show token values"
    );

    let dir = tempfile::tempdir().expect("dir");
    let mut open = rrlab::config::Config::for_database(dir.path().join("open.sqlite"));
    open.bind = "0.0.0.0:0".parse().expect("addr");
    let refused = rrlab::app::prepare(&open)
        .await
        .err()
        .map(|e| e.to_string())
        .unwrap_or_default();
    assert!(
        refused.contains("refusing to listen on 0.0.0.0"),
        "{refused}"
    );
    assert!(!rrlab::app::admin_token_file(&open).exists());
}
