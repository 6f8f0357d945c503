//! Batches of fits as queued jobs: 202 with the job's address, progress, each fit request's
//! outcome, and a job whose instance is killed mid-way finished by another instance on the
//! same database, with no fit made twice.

use std::time::Duration;

use serde_json::{Value, json};

use crate::harness::process::{pendulum_register, start_with_args};
use crate::harness::{TestApp, wait_until};

/// A pendulum run of the reference simulator at `rate_hz` (a longer one takes a while to fit).
fn pendulum_csv(seed: u64, rate_hz: f64) -> String {
    let sim = rrlab::sim::pendulum::simulate(&rrlab::sim::pendulum::PendulumSimConfig {
        sample_rate_hz: rate_hz,
        ..rrlab::sim::pendulum::PendulumSimConfig::reference(seed)
    })
    .expect("sim");
    rrlab::sim::to_csv("t_s", "angle_rad", &sim.t_s, &sim.angle_rad)
}

/// Polls a job until it has ended, and returns it.
async fn until_ended(client: &reqwest::Client, url: &str, limit: Duration) -> Value {
    wait_until("the job to end", limit, || async {
        let job: Value = client.get(url).send().await.ok()?.json().await.ok()?;
        matches!(job["state"].as_str(), Some("done" | "failed")).then_some(job)
    })
    .await
}

#[tokio::test]
async fn a_tyre_batch_is_queued_and_every_trace_gets_its_fit() {
    let app = TestApp::spawn().await;
    let seed = app.seed_register().await;
    let mut trace_ids = Vec::new();
    for run in 0..4 {
        let (status, _, body) = app
            .upload_csv(
                &format!("{}&contact_patch_m=0.22", seed.pendulum_query()),
                pendulum_csv(40 + run, 200.0),
            )
            .await;
        assert_eq!(status, 201, "{body}");
        trace_ids.push(body["trace"]["trace_id"].as_i64().expect("id"));
    }
    let (_, before) = app
        .get_json(&format!("/api/v1/fits?tyre_id={}", seed.tyre))
        .await;
    let fits_before = before["items"].as_array().expect("items").len();

    let (queued, location) = app
        .post_accepted("/api/v1/jobs", &json!({"tyre_id": seed.tyre}))
        .await;
    assert_eq!(queued["total"], 4);
    assert_eq!(location, format!("/api/v1/jobs/{}", queued["job_id"]));

    let job = until_ended(&app.client, &app.url(&location), Duration::from_secs(120)).await;
    assert_eq!(job["state"], "done", "{job}");
    assert_eq!(job["done"], 4);
    let items = job["items"].as_array().expect("items");
    assert_eq!(items.len(), 4);
    let mut fitted = Vec::new();
    for (position, item) in items.iter().enumerate() {
        assert_eq!(item["position"], position);
        let fit_id = item["fit_id"]
            .as_i64()
            .unwrap_or_else(|| panic!("a fit: {item}"));
        let (status, fit) = app.get_json(&format!("/api/v1/fits/{fit_id}")).await;
        assert_eq!(status, 200);
        fitted.push(fit["trace_ids"][0].as_i64().expect("trace"));
    }
    // Oldest first, one fit for each trace of the tyre.
    assert_eq!(fitted, trace_ids);
    let (_, after) = app
        .get_json(&format!("/api/v1/fits?tyre_id={}", seed.tyre))
        .await;
    assert_eq!(
        after["items"].as_array().expect("items").len(),
        fits_before + 4
    );
    app.stop().await;
}

#[tokio::test]
async fn a_refused_fit_request_is_an_outcome_and_the_others_still_run() {
    let app = TestApp::spawn().await;
    let seed = app.seed_register().await;
    let (status, _, body) = app
        .upload_csv(&seed.pendulum_query(), pendulum_csv(7, 200.0))
        .await;
    assert_eq!(status, 201, "{body}");
    let id = body["trace"]["trace_id"].as_i64().expect("id");
    let (status, job) = app
        .post_json(
            "/api/v1/jobs",
            &json!({"fits": [
                {"trace_ids": [id], "options": {"contact_patch_m": 0.22}},
                {"trace_ids": [id + 1000]},
                {"trace_ids": [id]},
            ]}),
        )
        .await;
    assert_eq!(status, 202, "{job}");
    let url = app.url(&format!("/api/v1/jobs/{}", job["job_id"]));
    let job = until_ended(&app.client, &url, Duration::from_secs(60)).await;
    assert_eq!(job["state"], "done", "{job}");
    let items = job["items"].as_array().expect("items");
    assert!(items[0]["fit_id"].is_i64(), "{}", items[0]);
    assert_eq!(items[1]["problem"]["status"], 422, "{}", items[1]);
    assert!(
        items[1]["problem"]["errors"][0]["message"]
            .as_str()
            .is_some_and(|m| m.contains("there is no trace")),
        "{}",
        items[1]
    );
    // Without a contact-patch length the fit request is refused with the reason, as POST
    // /fits would refuse it.
    assert_eq!(items[2]["problem"]["status"], 422, "{}", items[2]);
    app.stop().await;
}

