//! Crash safety: the real server binary is killed with SIGKILL while 8 clients upload 200
//! traces (and while multi-run fits run); after a restart every upload that was answered 201
//! is there with identical raw bytes and samples, no trace is half-stored, and SQLite's
//! integrity check passes.

use std::sync::Arc;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::time::Duration;

use serde_json::{Value, json};
use sha2::{Digest, Sha256};

use crate::harness::process::{ServerProcess, pendulum_register, start, start_with_args};
use crate::harness::wait_until;

/// How long the first answers may take (a debug build on a busy machine).
const ANSWER_TIMEOUT: Duration = Duration::from_secs(120);

async fn start_server(database: &std::path::Path) -> ServerProcess {
    start(env!("CARGO_BIN_EXE_rrlab"), database).await
}

fn csv(rows: usize, seed: usize) -> String {
    let mut out = String::from("t_s,angle_rad\n");
    for i in 0..rows {
        let t = i as f64 * 0.002;
        out.push_str(&format!(
            "{t},{}\n",
            0.4 * (t * (1.0 + seed as f64 * 0.01)).cos()
        ));
    }
    out
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn sigkill_during_uploads_loses_no_answered_trace() {
    let dir = tempfile::tempdir().expect("dir");
    let database = dir.path().join("crash.sqlite");
    let mut server = start_server(&database).await;
    let client = server.client.clone();
    server.register(&pendulum_register()).await;

    let answered: Arc<std::sync::Mutex<Vec<(i64, String, usize)>>> = Arc::default();
    let done = Arc::new(AtomicUsize::new(0));
    let mut clients = Vec::new();
    for c in 0..8 {
        let (client, base, answered, done) = (
            client.clone(),
            server.base.clone(),
            answered.clone(),
            done.clone(),
        );
        clients.push(tokio::spawn(async move {
            for k in 0..25 {
                let rows = 200 + 97 * ((c * 25 + k) % 20);
                let body = csv(rows, c * 25 + k);
                let sha = hex::encode(Sha256::digest(body.as_bytes()));
                let sent = client
                    .post(format!(
                        "{base}/api/v1/traces?kind=pendulum&tyre_id=T1&rig_id=P1"
                    ))
                    .header("content-type", "text/csv")
                    .body(body)
                    .send()
                    .await;
                // After the kill, requests fail: that is the point.
                let Ok(response) = sent else { break };
                if response.status() != 201 {
                    break;
                }
                let Ok(answer) = response.json::<Value>().await else {
                    break;
                };
                let id = answer["trace"]["trace_id"].as_i64().unwrap_or_default();
                if let Ok(mut list) = answered.lock() {
                    list.push((id, sha, rows));
                }
                done.fetch_add(1, Ordering::SeqCst);
            }
        }));
    }
    // Kill mid-way: after 80 of the 200 answers (or when every client has given up, which
    // the assertion below reports).
    wait_until(
        "80 of the 200 uploads to be answered",
        ANSWER_TIMEOUT,
        || async {
            (done.load(Ordering::SeqCst) >= 80 || clients.iter().all(|c| c.is_finished()))
                .then_some(())
        },
    )
    .await;
    server.child.start_kill().expect("SIGKILL");
    let _ = server.child.wait().await;
    for c in clients {
        let _ = c.await;
    }
    let answered = answered.lock().map(|a| a.clone()).unwrap_or_default();
    assert!(
        answered.len() >= 80 && answered.len() < 200,
        "killed mid-way ({} answered)",
        answered.len()
    );

    let server = start_server(&database).await;
    for (id, sha, rows) in &answered {
        let summary: Value = client
            .get(format!("{}/api/v1/traces/{id}", server.base))
            .send()
            .await
            .expect("get")
            .json()
            .await
            .expect("json");
        assert_eq!(summary["raw_sha256"], sha.as_str(), "trace {id}");
        assert_eq!(summary["sample_count"], *rows as i64, "trace {id}");
        let raw = client
            .get(format!("{}/api/v1/traces/{id}/raw", server.base))
            .send()
            .await
            .expect("raw")
            .bytes()
            .await
            .expect("bytes");
        assert_eq!(
            hex::encode(Sha256::digest(&raw)),
            *sha,
            "raw bytes of trace {id}"
        );
    }
    let pool = sqlx::SqlitePool::connect(&format!("sqlite://{}", database.display()))
        .await
        .expect("open");
    let half: i64 = sqlx::query_scalar(
        "select count(*) from trace t
          where not exists (select 1 from blob b where b.sha256 = t.raw_sha256)
             or not exists (select 1 from blob b where b.sha256 = t.samples_sha256)",
    )
    .fetch_one(&pool)
    .await
    .expect("count");
    assert_eq!(half, 0, "no half-stored trace");
    let torn: i64 = sqlx::query_scalar("select count(*) from trace t join blob b on b.sha256 = t.samples_sha256 where coalesce(length(b.bytes), b.size) != 16 * t.sample_count")
        .fetch_one(&pool)
        .await
        .expect("count");
    assert_eq!(torn, 0, "every sample blob is whole");
    let check: String = sqlx::query_scalar("pragma integrity_check")
        .fetch_one(&pool)
        .await
        .expect("check");
    assert_eq!(check, "ok");
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn sigkill_during_multi_run_fits_leaves_whole_fits_only() {
    let dir = tempfile::tempdir().expect("dir");
    let database = dir.path().join("crash-fit.sqlite");
    let mut server = start_server(&database).await;
    let client = server.client.clone();
    server
        .register(&[
            ("/api/v1/tyres", json!({"tyre_id": "TRK-0042", "class": "C3", "load_index": 156})),
            ("/api/v1/rigs", json!({"rig_id": "drum-2m", "kind": "drum", "drum_radius_m": 1.0, "drum_inertia_kg_m2": 1000.0})),
        ])
        .await;
    let mut ids = Vec::new();
    for (_, upload) in rrlab::sim::drum_reference_set(11).expect("sim") {
        let answer: Value = client
            .post(format!("{}/api/v1/traces", server.base))
            .json(&upload)
            .send()
            .await
            .expect("up")
            .json()
            .await
            .expect("json");
        ids.push(answer["trace"]["trace_id"].as_i64().unwrap_or_default());
    }
    let answered = Arc::new(std::sync::Mutex::new(Vec::new()));
    let mut fits = Vec::new();
    for _ in 0..6 {
        let (client, base, ids, answered) = (
            client.clone(),
            server.base.clone(),
            ids.clone(),
            answered.clone(),
        );
        fits.push(tokio::spawn(async move {
            let sent = client
                .post(format!("{base}/api/v1/fits"))
                .json(&json!({"trace_ids": ids, "options": {"transient": true}}))
                .send()
                .await;
            let Ok(response) = sent else { return };
            let Ok(fit) = response.json::<Value>().await else {
                return;
            };
            if let (Some(id), Ok(mut list)) = (fit["fit_id"].as_i64(), answered.lock()) {
                list.push(id);
            }
        }));
    }
    wait_until(
        "the first of 6 fits to be answered",
        ANSWER_TIMEOUT,
        || async {
            (answered.lock().is_ok_and(|a| !a.is_empty()) || fits.iter().all(|f| f.is_finished()))
                .then_some(())
        },
    )
    .await;
    server.child.start_kill().expect("SIGKILL");
    let _ = server.child.wait().await;
    for f in fits {
        let _ = f.await;
    }
    let answered = answered.lock().map(|a| a.clone()).unwrap_or_default();
    assert!(
        !answered.is_empty() && answered.len() < 6,
        "killed while fits ran ({} of 6 answered)",
        answered.len()
    );
    let server = start_server(&database).await;
    for id in &answered {
        let fit: Value = client
            .get(format!("{}/api/v1/fits/{id}", server.base))
            .send()
            .await
            .expect("get")
            .json()
            .await
            .expect("json");
        assert_eq!(
            fit["trace_ids"].as_array().map(Vec::len),
            Some(4),
            "fit {id} is whole"
        );
    }
    let pool = sqlx::SqlitePool::connect(&format!("sqlite://{}", database.display()))
        .await
        .expect("open");
    // A fit is whole when its trace rows are exactly the runs it names (`trace_key`).
    let partial: i64 = sqlx::query_scalar(
        "select count(*) from fit f where f.trace_key is not (select group_concat(trace_id, ',') from
            (select trace_id from fit_trace t where t.fit_id = f.fit_id order by trace_id))",
    )
        .fetch_one(&pool)
        .await
        .expect("count");
    assert_eq!(partial, 0, "no fit without all its traces");
    let check: String = sqlx::query_scalar("pragma integrity_check")
        .fetch_one(&pool)
        .await
        .expect("check");
    assert_eq!(check, "ok");
}

/// A long pendulum run (a default fit that takes a while in a debug build).
fn long_pendulum_csv() -> String {
    let sim = rrlab::sim::pendulum::simulate(&rrlab::sim::pendulum::PendulumSimConfig {
        sample_rate_hz: 2000.0,
        ..rrlab::sim::pendulum::PendulumSimConfig::reference(21)
    })
    .expect("sim");
    rrlab::sim::to_csv("t_s", "angle_rad", &sim.t_s, &sim.angle_rad)
}

async fn count(pool: &sqlx::SqlitePool, sql: &'static str) -> i64 {
    sqlx::query_scalar(sql)
        .fetch_one(pool)
        .await
        .expect("count")
}

/// SIGKILL between storing the work and answering, then a retry with the same key after a
/// restart: the retry gets the stored trace (once), within about one lease, never a 409 and
/// never a second copy; the same for a fit killed mid-run.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn sigkill_before_the_answer_then_retry_gets_the_stored_work_once() {
    let dir = tempfile::tempdir().expect("dir");
    let database = dir.path().join("lease.sqlite");
    let lease = ["--idempotency-lease-s", "4"];
    let mut server = start_with_args(env!("CARGO_BIN_EXE_rrlab"), &database, &lease).await;
    let client = server.client.clone();
    server.register(&pendulum_register()).await;
    let csv = long_pendulum_csv();
    let upload = |base: &str| {
        client
            .post(format!(
                "{base}/api/v1/traces?kind=pendulum&tyre_id=T1&rig_id=P1&contact_patch_m=0.22"
            ))
            .header("content-type", "text/csv")
            .header("idempotency-key", "daq-run-7")
            .body(csv.clone())
            .send()
    };
    let first = tokio::spawn(upload(&server.base));
    let pool = sqlx::SqlitePool::connect(&format!("sqlite://{}?mode=ro", database.display()))
        .await
        .expect("open");
    // Killed the moment the trace is committed: its default fit is still to run.
    wait_until("the trace to be committed", ANSWER_TIMEOUT, || async {
        (count(&pool, "select count(*) from trace").await > 0).then_some(())
    })
    .await;
    server.child.start_kill().expect("SIGKILL");
    let _ = server.child.wait().await;
    let _ = first.await;
    assert_eq!(count(&pool, "select count(*) from trace").await, 1);

    let server = start_with_args(env!("CARGO_BIN_EXE_rrlab"), &database, &lease).await;
    let started = std::time::Instant::now();
    let retry = upload(&server.base).await.expect("retry");
    let waited = started.elapsed();
    assert_eq!(
        retry.status(),
        201,
        "the retry gets the stored upload's answer"
    );
    assert!(
        waited < Duration::from_secs(3 * 4),
        "the retry waited {waited:?}: no longer than the lease, not the old 120 s"
    );
    let answer: Value = retry.json().await.expect("json");
    let stored: i64 = count(&pool, "select max(trace_id) from trace").await;
    assert_eq!(
        answer["trace"]["trace_id"], stored,
        "the stored trace, by id"
    );
    assert_eq!(
        count(&pool, "select count(*) from trace").await,
        1,
        "no second copy"
    );
    // Either the fit finished before the kill (the whole answer) or it did not (the trace
    // with the reason); never neither.
    let interrupted = answer["fit_problems"]
        .as_array()
        .is_some_and(|p| p.iter().any(|i| i["code"] == "fit_interrupted"));
    assert!(
        answer["fit"].is_object() || interrupted,
        "the answer has the fit or says it was interrupted: {answer}"
    );
    let again = upload(&server.base).await.expect("again");
    assert_eq!(again.status(), 201);
    assert_eq!(
        again
            .headers()
            .get("idempotent-replayed")
            .and_then(|v| v.to_str().ok()),
        Some("true")
    );

    // A fit killed mid-run, then retried: one fit, whichever side of the commit the kill fell.
    let fits_before = count(&pool, "select count(*) from fit").await;
    let trace_id = stored;
    let fit = |base: &str| {
        client
            .post(format!("{base}/api/v1/fits"))
            .header("idempotency-key", "daq-fit-7")
            .json(&json!({"trace_ids": [trace_id], "options": {"contact_patch_m": 0.22}}))
            .send()
    };
    let mut server = server;
    let first = tokio::spawn(fit(&server.base));
    wait_until("the fit to claim its key", ANSWER_TIMEOUT, || async {
        (count(
            &pool,
            "select count(*) from idempotency where scope like '% daq-fit-7'",
        )
        .await
            > 0)
        .then_some(())
    })
    .await;
    server.child.start_kill().expect("SIGKILL");
    let _ = server.child.wait().await;
    let _ = first.await;
    let server = start_with_args(env!("CARGO_BIN_EXE_rrlab"), &database, &lease).await;
    let retry = fit(&server.base).await.expect("retry fit");
    assert_eq!(retry.status(), 201);
    let answer: Value = retry.json().await.expect("json");
    assert_eq!(
        count(&pool, "select count(*) from fit").await,
        fits_before + 1,
        "exactly one fit for the key"
    );
    assert_eq!(
        answer["fit_id"],
        count(&pool, "select max(fit_id) from fit").await
    );
}
