//! The performance budget, against the release server binary on loopback:
//! small-trace upload rate with 16 concurrent clients, and history query latency with
//! 100,000 fits stored. Run with `cargo bench --bench budget`; figures go to
//! `benches/README.md`. (Peak RSS of a 1M-row upload: `bash benches/upload_rss.sh`.)

use std::process::Stdio;
use std::time::{Duration, Instant};

use serde_json::json;

fn csv(rows: usize) -> String {
    let mut out = String::from("t_s,angle_rad\n");
    for i in 0..rows {
        let t = i as f64 * 0.002;
        out.push_str(&format!("{t},{}\n", 0.5 * (t * 3.3).cos()));
    }
    out
}

fn percentile(sorted: &[f64], p: f64) -> f64 {
    sorted[((sorted.len() as f64 - 1.0) * p).round() as usize]
}

#[tokio::main]
async fn main() -> anyhow::Result<()> {
    let dir = tempfile::tempdir()?;
    let database = dir.path().join("budget.sqlite");
    let port = std::net::TcpListener::bind("127.0.0.1:0")?
        .local_addr()?
        .port();
    let mut child = tokio::process::Command::new(env!("CARGO_BIN_EXE_rrlab"))
        .arg("--database")
        .arg(&database)
        .arg("--bind")
        .arg(format!("127.0.0.1:{port}"))
        // Extra server flags, e.g. `RRLAB_BENCH_ARGS="--blob-store /tmp/blobs"`.
        .args(
            std::env::var("RRLAB_BENCH_ARGS")
                .unwrap_or_default()
                .split_whitespace(),
        )
        .env("RUST_LOG", "warn")
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .kill_on_drop(true)
        .spawn()?;
    let base = format!("http://127.0.0.1:{port}");
    let probe = reqwest::Client::new();
    for _ in 0..500 {
        if probe
            .get(format!("{base}/api/v1/health"))
            .send()
            .await
            .is_ok_and(|r| r.status().is_success())
        {
            break;
        }
        tokio::time::sleep(Duration::from_millis(20)).await;
    }
    let token = std::fs::read_to_string(rrlab::app::admin_token_file(
        &rrlab::config::Config::for_database(&database),
    ))?;
    let client = reqwest::Client::builder()
        .default_headers(
            [(
                reqwest::header::AUTHORIZATION,
                format!("Bearer {}", token.trim()).parse()?,
            )]
            .into_iter()
            .collect(),
        )
        .pool_max_idle_per_host(32)
        .build()?;
    for (path, body) in [
        ("/api/v1/tyres", json!({"tyre_id": "T1", "class": "C3"})),
        (
            "/api/v1/rigs",
            json!({"rig_id": "P1", "kind": "pendulum", "mass_kg": 8000.0, "cg_offset_m": 0.25, "inertia_cm_kg_m2": 800.0, "rolling_radius_m": 0.52, "test_tyres": 2}),
        ),
    ] {
        client
            .post(format!("{base}{path}"))
            .json(&body)
            .send()
            .await?;
    }

    // 1. Uploads of 2,000-row traces, 16 clients, 10 s.
    let body = csv(2000);
    let deadline = Instant::now() + Duration::from_secs(10);
    let started = Instant::now();
    let mut workers = Vec::new();
    for _ in 0..16 {
        let (client, base, body) = (client.clone(), base.clone(), body.clone());
        workers.push(tokio::spawn(async move {
            let mut ok = 0usize;
            while Instant::now() < deadline {
                let response = client
                    .post(format!(
                        "{base}/api/v1/traces?kind=pendulum&tyre_id=T1&rig_id=P1"
                    ))
                    .header("content-type", "text/csv")
                    .body(body.clone())
                    .send()
                    .await;
                if response.is_ok_and(|r| r.status() == 201) {
                    ok += 1;
                }
            }
            ok
        }));
    }
    let mut uploads = 0;
    for w in workers {
        uploads += w.await?;
    }
    let elapsed = started.elapsed().as_secs_f64();
    println!(
        "uploads: {uploads} 2,000-row traces in {elapsed:.1} s with 16 clients = {:.0}/s ({} bytes each)",
        uploads as f64 / elapsed,
        body.len()
    );

    // 2. History with 100,000 fits stored: one real fit, copied in SQL (spread over 100 tyres,
    //    and all on one tyre), then timed queries of the first page.
    let sim =
        rrlab::sim::pendulum::simulate(&rrlab::sim::pendulum::PendulumSimConfig::reference(1))?;
    let answer: serde_json::Value = client
        .post(format!(
            "{base}/api/v1/traces?kind=pendulum&tyre_id=T1&rig_id=P1&contact_patch_m=0.22"
        ))
        .header("content-type", "text/csv")
        .body(rrlab::sim::to_csv(
            "t_s",
            "angle_rad",
            &sim.t_s,
            &sim.angle_rad,
        ))
        .send()
        .await?
        .json()
        .await?;
    let fit_id = answer["fit"]["fit_id"].as_i64().unwrap_or_default();
    let pool = sqlx::SqlitePool::connect(&format!("sqlite://{}", database.display())).await?;
    for t in 0..100 {
        sqlx::query(sqlx::AssertSqlSafe(format!(
            "insert or ignore into tyre (tyre_id, class) values ('S{t}', 'C3')"
        )))
        .execute(&pool)
        .await?;
    }
    let columns = "model, model_version, tyre_id, rig_id, trace_key, load_n, pressure_kpa, ambient_c, measured_at, steady_name, cr_steady, cr_steady_se, cr_steady_lo, cr_steady_hi, transient_name, transient, transient_se, transient_lo, transient_hi, warnings, created_by";
    let copy = |tyre: &str, n: usize| {
        let select = columns
            .replace("tyre_id", &format!("'{tyre}' as tyre_id"))
            .replace("trace_key", "cast(x as text) as trace_key")
            .replace(
                "measured_at",
                "strftime('%Y-%m-%dT%H:%M:%fZ', 'now', '-' || x || ' seconds') as measured_at",
            );
        format!(
            "with recursive c(x) as (select 1 union all select x + 1 from c where x < {n})
             insert into fit ({columns}) select {select} from c, fit where fit.fit_id = {fit_id}"
        )
    };
    for t in 0..100 {
        sqlx::query(sqlx::AssertSqlSafe(copy(&format!("S{t}"), 500)))
            .execute(&pool)
            .await?;
    }
    sqlx::query(sqlx::AssertSqlSafe(copy("T1", 50_000)))
        .execute(&pool)
        .await?;
    let total: i64 = sqlx::query_scalar("select count(*) from fit")
        .fetch_one(&pool)
        .await?;
    println!("fits stored: {total}");
    for (label, tyre) in [
        ("a tyre with 500 fits", "S7"),
        ("the tyre with 50,000 fits", "T1"),
    ] {
        let mut times = Vec::new();
        for _ in 0..200 {
            let t0 = Instant::now();
            let status = client
                .get(format!("{base}/api/v1/tyres/{tyre}/history?limit=50"))
                .send()
                .await?
                .status();
            anyhow::ensure!(status.is_success(), "history {status}");
            times.push(t0.elapsed().as_secs_f64() * 1000.0);
        }
        times.sort_by(f64::total_cmp);
        println!(
            "history, {label}: p50 {:.2} ms, p99 {:.2} ms (first page of 50, 200 requests)",
            percentile(&times, 0.5),
            percentile(&times, 0.99)
        );
    }
    child.start_kill()?;
    Ok(())
}
