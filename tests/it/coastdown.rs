//! Coast-down fits through HTTP: the four-run drum design uploaded as JSON and fitted jointly,
//! identifiability warnings, the rig's parasitic calibration, and a vehicle in both directions.

use crate::harness::{SharedServer, TestApp};
use rrlab::estimate::coastdown::{
    CoastdownRun, DrumOptions, DrumRig, DrumSettings, TyreInfo, fit_drum,
};
use rrlab::estimate::standards::TyreClass;
use rrlab::sim::coastdown::{
    CoastdownSampling, DrumCoastdownSim, VehicleCoastdownSim, simulate_drum, simulate_vehicle,
};
use serde_json::{Value, json};

const MPH: f64 = 0.447_04;

fn param<'a>(fit: &'a Value, name: &str) -> Option<&'a Value> {
    fit["report"]["parameters"]
        .as_array()?
        .iter()
        .find(|p| p["name"] == name)
}

fn value(fit: &Value, name: &str) -> (f64, f64) {
    param(fit, name).map_or((f64::NAN, f64::NAN), |p| {
        (
            p["value"].as_f64().unwrap_or(f64::NAN),
            p["std_error"].as_f64().unwrap_or(f64::NAN),
        )
    })
}

fn warning_codes(fit: &Value) -> Vec<String> {
    fit["report"]["warnings"]
        .as_array()
        .into_iter()
        .flatten()
        .filter_map(|w| w["code"].as_str().map(str::to_owned))
        .collect()
}

/// The module's server; each test registers ids of its own.
static SERVER: SharedServer = SharedServer::new();

/// A truck tyre (C3, load index 156) and a 2 m drum rig registered for one test.
struct Drum {
    tyre: String,
    rig: String,
}

async fn register_drum(app: &TestApp, tag: &str) -> Drum {
    let drum = Drum {
        tyre: format!("TRK-{tag}"),
        rig: format!("drum-{tag}"),
    };
    let (status, body) = app
        .post_json(
            "/api/v1/tyres",
            &json!({"tyre_id": drum.tyre, "class": "C3", "load_index": 156}),
        )
        .await;
    assert_eq!(status, 201, "{body}");
    let (status, body) = app
        .post_json("/api/v1/rigs", &json!({"rig_id": drum.rig, "kind": "drum", "drum_radius_m": 1.0, "drum_inertia_kg_m2": 1000.0}))
        .await;
    assert_eq!(status, 201, "{body}");
    drum
}

impl Drum {
    /// A simulator's upload (made for `TRK-0042` on `drum-2m`) for this tyre and rig.
    fn retarget(&self, upload: &Value) -> Value {
        let mut upload = upload.clone();
        upload["tyre_id"] = json!(self.tyre);
        upload["rig_id"] = json!(self.rig);
        upload
    }
}

async fn upload(app: &TestApp, body: &Value) -> Value {
    let (status, answer) = app.post_json("/api/v1/traces", body).await;
    assert_eq!(status, 201, "{answer}");
    answer
}

