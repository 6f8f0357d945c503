//! DAQ file readers and uploads: MDF4 and TDMS parse throughput on ~200 MB files built in
//! memory, and a 200 MB MDF4 pendulum upload with its default fit over HTTP into SQLite.
//! Figures and the commands that reproduce them are in `benches/README.md`.

mod common;
#[path = "../tests/daq/mdf4_writer.rs"]
mod mdf4_writer;

use std::hint::black_box;

use criterion::{Criterion, Throughput, criterion_group, criterion_main};
use mdf4_writer::{Chan, Dg, Group, Storage, build};
use rrlab::config::Config;
use rrlab::trace::recording::Recording;
use rrlab::trace::{mdf4, tdms};

/// A sorted MDF4 file of `n` 100-byte records (t f64, speed f64, angle f32 and ten more f64
/// channels) in 4 MiB blocks, DT or transposed DZ, as loggers split their data.
fn mdf4_file(n: u64, dz: bool) -> Vec<u8> {
    let rec = 100usize;
    let mut stream = Vec::with_capacity(n as usize * rec);
    for i in 0..n {
        let t = i as f64 * 1e-3;
        stream.extend_from_slice(&t.to_le_bytes());
        stream.extend_from_slice(&(80.0 + t.sin()).to_le_bytes());
        stream.extend_from_slice(&((t * 3.0).cos() as f32).to_le_bytes());
        for k in 0..10 {
            stream.extend_from_slice(&(t * f64::from(k)).to_le_bytes());
        }
    }
    let mut channels = vec![
        Chan::master("t", 0),
        Chan::new("speed", 4, 8, 64),
        Chan::new("angle", 4, 16, 32),
    ];
    const FILLER: [&str; 10] = ["c0", "c1", "c2", "c3", "c4", "c5", "c6", "c7", "c8", "c9"];
    for (k, name) in FILLER.iter().enumerate() {
        channels.push(Chan::new(name, 4, 20 + 8 * k as u32, 64));
    }
    build(&[Dg {
        rec_id_size: 0,
        groups: vec![Group {
            name: Some("bench"),
            record_id: 0,
            data_bytes: rec as u32,
            cycles: n,
            channels,
        }],
        stream,
        storage: if dz {
            Storage::DlDz(4 << 20)
        } else {
            Storage::Dl(4 << 20)
        },
    }])
}

fn tdms_lead_in(toc: u32, meta: usize, data: usize) -> Vec<u8> {
    let mut v = b"TDSm".to_vec();
    v.extend(toc.to_le_bytes());
    v.extend(4713u32.to_le_bytes());
    v.extend(((meta + data) as u64).to_le_bytes());
    v.extend((meta as u64).to_le_bytes());
    v
}

fn tdms_string(v: &mut Vec<u8>, s: &str) {
    v.extend((s.len() as u32).to_le_bytes());
    v.extend(s.as_bytes());
}

/// 4 f64 channels of 6.25 M values in 125 segments (metadata in the first, raw data only in
/// the rest, as LabVIEW's TDMS Write leaves them): 200 MB.
fn tdms_file() -> Vec<u8> {
    let per = 50_000usize;
    let mut meta = 4u32.to_le_bytes().to_vec();
    for c in 0..4 {
        tdms_string(&mut meta, &format!("/'G'/'ch{c}'"));
        for w in [20u32, 10, 1] {
            meta.extend(w.to_le_bytes());
        }
        meta.extend((per as u64).to_le_bytes());
        meta.extend(0u32.to_le_bytes());
    }
    let mut data = Vec::with_capacity(4 * per * 8);
    for c in 0..4 {
        for i in 0..per {
            data.extend((i as f64 * 0.001 + f64::from(c)).to_le_bytes());
        }
    }
    let mut file = tdms_lead_in(0b1110, meta.len(), data.len());
    file.extend(&meta);
    file.extend(&data);
    for _ in 1..125 {
        file.extend(tdms_lead_in(0b1000, 0, data.len()));
        file.extend(&data);
    }
    file
}

fn parse(c: &mut Criterion) {
    let mut group = c.benchmark_group("daq_parse");
    group.sample_size(10);
    for (name, dz) in [
        ("mdf4_200mb_dt_f64_f32", false),
        ("mdf4_200mb_dz_transposed_f64_f32", true),
    ] {
        let file = mdf4_file(2_000_000, dz);
        // Throughput of the records a reader has to get through, not of the compressed file.
        group.throughput(Throughput::Bytes(200_000_000));
        group.bench_function(name, |b| {
            b.iter(|| {
                let rec = mdf4::open(black_box(&file)).ok()?;
                Some((rec.read(1).ok()?.len(), rec.read(2).ok()?.len()))
            })
        });
    }
    let file = tdms_file();
    group.throughput(Throughput::Bytes(file.len() as u64));
    group.bench_function("tdms_200mb_contiguous_f64", |b| {
        b.iter(|| {
            let rec = tdms::open(black_box(&file)).ok()?;
            rec.read(2).ok().map(|v| v.len())
        })
    });
    group.finish();
}

