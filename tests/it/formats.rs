//! Lab data as the DAQ writes it: VBO files, mark logs with missed and spurious marks, rig
//! channel maps, and MDF4 and TDMS files written by the reference tools (asammdf, npTDMS),
//! each giving the fit of the same samples as CSV.

#[path = "../common/fixture.rs"]
mod fixture;

use crate::harness::{SharedServer, TestApp};
use rand::SeedableRng;
use rand_distr::{Distribution, Normal};
use rrlab::sim::coastdown::{CoastdownSampling, VehicleCoastdownSim, simulate_vehicle};
use serde_json::{Value, json};
use std::f64::consts::PI;

/// The module's server; each test registers ids of its own.
static SERVER: SharedServer = SharedServer::new();

const MPH: f64 = 0.447_04;

fn parameters(fit: &Value) -> Vec<(String, f64, f64)> {
    fit["report"]["parameters"]
        .as_array()
        .into_iter()
        .flatten()
        .map(|p| {
            (
                p["name"].as_str().unwrap_or_default().to_owned(),
                p["value"].as_f64().unwrap_or(f64::NAN),
                p["std_error"].as_f64().unwrap_or(f64::NAN),
            )
        })
        .collect()
}

/// Every parameter of `got` equals `want`'s within `ses` of `got`'s standard errors plus a
/// relative `rel`.
fn assert_same_fit(label: &str, got: &Value, want: &Value, ses: f64, rel: f64) {
    let (got_p, want_p) = (parameters(got), parameters(want));
    assert!(!want_p.is_empty(), "{label}: a fit with parameters: {want}");
    assert_eq!(
        got_p.iter().map(|p| &p.0).collect::<Vec<_>>(),
        want_p.iter().map(|p| &p.0).collect::<Vec<_>>(),
        "{label}: the same parameters"
    );
    for ((name, g, se), (_, w, _)) in got_p.iter().zip(&want_p) {
        let tolerance = ses * se.abs() + rel * w.abs();
        assert!(
            (g - w).abs() <= tolerance,
            "{label}: {name} = {g} against {w} (tolerance {tolerance})"
        );
    }
}

async fn register_vehicle(app: &TestApp, tag: &str) -> (String, String) {
    let (tyre, rig) = (format!("{tag}-T"), format!("{tag}-car"));
    let (status, body) = app
        .post_json("/api/v1/tyres", &json!({"tyre_id": tyre, "class": "C1"}))
        .await;
    assert_eq!(status, 201, "{body}");
    let (status, body) = app
        .post_json(
            "/api/v1/rigs",
            &json!({"rig_id": rig, "kind": "vehicle", "mass_kg": 1600.0, "rotating_mass_kg": 48.0}),
        )
        .await;
    assert_eq!(status, 201, "{body}");
    (tyre, rig)
}

/// A vehicle coast-down at 20 Hz, times rounded to the VBO's centiseconds and speeds to its
/// thousandths of km/h, so the VBO and CSV files hold the same numbers.
fn vehicle_run(seed: u64) -> (Vec<f64>, Vec<f64>) {
    let config = VehicleCoastdownSim {
        mass_kg: 1600.0,
        rotating_mass_kg: 48.0,
        f0_n: 130.0,
        f1_n_s_per_m: 1.5,
        f2_n_s2_per_m2: 0.40,
        grade_rad: 0.0,
        headwind_m_s: 0.0,
        sampling: CoastdownSampling {
            v_start_m_s: 70.0 * MPH,
            v_end_m_s: 15.0 * MPH,
            sample_rate_hz: 20.0,
            noise_sigma_m_s: 0.05 * MPH,
            seed,
            max_step_s: 1e-3,
            max_duration_s: 3600.0,
        },
    };
    let trace = simulate_vehicle(&config).expect("simulation");
    let t: Vec<f64> = trace
        .time_s
        .iter()
        .map(|t| (t * 100.0).round() / 100.0)
        .collect();
    let kmh: Vec<f64> = trace
        .speed_m_s
        .iter()
        .map(|v| (v * 3.6 * 1000.0).round() / 1000.0)
        .collect();
    (t, kmh)
}

/// A VBO file of the run, its clock starting at `start_of_day_s` UTC, with extra channels.
fn vbo_file(t: &[f64], kmh: &[f64], start_of_day_s: f64, wheel_speed: bool) -> String {
    let mut out = String::from(
        "File created on 14/12/2026 at 23:58:00\r\n\r\n[header]\r\nsatellites\r\ntime\r\nlatitude\r\nvelocity kmh\r\n",
    );
    if wheel_speed {
        out.push_str("wheel_speed kmh\r\n");
    }
    out.push_str("\r\n[column names]\r\nsats time lat velocity");
    if wheel_speed {
        out.push_str(" wheel_speed");
    }
    out.push_str("\r\n\r\n[data]\r\n");
    for (i, (t, v)) in t.iter().zip(kmh).enumerate() {
        let clock = (start_of_day_s + t).rem_euclid(86_400.0);
        let centis = (clock * 100.0).round() as u64;
        let (h, m, s) = (centis / 360_000, centis / 6000 % 60, centis % 6000);
        out.push_str(&format!(
            "011 {h:02}{m:02}{:02}.{:02} +03119.{:05} {v:07.3}",
            s / 100,
            s % 100,
            i % 100_000
        ));
        if wheel_speed {
            out.push_str(&format!(" {:07.3}", v * 1.02));
        }
        out.push_str("\r\n");
    }
    out
}