#[tokio::test]
async fn four_run_drum_design_is_fitted_jointly_with_the_transient() {
    let app = SERVER.app().await;
    let drum = register_drum(&app, "joint").await;
    let set = rrlab::sim::drum_reference_set(1).expect("simulation");
    let mut ids = Vec::new();
    for (name, body) in &set {
        let answer = upload(&app, &drum.retarget(body)).await;
        // One run at one load: the default fit is the total force, and says why.
        let fit = &answer["fit"];
        assert!(fit.is_object(), "{name}: {answer}");
        assert!(
            warning_codes(fit).contains(&"tyre_parasitic_inseparable".to_owned()),
            "{name}"
        );
        assert!(
            param(fit, "p0").is_none() && param(fit, "a").is_none(),
            "{name}: nothing unidentifiable is a number"
        );
        assert!(param(fit, "f0").is_some());
        ids.push(answer["trace"]["trace_id"].as_i64().unwrap_or_default());
    }
    let (status, fit) = app
        .post_json(
            "/api/v1/fits",
            &json!({"trace_ids": ids, "model": "drum_coastdown", "options": {"transient": true}}),
        )
        .await;
    assert_eq!(status, 201, "{fit}");
    let truth = [
        ("a", 5e-3),
        ("b", 1e-5),
        ("c", 5e-7),
        ("d", 1e-3),
        ("tau_s", 900.0),
        ("p0", 15.0),
        ("p1", 0.5),
        ("p2", 0.02),
    ];
    for (name, true_value) in truth {
        let (v, se) = value(&fit, name);
        assert!(
            (v - true_value).abs() <= 3.0 * se,
            "{name}: {v} ± {se} vs truth {true_value}"
        );
    }
    assert!(
        (value(&fit, "a").0 / 5e-3 - 1.0).abs() < 0.025,
        "A within 2.5 %"
    );
    assert!(
        (value(&fit, "d").0 / 1e-3 - 1.0).abs() < 0.08,
        "D within 8 %"
    );
    let details = &fit["report"]["details"]["coastdown"];
    assert_eq!(details["runs"].as_array().map(Vec::len), Some(4));
    let tau_low = details["tau_profile"]["interval_s"][0]
        .as_f64()
        .unwrap_or_else(|| panic!("the τ profile has an interval: {details}"));
    assert!(tau_low < 900.0, "the τ interval starts below the truth");
    assert!(
        fit["standards"]["reported_n_per_kn"].is_number(),
        "separated: the ISO value is the tyre's"
    );
    assert_eq!(fit["standards"]["parameter"], "cr_at_reference_speed");

    // The server's numbers are the library's on the same samples.
    let rig = DrumRig {
        drum_radius_m: 1.0,
        drum_inertia_kg_m2: 1000.0,
        tyre_inertia_kg_m2: 20.0,
        tyre_rolling_radius_m: 0.52,
    };
    let columns: Vec<(Vec<f64>, Vec<f64>, f64, f64)> = set
        .iter()
        .map(|(_, b)| {
            let floats = |key: &str| {
                b["columns"][key]
                    .as_array()
                    .into_iter()
                    .flatten()
                    .filter_map(Value::as_f64)
                    .collect()
            };
            (
                floats("t_s"),
                floats("speed_m_s"),
                b["load_n"].as_f64().unwrap_or(0.0),
                b["t_since_warmup_s"].as_f64().unwrap_or(0.0),
            )
        })
        .collect();
    let runs: Vec<CoastdownRun> = columns
        .iter()
        .map(|(t, v, load, warm)| CoastdownRun {
            t_since_warmup_s: Some(*warm),
            tyre_inertia_kg_m2: Some(20.0),
            tyre_rolling_radius_m: Some(0.52),
            ..CoastdownRun::new(t, v, *load)
        })
        .collect();
    let options = DrumOptions {
        settings: DrumSettings {
            transient: true,
            ..DrumSettings::default()
        },
        tyre: Some(TyreInfo {
            class: TyreClass::C3,
            load_index: 156,
        }),
        ambient_c: Some(25.0),
        ..DrumOptions::default()
    };
    let library = fit_drum(&runs, &rig, &options).expect("library fit");
    for p in &library.parameters {
        let (v, _) = value(&fit, &p.name);
        assert!(
            (v - p.value).abs() <= 1e-9 * p.value.abs().max(1e-12),
            "{}: http {v} vs library {}",
            p.name,
            p.value
        );
    }
}

#[tokio::test]
async fn transient_from_one_run_is_refused_by_name_not_guessed() {
    let app = SERVER.app().await;
    let drum = register_drum(&app, "single").await;
    let set = rrlab::sim::drum_reference_set(5).expect("simulation");
    let first = upload(&app, &drum.retarget(&set[0].1)).await;
    let id = first["trace"]["trace_id"].as_i64().unwrap_or_default();
    let (status, fit) = app
        .post_json(
            "/api/v1/fits",
            &json!({"trace_ids": [id], "options": {"transient": true}}),
        )
        .await;
    assert_eq!(status, 201, "{fit}");
    let codes = warning_codes(&fit);
    assert!(
        codes.contains(&"transient_unidentifiable".to_owned()),
        "{codes:?}"
    );
    assert!(param(&fit, "d").is_none() && param(&fit, "tau_s").is_none());
    let message = fit["report"]["warnings"].to_string();
    assert!(
        message.contains("warm-up"),
        "the warning names the run that would help: {message}"
    );

    let (status, problem) = app
        .post_json(
            "/api/v1/fits",
            &json!({"trace_ids": [id], "options": {"tyre": {"class": "C1"}}}),
        )
        .await;
    assert_eq!(status, 422);
    assert_eq!(problem["errors"][0]["field"], "options.tyre");
}

