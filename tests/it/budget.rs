//! Uncertainty budgets (GUM) of pendulum fits on a rig whose calibration values carry standard
//! uncertainties: each term is the fit's sensitivity times the value's uncertainty, and a 1 %
//! error in a calibration value moves Cr1 by what the budget says: nothing for the mass (it
//! scales the energy lost and the load alike, so it cancels), about 1 % for the c.g. offset.

use crate::harness::SharedServer;
use serde_json::{Value, json};

/// The module's server; each test registers ids of its own.
static SERVER: SharedServer = SharedServer::new();

fn cr1(fit: &Value) -> f64 {
    fit["report"]["parameters"]
        .as_array()
        .and_then(|all| all.iter().find(|p| p["name"] == "cr1"))
        .and_then(|p| p["value"].as_f64())
        .unwrap_or(f64::NAN)
}

/// Registers a C3 tyre (load index 156).
async fn register_truck_tyre(app: &crate::harness::TestApp, tyre_id: &str) {
    let (status, body) = app
        .post_json(
            "/api/v1/tyres",
            &json!({"tyre_id": tyre_id, "class": "C3", "load_index": 156}),
        )
        .await;
    assert_eq!(status, 201, "{body}");
}

/// A budget's terms and `(type_a, combined)`, after checking `u_c = √(u_A² + Σ (c_i u_i)²)`
/// and that the rig's terms add to the fit's own.
fn checked_budget(budget: &Value) -> (Vec<Value>, f64, f64) {
    let terms = budget["terms"].as_array().cloned().unwrap_or_default();
    let (type_a, combined) = (
        budget["type_a"].as_f64().unwrap_or(f64::NAN),
        budget["combined"].as_f64().unwrap_or(f64::NAN),
    );
    let sum_sq: f64 = terms
        .iter()
        .map(|t| t["contribution"].as_f64().unwrap_or(f64::NAN).powi(2))
        .sum();
    assert!((combined - (type_a * type_a + sum_sq).sqrt()).abs() <= 1e-12 * combined);
    assert!(
        combined > type_a,
        "the rig's uncertainties add to the fit's own"
    );
    (terms, type_a, combined)
}

/// The sensitivity of a budget's term for `input`, NaN when absent.
fn sensitivity(terms: &[Value], input: &str) -> f64 {
    terms
        .iter()
        .find(|t| t["input"] == input)
        .and_then(|t| t["sensitivity"].as_f64())
        .unwrap_or(f64::NAN)
}

#[tokio::test]
async fn a_one_percent_mass_error_moves_cr1_by_what_the_budget_says() {
    let app = SERVER.app().await;
    register_truck_tyre(&app, "GUM-T").await;
    let rig = |id: &str, mass: f64, cg: f64, uncertainties: Value| {
        json!({"rig_id": id, "kind": "pendulum", "mass_kg": mass, "cg_offset_m": cg,
               "inertia_cm_kg_m2": 800.0, "rolling_radius_m": 0.52, "test_tyres": 2,
               "uncertainties": uncertainties})
    };
    let u = json!({"mass_kg": 80.0, "cg_offset_m": 0.0005, "inertia_cm_kg_m2": 8.0, "rolling_radius_m": 0.0005});
    for (id, mass, cg, uncertainties) in [
        ("GUM-P", 8000.0, 0.25, u.clone()),
        ("GUM-P-heavy", 8080.0, 0.25, Value::Null),
        ("GUM-P-low", 8000.0, 0.2525, Value::Null),
    ] {
        let mut body = rig(id, mass, cg, uncertainties.clone());
        if uncertainties.is_null()
            && let Some(object) = body.as_object_mut()
        {
            object.remove("uncertainties");
        }
        let (status, answer) = app.post_json("/api/v1/rigs", &body).await;
        assert_eq!(status, 201, "{answer}");
    }
    let (status, bad) = app
        .post_json(
            "/api/v1/rigs",
            &rig("GUM-bad", 8000.0, 0.25, json!({"mass_kg": -1.0})),
        )
        .await;
    assert_eq!(status, 422, "{bad}");
    assert_eq!(bad["errors"][0]["field"], "uncertainties.mass_kg");

    let csv = rrlab::sim::reference_pendulum_csv(41).expect("sim");
    let mut fits = Vec::new();
    for rig_id in ["GUM-P", "GUM-P-heavy", "GUM-P-low"] {
        let (status, answer) = app
            .upload_file(
                &format!("kind=pendulum&tyre_id=GUM-T&rig_id={rig_id}&contact_patch_m=0.22"),
                "text/csv",
                csv.clone(),
            )
            .await;
        assert_eq!(status, 201, "{answer}");
        fits.push(answer["fit"].clone());
    }
    let budget = &fits[0]["standards"]["uncertainty_budget"];
    let (terms, _, _) = checked_budget(budget);
    assert_eq!(terms.len(), 4, "{budget}");
    assert!(
        fits[1]["standards"]["uncertainty_budget"].is_null(),
        "no budget without uncertainties"
    );
    let base = cr1(&fits[0]);
    // 1 % more mass: Cr1 does not move, and the budget says so.
    let moved = cr1(&fits[1]) - base;
    let predicted = sensitivity(&terms, "mass_kg") * 80.0;
    assert!(
        moved.abs() < 1e-9 * base && predicted.abs() < 1e-9 * base,
        "1 % more mass moved Cr1 by {moved:e}; the budget says {predicted:e}"
    );
    // A c.g. offset 1 % larger: Cr1 moves by what the sensitivity predicts, within 2 %.
    let moved = cr1(&fits[2]) - base;
    let predicted = sensitivity(&terms, "cg_offset_m") * 0.0025;
    assert!(
        moved.abs() > 1e-3 * base && (moved - predicted).abs() <= 0.02 * moved.abs(),
        "a 1 % larger c.g. offset moved Cr1 by {moved:e}; the budget says {predicted:e}"
    );
}

