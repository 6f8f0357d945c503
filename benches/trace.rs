//! Trace ingestion: CSV parsing throughput, and a full 1,000,000-row upload through HTTP into
//! SQLite. Figures and the commands that reproduce them are in `benches/README.md`.

use std::hint::black_box;

mod common;

use criterion::{Criterion, Throughput, criterion_group, criterion_main};
use rrlab::config::Config;
use rrlab::trace::TraceKind;

/// A 1M-row pendulum CSV (about 25 MB), like a 1 kHz encoder log of a long run.
fn big_csv(rows: usize) -> String {
    let mut out = String::with_capacity(rows * 26);
    out.push_str("t_s,angle_rad\n");
    for i in 0..rows {
        let t = i as f64 * 0.001;
        let angle = 0.6 * (-0.02 * t).exp() * (std::f64::consts::TAU * t / 1.8).cos();
        out.push_str(&format!("{t:.4},{angle:.8}\n"));
    }
    out
}

fn parse(c: &mut Criterion) {
    let csv = big_csv(1_000_000);
    let mut group = c.benchmark_group("csv_parse");
    group.throughput(Throughput::Bytes(csv.len() as u64));
    group.sample_size(20);
    group.bench_function("pendulum_1m_rows", |b| {
        b.iter(|| {
            rrlab::trace::csv::parse(black_box(csv.as_bytes()), TraceKind::Pendulum)
                .map(|(columns, _)| columns.time_s.len())
        })
    });
    group.finish();
}

fn upload(c: &mut Criterion) {
    let Ok(runtime) = tokio::runtime::Runtime::new() else {
        return;
    };
    let Ok(dir) = tempfile::tempdir() else { return };
    let config = Config::for_database(dir.path().join("bench.sqlite"));
    let Some((base, client)) = runtime.block_on(common::serve_in_process(config)) else {
        return;
    };
    let csv = bytes::Bytes::from(big_csv(1_000_000));
    let url = format!("{base}/api/v1/traces?kind=pendulum&tyre_id=T1&rig_id=P1");
    let mut group = c.benchmark_group("upload");
    group.throughput(Throughput::Bytes(csv.len() as u64));
    group.sample_size(10);
    group.bench_function("pendulum_1m_rows_http_sqlite", |b| {
        b.iter(|| {
            runtime.block_on(async {
                let response = client
                    .post(&url)
                    .header("content-type", "text/csv")
                    .body(csv.clone())
                    .send()
                    .await
                    .map(|r| r.status().as_u16());
                assert_eq!(response.ok(), Some(201));
            })
        })
    });
    group.finish();
}

criterion_group!(benches, parse, upload);
criterion_main!(benches);
