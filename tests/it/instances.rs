//! Several instances on one PostgreSQL database and one S3 bucket, as a company runs them
//! behind a load balancer: real server processes, a real PostgreSQL and a real S3 server.
//!
//! Without `RRLAB_TEST_POSTGRES_URL` or `RRLAB_TEST_S3_ENDPOINT` these tests skip with a
//! message (CI sets both, and makes a skip a failure).

use std::collections::BTreeMap;
use std::time::{Duration, Instant};

use serde_json::{Value, json};

use crate::harness::pendulum_csv;
use crate::harness::process::{ServerProcess, pendulum_register, start_instance};

/// The job lease of these servers: short, so that the kill's takeover comes quickly.
const LEASE_S: &str = "3";

/// What every instance of a test is started with: the bucket, one fit worker, a short lease.
struct Deployment {
    url: String,
    folder: tempfile::TempDir,
    args: Vec<String>,
    env: Vec<(&'static str, String)>,
}

impl Deployment {
    /// A fresh database and bucket prefix; `None` (skipped) without the services.
    async fn new(name: &str) -> Option<Self> {
        let s3 = crate::harness::s3::s3_settings()?;
        let url = crate::harness::postgres::fresh_database(name).await?;
        let prefix = crate::harness::s3::unique_prefix(name);
        Some(Self {
            url,
            folder: tempfile::tempdir().expect("dir"),
            args: vec![
                "--blob-store".into(),
                format!("s3://{}/{prefix}", s3.bucket),
                "--fit-workers".into(),
                "1".into(),
                "--job-lease-s".into(),
                LEASE_S.into(),
            ],
            env: vec![
                ("AWS_ENDPOINT", s3.endpoint.clone()),
                ("AWS_ALLOW_HTTP", "true".to_owned()),
                ("AWS_ACCESS_KEY_ID", s3.access_key_id.clone()),
                ("AWS_SECRET_ACCESS_KEY", s3.secret_access_key.clone()),
                ("AWS_REGION", s3.region.clone()),
            ],
        })
    }

    async fn start(&self, name: &str) -> ServerProcess {
        let args: Vec<&str> = self.args.iter().map(String::as_str).collect();
        let env: Vec<(&str, &str)> = self.env.iter().map(|(k, v)| (*k, v.as_str())).collect();
        start_instance(
            env!("CARGO_BIN_EXE_rrlab"),
            &self.url,
            self.folder.path(),
            name,
            &args,
            &env,
        )
        .await
    }
}

/// Uploads `csv` as a pendulum run of T1 on P1; the status and the answer.
async fn upload(server: &ServerProcess, csv: &str) -> (u16, Value) {
    let answer = server
        .client
        .post(format!(
            "{}/api/v1/traces?kind=pendulum&tyre_id=T1&rig_id=P1",
            server.base
        ))
        .header("content-type", "text/csv")
        .body(csv.to_owned())
        .send()
        .await
        .expect("upload");
    let status = answer.status().as_u16();
    (status, answer.json().await.unwrap_or(Value::Null))
}

/// The raw bytes `server` serves for a trace.
async fn raw(server: &ServerProcess, trace_id: i64) -> Vec<u8> {
    let answer = server
        .client
        .get(format!("{}/api/v1/traces/{trace_id}/raw", server.base))
        .send()
        .await
        .expect("raw");
    assert_eq!(answer.status(), 200, "raw bytes of trace {trace_id}");
    answer.bytes().await.expect("bytes").to_vec()
}

/// A pendulum run that no other upload of the test has: `k` sets its length.
fn run_csv(k: usize) -> String {
    pendulum_csv(600 + k)
}

/// Upload to A, read and fit on B; eight clients spread over both for 30 s with no 5xx; then
/// A is killed while it holds job leases, B finishes every acknowledged job, and every
/// acknowledged upload reads back from B byte for byte.
#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn two_instances_share_records_blobs_and_jobs_and_survive_a_kill() {
    let Some(deployment) = Deployment::new("instances").await else {
        return;
    };
    let a = deployment.start("a").await;
    a.register(&pendulum_register()).await;
    let b = deployment.start("b").await;

    // Upload to A; B reads the bytes and fits the run.
    let first = run_csv(0);
    let (status, answer) = upload(&a, &first).await;
    assert_eq!(status, 201, "{answer}");
    let first_id = answer["trace"]["trace_id"].as_i64().expect("an id");
    assert_eq!(raw(&b, first_id).await, first.as_bytes());
    let fit = b
        .client
        .post(format!("{}/api/v1/fits", b.base))
        .json(&json!({"trace_ids": [first_id], "options": {"contact_patch_m": 0.22}}))
        .send()
        .await
        .expect("fit");
    assert_eq!(fit.status(), 201, "a fit on B of a run uploaded to A");
    let fit: Value = fit.json().await.expect("json");
    let fit_id = fit["fit_id"].as_i64().expect("a fit id");
    let read = a
        .client
        .get(format!("{}/api/v1/fits/{fit_id}", a.base))
        .send()
        .await
        .expect("read");
    assert_eq!(read.status(), 200, "A reads the fit B made");