fn csv_file(t: &[f64], kmh: &[f64]) -> String {
    let mut csv = String::from("t_s,speed_kmh\n");
    for (t, v) in t.iter().zip(kmh) {
        csv.push_str(&format!("{t},{v}\n"));
    }
    csv
}

/// A VBO file straight from the logger, across midnight UTC, gives the fit of the same
/// samples as CSV, and is stored as it came.
#[tokio::test]
async fn a_vbo_file_gives_the_fit_of_the_same_samples_as_csv() {
    let app = SERVER.app().await;
    let (tyre, rig) = register_vehicle(&app, "vbo").await;
    let (t, kmh) = vehicle_run(71);
    let query = format!("kind=coastdown&tyre_id={tyre}&rig_id={rig}");
    // 30 s before midnight: the clock passes 23:59:59.95 to 00:00:00.00 during the run.
    let vbo = vbo_file(&t, &kmh, 86_370.0, false);
    let (status, from_vbo) = app
        .upload_file(&query, "application/octet-stream", vbo.clone())
        .await;
    assert_eq!(status, 201, "{from_vbo}");
    let (status, from_csv) = app
        .upload_file(&query, "text/csv", csv_file(&t, &kmh))
        .await;
    assert_eq!(status, 201, "{from_csv}");

    let trace = &from_vbo["trace"];
    assert_eq!(trace["file_format"], "vbo");
    assert_eq!(trace["content_type"], "text/plain");
    assert_eq!(trace["sample_count"], t.len());
    assert_eq!(trace["source_columns"]["signal_header"], "data/velocity");
    assert!(
        (trace["duration_s"].as_f64().unwrap_or_default() - (t[t.len() - 1] - t[0])).abs() < 1e-6,
        "duration across midnight: {trace}"
    );
    assert_same_fit("VBO", &from_vbo["fit"], &from_csv["fit"], 0.0, 1e-9);

    let id = trace["trace_id"].as_i64().unwrap_or_default();
    let raw = app
        .client
        .get(app.url(&format!("/api/v1/traces/{id}/raw")))
        .send()
        .await
        .expect("raw");
    assert_eq!(raw.bytes().await.expect("bytes").as_ref(), vbo.as_bytes());

    // A broken cell (sample 7, on line 20) is named by its line and column, and nothing is
    // stored.
    let broken = vbo.replacen("+03119.00007", "+0311x.00007", 1);
    let (status, problem) = app
        .upload_file(&query, "application/octet-stream", broken)
        .await;
    assert_eq!(status, 422, "{problem}");
    let message = problem["errors"][0]["message"].as_str().unwrap_or_default();
    assert!(
        message.contains("line 20, column 3") && message.contains("VBO"),
        "{problem}"
    );
}

