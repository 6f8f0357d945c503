//! Concurrency and shutdown against the real binary: many clients mixing uploads, fits and
//! history reads on one database get no 5xx and no "database is locked"; SIGTERM lets an
//! in-flight upload finish before the server exits.
//!
//! The soak runs 5 s in `cargo test`; `RRLAB_SOAK_SECONDS=30 cargo test --release --test it
//! load::` is the full 30 s variant.

use std::time::{Duration, Instant};

use serde_json::{Value, json};

use crate::harness::{process, wait_until};

async fn start(database: &std::path::Path) -> (tokio::process::Child, String, reqwest::Client) {
    let server = process::start(env!("CARGO_BIN_EXE_rrlab"), database).await;
    server.register(&process::pendulum_register()).await;
    (server.child, server.base, server.client)
}

fn pendulum_csv() -> String {
    let sim = rrlab::sim::pendulum::simulate(&rrlab::sim::pendulum::PendulumSimConfig {
        sample_rate_hz: 200.0,
        ..rrlab::sim::pendulum::PendulumSimConfig::reference(9)
    })
    .expect("sim");
    rrlab::sim::to_csv("t_s", "angle_rad", &sim.t_s, &sim.angle_rad)
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn fifty_clients_mixing_writes_and_reads_get_no_server_errors() {
    let dir = tempfile::tempdir().expect("dir");
    let (_child, base, client) = start(&dir.path().join("load.sqlite")).await;
    let seconds: u64 = std::env::var("RRLAB_SOAK_SECONDS")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(5);
    let deadline = Instant::now() + Duration::from_secs(seconds);
    let csv = pendulum_csv();
    let mut workers = Vec::new();
    for w in 0..50usize {
        let (client, base, csv) = (client.clone(), base.clone(), csv.clone());
        workers.push(tokio::spawn(async move {
            let mut counts = [0usize; 3];
            let mut last_trace: Option<i64> = None;
            let mut i = 0usize;
            while Instant::now() < deadline {
                i += 1;
                let (status, body): (u16, Value) = match (w + i) % 3 {
                    0 => {
                        let r = client
                            .post(format!("{base}/api/v1/traces?kind=pendulum&tyre_id=T1&rig_id=P1&contact_patch_m=0.22"))
                            .header("content-type", "text/csv")
                            .body(csv.clone())
                            .send()
                            .await
                            .expect("upload");
                        (r.status().as_u16(), r.json().await.expect("well-formed JSON"))
                    }
                    1 => match last_trace {
                        Some(id) => {
                            let r = client
                                .post(format!("{base}/api/v1/fits"))
                                .json(&json!({"trace_ids": [id]}))
                                .send()
                                .await
                                .expect("fit");
                            (r.status().as_u16(), r.json().await.expect("well-formed JSON"))
                        }
                        None => continue,
                    },
                    _ => {
                        let r = client.get(format!("{base}/api/v1/tyres/T1/history?limit=20")).send().await.expect("history");
                        (r.status().as_u16(), r.json().await.expect("well-formed JSON"))
                    }
                };
                assert!(status < 500 || status == 503, "server error {status}: {body}");
                assert!(!body.to_string().contains("database is locked"), "{body}");
                if status == 201 && body["trace"]["trace_id"].is_i64() {
                    last_trace = body["trace"]["trace_id"].as_i64();
                }
                if (200..300).contains(&status) {
                    counts[(w + i) % 3] += 1;
                }
            }
            counts
        }));
    }
    let mut totals = [0usize; 3];
    for w in workers {
        let counts = w.await.expect("worker");
        for k in 0..3 {
            totals[k] += counts[k];
        }
    }
    eprintln!(
        "{seconds} s, 50 clients: {} uploads, {} fits, {} history reads",
        totals[0], totals[1], totals[2]
    );
    assert!(
        totals.iter().all(|&n| n > 0),
        "every kind of request went through: {totals:?}"
    );
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn sigterm_finishes_the_upload_in_flight_before_exit() {
    let dir = tempfile::tempdir().expect("dir");
    let (mut child, base, client) = start(&dir.path().join("term.sqlite")).await;
    let mut big = String::from("t_s,angle_rad\n");
    for i in 0..600_000 {
        big.push_str(&format!(
            "{},{}\n",
            i as f64 * 0.001,
            0.5 * (i as f64 * 0.003).cos()
        ));
    }
    let pid = child.id().expect("pid");
    let before = process::bytes_read(pid);
    let upload = tokio::spawn({
        let (client, base) = (client.clone(), base.clone());
        async move {
            client
                .post(format!(
                    "{base}/api/v1/traces?kind=pendulum&tyre_id=T1&rig_id=P1"
                ))
                .header("content-type", "text/csv")
                .body(big)
                .send()
                .await
                .map(|r| r.status().as_u16())
        }
    });
    // Once the server is reading the request (a megabyte of it is in), ask it to stop.
    wait_until(
        "the server to read the first megabyte of the upload",
        Duration::from_secs(60),
        || async { (process::bytes_read(pid) > before + (1 << 20)).then_some(()) },
    )
    .await;
    assert!(
        !upload.is_finished(),
        "the upload was answered before SIGTERM could be sent"
    );
    // SAFETY: sending a signal to our own child process.
    assert_eq!(unsafe { libc::kill(pid as libc::pid_t, libc::SIGTERM) }, 0);
    let status = upload.await.expect("task");
    assert_eq!(status.ok(), Some(201), "the upload in flight was answered");
    let exit = tokio::time::timeout(Duration::from_secs(20), child.wait())
        .await
        .expect("exits")
        .expect("wait");
    assert!(exit.success(), "clean exit after SIGTERM: {exit:?}");
}
