//! `rrlab migrate-to`: a SQLite deployment copied into PostgreSQL and S3 by the real binary,
//! then served from there. Skips without PostgreSQL or S3 (see README).

use serde_json::{Value, json};

use crate::harness::{TestApp, pendulum_csv};

/// Runs the binary with `args`; its status and its stdout and stderr.
fn rrlab(args: &[&str], env: &[(&str, String)]) -> (bool, String) {
    let output = std::process::Command::new(env!("CARGO_BIN_EXE_rrlab"))
        .args(args)
        .envs(env.iter().map(|(k, v)| (*k, v.as_str())))
        .output()
        .expect("run rrlab");
    let text = format!(
        "{}{}",
        String::from_utf8_lossy(&output.stdout),
        String::from_utf8_lossy(&output.stderr)
    );
    (output.status.success(), text)
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_sqlite_deployment_moves_to_postgres_and_s3_whole() {
    let Some(s3) = crate::harness::s3::s3_settings() else {
        return;
    };
    let Some(url) = crate::harness::postgres::fresh_database("migrate").await else {
        return;
    };
    // A SQLite deployment with traces (two sharing one file's content), fits, an external
    // result and a second token.
    let dir = tempfile::tempdir().expect("dir");
    // Its blobs in the file, as a lab's default deployment keeps them.
    let app = TestApp::spawn_on(dir.path().join("lab.sqlite"), |config| {
        config.blob_store = rrlab::config::BlobLocation::Database;
    })
    .await;
    let seed = app.seed_register().await;
    let mut uploads = Vec::new();
    for rows in [900, 1100, 900] {
        let csv = pendulum_csv(rows);
        let (status, _, body) = app.upload_csv(&seed.pendulum_query(), csv.clone()).await;
        assert_eq!(status, 201, "{body}");
        uploads.push((body["trace"]["trace_id"].as_i64().expect("id"), csv));
    }
    let (status, body) = app
        .post_json(
            "/api/v1/results",
            &json!({"tyre_id": seed.tyre, "method": "drum_coastdown", "cr": 0.0061,
                    "cr_std_error": 0.00005, "source_system": "lab B drum 2",
                    "measured_at": "2026-11-30T09:00:00Z"}),
        )
        .await;
    assert_eq!(status, 201, "{body}");
    let reader = app.token("reader", "designer").await;
    let (_, history_before) = app
        .get_json(&format!("/api/v1/tyres/{}/history", seed.tyre))
        .await;
    let database = app.database.clone();
    app.stop().await;

    let prefix = crate::harness::s3::unique_prefix("migrated");
    let store = format!("s3://{}/{prefix}", s3.bucket);
    let env = vec![
        ("AWS_ENDPOINT", s3.endpoint.clone()),
        ("AWS_ALLOW_HTTP", "true".to_owned()),
        ("AWS_ACCESS_KEY_ID", s3.access_key_id.clone()),
        ("AWS_SECRET_ACCESS_KEY", s3.secret_access_key.clone()),
        ("AWS_REGION", s3.region.clone()),
    ];
    let source = database.display().to_string();
    let migrate = [
        "--database",
        source.as_str(),
        "migrate-to",
        url.as_str(),
        "--to-blob-store",
        store.as_str(),
    ];
    let (ok, report) = rrlab(&migrate, &env);
    assert!(ok, "migrate-to failed: {report}");
    assert!(report.contains("trace  3 rows"), "{report}");
    assert!(
        report.contains("  4 blobs"),
        "three uploads, two of one content: their raw and sample blobs, each once: {report}"
    );

    // Once is enough: a second run into the filled database is refused and changes nothing.
    let (ok, refused) = rrlab(&migrate, &env);
    assert!(!ok, "{refused}");
    assert!(refused.contains("holds records already"), "{refused}");

    // Served from PostgreSQL and the bucket: the same records, bytes, tokens and history; new
    // rows get new ids.
    let folder = tempfile::tempdir().expect("dir");
    let env_refs: Vec<(&str, &str)> = env.iter().map(|(k, v)| (*k, v.as_str())).collect();
    let server = crate::harness::process::start_instance_with_token(
        env!("CARGO_BIN_EXE_rrlab"),
        &url,
        folder.path(),
        &reader,
        &["--blob-store", &store],
        &env_refs,
    )
    .await;
    for (id, csv) in &uploads {
        let answer = server
            .client
            .get(format!("{}/api/v1/traces/{id}/raw", server.base))
            .send()
            .await
            .expect("raw");
        assert_eq!(answer.status(), 200);
        assert_eq!(answer.bytes().await.expect("bytes"), csv.as_bytes());
    }
    let history_after: Value = server
        .client
        .get(format!(
            "{}/api/v1/tyres/{}/history",
            server.base, seed.tyre
        ))
        .send()
        .await
        .expect("history")
        .json()
        .await
        .expect("json");
    // Every entry as stored; the summaries by their runs (their sums may add in another order).
    assert_eq!(history_after["entries"], history_before["entries"]);
    assert_eq!(history_after["tyre"], history_before["tyre"]);
    let runs = |history: &Value| -> Vec<(Value, Value)> {
        history["summaries"]
            .as_array()
            .expect("summaries")
            .iter()
            .map(|s| (s["method"].clone(), s["n_runs"].clone()))
            .collect()
    };
    assert_eq!(runs(&history_after), runs(&history_before));
    // The reader's token works, and a write is still forbidden to it.
    let refused = server
        .client
        .post(format!("{}/api/v1/tyres", server.base))
        .json(&json!({"tyre_id": "T9", "class": "C1"}))
        .send()
        .await
        .expect("post");
    assert_eq!(refused.status(), 403);
    // An admin token (copied from SQLite) registers; the new trace's id follows the copied ones.
    let admin = crate::harness::client_with_token(
        std::fs::read_to_string(rrlab::app::admin_token_file(
            &rrlab::config::Config::for_database(&database),
        ))
        .expect("the SQLite deployment's admin token")
        .trim(),
    );
    let answer = admin
        .post(format!(
            "{}/api/v1/traces?{}",
            server.base,
            seed.pendulum_query()
        ))
        .header("content-type", "text/csv")
        .body(pendulum_csv(1300))
        .send()
        .await
        .expect("upload");
    assert_eq!(answer.status(), 201);
    let body: Value = answer.json().await.expect("json");
    let largest = uploads.iter().map(|u| u.0).max().unwrap_or(0);
    assert_eq!(body["trace"]["trace_id"], json!(largest + 1));
    crate::harness::postgres::drop_database(&url).await;
}