/// With two speed channels the upload is refused with both listed; the rig's channel map
/// chooses one, is versioned, and an upload's own `signal_channel` wins over it.
#[tokio::test]
async fn a_rig_channel_map_chooses_among_candidate_channels_and_is_versioned() {
    let app = SERVER.app().await;
    let (tyre, rig) = register_vehicle(&app, "chmap").await;
    let (t, kmh) = vehicle_run(72);
    let vbo = vbo_file(&t, &kmh, 36_000.0, true);
    let query = format!("kind=coastdown&tyre_id={tyre}&rig_id={rig}");

    let (status, problem) = app
        .upload_file(&query, "application/octet-stream", vbo.clone())
        .await;
    assert_eq!(status, 422, "{problem}");
    let error = &problem["errors"][0];
    assert_eq!(error["code"], "several_signal_channels", "{problem}");
    assert_eq!(error["field"], "signal_channel");
    let message = error["message"].as_str().unwrap_or_default();
    assert!(
        message.contains("'data/velocity' (kmh") && message.contains("'data/wheel_speed' (kmh"),
        "{message}"
    );

    let (status, missing) = app
        .get_json(&format!("/api/v1/rigs/{rig}/channel-map"))
        .await;
    assert_eq!(status, 404, "{missing}");
    let (status, bad) = app
        .post_json(
            &format!("/api/v1/rigs/{rig}/channel-map"),
            &json!({"signal": {"channel": "velocity", "unit": "furlong"}}),
        )
        .await;
    assert_eq!(status, 422, "{bad}");
    assert_eq!(bad["errors"][0]["field"], "map.signal.unit");

    let (status, v1) = app
        .post_json(
            &format!("/api/v1/rigs/{rig}/channel-map"),
            &json!({"signal": {"channel": "velocity"}, "aux": ["lat"]}),
        )
        .await;
    assert_eq!(status, 201, "{v1}");
    assert_eq!(v1["version"], 1);
    let (status, first) = app
        .upload_file(&query, "application/octet-stream", vbo.clone())
        .await;
    assert_eq!(status, 201, "{first}");
    let source = &first["trace"]["source_columns"];
    assert_eq!(source["signal_header"], "data/velocity");
    assert_eq!(source["channel_map_version"], 1);
    // The map's auxiliary channel is noted with its range.
    let aux = &source["aux_channels"][0];
    assert_eq!(aux["channel"], "data/lat", "{source}");
    assert_eq!(aux["samples"], t.len());
    assert!(aux["min"].as_f64() < aux["max"].as_f64(), "{aux}");

    let (status, v2) = app
        .post_json(
            &format!("/api/v1/rigs/{rig}/channel-map"),
            &json!({"signal": {"channel": "data/wheel_speed", "scale": 0.5, "unit": "km/h"}}),
        )
        .await;
    assert_eq!(status, 201, "{v2}");
    assert_eq!(v2["version"], 2);
    let (status, second) = app
        .upload_file(&query, "application/octet-stream", vbo.clone())
        .await;
    assert_eq!(status, 201, "{second}");
    assert_eq!(
        second["trace"]["source_columns"]["signal_header"],
        "data/wheel_speed"
    );
    assert_eq!(second["trace"]["source_columns"]["channel_map_version"], 2);
    // The map's scale is applied: half of 1.02 × the speed.
    let id = second["trace"]["trace_id"].as_i64().unwrap_or_default();
    let (_, samples) = app.get_json(&format!("/api/v1/traces/{id}/samples")).await;
    let first_speed = samples["columns"]["speed_m_s"][0]
        .as_f64()
        .unwrap_or_default();
    let expected = (kmh[0] * 1.02 * 1000.0).round() / 1000.0 * 0.5 / 3.6;
    assert!(
        (first_speed - expected).abs() < 1e-9,
        "{first_speed} vs {expected}"
    );

    let (status, chosen) = app
        .upload_file(
            &format!("{query}&signal_channel=velocity"),
            "application/octet-stream",
            vbo,
        )
        .await;
    assert_eq!(status, 201, "{chosen}");
    assert_eq!(
        chosen["trace"]["source_columns"]["signal_header"],
        "data/velocity"
    );
    let (status, old) = app
        .get_json(&format!("/api/v1/rigs/{rig}/channel-map?version=1"))
        .await;
    assert_eq!(status, 200);
    assert_eq!(old["map"]["signal"]["channel"], "velocity");
    let (status, current) = app
        .get_json(&format!("/api/v1/rigs/{rig}/channel-map"))
        .await;
    assert_eq!(status, 200);
    assert_eq!(current["version"], 2);

    // Channel choices belong to DAQ files: a CSV names its columns in its header.
    let (status, problem) = app
        .upload_file(
            &format!("{query}&signal_channel=velocity"),
            "text/csv",
            csv_file(&t, &kmh),
        )
        .await;
    assert_eq!(status, 422, "{problem}");
    assert_eq!(problem["errors"][0]["field"], "signal_channel");
}

/// A coast-down of `m dv/dt = −(F0 + F2 v²)` on a drum of radius 1 m, written independently
/// of rrlab's simulator: the mark times come from the closed-form distance
/// `s(t) = (m/F2) ln(cos(φ0 − c t) / cos φ0)`, `c = √(F0 F2)/m`, `tan φ0 = v0 √(F2/F0)`.
struct ClosedFormCoast {
    m: f64,
    f0: f64,
    f2: f64,
    v0: f64,
}

impl ClosedFormCoast {
    fn c(&self) -> f64 {
        (self.f0 * self.f2).sqrt() / self.m
    }

    fn phi0(&self) -> f64 {
        (self.v0 * (self.f2 / self.f0).sqrt()).atan()
    }

    fn speed(&self, t: f64) -> f64 {
        (self.f0 / self.f2).sqrt() * (self.phi0() - self.c() * t).tan()
    }

    /// The time at which the surface has travelled `s` metres.
    fn time_at_distance(&self, s: f64) -> Option<f64> {
        let arg = self.phi0().cos() * (s * self.f2 / self.m).exp();
        (arg < 1.0).then(|| (self.phi0() - arg.acos()) / self.c())
    }