/// A 200 MB MDF4 file of a pendulum run at ~110 kHz (t and angle f64, ten more f64 channels
/// a logger would record beside them).
pub fn pendulum_mdf4() -> Option<Vec<u8>> {
    use rrlab::sim::pendulum::{PendulumSimConfig, simulate};
    let base = PendulumSimConfig::reference(1);
    let probe = simulate(&base).ok()?;
    let duration_s = probe.t_s.last().copied()? - probe.t_s[0];
    let samples = 200_000_000 / 96;
    let config = PendulumSimConfig {
        sample_rate_hz: samples as f64 / duration_s,
        ..base
    };
    let sim = simulate(&config).ok()?;
    let n = sim.t_s.len();
    let mut stream = Vec::with_capacity(n * 96);
    for (t, angle) in sim.t_s.iter().zip(&sim.angle_rad) {
        stream.extend_from_slice(&t.to_le_bytes());
        stream.extend_from_slice(&angle.to_le_bytes());
        for k in 0..10 {
            stream.extend_from_slice(&(t * f64::from(k)).to_le_bytes());
        }
    }
    let mut channels = vec![
        Chan::master("t", 0),
        Chan {
            unit: "rad",
            ..Chan::new("angle", 4, 8, 64)
        },
    ];
    const FILLER: [&str; 10] = ["c0", "c1", "c2", "c3", "c4", "c5", "c6", "c7", "c8", "c9"];
    for (k, name) in FILLER.iter().enumerate() {
        channels.push(Chan::new(name, 4, 16 + 8 * k as u32, 64));
    }
    Some(build(&[Dg {
        rec_id_size: 0,
        groups: vec![Group {
            name: Some("Pendulum"),
            record_id: 0,
            data_bytes: 96,
            cycles: n as u64,
            channels,
        }],
        stream,
        storage: Storage::Dl(4 << 20),
    }]))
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
    let Some(file) = pendulum_mdf4() else {
        return;
    };
    let file = bytes::Bytes::from(file);
    let url =
        format!("{base}/api/v1/traces?kind=pendulum&tyre_id=T1&rig_id=P1&contact_patch_m=0.22");
    let mut group = c.benchmark_group("daq_upload");
    group.throughput(Throughput::Bytes(file.len() as u64));
    group.sample_size(10);
    group.bench_function("mdf4_200mb_pendulum_with_default_fit", |b| {
        b.iter(|| {
            runtime.block_on(async {
                let answer = match client
                    .post(&url)
                    .header("content-type", "application/octet-stream")
                    .body(file.clone())
                    .send()
                    .await
                {
                    Ok(response) => response.json::<serde_json::Value>().await.ok(),
                    Err(_) => None,
                };
                // A refused upload would time nothing worth knowing: say so and stop.
                let fitted = answer.as_ref().and_then(|a| a["fit"]["fit_id"].as_i64());
                assert!(fitted.is_some(), "the upload was not fitted: {answer:?}");
                fitted
            })
        })
    });
    group.finish();
}

/// An hour of a 60-mark drum encoder slowing from 25 to 12 m/s on a 1 m drum (about 620,000
/// marks),
/// and an hour of 1 kHz speed with a coast-down every 90 s between powered plateaus.
fn events(c: &mut Criterion) {
    use rrlab::trace::events::{MarkOptions, speed_from_marks};
    use rrlab::trace::session::{SplitOptions, split_coastdowns};
    let (v0, decel) = (25.0_f64, 0.000_2_f64);
    let pitch = std::f64::consts::TAU / 60.0;
    let mut marks = Vec::new();
    let (mut t, mut angle) = (0.0_f64, 0.0_f64);
    while t < 3600.0 {
        // Surface speed v0·exp(−decel·t) on a 1 m drum: the next mark by one explicit step is
        // close enough for a timing.
        let omega = v0 * (-decel * t).exp();
        t += pitch / omega;
        angle += pitch;
        marks.push(t);
    }
    let mut group = c.benchmark_group("events");
    group.sample_size(10);
    group.throughput(Throughput::Elements(marks.len() as u64));
    group.bench_function("marks_one_hour_60_per_rev", |b| {
        b.iter(|| {
            speed_from_marks(black_box(&marks), &MarkOptions::new(60)).map(|s| s.time_s.len())
        })
    });
    let n = 3_600_000;
    let (mut times, mut speeds) = (Vec::with_capacity(n), Vec::with_capacity(n));
    for i in 0..n {
        let t = i as f64 * 1e-3;
        let phase = t % 90.0;
        let v = if phase < 20.0 {
            25.0
        } else {
            25.0 - 0.15 * (phase - 20.0)
        };
        times.push(t);
        speeds.push(v + 0.01 * ((i * 7919) % 13) as f64 / 13.0);
    }
    group.throughput(Throughput::Elements(n as u64));
    group.bench_function("session_split_one_hour_1khz", |b| {
        b.iter(|| {
            split_coastdowns(black_box(&times), &speeds, &SplitOptions::default())
                .runs
                .len()
        })
    });
    group.finish();
    black_box(angle);
}

criterion_group!(benches, parse, upload, events);
criterion_main!(benches);
