//! SQLite with one instance against PostgreSQL with one and with two, side by side in one run,
//! against the release server binary on loopback: the upload rate of 2,000-row traces with 16
//! clients for 10 s (spread over the instances), and the latency of a tyre's history (first
//! page of 50) with many fits stored, asked of the instances in turn.
//!
//! Needs a PostgreSQL server: `RRLAB_BENCH_POSTGRES_URL` or `RRLAB_TEST_POSTGRES_URL` (a user
//! that may create databases; `source .ci/services.sh` starts one). Run with
//! `cargo bench --bench instances`; `RRLAB_BENCH_FITS` sets how many fits the PostgreSQL history
//! is measured at (default 1,000,000). Figures go to `benches/README.md`.

use std::process::Stdio;
use std::time::Duration;

use sqlx::Connection;

#[path = "common/mod.rs"]
mod common;

use common::Records;

struct Instance {
    _child: tokio::process::Child,
    base: String,
}

/// Starts the release binary on `database`, with its token file in `folder`.
async fn start(database: &str, folder: &std::path::Path, name: &str) -> anyhow::Result<Instance> {
    let port = std::net::TcpListener::bind("127.0.0.1:0")?
        .local_addr()?
        .port();
    let child = tokio::process::Command::new(env!("CARGO_BIN_EXE_rrlab"))
        .args([
            "--database",
            database,
            "--bind",
            &format!("127.0.0.1:{port}"),
        ])
        .arg("--admin-token-file")
        .arg(folder.join("admin-token"))
        .arg("--database-pool")
        .arg("16")
        .env("RUST_LOG", "warn")
        .stdout(Stdio::null())
        .stderr(std::fs::File::create(folder.join(format!("{name}.log")))?)
        .kill_on_drop(true)
        .spawn()?;
    let base = format!("http://127.0.0.1:{port}");
    let probe = reqwest::Client::new();
    for _ in 0..1500 {
        if probe
            .get(format!("{base}/api/v1/health"))
            .send()
            .await
            .is_ok_and(|r| r.status().is_success())
        {
            return Ok(Instance {
                _child: child,
                base,
            });
        }
        tokio::time::sleep(Duration::from_millis(20)).await;
    }
    anyhow::bail!("{name} did not start; see {}", folder.display())
}

#[tokio::main]
async fn main() -> anyhow::Result<()> {
    let server = std::env::var("RRLAB_BENCH_POSTGRES_URL")
        .or_else(|_| std::env::var("RRLAB_TEST_POSTGRES_URL"))
        .map_err(|_| anyhow::anyhow!("set RRLAB_BENCH_POSTGRES_URL (or source .ci/services.sh)"))?;
    let many: usize = std::env::var("RRLAB_BENCH_FITS")
        .ok()
        .and_then(|n| n.parse().ok())
        .unwrap_or(1_000_000);
    println!(
        "| deployment | uploads/s | history p50 / p99, 500 fits | history p50 / p99, 50,000 fits on one tyre | fits stored |"
    );
    println!("|---|---|---|---|---|");
    for (label, engine, instances) in [
        ("SQLite, 1 instance", "sqlite", 1),
        ("PostgreSQL, 1 instance", "postgres", 1),
        ("PostgreSQL, 2 instances", "postgres", 2),
    ] {
        let folder = tempfile::tempdir()?;
        let (database, records) = if engine == "sqlite" {
            let path = folder.path().join("bench.sqlite");
            (path.display().to_string(), None)
        } else {
            let name = format!(
                "rrlab_bench_{}_{instances}",
                std::time::SystemTime::now()
                    .duration_since(std::time::UNIX_EPOCH)?
                    .as_millis()
            );
            let mut admin = sqlx::PgConnection::connect(&server).await?;
            sqlx::query(sqlx::AssertSqlSafe(format!("create database {name}")))
                .execute(&mut admin)
                .await?;
            let url = format!(
                "{}/{name}",
                server.rsplit_once('/').map_or(&*server, |p| p.0)
            );
            (url, Some(name))
        };
        let mut running = Vec::new();
        running.push(start(&database, folder.path(), "a").await?);
        let client = common::token_client(&folder.path().join("admin-token"))?;
        common::register(&client, &running[0].base).await?;
        for k in 1..instances {
            running.push(start(&database, folder.path(), &format!("i{k}")).await?);
        }
        let bases: Vec<String> = running.iter().map(|i| i.base.clone()).collect();
        let rate = common::upload_rate(&client, &bases, |k| common::csv(2000, k)).await?;

        // Fits to ask the history of: one real fit, copied in SQL.
        let fit_id = common::reference_fit(&client, &bases[0]).await?;
        let records = match &records {
            None => {
                Records::Sqlite(sqlx::SqlitePool::connect(&format!("sqlite://{database}")).await?)
            }
            Some(_) => Records::Postgres(sqlx::PgPool::connect(&database).await?),
        };
        // SQLite as in `benches/budget.rs` (100,000 fits: 500 on each of 100 tyres, 50,000 on one); PostgreSQL at `many` fits: 500 on
        // each of the other tyres, 50,000 on one.
        let spread = if engine == "sqlite" {
            50_000
        } else {
            many.saturating_sub(50_000).max(500)
        };
        let tyres = spread / 500;
        for t in 0..tyres {
            records
                .execute(format!(
                    "insert into tyre (tyre_id, class) values ('S{t}', 'C3') on conflict do nothing"
                ))
                .await?;
            records.copy_fit(fit_id, &format!("S{t}"), 500).await?;
        }
        records.copy_fit(fit_id, "T1", 50_000).await?;
        // The copies went in behind the server's back: its kept summaries are rebuilt.
        records.rebuild_summaries().await?;
        records.analyse().await?;
        let total = records.fits().await?;
        let (p50, p99) = common::history(&client, &bases, "S7").await?;
        let (big50, big99) = common::history(&client, &bases, "T1").await?;
        println!(
            "| {label} | {rate:.0} | {p50:.2} / {p99:.2} ms | {big50:.1} / {big99:.1} ms | {total} |"
        );
        drop(running);
        if let (Records::Postgres(pool), Some(name)) = (records, database_name(&database, engine)) {
            pool.close().await;
            let mut admin = sqlx::PgConnection::connect(&server).await?;
            sqlx::query(sqlx::AssertSqlSafe(format!(
                "drop database if exists {name} with (force)"
            )))
            .execute(&mut admin)
            .await?;
        }
    }
    Ok(())
}

/// The database name of a PostgreSQL URL (for dropping it afterwards).
fn database_name(database: &str, engine: &str) -> Option<String> {
    (engine == "postgres").then(|| database.rsplit('/').next().unwrap_or_default().to_owned())
}
