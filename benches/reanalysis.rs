//! Re-analysis throughput, against the release server binary on loopback: 1,000 stored
//! pendulum traces of 10,000 samples (a release at 500 Hz with MEMS-like noise) fitted
//! again by one `POST /api/v1/reanalyses` job, end to end (read the samples, fit, store the
//! fit and its report). Run with `cargo bench --bench reanalysis`; figures go to
//! `benches/README.md`. `RRLAB_BENCH_RUNS` changes the number of traces.

use std::time::{Duration, Instant};

#[path = "common/mod.rs"]
mod common;

#[tokio::main]
async fn main() -> anyhow::Result<()> {
    let runs: u64 = std::env::var("RRLAB_BENCH_RUNS")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(1000);
    let dir = tempfile::tempdir()?;
    let database = dir.path().join("reanalysis.sqlite");
    let (mut child, base, client) = common::start_release_server(&database).await?;
    common::register(&client, &base).await?;

    // One simulated release; each stored run is it with noise of its own (so each is its own
    // set of runs), 10,000 samples.
    let sim = rrlab::sim::pendulum::simulate(&rrlab::sim::pendulum::PendulumSimConfig {
        sample_rate_hz: 500.0,
        max_duration_s: 100.0,
        noise_sigma_rad: 0.0,
        encoder_bits: None,
        ..rrlab::sim::pendulum::PendulumSimConfig::reference(1)
    })?;
    let samples = sim.t_s.len();
    let started = Instant::now();
    for i in 0..runs {
        use rand::SeedableRng;
        use rand_distr::Distribution;
        let mut rng = rand::rngs::StdRng::seed_from_u64(i);
        // MEMS-like: white noise of 1e-4 rad.
        let noise = rand_distr::Normal::new(0.0, 1e-4)?;
        let angle: Vec<f64> = sim
            .angle_rad
            .iter()
            .map(|a| a + noise.sample(&mut rng))
            .collect();
        let body = rrlab::sim::to_csv("t_s", "angle_rad", &sim.t_s, &angle);
        let answer = client
            .post(format!(
                "{base}/api/v1/traces?kind=pendulum&tyre_id=T1&rig_id=P1&contact_patch_m=0.22"
            ))
            .header("content-type", "text/csv")
            .body(body)
            .send()
            .await?;
        anyhow::ensure!(answer.status() == 201, "upload: {}", answer.text().await?);
    }
    println!(
        "stored {runs} traces of {samples} samples (with their default fits) in {:.1} s",
        started.elapsed().as_secs_f64()
    );

    // The page's poll: each GET rebuilds the report so far, so a faster poll costs the
    // server more (`RRLAB_BENCH_POLL_MS`, default 200 ms; the re-analysis page reloads every
    // 3 s).
    let poll = Duration::from_millis(
        std::env::var("RRLAB_BENCH_POLL_MS")
            .ok()
            .and_then(|v| v.parse().ok())
            .unwrap_or(200),
    );
    let fit_before = fit_seconds(&client, &base).await?;
    let started = Instant::now();
    let job: serde_json::Value = client
        .post(format!("{base}/api/v1/reanalyses"))
        .json(&serde_json::json!({"tyre_id": "T1", "include_current": true}))
        .send()
        .await?
        .json()
        .await?;
    let url = format!("{base}/api/v1/reanalyses/{}?limit=1", job["job_id"]);
    let done = loop {
        let body: serde_json::Value = client.get(&url).send().await?.json().await?;
        if matches!(body["state"].as_str(), Some("done" | "failed")) {
            break body;
        }
        tokio::time::sleep(poll).await;
    };
    let seconds = started.elapsed().as_secs_f64();
    anyhow::ensure!(done["state"] == "done", "{done}");
    anyhow::ensure!(
        done["totals"]["refitted"] == runs,
        "every trace re-fitted: {}",
        done["totals"]
    );
    println!(
        "re-analysis of {runs} traces: {seconds:.2} s = {:.0} traces/s ({:.2} ms per trace); largest move {} old SE",
        runs as f64 / seconds,
        1000.0 * seconds / runs as f64,
        done["totals"]["steady"]["max_abs_difference_in_se"]
    );
    // The job's own span, from its first claim to its last outcome (the server's clock): the
    // wall time above less the poll's granularity.
    let span = |field: &str| {
        done[field]
            .as_str()
            .and_then(rrlab::timestamp::Timestamp::parse)
            .map(rrlab::timestamp::Timestamp::unix_seconds)
    };
    if let (Some(from), Some(to)) = (span("started_at"), span("finished_at")) {
        let server = to - from;
        println!(
            "the job's span on the server: {server:.2} s = {:.0} traces/s ({:.2} ms per trace)",
            runs as f64 / server,
            1000.0 * server / runs as f64
        );
    }
    let fit_after = fit_seconds(&client, &base).await?;
    let fits = fit_after.1 - fit_before.1;
    println!(
        "of which the fits themselves (the server's fit histogram): {:.2} ms per fit over {fits:.0} fits",
        1000.0 * (fit_after.0 - fit_before.0) / fits.max(1.0)
    );
    child.kill().await?;
    Ok(())
}

/// The pendulum fits' total seconds and count from `/metrics`.
async fn fit_seconds(client: &reqwest::Client, base: &str) -> anyhow::Result<(f64, f64)> {
    let text = client
        .get(format!("{base}/metrics"))
        .send()
        .await?
        .text()
        .await?;
    let read = |suffix: &str| {
        text.lines()
            .find(|l| {
                l.starts_with(&format!("rrlab_fit_duration_seconds_{suffix}"))
                    && l.contains("pendulum")
            })
            .and_then(|l| l.rsplit(' ').next())
            .and_then(|v| v.parse::<f64>().ok())
            .unwrap_or(0.0)
    };
    Ok((read("sum"), read("count")))
}