/// The budget of a drum fit: a 1 % error in the drum's inertia (the rig calibrated again with
/// it, as a lab would) and a 1 % error of the load cell move the ISO value by what the budget
/// says, and the load's sensitivity is the −Cr/Z that Cr = F/Z gives.
#[tokio::test]
async fn a_one_percent_drum_inertia_or_load_error_moves_cr_by_what_the_budget_says() {
    use rrlab::sim::coastdown::{DrumCoastdownSim, simulate_drum};
    let app = SERVER.app().await;
    register_truck_tyre(&app, "GUM-TRK").await;
    let u = json!({"drum_radius_m": 0.001, "drum_inertia_kg_m2": 10.0,
                   "tyre_inertia_kg_m2": 0.2, "tyre_rolling_radius_m": 0.002, "load_n": 50.0});
    for (rig_id, inertia, uncertainties) in [
        ("GUM-D", 1000.0, Some(u)),
        ("GUM-D-heavy", 1010.0, None),
        ("GUM-D-plain", 1000.0, None),
    ] {
        let mut body = json!({"rig_id": rig_id, "kind": "drum", "drum_radius_m": 1.0,
                              "drum_inertia_kg_m2": inertia});
        if let Some(u) = uncertainties {
            body["uncertainties"] = u;
        }
        let (status, answer) = app.post_json("/api/v1/rigs", &body).await;
        assert_eq!(status, 201, "{answer}");
    }
    let (status, bad) = app
        .post_json(
            "/api/v1/rigs",
            &json!({"rig_id": "GUM-D-bad", "kind": "drum", "drum_radius_m": 1.0,
                    "drum_inertia_kg_m2": 1000.0, "uncertainties": {"drum_inertia_kg_m2": 900.0}}),
        )
        .await;
    assert_eq!(status, 422, "{bad}");
    assert_eq!(
        bad["errors"][0]["field"],
        "uncertainties.drum_inertia_kg_m2"
    );

    let run = |load_n: f64, t_warm: f64, seed: u64, rig_id: &str, stated_load: f64| {
        let config = DrumCoastdownSim::truck_reference(load_n, t_warm, seed);
        let trace = simulate_drum(&config).expect("simulation");
        rrlab::sim::coastdown_upload(
            &trace,
            "GUM-TRK",
            rig_id,
            json!({"load_n": stated_load, "t_since_warmup_s": t_warm,
                   "tyre_inertia_kg_m2": 20.0, "tyre_rolling_radius_m": 0.52, "ambient_c": 25.0}),
        )
    };
    // Each rig calibrated from the same tyre-lifted run, with its own drum inertia.
    for rig_id in ["GUM-D", "GUM-D-heavy", "GUM-D-plain"] {
        let (status, lifted) = app
            .post_json("/api/v1/traces", &run(0.0, 0.0, 10, rig_id, 0.0))
            .await;
        assert_eq!(status, 201, "{lifted}");
        let (status, calibration) = app
            .post_json(
                &format!("/api/v1/rigs/{rig_id}/parasitic-calibration"),
                &json!({"trace_ids": [lifted["trace"]["trace_id"]]}),
            )
            .await;
        assert_eq!(status, 201, "{calibration}");
    }
    let full = 0.85 * 4000.0 * 9.806_65;
    let mut fits = Vec::new();
    for (rig_id, stated) in [
        ("GUM-D", full),
        ("GUM-D-heavy", full),
        ("GUM-D-plain", 1.01 * full),
    ] {
        let (status, answer) = app
            .post_json("/api/v1/traces", &run(full, 10_800.0, 77, rig_id, stated))
            .await;
        assert_eq!(status, 201, "{answer}");
        fits.push(answer["fit"].clone());
    }
    let iso = |fit: &Value| {
        fit["report"]["details"]["coastdown"]["iso"]["cr_measured"]
            .as_f64()
            .unwrap_or(f64::NAN)
    };
    let budget = &fits[0]["standards"]["uncertainty_budget"];
    let (terms, type_a, combined) = checked_budget(budget);
    assert_eq!(terms.len(), 5, "{budget}");
    assert_eq!(budget["parameter"], "cr_at_reference_speed");
    assert!(fits[1]["standards"]["uncertainty_budget"].is_null());
    let base = iso(&fits[0]);
    for (what, moved, predicted) in [
        (
            "1 % more drum inertia",
            iso(&fits[1]) - base,
            sensitivity(&terms, "drum_inertia_kg_m2") * 10.0,
        ),
        (
            "a load stated 1 % high",
            iso(&fits[2]) - base,
            sensitivity(&terms, "load_n") * 0.01 * full,
        ),
    ] {
        assert!(
            moved.abs() > 1e-3 * base && (moved - predicted).abs() <= 0.02 * moved.abs(),
            "{what} moved Cr by {moved:e}; the budget says {predicted:e}"
        );
    }
    let expected = -base / full;
    assert!(
        (sensitivity(&terms, "load_n") / expected - 1.0).abs() < 0.02,
        "∂Cr/∂Z {} against −Cr/Z {expected}",
        sensitivity(&terms, "load_n")
    );

    // The history weights the run by its fit's error, or by the combined uncertainty when
    // asked; the entry carries both.
    let summary_se = |history: &Value| {
        history["summaries"]
            .as_array()
            .and_then(|all| all.iter().find(|s| s["method"] == "drum_coastdown"))
            .map(|s| {
                (
                    s["internal_std_error_n_per_kn"]
                        .as_f64()
                        .unwrap_or(f64::NAN),
                    s["combined_uncertainty_runs"].clone(),
                )
            })
            .unwrap_or((f64::NAN, Value::Null))
    };
    let (status, by_fit) = app
        .get_json("/api/v1/tyres/GUM-TRK/history?rig_id=GUM-D")
        .await;
    assert_eq!(status, 200, "{by_fit}");
    let (status, by_budget) = app
        .get_json("/api/v1/tyres/GUM-TRK/history?rig_id=GUM-D&uncertainty=combined")
        .await;
    assert_eq!(status, 200, "{by_budget}");
    let n_per_kn = 1000.0;
    let (se, runs) = summary_se(&by_fit);
    assert!((se - n_per_kn * type_a).abs() <= 1e-9 * se, "{by_fit}");
    assert!(runs.is_null());
    let (se, runs) = summary_se(&by_budget);
    assert!((se - n_per_kn * combined).abs() <= 1e-9 * se, "{by_budget}");
    assert_eq!(runs, 1, "{by_budget}");
    let entry = &by_budget["entries"][0];
    assert_eq!(entry["fit_id"], fits[0]["fit_id"]);
    assert_eq!(
        entry["steady_combined_uncertainty"].as_f64(),
        Some(combined)
    );
    let (status, bad) = app
        .get_json("/api/v1/tyres/GUM-TRK/history?uncertainty=gum")
        .await;
    assert_eq!(status, 422, "{bad}");
    assert_eq!(bad["errors"][0]["field"], "uncertainty");
}