    // Eight clients for 30 s, each alternating between the instances: uploads, reads of what
    // they uploaded, the tyre's history, fits. No answer may be a 5xx.
    let servers = std::sync::Arc::new([
        (a.base.clone(), a.client.clone()),
        (b.base.clone(), b.client.clone()),
    ]);
    let until = Instant::now() + Duration::from_secs(30);
    let mut clients = Vec::new();
    for client in 0..8_usize {
        let servers = servers.clone();
        clients.push(tokio::spawn(async move {
            let mut stored: Vec<(i64, String)> = Vec::new();
            let mut answers: BTreeMap<u16, u64> = BTreeMap::new();
            let mut step = 0_usize;
            while Instant::now() < until {
                let (base, http) = &servers[(client + step) % 2];
                step += 1;
                let status = match step % 4 {
                    0 | 1 => {
                        let csv = run_csv(1 + client * 10_000 + step);
                        let answer = http
                            .post(format!(
                                "{base}/api/v1/traces?kind=pendulum&tyre_id=T1&rig_id=P1"
                            ))
                            .header("content-type", "text/csv")
                            .body(csv.clone())
                            .send()
                            .await
                            .expect("upload");
                        let status = answer.status().as_u16();
                        if status == 201 {
                            let body: Value = answer.json().await.expect("json");
                            let id = body["trace"]["trace_id"].as_i64().expect("id");
                            stored.push((id, csv));
                        }
                        status
                    }
                    2 => match stored.last() {
                        Some((id, _)) => http
                            .post(format!("{base}/api/v1/fits"))
                            .json(&json!({"trace_ids": [id], "options": {"contact_patch_m": 0.22}}))
                            .send()
                            .await
                            .expect("fit")
                            .status()
                            .as_u16(),
                        None => continue,
                    },
                    _ => http
                        .get(format!("{base}/api/v1/tyres/T1/history?limit=20"))
                        .send()
                        .await
                        .expect("history")
                        .status()
                        .as_u16(),
                };
                *answers.entry(status).or_default() += 1;
            }
            (stored, answers)
        }));
    }
    let mut stored = vec![(first_id, first)];
    let mut answers: BTreeMap<u16, u64> = BTreeMap::new();
    for client in clients {
        let (mine, counts) = client.await.expect("client");
        stored.extend(mine);
        for (status, n) in counts {
            *answers.entry(status).or_default() += n;
        }
    }
    assert!(
        answers.keys().all(|&status| status < 500),
        "no 5xx from either instance under load: {answers:?}"
    );
    assert!(
        answers.get(&201).copied().unwrap_or(0) >= 16,
        "the clients got work done: {answers:?}"
    );

    // Jobs queued on A. Once A's worker holds one, A is killed; B takes over every job whose
    // lease runs out and finishes it.
    let ids: Vec<i64> = stored.iter().map(|(id, _)| *id).collect();
    let mut jobs = Vec::new();
    for chunk in ids.chunks(ids.len().div_ceil(4)) {
        // Options no earlier fit of these runs used, so each request makes a fit.
        let fits: Vec<Value> = chunk
            .iter()
            .map(|id| json!({"trace_ids": [id], "options": {"contact_patch_m": 0.23}}))
            .collect();
        let answer = a
            .client
            .post(format!("{}/api/v1/jobs", a.base))
            .json(&json!({"fits": fits}))
            .send()
            .await
            .expect("queue");
        assert_eq!(answer.status(), 202, "a job is acknowledged");
        let job: Value = answer.json().await.expect("json");
        jobs.push((job["job_id"].as_i64().expect("job id"), chunk.len()));
    }
    let records = crate::harness::Records::open(std::path::Path::new(&deployment.url)).await;
    let a_pid = a.child.id().expect("A's pid");
    let held_by_a = format!("{a_pid}-");
    let deadline = Instant::now() + Duration::from_secs(60);
    loop {
        let Records::Postgres(pool) = &records else {
            unreachable!("the deployment is on PostgreSQL")
        };
        let holders: Vec<String> = sqlx::query_scalar(
            "select holder from fit_job where state = 'running' and holder is not null",
        )
        .fetch_all(pool)
        .await
        .expect("holders");
        if holders.iter().any(|h| h.starts_with(&held_by_a)) {
            break;
        }
        let open: i64 = records
            .count("select count(*) from fit_job where state in ('queued', 'running')")
            .await;
        assert!(
            open > 0,
            "every job finished before A was seen holding one: make the jobs longer"
        );
        assert!(Instant::now() < deadline, "A never claimed a job");
        tokio::time::sleep(Duration::from_millis(20)).await;
    }
    let mut a = a;
    a.child.start_kill().expect("SIGKILL A");
    let _ = a.child.wait().await;

    let deadline = Instant::now() + Duration::from_secs(120);
    for (job_id, total) in &jobs {
        let job = loop {
            let job: Value = b
                .client
                .get(format!("{}/api/v1/jobs/{job_id}", b.base))
                .send()
                .await
                .expect("job")
                .json()
                .await
                .expect("json");
            if job["state"] == "done" || job["state"] == "failed" {
                break job;
            }
            assert!(
                Instant::now() < deadline,
                "job {job_id} not finished by B: {job}"
            );
            tokio::time::sleep(Duration::from_millis(100)).await;
        };
        assert_eq!(job["state"], "done", "{job}");
        assert_eq!(job["done"], json!(total), "{job}");
        let items = job["items"].as_array().expect("items");
        assert_eq!(items.len(), *total, "{job}");
        for item in items {
            assert!(
                item["fit_id"].is_i64(),
                "every fit request made its fit: {item}"
            );
        }
    }
    let taken_over = records
        .count("select count(*) from fit_job where attempts > 1")
        .await;
    assert!(taken_over >= 1, "B took over the job A held");
    // No fit request of a job made two fits: one item per position, one fit per item.
    let (items, distinct) = records
        .pair("select count(*), count(distinct fit_id) from fit_job_item")
        .await;
    assert_eq!(items, distinct);

    // Every acknowledged upload is readable from B, byte for byte.
    for (id, csv) in &stored {
        assert_eq!(raw(&b, *id).await, csv.as_bytes(), "trace {id} from B");
    }
    records.close().await;
    crate::harness::postgres::drop_database(&deployment.url).await;
}

use crate::harness::Records;
