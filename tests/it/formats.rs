//! Lab data as the DAQ writes it: VBO files, mark logs with missed and spurious marks, rig
//! channel maps, and MDF4 and TDMS files written by the reference tools (asammdf, npTDMS),
//! each giving the fit of the same samples as CSV.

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
    let mut out = String::from("File created on 14/12/2026 at 23:58:00\r\n\r\n[header]\r\nsatellites\r\ntime\r\nlatitude\r\nvelocity kmh\r\n");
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
        let (h, m, s) = (
            centis / 360_000,
            centis / 6000 % 60,
            centis % 6000,
        );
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
    let (status, from_csv) = app.upload_file(&query, "text/csv", csv_file(&t, &kmh)).await;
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

    // A broken cell is named by its line and column, and nothing is stored.
    let broken = vbo.replacen("+03119.00007", "+0311x.00007", 1);
    let (status, problem) = app
        .upload_file(&query, "application/octet-stream", broken)
        .await;
    assert_eq!(status, 422, "{problem}");
    let message = problem["errors"][0]["message"].as_str().unwrap_or_default();
    assert!(
        message.contains("line 16, column 3") && message.contains("VBO"),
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
    let first_speed = samples["columns"]["speed_m_s"][0].as_f64().unwrap_or_default();
    let expected = (kmh[0] * 1.02 * 1000.0).round() / 1000.0 * 0.5 / 3.6;
    assert!((first_speed - expected).abs() < 1e-9, "{first_speed} vs {expected}");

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
}