    /// Times of the marks (`per_rev` to a revolution of the 1 m drum) while the surface
    /// speed is above `v_end`, with Gaussian timing jitter.
    fn marks(&self, per_rev: u32, v_end: f64, jitter_s: f64, seed: u64) -> Vec<f64> {
        let mut rng = rand::rngs::StdRng::seed_from_u64(seed);
        let noise = Normal::new(0.0, jitter_s).expect("normal");
        let pitch = 2.0 * PI / f64::from(per_rev);
        let mut out = Vec::new();
        for j in 0.. {
            let Some(t) = self.time_at_distance(pitch * f64::from(j)) else {
                break;
            };
            if self.speed(t) < v_end {
                break;
            }
            out.push(t + noise.sample(&mut rng));
        }
        out
    }
}

fn marks_csv(marks: &[f64]) -> String {
    let mut csv = String::from("mark_time_us\n");
    for t in marks {
        csv.push_str(&format!("{}\n", (t * 1e6).round() as i64));
    }
    csv
}

/// A drum's encoder log (µs time of each mark, 4 per revolution) becomes its surface speed:
/// the speeds are the closed form's, a missed and a spurious mark are repaired and listed,
/// the fit is the fit of the same speeds as CSV, and a mark that cannot be explained is
/// refused at its place.
#[tokio::test]
async fn a_mark_log_gives_the_drum_speed_with_its_repairs_listed() {
    let app = SERVER.app().await;
    let seed = app.seed_register_as("marks-").await;
    let coast = ClosedFormCoast {
        m: 1500.0,
        f0: 90.0,
        f2: 0.06,
        v0: 80.0 / 3.6,
    };
    let marks = coast.marks(4, 8.0, 2e-6, 9);
    assert!(marks.len() > 1000, "{} marks", marks.len());
    let query = format!(
        "kind=coastdown&tyre_id={}&rig_id={}&load_n=30000&tyre_inertia_kg_m2=20&tyre_rolling_radius_m=0.5&marks_per_rev=4",
        seed.tyre, seed.drum
    );
    let (status, clean) = app.upload_file(&query, "text/csv", marks_csv(&marks)).await;
    assert_eq!(status, 201, "{clean}");
    let trace = &clean["trace"];
    assert!(
        trace["source_columns"]["mark_repairs"].is_null(),
        "no repairs on a clean log: {trace}"
    );
    let id = trace["trace_id"].as_i64().unwrap_or_default();
    let (_, samples) = app.get_json(&format!("/api/v1/traces/{id}/samples")).await;
    let times: Vec<f64> = samples["columns"]["t_s"]
        .as_array()
        .into_iter()
        .flatten()
        .filter_map(Value::as_f64)
        .collect();
    let speeds: Vec<f64> = samples["columns"]["speed_m_s"]
        .as_array()
        .into_iter()
        .flatten()
        .filter_map(Value::as_f64)
        .collect();
    assert!(times.len() > 1000 && times.len() == speeds.len());
    // Timing jitter of 2 µs on revolutions of ~0.3 s: speed within 1e-4 relative.
    let worst = times
        .iter()
        .zip(&speeds)
        .map(|(t, v)| (v / coast.speed(*t) - 1.0).abs())
        .fold(0.0, f64::max);
    assert!(worst < 1e-4, "worst relative speed error {worst}");

    // The same speeds as CSV give the same fit.
    let csv: String = std::iter::once("t_s,speed_m_s\n".to_owned())
        .chain(times.iter().zip(&speeds).map(|(t, v)| format!("{t},{v}\n")))
        .collect();
    let csv_query = query.replace("&marks_per_rev=4", "");
    let (status, from_csv) = app.upload_file(&csv_query, "text/csv", csv).await;
    assert_eq!(status, 201, "{from_csv}");
    assert_same_fit("marks", &clean["fit"], &from_csv["fit"], 0.0, 1e-6);

    // A missed mark at 500 and a spurious one between 900 and 901.
    let mut damaged = marks.clone();
    damaged.remove(500);
    let spurious = damaged[900] + 0.3 * (damaged[901] - damaged[900]);
    damaged.insert(901, spurious);
    let (status, repaired) = app
        .upload_file(&query, "text/csv", marks_csv(&damaged))
        .await;
    assert_eq!(status, 201, "{repaired}");
    let repairs = repaired["trace"]["source_columns"]["mark_repairs"]
        .as_array()
        .cloned()
        .unwrap_or_default();
    let kinds: Vec<(String, i64)> = repairs
        .iter()
        .map(|r| {
            (
                r["kind"].as_str().unwrap_or_default().to_owned(),
                r["mark"].as_i64().unwrap_or(-1),
            )
        })
        .collect();
    assert_eq!(kinds.len(), 2, "{repairs:?}");
    assert_eq!(kinds[0].0, "missed");
    assert!((kinds[0].1 - 500).abs() <= 1, "{kinds:?}");
    assert_eq!(kinds[1].0, "spurious");
    assert!((kinds[1].1 - 901).abs() <= 1, "{kinds:?}");
    assert_same_fit("repaired marks", &repaired["fit"], &clean["fit"], 0.5, 1e-6);

    // Half an interval too long (no whole number of missing marks): refused at its place.
    let mut odd = marks.clone();
    let step = odd[701] - odd[700];
    for t in &mut odd[701..] {
        *t += 0.5 * step;
    }
    let (status, problem) = app.upload_file(&query, "text/csv", marks_csv(&odd)).await;
    assert_eq!(status, 422, "{problem}");
    let text = problem.to_string();
    assert!(text.contains("mark 70"), "{problem}");
    // A CSV mark log's problem names its file line: the header is line 1, mark 700 line 702.
    let lines: Vec<i64> = problem["errors"]
        .as_array()
        .into_iter()
        .flatten()
        .filter_map(|e| e["line"].as_i64())
        .collect();
    assert!(lines.iter().any(|l| (701..=704).contains(l)), "{problem}");

    // A mark count that jumps by millions is refused at its row, never expanded; one that
    // goes back (a wrapped counter) is refused too.
    let mut huge = String::from("t_s,count [pulses]\n");
    for i in 0..40 {
        huge.push_str(&format!(
            "{},{}\n",
            f64::from(i) * 0.001,
            i64::from(i) * 1_000_000
        ));
    }
    let (status, problem) = app.upload_file(&query, "text/csv", huge).await;
    assert_eq!(status, 422, "{problem}");
    assert!(
        problem.to_string().contains("more than 10000000 marks"),
        "{problem}"
    );
    let back = "t_s,count [pulses]\n0,5\n0.001,7\n0.002,3\n".to_owned();
    let (status, problem) = app.upload_file(&query, "text/csv", back).await;
    assert_eq!(status, 422, "{problem}");
    assert_eq!(problem["errors"][0]["line"], 4, "{problem}");
    // A file that already has a speed is not a mark log.
    let (status, problem) = app
        .upload_file(
            &query,
            "text/csv",
            "t_s,speed_kmh\n0,80\n0.01,79.9\n".to_owned(),
        )
        .await;
    assert_eq!(status, 422, "{problem}");
    assert!(problem.to_string().contains("not a mark log"), "{problem}");
}

