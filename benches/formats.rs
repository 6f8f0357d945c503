//! DAQ file readers and uploads: MDF4 and TDMS parse throughput on ~200 MB files built in
//! memory, and a 200 MB MDF4 pendulum upload with its default fit over HTTP into SQLite.
//! Figures and the commands that reproduce them are in `benches/README.md`.

#[path = "../tests/daq/mdf4_writer.rs"]
mod mdf4_writer;

use std::hint::black_box;
use std::net::SocketAddr;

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
    let base = runtime.block_on(async {
        let listener = tokio::net::TcpListener::bind(SocketAddr::from(([127, 0, 0, 1], 0)))
            .await
            .ok()?;
        let base = format!("http://{}", listener.local_addr().ok()?);
        tokio::spawn(rrlab::app::serve(listener, config, std::future::pending()));
        let client = reqwest::Client::new();
        for _ in 0..200 {
            if client.get(format!("{base}/api/v1/health")).send().await.is_ok() {
                break;
            }
            tokio::time::sleep(std::time::Duration::from_millis(10)).await;
        }
        client
            .post(format!("{base}/api/v1/tyres"))
            .json(&serde_json::json!({"tyre_id": "T1", "class": "C3"}))
            .send()
            .await
            .ok()?;
        client
            .post(format!("{base}/api/v1/rigs"))
            .json(&serde_json::json!({"rig_id": "P1", "kind": "pendulum", "mass_kg": 8000.0, "cg_offset_m": 0.25,
                "inertia_cm_kg_m2": 800.0, "rolling_radius_m": 0.52, "test_tyres": 2}))
            .send()
            .await
            .ok()?;
        Some(base)
    });
    let (Some(base), Some(file)) = (base, pendulum_mdf4()) else {
        return;
    };
    let file = bytes::Bytes::from(file);
    let client = reqwest::Client::new();
    let url =
        format!("{base}/api/v1/traces?kind=pendulum&tyre_id=T1&rig_id=P1&contact_patch_m=0.22");
    let mut group = c.benchmark_group("daq_upload");
    group.throughput(Throughput::Bytes(file.len() as u64));
    group.sample_size(10);
    group.bench_function("mdf4_200mb_pendulum_with_default_fit", |b| {
        b.iter(|| {
            runtime.block_on(async {
                let answer = client
                    .post(&url)
                    .header("content-type", "application/octet-stream")
                    .body(file.clone())
                    .send()
                    .await
                    .ok()?
                    .json::<serde_json::Value>()
                    .await
                    .ok()?;
                answer["fit"]["fit_id"].as_i64()
            })
        })
    });
    group.finish();
}

criterion_group!(benches, parse, upload);
criterion_main!(benches);