#[tokio::test]
async fn skim_calibration_is_subtracted_from_later_single_runs() {
    let app = SERVER.app().await;
    let drum = register_drum(&app, "skim").await;
    let calibration_path = format!("/api/v1/rigs/{}/parasitic-calibration", drum.rig);
    let (status, _) = app.get_json(&calibration_path).await;
    assert_eq!(status, 404, "no calibration yet");
    // A skim run at 500 N, the ISO 28580 skim load of a C3 tyre.
    let skim = upload(&app, &drum_upload(&drum, 500.0, 3600.0, 9)).await;
    let skim_id = skim["trace"]["trace_id"].as_i64().unwrap_or_default();
    let (status, calibration) = app
        .post_json(&calibration_path, &json!({"trace_ids": [skim_id]}))
        .await;
    assert_eq!(status, 201, "{calibration}");
    assert!(
        (calibration["calibration"]["skim_load_n"]
            .as_f64()
            .unwrap_or(0.0)
            - 500.0)
            .abs()
            < 1e-9
    );
    let (status, current) = app.get_json(&calibration_path).await;
    assert_eq!(status, 200);
    assert_eq!(current["rig_parasitic_id"], calibration["rig_parasitic_id"]);

    // A full-load run after the ISO warm-up of this tyre (C3, load index 156: 180 min).
    let answer = upload(&app, &drum_upload(&drum, FULL_LOAD_N, 10_800.0, 77)).await;
    let fit = &answer["fit"];
    assert!(
        param(fit, "a").is_some(),
        "with a calibration the tyre's A, B, C are reported: {fit}"
    );
    let iso = &fit["report"]["details"]["coastdown"]["iso"];
    assert_eq!(iso["parasitic_subtracted"], true);
    assert_eq!(iso["reference_speed_kmh"], 60.0, "C3 with load index 156");
    let v = 60.0 / 3.6;
    let transient = 1e-3 * (-(10_800.0 + 30.0) / 900.0_f64).exp();
    let truth = 5e-3 + 1e-5 * v + 5e-7 * v * v + transient;
    let measured = iso["cr_measured"].as_f64().unwrap_or(f64::NAN);
    assert!(
        (measured / truth - 1.0).abs() < 0.01,
        "Cr(60 km/h) {measured} vs about {truth}"
    );
    assert!(fit["standards"]["cr_n_per_kn"].is_number());
    assert_eq!(fit["options"]["subtract_rig_calibration"], true);
    assert_eq!(fit["standards"]["label_class_indicative"], "C");
    assert!(!warning_codes(fit).contains(&"run_too_soon_after_warm_up".to_owned()));

    // The same tyre at the warm-up start: the value holds the transient, says so, and gets
    // no label class.
    let early = upload(&app, &drum_upload(&drum, FULL_LOAD_N, 0.0, 78)).await;
    let early = &early["fit"];
    assert!(
        warning_codes(early).contains(&"run_too_soon_after_warm_up".to_owned()),
        "{early}"
    );
    assert_eq!(
        early["report"]["details"]["coastdown"]["iso"]["label_class"],
        "none"
    );
    assert_eq!(
        early["standards"]["label_class_indicative"], "none",
        "{early}"
    );

    // Opting out gives the apparent value, flagged.
    let id = answer["trace"]["trace_id"].as_i64().unwrap_or_default();
    let (status, raw) = app
        .post_json(
            "/api/v1/fits",
            &json!({"trace_ids": [id], "options": {"subtract_rig_calibration": false}}),
        )
        .await;
    assert_eq!(status, 201);
    assert!(param(&raw, "a").is_none());
    assert!(raw["standards"].is_null());

    // The rig is calibrated again (tyre lifted). A re-analysis of the early run still uses the
    // calibration its fit used, so old and new differ by the estimator alone; a new fit on
    // request uses the new calibration.
    let lifted = upload(&app, &drum_upload(&drum, 0.0, 0.0, 10)).await;
    let lifted_id = lifted["trace"]["trace_id"].as_i64().unwrap_or_default();
    let (status, recalibrated) = app
        .post_json(&calibration_path, &json!({"trace_ids": [lifted_id]}))
        .await;
    assert_eq!(status, 201, "{recalibrated}");
    assert_ne!(
        recalibrated["calibration"]["p0_n"],
        early["options"]["parasitic_calibration"]["p0_n"]
    );
    let (status, job) = app
        .post_json(
            "/api/v1/reanalyses",
            &json!({"tyre_id": drum.tyre, "include_current": true}),
        )
        .await;
    assert_eq!(status, 202, "{job}");
    let path = format!("/api/v1/reanalyses/{}", job["job_id"]);
    let done = crate::harness::wait_until(
        "the re-analysis to end",
        std::time::Duration::from_secs(120),
        || async {
            let (_, body) = app.get_json(&path).await;
            (body["state"] == "done").then_some(body)
        },
    )
    .await;
    let item = done["items"]
        .as_array()
        .and_then(|items| items.iter().find(|i| i["source_fit_id"] == early["fit_id"]))
        .unwrap_or_else(|| panic!("the early run is re-analysed: {done}"));
    let (status, refit) = app
        .get_json(&format!("/api/v1/fits/{}", item["fit_id"]))
        .await;
    assert_eq!(status, 200, "{item}");
    assert_eq!(refit["reanalysis_of"], early["fit_id"]);
    assert_eq!(
        refit["options"]["parasitic_calibration"],
        early["options"]["parasitic_calibration"]
    );
    assert_eq!(refit["rig_snapshot"], early["rig_snapshot"]);
    assert_eq!(item["steady"]["difference"].as_f64(), Some(0.0), "{item}");
    let early_trace = early["trace_ids"][0].clone();
    let (status, fresh) = app
        .post_json("/api/v1/fits", &json!({"trace_ids": [early_trace]}))
        .await;
    assert_eq!(status, 201, "{fresh}");
    assert_eq!(
        fresh["options"]["parasitic_calibration"],
        recalibrated["calibration"]
    );
}