/// A pendulum trace written by asammdf (MDF4, plain and with transposed deflate, beside a
/// slower channel group) and by npTDMS (a waveform channel) gives the fit of the same samples
/// as CSV; the chosen channel keeps its own group's time, and the other channels are listed as
/// not used.
#[tokio::test]
async fn mdf4_and_tdms_files_from_the_reference_tools_give_the_fit_of_their_csv() {
    let Some(python) = fixture::fixture_python("the MDF4 and TDMS upload test") else {
        return;
    };
    let app = SERVER.app().await;
    let seed = app.seed_register_as("daq-").await;
    let csv = rrlab::sim::reference_pendulum_csv(11).expect("sim");
    let dir = tempfile::tempdir().expect("tempdir");
    let csv_path = dir.path().join("trace.csv");
    // The simulator's CSV starts with comment lines: the reference tools get the bare table.
    let table: String = csv
        .lines()
        .filter(|line| !line.starts_with('#'))
        .map(|line| format!("{line}\n"))
        .collect();
    std::fs::write(&csv_path, &table).expect("csv");
    let script =
        std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/trace_to_daq.py");
    let out = std::process::Command::new(&python)
        .arg(&script)
        .arg(&csv_path)
        .arg(dir.path())
        .output()
        .expect("python");
    assert!(
        out.status.success(),
        "trace_to_daq.py: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    let query = format!("{}&contact_patch_m=0.22", seed.pendulum_query());
    let (status, from_csv) = app.upload_file(&query, "text/csv", table).await;
    assert_eq!(status, 201, "{from_csv}");
    for (file, format, signal, rel) in [
        ("trace.mf4", "mdf4", "Fast/Angle", 1e-12),
        ("trace_dz.mf4", "mdf4", "Fast/Angle", 1e-12),
        // TDMS waveform times are start + i·increment, not the CSV's own decimals.
        ("trace.tdms", "tdms", "Rig/Angle", 1e-9),
    ] {
        let bytes = std::fs::read(dir.path().join(file)).expect("fixture");
        let (status, answer) = app
            .upload_file(&query, "application/octet-stream", bytes)
            .await;
        assert_eq!(status, 201, "{file}: {answer}");
        let trace = &answer["trace"];
        assert_eq!(trace["file_format"], format, "{file}");
        assert_eq!(trace["source_columns"]["signal_header"], signal, "{file}");
        assert_eq!(
            trace["sample_count"], from_csv["trace"]["sample_count"],
            "{file}"
        );
        let ignored = trace["source_columns"]["ignored_columns"].to_string();
        assert!(ignored.contains("Temperature"), "{file}: {ignored}");
        assert_same_fit(file, &answer["fit"], &from_csv["fit"], 0.0, rel);
    }

    // A file cut short is refused naming where it breaks, and nothing is stored.
    let (_, before) = app
        .get_json(&format!("/api/v1/traces?tyre_id={}", seed.tyre))
        .await;
    let whole = std::fs::read(dir.path().join("trace.tdms")).expect("fixture");
    let (status, problem) = app
        .upload_file(
            &query,
            "application/octet-stream",
            whole[..whole.len() - 100].to_vec(),
        )
        .await;
    assert_eq!(status, 422, "{problem}");
    let message = problem["errors"][0]["message"].as_str().unwrap_or_default();
    assert!(
        message.contains("TDMS") && message.contains("segment 0"),
        "{message}"
    );
    let whole = std::fs::read(dir.path().join("trace.mf4")).expect("fixture");
    let (status, problem) = app
        .upload_file(
            &query,
            "application/octet-stream",
            whole[..whole.len() / 2].to_vec(),
        )
        .await;
    assert_eq!(status, 422, "{problem}");
    let message = problem["errors"][0]["message"].as_str().unwrap_or_default();
    assert!(
        message.contains("MDF4") && message.contains("block"),
        "{message}"
    );
    let (_, after) = app
        .get_json(&format!("/api/v1/traces?tyre_id={}", seed.tyre))
        .await;
    assert_eq!(
        before["items"].as_array().map(Vec::len),
        after["items"].as_array().map(Vec::len),
        "a refused file stores nothing"
    );
}

/// A vehicle session written independently of rrlab's simulator: spin-up, a powered plateau,
/// a free coast-down of `m dv/dt = −(f0 + f1 v + f2 v²)` (RK4), re-acceleration, and so on
/// three times, at 10 Hz with speed noise. Returns the recording and each true coasting window.
fn vehicle_session(seed: u64) -> (Vec<f64>, Vec<f64>, Vec<[f64; 2]>) {
    let (m, f0, f1, f2) = (1648.0, 130.0, 1.5, 0.40);
    let decel = |v: f64| -(f0 + f1 * v + f2 * v * v) / m;
    let dt = 0.1;
    let mut rng = rand::rngs::StdRng::seed_from_u64(seed);
    let noise = Normal::new(0.0, 0.02).expect("normal");
    let (mut t, mut v) = (0.0_f64, 0.0_f64);
    let (mut times, mut speeds, mut windows) = (Vec::new(), Vec::new(), Vec::new());
    let mut record = |t: f64, v: f64, times: &mut Vec<f64>, speeds: &mut Vec<f64>| {
        times.push(t);
        speeds.push(v + noise.sample(&mut rng));
    };
    for (plateau_kmh, hold_s, end_kmh) in
        [(80.0, 15.0, 25.0), (60.0, 10.0, 20.0), (100.0, 20.0, 30.0)]
    {
        let target = plateau_kmh / 3.6;
        while v < target {
            v = (v + 1.5 * dt).min(target);
            t += dt;
            record(t, v, &mut times, &mut speeds);
        }
        let hold_until = t + hold_s;
        while t < hold_until {
            t += dt;
            record(t, v, &mut times, &mut speeds);
        }
        let start = t;
        while v > end_kmh / 3.6 {
            let k1 = decel(v);
            let k2 = decel(v + 0.5 * dt * k1);
            let k3 = decel(v + 0.5 * dt * k2);
            let k4 = decel(v + dt * k3);
            v += dt / 6.0 * (k1 + 2.0 * k2 + 2.0 * k3 + k4);
            t += dt;
            record(t, v, &mut times, &mut speeds);
        }
        windows.push([start, t]);
    }
    // The driver brakes to a stop at the end.
    while v > 0.0 {
        v = (v - 3.0 * dt).max(0.0);
        t += dt;
        record(t, v, &mut times, &mut speeds);
    }
    (times, speeds, windows)
}

/// A session recording is split into its three coast-downs: previewed with `dry_run` (nothing
/// stored), then stored as the recording plus one linked trace per run, in one go; the runs
/// fitted together give the road load that made them, and a recording without a coast-down
/// is refused with its phases.
#[tokio::test]
async fn a_session_recording_is_split_into_its_coastdowns() {
    let app = SERVER.app().await;
    let (tyre, rig) = register_vehicle(&app, "session").await;
    let (t, v, truth) = vehicle_session(5);
    let mut csv = String::from("t_s,speed_m_s\n");
    for (t, v) in t.iter().zip(&v) {
        csv.push_str(&format!("{t:.3},{v:.4}\n"));
    }
    let query = format!("kind=coastdown&tyre_id={tyre}&rig_id={rig}&split=coastdowns");
    let count = |listing: &Value| listing["items"].as_array().map_or(0, Vec::len);
    let (_, before) = app
        .get_json(&format!("/api/v1/traces?tyre_id={tyre}"))
        .await;

    let (status, preview) = app
        .upload_file(&format!("{query}&dry_run=true"), "text/csv", csv.clone())
        .await;
    assert_eq!(status, 200, "{preview}");
    let runs = preview["runs"].as_array().cloned().unwrap_or_default();
    assert_eq!(runs.len(), 3, "{preview}");
    for (run, [t0, t1]) in runs.iter().zip(&truth) {
        let (a, b) = (
            run["t0_s"].as_f64().unwrap_or_default(),
            run["t1_s"].as_f64().unwrap_or_default(),
        );
        assert!(
            a >= t0 - 0.05 && b <= t1 + 0.05,
            "run {a}–{b} outside {t0}–{t1}"
        );
        assert!(
            b - a >= 0.85 * (t1 - t0),
            "run {a}–{b} covers too little of {t0}–{t1}"
        );
    }
    let kinds: Vec<&str> = preview["phases"]
        .as_array()
        .into_iter()
        .flatten()
        .filter_map(|p| p["kind"].as_str())
        .collect();
    assert_eq!(
        kinds.iter().filter(|k| **k == "coasting").count(),
        3,
        "{kinds:?}"
    );
    assert!(
        kinds.contains(&"powered") && kinds.contains(&"accelerating"),
        "{kinds:?}"
    );
    let (_, unchanged) = app
        .get_json(&format!("/api/v1/traces?tyre_id={tyre}"))
        .await;
    assert_eq!(
        count(&unchanged),
        count(&before),
        "a dry run stores nothing"
    );

    let (status, stored) = app.upload_file(&query, "text/csv", csv.clone()).await;
    assert_eq!(status, 201, "{stored}");
    let session = &stored["trace"];
    let session_id = session["trace_id"].as_i64().unwrap_or_default();
    assert!(stored["fit"].is_null(), "a session gets no fit of its own");
    let stored_runs = stored["runs"].as_array().cloned().unwrap_or_default();
    assert_eq!(stored_runs.len(), 3);
    let mut ids = Vec::new();
    for (run, proposed) in stored_runs.iter().zip(&runs) {
        assert_eq!(run["source_trace_id"], session_id);
        assert_eq!(run["source_window_s"][0], proposed["t0_s"]);
        assert_eq!(run["source_window_s"][1], proposed["t1_s"]);
        assert_eq!(
            run["raw_sha256"], session["raw_sha256"],
            "one file, one raw blob"
        );
        assert_eq!(run["sample_count"], proposed["samples"]);
        ids.push(run["trace_id"].as_i64().unwrap_or_default());
    }
    let (_, after) = app
        .get_json(&format!("/api/v1/traces?tyre_id={tyre}"))
        .await;
    assert_eq!(count(&after), count(&before) + 4);

    let (status, fit) = app
        .post_json("/api/v1/fits", &json!({"trace_ids": ids}))
        .await;
    assert_eq!(status, 201, "{fit}");
    let value = |name: &str| {
        parameters(&fit)
            .into_iter()
            .find(|p| p.0 == name)
            .map_or(f64::NAN, |p| p.1)
    };
    for speed in [8.0, 15.0, 25.0] {
        let truth = 130.0 + 1.5 * speed + 0.40 * speed * speed;
        let got = value("f0") + value("f1") * speed + value("f2") * speed * speed;
        assert!(
            (got / truth - 1.0).abs() < 0.01,
            "road load at {speed} m/s: {got} vs {truth}"
        );
    }

    // Plateaus only: no coast-down to store, and the phases say what was found.
    let mut flat = String::from("t_s,speed_m_s\n");
    for i in 0..3000 {
        let t = f64::from(i) * 0.1;
        flat.push_str(&format!(
            "{t:.1},{:.3}\n",
            if t < 150.0 { 22.0 } else { 27.0 }
        ));
    }
    let (status, problem) = app.upload_file(&query, "text/csv", flat).await;
    assert_eq!(status, 422, "{problem}");
    assert_eq!(problem["errors"][0]["code"], "no_coastdown_in_session");
    let (_, last) = app
        .get_json(&format!("/api/v1/traces?tyre_id={tyre}"))
        .await;
    assert_eq!(count(&last), count(&after));
}

/// The DAQ examples the README uploads: the text ones are exactly what these tests write
/// (`RRLAB_WRITE_EXAMPLES=1` writes them again), and the MDF4 and TDMS ones, written by asammdf
/// and npTDMS from `examples/pendulum.csv` with `tests/fixtures/trace_to_daq.py`, give that
/// CSV's fit.
#[tokio::test]
async fn the_daq_examples_are_the_runs_these_tests_write() {
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("examples");
    let (t, kmh) = vehicle_run(71);
    let (st, sv, _) = vehicle_session(5);
    let mut session = String::from("t_s,speed_m_s\n");
    for (t, v) in st.iter().zip(&sv) {
        session.push_str(&format!("{t:.3},{v:.4}\n"));
    }
    let coast = ClosedFormCoast {
        m: 1500.0,
        f0: 90.0,
        f2: 0.06,
        v0: 80.0 / 3.6,
    };
    let written = [
        ("vehicle/coastdown.vbo", vbo_file(&t, &kmh, 86_370.0, true)),
        ("vehicle/session.csv", session),
        ("drum/marks.csv", marks_csv(&coast.marks(4, 8.0, 2e-6, 9))),
    ];
    for (name, text) in &written {
        let path = dir.join(name);
        if std::env::var("RRLAB_WRITE_EXAMPLES").as_deref() == Ok("1") {
            std::fs::create_dir_all(path.parent().expect("a folder")).expect("folder");
            std::fs::write(&path, text).expect("write example");
        }
        let stored = std::fs::read_to_string(&path).unwrap_or_default();
        assert!(
            stored == *text,
            "examples/{name} is not what this test writes: RRLAB_WRITE_EXAMPLES=1 cargo test --test it formats::the_daq_examples"
        );
    }

    let app = SERVER.app().await;
    let seed = app.seed_register_as("examples-").await;
    let query = format!("{}&contact_patch_m=0.22", seed.pendulum_query());
    let csv = std::fs::read(dir.join("pendulum.csv")).expect("pendulum.csv");
    let (status, from_csv) = app.upload_file(&query, "text/csv", csv).await;
    assert_eq!(status, 201, "{from_csv}");
    for (name, rel) in [("pendulum.mf4", 1e-12), ("pendulum.tdms", 1e-9)] {
        let bytes = std::fs::read(dir.join(name)).expect("example");
        let (status, answer) = app
            .upload_file(&query, "application/octet-stream", bytes)
            .await;
        assert_eq!(status, 201, "{name}: {answer}");
        assert_same_fit(name, &answer["fit"], &from_csv["fit"], 0.0, rel);
    }
}

/// A pendulum session of two releases with the axle at rest between them is cut into its two
/// releases, and a release fitted alone gives the simulated coefficient.
#[tokio::test]
async fn a_pendulum_session_is_split_into_its_releases() {
    let app = SERVER.app().await;
    let seed = app.seed_register_as("releases-").await;
    let sim =
        rrlab::sim::pendulum::simulate(&rrlab::sim::pendulum::PendulumSimConfig::reference(21))
            .expect("sim");
    let dt = sim.t_s[1] - sim.t_s[0];
    let span = sim.t_s[sim.t_s.len() - 1] - sim.t_s[0];
    let mut csv = String::from("t_s,angle_rad\n");
    let mut t = 0.0;
    let mut windows = Vec::new();
    for _ in 0..2 {
        // 10 s at rest (the encoder's last count), then the release.
        for _ in 0..(10.0 / dt) as usize {
            csv.push_str(&format!("{t:.6},0\n"));
            t += dt;
        }
        let start = t;
        for angle in &sim.angle_rad {
            csv.push_str(&format!("{t:.6},{angle}\n"));
            t += dt;
        }
        windows.push([start, start + span]);
    }
    let query = format!("{}&split=releases", seed.pendulum_query());
    let (status, preview) = app
        .upload_file(&format!("{query}&dry_run=true"), "text/csv", csv.clone())
        .await;
    assert_eq!(status, 200, "{preview}");
    let runs = preview["runs"].as_array().cloned().unwrap_or_default();
    assert_eq!(runs.len(), 2, "{preview}");
    for (run, [t0, t1]) in runs.iter().zip(&windows) {
        let (a, b) = (
            run["t0_s"].as_f64().unwrap_or_default(),
            run["t1_s"].as_f64().unwrap_or_default(),
        );
        assert!(
            a >= t0 - 2.0 && b <= t1 + 2.0,
            "release {a}–{b} against {t0}–{t1}"
        );
        assert!(
            b - a >= 0.8 * (t1 - t0),
            "release {a}–{b} covers too little of {t0}–{t1}"
        );
        assert!(
            run["amplitude_rad"].as_f64().unwrap_or_default() > 0.1,
            "{run}"
        );
    }
    let (status, stored) = app.upload_file(&query, "text/csv", csv).await;
    assert_eq!(status, 201, "{stored}");
    let first = stored["runs"][0]["trace_id"].as_i64().unwrap_or_default();
    let (status, fit) = app
        .post_json(
            "/api/v1/fits",
            &json!({"trace_ids": [first], "options": {"contact_patch_m": 0.22}}),
        )
        .await;
    assert_eq!(status, 201, "{fit}");
    let cr1 = parameters(&fit)
        .into_iter()
        .find(|p| p.0 == "cr1")
        .map_or(f64::NAN, |p| p.1);
    assert!(
        (cr1 / 0.005 - 1.0).abs() < 0.01,
        "cr1 {cr1} from the first release"
    );

    // A coast-down split asked of a pendulum trace is refused at the field.
    let (status, problem) = app
        .upload_file(
            &format!("{}&split=coastdowns", seed.pendulum_query()),
            "text/csv",
            "t_s,angle_rad\n0,0\n".to_owned(),
        )
        .await;
    assert_eq!(status, 422, "{problem}");
    assert!(
        problem.to_string().contains("\"field\":\"split\""),
        "{problem}"
    );
}
