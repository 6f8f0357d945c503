//! Concurrency, limits and shutdown against the real binary: many clients mixing uploads, fits
//! and history reads on one database get no 5xx and no "database is locked"; half-sent
//! requests and idle sockets are closed and cannot starve a health check; parallel huge
//! sign-in posts do not grow the server's memory; SIGTERM lets an in-flight upload finish
//! before the server exits.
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
    // On the database blob store: the test sees that the server is reading the body from the
    // process's read count (`rchar`), which with an object store was seen not to move until
    // the whole body had arrived.
    let server = process::start_with_args(
        env!("CARGO_BIN_EXE_rrlab"),
        &dir.path().join("term.sqlite"),
        &["--blob-store", "database"],
    )
    .await;
    server.register(&process::pendulum_register()).await;
    let (mut child, base, client) = (server.child, server.base, server.client);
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

/// The server's peak resident memory so far, in KiB (`VmHWM` of `/proc/<pid>/status`).
fn peak_rss_kib(pid: u32) -> u64 {
    let status = std::fs::read_to_string(format!("/proc/{pid}/status"))
        .unwrap_or_else(|e| panic!("/proc/{pid}/status: {e}"));
    status
        .lines()
        .find_map(|line| line.strip_prefix("VmHWM:"))
        .and_then(|v| v.trim().trim_end_matches("kB").trim().parse().ok())
        .unwrap_or_else(|| panic!("no VmHWM in /proc/{pid}/status"))
}

/// A health check answers 200 (before: it timed out behind idle sockets). The bound is the
/// client's 30 s timeout: an answer at all is the point, its latency is the benchmarks'.
async fn health_answers(base: &str, context: &str) {
    let health = reqwest::Client::new()
        .get(format!("{base}/api/v1/health"))
        .timeout(Duration::from_secs(30))
        .send()
        .await
        .unwrap_or_else(|e| panic!("a health check {context}: {e}"));
    assert_eq!(health.status(), 200, "a health check {context}");
}