/// 85 % of a 4000 kg load capacity, N.
const FULL_LOAD_N: f64 = 0.85 * 4000.0 * 9.806_65;

/// A simulated run of the reference truck tyre at `load_n` and `t_since_warmup_s`, as an upload
/// for this tyre and rig.
fn drum_upload(drum: &Drum, load_n: f64, t_since_warmup_s: f64, seed: u64) -> Value {
    let config = DrumCoastdownSim::truck_reference(load_n, t_since_warmup_s, seed);
    let trace = simulate_drum(&config).expect("simulation");
    rrlab::sim::coastdown_upload(
        &trace,
        &drum.tyre,
        &drum.rig,
        json!({"load_n": load_n, "t_since_warmup_s": t_since_warmup_s,
        "tyre_inertia_kg_m2": 20.0, "tyre_rolling_radius_m": 0.52, "ambient_c": 25.0}),
    )
}

/// A run with the tyre in full contact is not a calibration of the rig: it would store the
/// tyre's own loss as the rig's. Refused by code, and nothing is stored; so is a 1 kN run,
/// above the 500 N skim load of a C3 tyre.
#[tokio::test]
async fn a_contact_run_is_refused_as_a_calibration() {
    let app = SERVER.app().await;
    let drum = register_drum(&app, "contact").await;
    let path = format!("/api/v1/rigs/{}/parasitic-calibration", drum.rig);
    for (load, seed) in [(FULL_LOAD_N, 61), (1000.0, 62)] {
        let answer = upload(&app, &drum_upload(&drum, load, 3600.0, seed)).await;
        let id = answer["trace"]["trace_id"].as_i64().expect("an id");
        let response = app
            .client
            .post(app.url(&path))
            .json(&json!({"trace_ids": [id]}))
            .send()
            .await
            .expect("request");
        let status = response.status().as_u16();
        let media = crate::harness::content_type(&response);
        let problem: Value = response.json().await.unwrap_or(Value::Null);
        assert_eq!(status, 422, "{load} N: {problem}");
        assert_eq!(media, "application/problem+json");
        assert!(
            problem["type"]
                .as_str()
                .is_some_and(|t| t.ends_with("fit-refused")),
            "{problem}"
        );
        let codes: Vec<&str> = problem["errors"]
            .as_array()
            .into_iter()
            .flatten()
            .filter_map(|e| e["code"].as_str())
            .collect();
        assert_eq!(codes, ["calibration_load_not_skim"], "{problem}");
        let (status, body) = app.get_json(&path).await;
        assert_eq!(status, 404, "nothing stored after a {load} N run: {body}");
    }
}