#[tokio::test]
async fn a_job_that_cannot_be_queued_is_refused_with_the_field() {
    let app = TestApp::spawn().await;
    let seed = app.seed_register().await;
    let too_many: Vec<Value> = (0..10_001).map(|i| json!({"trace_ids": [i + 1]})).collect();
    for (body, field) in [
        (json!({}), "fits"),
        (json!({"fits": [], "tyre_id": seed.tyre}), "fits"),
        (json!({"fits": []}), "fits"),
        (json!({"fits": [{"trace_ids": []}]}), "fits[0].trace_ids"),
        (json!({"tyre_id": "NO-SUCH"}), "tyre_id"),
        (json!({"tyre_id": seed.tyre}), "fits"),
        (
            json!({"fits": [{"trace_ids": [1]}], "model": "pendulum"}),
            "model",
        ),
        (json!({"fits": too_many}), "fits"),
    ] {
        let (status, problem) = app.post_json("/api/v1/jobs", &body).await;
        assert_eq!(status, 422, "{problem}");
        assert_eq!(problem["errors"][0]["field"], field, "{problem}");
    }
    let (status, _) = app.get_json("/api/v1/jobs/99999").await;
    assert_eq!(status, 404);
    let (status, _) = app.get_json("/api/v1/jobs/not-a-job").await;
    assert_eq!(status, 404);
    app.stop().await;
}

/// Two server processes on one database file (SQLite serves several processes on one
/// machine). The instance holding the job is SIGKILLed mid-way; the other takes the job over
/// once its lease runs out and finishes it: every fit request has exactly one outcome and the
/// tyre has exactly one fit per trace.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_job_whose_instance_is_killed_is_finished_by_the_other_without_a_fit_twice() {
    const RUNS: usize = 16;
    let dir = tempfile::tempdir().expect("dir");
    let database = dir.path().join("shared.sqlite");
    let args = ["--job-lease-s", "3", "--fit-workers", "1"];
    let first = start_with_args(env!("CARGO_BIN_EXE_rrlab"), &database, &args).await;
    first.register(&pendulum_register()).await;
    for run in 0..RUNS {
        let answer = first
            .client
            .post(format!(
                "{}/api/v1/traces?kind=pendulum&tyre_id=T1&rig_id=P1",
                first.base
            ))
            .header("content-type", "text/csv")
            .body(pendulum_csv(100 + run as u64, 1000.0))
            .send()
            .await
            .expect("upload");
        assert_eq!(answer.status(), 201);
    }
    let second = start_with_args(env!("CARGO_BIN_EXE_rrlab"), &database, &args).await;
    let pool = sqlx::SqlitePool::connect(&format!("sqlite://{}?mode=ro", database.display()))
        .await
        .expect("open");
    let fits_before: i64 = sqlx::query_scalar("select count(*) from fit")
        .fetch_one(&pool)
        .await
        .expect("count");

    let answer = first
        .client
        .post(format!("{}/api/v1/jobs", first.base))
        .json(&json!({"tyre_id": "T1", "options": {"contact_patch_m": 0.22}}))
        .send()
        .await
        .expect("queue");
    assert_eq!(answer.status(), 202);
    let job: Value = answer.json().await.expect("json");
    let job_id = job["job_id"].as_i64().expect("id");

    // Kill whichever instance holds the job, once it has made its first fit.
    let holder: String = wait_until("a fit of the job", Duration::from_secs(60), || async {
        sqlx::query_scalar::<_, String>(
            "select holder from fit_job where job_id = ? and done >= 1 and done < total",
        )
        .bind(job_id)
        .fetch_optional(&pool)
        .await
        .ok()
        .flatten()
    })
    .await;
    let first_pid = first.child.id().expect("pid");
    let (mut doomed, survivor) = if holder.starts_with(&format!("{first_pid}-")) {
        (first, second)
    } else {
        (second, first)
    };
    doomed.child.start_kill().expect("SIGKILL");
    let _ = doomed.child.wait().await;
    let done_at_kill: i64 = sqlx::query_scalar("select done from fit_job where job_id = ?")
        .bind(job_id)
        .fetch_one(&pool)
        .await
        .expect("done");
    assert!((done_at_kill as usize) < RUNS, "killed mid-way");

    let url = format!("{}/api/v1/jobs/{job_id}", survivor.base);
    let job = until_ended(&survivor.client, &url, Duration::from_secs(180)).await;
    assert_eq!(job["state"], "done", "{job}");
    assert_eq!(job["done"], RUNS);
    assert!(job["attempts"].as_i64() >= Some(2), "taken over: {job}");
    let items = job["items"].as_array().expect("items");
    assert_eq!(items.len(), RUNS, "one outcome per fit request");
    let mut fit_ids: Vec<i64> = items
        .iter()
        .map(|item| item["fit_id"].as_i64().unwrap_or_else(|| panic!("{item}")))
        .collect();
    fit_ids.sort_unstable();
    fit_ids.dedup();
    assert_eq!(fit_ids.len(), RUNS, "a distinct fit for each");
    let fits_after: i64 = sqlx::query_scalar("select count(*) from fit")
        .fetch_one(&pool)
        .await
        .expect("count");
    assert_eq!(
        fits_after - fits_before,
        RUNS as i64,
        "no fit made twice, none lost: the killed worker's uncommitted fit rolled back"
    );
    let per_trace: i64 = sqlx::query_scalar(
        "select max(n) from (select count(*) as n from fit_trace ft join fit f using (fit_id)
           where f.fit_id in (select fit_id from fit_job_item where job_id = ?) group by ft.trace_id)",
    )
    .bind(job_id)
    .fetch_one(&pool)
    .await
    .expect("per trace");
    assert_eq!(per_trace, 1, "each trace fitted once by the job");
}