/// Reads from `stream` until the server closes it; `None` if it is still open after `limit`.
async fn closed_within(stream: &mut tokio::net::TcpStream, limit: Duration) -> Option<Duration> {
    use tokio::io::AsyncReadExt;
    let started = Instant::now();
    let mut buf = [0u8; 4096];
    loop {
        match tokio::time::timeout_at((started + limit).into(), stream.read(&mut buf)).await {
            Err(_) => return None,
            Ok(Ok(0) | Err(_)) => return Some(started.elapsed()),
            Ok(Ok(_)) => {}
        }
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn half_sent_requests_and_idle_sockets_are_closed_and_cannot_starve_health_checks() {
    use tokio::io::AsyncWriteExt;
    let dir = tempfile::tempdir().expect("dir");
    let server = process::start_with_args(
        env!("CARGO_BIN_EXE_rrlab"),
        &dir.path().join("slow.sqlite"),
        &["--header-timeout-s", "1", "--max-connections", "16"],
    )
    .await;
    let addr = server.base.trim_start_matches("http://").to_owned();

    // A request line and half its headers, then silence: closed after the header timeout.
    let mut half = tokio::net::TcpStream::connect(&addr)
        .await
        .expect("connect");
    half.write_all(b"POST /api/v1/traces HTTP/1.1\r\nHost: x\r\nContent-Type: text/csv\r\n")
        .await
        .expect("write");
    let closed = closed_within(&mut half, Duration::from_secs(20)).await;
    assert!(
        closed.is_some_and(|t| t < Duration::from_secs(10)),
        "a half-sent request stays open: {closed:?}"
    );

    // An idle keep-alive connection (one answered request, then nothing) is closed too.
    let mut idle = tokio::net::TcpStream::connect(&addr)
        .await
        .expect("connect");
    idle.write_all(b"GET /api/v1/health HTTP/1.1\r\nHost: x\r\n\r\n")
        .await
        .expect("write");
    let closed = closed_within(&mut idle, Duration::from_secs(20)).await;
    assert!(
        closed.is_some_and(|t| t < Duration::from_secs(10)),
        "an idle keep-alive connection stays open: {closed:?}"
    );

    // Forty silent sockets against a cap of 16: a health check still answers, once the
    // header timeout has closed the silent ones ahead of it.
    let mut silent = Vec::new();
    for _ in 0..40 {
        silent.push(
            tokio::net::TcpStream::connect(&addr)
                .await
                .expect("connect"),
        );
    }
    health_answers(&server.base, "behind 40 silent sockets").await;
    drop(silent);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn two_hundred_idle_sockets_leave_the_server_answering() {
    let dir = tempfile::tempdir().expect("dir");
    let server = process::start(env!("CARGO_BIN_EXE_rrlab"), &dir.path().join("idle.sqlite")).await;
    let addr = server.base.trim_start_matches("http://").to_owned();
    let mut idle = Vec::new();
    for _ in 0..200 {
        idle.push(
            tokio::net::TcpStream::connect(&addr)
                .await
                .expect("connect"),
        );
    }
    for _ in 0..5 {
        health_answers(&server.base, "beside 200 idle sockets").await;
    }
    drop(idle);
}

/// Four sign-in posts of 200 MB each, sent at once as chunked bodies (so no Content-Length
/// refuses them up front): each is refused after its first 16 KiB, and the server's peak
/// memory grows by a few MB, not by the 800 MB sent (it grew by 1.6 GB before the limit).
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn parallel_huge_sign_in_posts_do_not_grow_memory() {
    use tokio::io::{AsyncReadExt, AsyncWriteExt};
    let dir = tempfile::tempdir().expect("dir");
    let server = process::start(env!("CARGO_BIN_EXE_rrlab"), &dir.path().join("rss.sqlite")).await;
    let pid = server.child.id().expect("pid");
    let addr = server.base.trim_start_matches("http://").to_owned();
    let before = peak_rss_kib(pid);
    let mut posts = Vec::new();
    for _ in 0..4 {
        let addr = addr.clone();
        posts.push(tokio::spawn(async move {
            let mut stream = tokio::net::TcpStream::connect(&addr).await.expect("connect");
            stream
                .write_all(
                    b"POST /signin HTTP/1.1\r\nHost: x\r\nContent-Type: application/x-www-form-urlencoded\r\nTransfer-Encoding: chunked\r\n\r\n",
                )
                .await
                .expect("headers");
            let chunk = vec![b'a'; 1 << 20];
            let mut sent = 0usize;
            // Until the server answers and closes, or 200 MB are sent.
            while sent < 200 << 20 {
                let head = format!("{:x}\r\n", chunk.len());
                let wrote = async {
                    stream.write_all(head.as_bytes()).await?;
                    stream.write_all(&chunk).await?;
                    stream.write_all(b"\r\n").await
                };
                if wrote.await.is_err() {
                    break;
                }
                sent += chunk.len();
            }
            let mut answer = Vec::new();
            let _ = tokio::time::timeout(Duration::from_secs(10), stream.read_to_end(&mut answer)).await;
            (sent, String::from_utf8_lossy(&answer).into_owned())
        }));
    }
    for post in posts {
        let (sent, answer) = post.await.expect("post");
        assert!(
            answer.is_empty() || answer.starts_with("HTTP/1.1 413"),
            "after {sent} bytes: {answer}"
        );
    }
    let grown_kib = peak_rss_kib(pid).saturating_sub(before);
    assert!(
        grown_kib < 64 * 1024,
        "peak RSS grew by {} MB for four refused 200 MB sign-ins",
        grown_kib / 1024
    );
    let health = reqwest::get(format!("{}/api/v1/health", server.base))
        .await
        .expect("health");
    assert_eq!(health.status(), 200);
}