#[tokio::test]
async fn vehicle_runs_both_ways_give_the_road_load() {
    let app = SERVER.app().await;
    let (status, _) = app
        .post_json("/api/v1/tyres", &json!({"tyre_id": "CAR-1", "class": "C1"}))
        .await;
    assert_eq!(status, 201);
    let (status, _) = app
        .post_json("/api/v1/rigs", &json!({"rig_id": "car", "kind": "vehicle", "mass_kg": 1600.0, "rotating_mass_kg": 48.0}))
        .await;
    assert_eq!(status, 201);
    let mut ids = Vec::new();
    for (i, direction) in ["east", "west", "east", "west"].iter().enumerate() {
        let config = VehicleCoastdownSim {
            mass_kg: 1600.0,
            rotating_mass_kg: 48.0,
            f0_n: 130.0,
            f1_n_s_per_m: 1.5,
            f2_n_s2_per_m2: 0.40,
            grade_rad: 0.0,
            headwind_m_s: 0.0,
            sampling: CoastdownSampling {
                v_start_m_s: 80.0 * MPH,
                v_end_m_s: 15.0 * MPH,
                sample_rate_hz: 10.0,
                noise_sigma_m_s: 0.05 * MPH,
                seed: 40 + i as u64,
                max_step_s: 1e-3,
                max_duration_s: 3600.0,
            },
        };
        let trace = simulate_vehicle(&config).expect("simulation");
        let answer = upload(
            &app,
            &rrlab::sim::coastdown_upload(&trace, "CAR-1", "car", json!({"direction": direction})),
        )
        .await;
        assert!(
            answer["fit"].is_object(),
            "a vehicle run gets its default fit: {answer}"
        );
        ids.push(answer["trace"]["trace_id"].as_i64().unwrap_or_default());
    }
    let (status, fit) = app
        .post_json("/api/v1/fits", &json!({"trace_ids": ids}))
        .await;
    assert_eq!(status, 201, "{fit}");
    assert_eq!(fit["model"], "vehicle_coastdown");
    for mph in [20.0, 40.0, 60.0] {
        let v = mph * MPH;
        let truth = 130.0 + 1.5 * v + 0.40 * v * v;
        let got = value(&fit, "f0").0 + value(&fit, "f1").0 * v + value(&fit, "f2").0 * v * v;
        assert!(
            (got / truth - 1.0).abs() < 0.005,
            "road load at {mph} mph: {got} vs {truth}"
        );
    }
    assert!((value(&fit, "f0").0 / 130.0 - 1.0).abs() < 0.02);
    assert!((value(&fit, "f2").0 / 0.40 - 1.0).abs() < 0.02);
    let bound = &fit["report"]["details"]["coastdown"]["cr_upper_bound"];
    assert!(
        (bound["value"].as_f64().unwrap_or(0.0) - value(&fit, "f0").0 / (1600.0 * 9.806_65)).abs()
            < 1e-9
    );
}