#[tokio::test]
async fn a_retried_job_request_with_its_key_is_queued_once() {
    let app = TestApp::spawn_with(|config| config.fit_workers = 0).await;
    let seed = app.seed_register().await;
    let (status, _, body) = app
        .upload_csv(&seed.pendulum_query(), pendulum_csv(3, 200.0))
        .await;
    assert_eq!(status, 201, "{body}");
    let body = json!({"tyre_id": seed.tyre, "options": {"contact_patch_m": 0.22}});
    let mut answers = Vec::new();
    for _ in 0..2 {
        let answer = app
            .client
            .post(app.url("/api/v1/jobs"))
            .header("idempotency-key", "nightly-refit-1")
            .json(&body)
            .send()
            .await
            .expect("queue");
        assert_eq!(answer.status(), 202);
        let location = answer.headers().get("location").cloned();
        answers.push((location, answer.json::<Value>().await.expect("json")));
    }
    assert_eq!(
        answers[0].1["job_id"], answers[1].1["job_id"],
        "the same job"
    );
    assert_eq!(answers[0].0, answers[1].0, "the same Location");
    let jobs = app
        .records()
        .await
        .count("select count(*) from fit_job")
        .await;
    assert_eq!(jobs, 1, "queued once");
    // With no workers on this instance the job waits, queued, for another instance's.
    let (_, job) = app
        .get_json(&format!("/api/v1/jobs/{}", answers[0].1["job_id"]))
        .await;
    assert_eq!(job["state"], "queued", "{job}");
    app.stop().await;
}

/// A fit request whose worker died on it twice in a row is given up with a problem as its
/// outcome, and the rest of the job runs.
#[tokio::test]
async fn a_fit_request_that_keeps_killing_its_worker_is_given_up_and_the_job_goes_on() {
    let dir = tempfile::tempdir().expect("dir");
    let database = dir.path().join("stalled.sqlite");
    let app = TestApp::spawn_on(database.clone(), |config| config.fit_workers = 0).await;
    let seed = app.seed_register().await;
    for run in 0..2 {
        let (status, _, body) = app
            .upload_csv(
                &format!("{}&contact_patch_m=0.22", seed.pendulum_query()),
                pendulum_csv(60 + run, 200.0),
            )
            .await;
        assert_eq!(status, 201, "{body}");
    }
    let (status, job) = app
        .post_json("/api/v1/jobs", &json!({"tyre_id": seed.tyre}))
        .await;
    assert_eq!(status, 202, "{job}");
    let job_id = job["job_id"].as_i64().expect("id");
    // As two workers that died on its first fit request left it: claimed twice at done = 0,
    // the last lease run out.
    let pool = sqlx::SqlitePool::connect(&format!("sqlite://{}", database.display()))
        .await
        .expect("open");
    sqlx::query(
        "update fit_job set state = 'running', holder = 'dead-w0', attempts = 2,
                lease_until = '2000-01-01T00:00:00.000Z', claimed_done = 0, stalls = 1
          where job_id = ?",
    )
    .bind(job_id)
    .execute(&pool)
    .await
    .expect("stall the job");
    app.stop().await;

    let app = TestApp::spawn_on(database, |_| {}).await;
    let url = app.url(&format!("/api/v1/jobs/{job_id}"));
    let job = until_ended(&app.client, &url, Duration::from_secs(60)).await;
    assert_eq!(job["state"], "done", "{job}");
    let items = job["items"].as_array().expect("items");
    assert_eq!(
        items[0]["problem"]["type"], "urn:rrlab:problem:fit-abandoned",
        "{}",
        items[0]
    );
    assert!(items[1]["fit_id"].is_i64(), "the rest runs: {}", items[1]);
    app.stop().await;
}