/// A run with the tyre lifted off the drum is the truthful way to measure the rig alone:
/// load 0, no tyre inertia. It is stored, refused as a tyre fit with the way to use it, and
/// calibrates the rig's parasitic losses, which come back within their own uncertainty.
#[tokio::test]
async fn a_lifted_run_is_valid_and_calibrates_the_rig() {
    let app = SERVER.app().await;
    let drum = register_drum(&app, "lifted").await;
    let mut config = DrumCoastdownSim::truck_reference(0.0, 0.0, 31);
    // Lifted: the tyre neither loads nor turns with the drum.
    config.tyre_inertia_kg_m2 = 0.0;
    let trace = simulate_drum(&config).expect("simulation");
    let body = rrlab::sim::coastdown_upload(&trace, &drum.tyre, &drum.rig, json!({"load_n": 0.0}));
    let answer = upload(&app, &body).await;
    assert_eq!(answer["trace"]["load_n"], 0.0);
    assert!(
        answer["fit"].is_null(),
        "no tyre fit of a lifted run: {answer}"
    );
    let id = answer["trace"]["trace_id"].as_i64().expect("an id");

    let (status, problem) = app
        .post_json("/api/v1/fits", &json!({"trace_ids": [id]}))
        .await;
    assert_eq!(status, 422, "{problem}");
    let message = problem["errors"][0]["message"].as_str().unwrap_or_default();
    assert!(message.contains("parasitic-calibration"), "{message}");

    let path = format!("/api/v1/rigs/{}/parasitic-calibration", drum.rig);
    let (status, calibration) = app.post_json(&path, &json!({"trace_ids": [id]})).await;
    assert_eq!(status, 201, "{calibration}");
    let cal = &calibration["calibration"];
    assert_eq!(cal["skim_load_n"], 0.0);
    let p0 = cal["p0_n"].as_f64().expect("p0");
    let report = &calibration["report"];
    let se = report["parameters"]
        .as_array()
        .and_then(|ps| ps.iter().find(|p| p["name"] == "f0"))
        .and_then(|p| p["std_error"].as_f64())
        .expect("f0 with its standard error");
    assert!(
        (p0 - config.p0_n).abs() < 4.0 * se,
        "p0 {p0} vs truth {} (se {se})",
        config.p0_n
    );
}

/// The J2452 campaign of the README (`examples/j2452/`): drum runs of the reference truck tyre
/// at three pressures and three loads, whose tyre force follows
/// `(P/P_ref)^α (Z/Z_ref)^β Z_ref (A + B v + C v²)` with α −0.4, β 0.9 about 850 kPa and
/// 30 kN (simulated at each run's effective load), made for `TRK-0042` on `drum-2m`.
fn j2452_campaign() -> Vec<(String, Value)> {
    let (alpha, beta, p_ref, z_ref): (f64, f64, f64, f64) = (-0.4, 0.9, 850.0, 30_000.0);
    let mut runs = Vec::new();
    let mut seed = 500;
    for pressure in [700.0_f64, 850.0, 1000.0] {
        for load in [20_000.0_f64, 30_000.0, 40_000.0] {
            let effective = (pressure / p_ref).powf(alpha) * (load / z_ref).powf(beta) * z_ref;
            let mut config = DrumCoastdownSim::truck_reference(effective, 36_000.0, seed);
            config.d = 0.0;
            config.sampling =
                rrlab::sim::coastdown::CoastdownSampling::kmh(80.0, 20.0, 2.0, 0.01, seed);
            seed += 1;
            let trace = simulate_drum(&config).expect("simulation");
            let body = rrlab::sim::coastdown_upload(
                &trace,
                "TRK-0042",
                "drum-2m",
                json!({"load_n": load, "pressure_kpa": pressure, "t_since_warmup_s": 36_000.0,
                       "tyre_inertia_kg_m2": 20.0, "tyre_rolling_radius_m": 0.52, "ambient_c": 25.0}),
            );
            runs.push((
                format!("run-{}-{pressure:.0}kpa-{load:.0}n.json", runs.len() + 1),
                body,
            ));
        }
    }
    runs
}

/// An SAE J2452 campaign through HTTP, from the README's example files (which this test writes
/// with `RRLAB_WRITE_EXAMPLES=1` and otherwise checks): α, β and Cr at the reference condition
/// come back within 3 SE, with MERF over the EPA cycles; a run without its pressure is refused.
#[tokio::test]
async fn a_j2452_campaign_recovers_its_exponents() {
    let (alpha, beta, p_ref, z_ref) = (-0.4, 0.9, 850.0, 30_000.0);
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("examples/j2452");
    let campaign = j2452_campaign();
    for (name, body) in &campaign {
        let path = dir.join(name);
        let text = body.to_string();
        if std::env::var("RRLAB_WRITE_EXAMPLES").as_deref() == Ok("1") {
            std::fs::create_dir_all(&dir).expect("folder");
            std::fs::write(&path, &text).expect("write example");
        }
        let stored = std::fs::read_to_string(&path).unwrap_or_default();
        assert!(
            stored == text,
            "examples/j2452/{name} is not what this test writes: RRLAB_WRITE_EXAMPLES=1 cargo test --test it j2452"
        );
    }
    let app = SERVER.app().await;
    let drum = register_drum(&app, "j2452").await;
    let mut trace_ids = Vec::new();
    for (_, body) in &campaign {
        let answer = upload(&app, &drum.retarget(body)).await;
        trace_ids.push(answer["trace"]["trace_id"].as_i64().expect("id"));
    }
    let (status, fit) = app
        .post_json(
            "/api/v1/fits",
            &json!({"trace_ids": trace_ids, "model": "drum_coastdown",
                    "options": {"j2452": {"reference_pressure_kpa": p_ref, "reference_load_n": z_ref}}}),
        )
        .await;
    assert_eq!(status, 201, "{fit}");
    assert_eq!(fit["report"]["model"], "sae_j2452_coastdown");
    assert_eq!(
        fit["model_version"],
        rrlab::estimate::coastdown::j2452::J2452_MODEL_VERSION
    );
    for (name, truth) in [("alpha", alpha), ("beta", beta)] {
        assert!(param(&fit, name).is_some(), "{name} is fitted: {fit}");
        let (value, se) = value(&fit, name);
        assert!(
            (value - truth).abs() < 3.0 * se,
            "{name} {value} ± {se} vs {truth}"
        );
    }
    let j = &fit["report"]["details"]["coastdown"]["j2452"];
    let cr = &j["at_reference"]["cr"];
    let v = 80.0 / 3.6;
    let truth = 5e-3 + 1e-5 * v + 5e-7 * v * v;
    let (value, se) = (
        cr["value"].as_f64().expect("cr"),
        cr["std_error"].as_f64().expect("se"),
    );
    assert!(
        (value - truth).abs() < 3.0 * se,
        "Cr(ref) {value} ± {se} vs {truth}"
    );
    assert!(
        j["merf"]["combined_n"]["value"]
            .as_f64()
            .is_some_and(|f| f > 0.0),
        "{j}"
    );
    assert_eq!(j["conditions"].as_array().map(Vec::len), Some(9));
    let (status, stored) = app
        .get_json(&format!("/api/v1/fits/{}", fit["fit_id"]))
        .await;
    assert_eq!(status, 200);
    assert_eq!(stored["options"]["j2452"]["reference_load_n"], z_ref);

    // A run without its pressure cannot join a campaign: refused, naming it.
    let mut config = DrumCoastdownSim::truck_reference(z_ref, 36_000.0, 900);
    config.d = 0.0;
    let trace = simulate_drum(&config).expect("simulation");
    let body = rrlab::sim::coastdown_upload(
        &trace,
        &drum.tyre,
        &drum.rig,
        json!({"load_n": z_ref, "t_since_warmup_s": 36_000.0,
               "tyre_inertia_kg_m2": 20.0, "tyre_rolling_radius_m": 0.52}),
    );
    let bare = upload(&app, &body).await["trace"]["trace_id"].clone();
    let mut with_bare = trace_ids.clone();
    with_bare.push(bare.as_i64().expect("id"));
    let (status, problem) = app
        .post_json(
            "/api/v1/fits",
            &json!({"trace_ids": with_bare,
                    "options": {"j2452": {"reference_pressure_kpa": p_ref, "reference_load_n": z_ref}}}),
        )
        .await;
    assert_eq!(status, 422, "{problem}");
    assert!(problem.to_string().contains("pressure_kpa"), "{problem}");
}
