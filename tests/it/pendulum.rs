//! Pendulum fits through HTTP: a simulated trace uploaded as CSV comes back with the same
//! coefficients the library computes, with intervals, warnings and the standards summary.

use crate::harness::{SharedServer, TestApp};
use rrlab::estimate::pendulum::{PendulumOptions, fit_pendulum};
use rrlab::sim::pendulum::{PendulumSimConfig, simulate};
use serde_json::{Value, json};

fn param<'a>(fit: &'a Value, name: &str) -> Option<&'a Value> {
    fit["report"]["parameters"]
        .as_array()?
        .iter()
        .find(|p| p["name"] == name)
}

/// The module's server; each test registers ids of its own.
static SERVER: SharedServer = SharedServer::new();

/// A number of a JSON value; panics naming `what` when it is missing or not a number.
fn number(value: &Value, what: &str) -> f64 {
    value
        .as_f64()
        .unwrap_or_else(|| panic!("{what} is not a number: {value}"))
}

fn value(fit: &Value, name: &str) -> f64 {
    param(fit, name)
        .and_then(|p| p["value"].as_f64())
        .unwrap_or(f64::NAN)
}

#[tokio::test]
async fn uploaded_reference_trace_is_fitted_like_the_library_does() {
    let app = SERVER.app().await;
    let seed = app.seed_register_as("ref-").await;
    let config = PendulumSimConfig::reference(7);
    let sim = simulate(&config).expect("simulation");
    let csv = rrlab::sim::to_csv("t_s", "angle_rad", &sim.t_s, &sim.angle_rad);
    let query = format!(
        "{}&contact_patch_m=0.22&ambient_c=24&tyre_rolling_radius_m=0.52",
        seed.pendulum_query()
    );
    let (status, _, body) = app.upload_csv(&query, csv).await;
    assert_eq!(status, 201, "{body}");
    let fit = &body["fit"];
    assert!(
        fit.is_object(),
        "a pendulum upload with L_cp gets its default fit: {body}"
    );

    let library = fit_pendulum(
        &config.rig,
        0.22,
        &sim.t_s,
        &sim.angle_rad,
        &PendulumOptions::default(),
    )
    .expect("library fit");
    for name in ["cr1", "l2_m", "cr2", "e0_j", "theta_off_rad"] {
        let expected = library.parameter(name).map(|p| p.value).unwrap_or(f64::NAN);
        let got = value(fit, name);
        assert!(
            (got - expected).abs() <= 1e-12 * expected.abs().max(1e-9),
            "{name}: http {got} vs library {expected}"
        );
    }
    // And the library is right: the reference tolerances.
    assert!((value(fit, "cr1") / 0.005 - 1.0).abs() < 0.01);
    assert!((value(fit, "cr2") / 0.004 - 1.0).abs() < 0.03);
    let cr1 = param(fit, "cr1").cloned().expect("cr1 is reported");
    let (low, cr1_value, high) = (
        number(&cr1["ci95"][0], "cr1 ci95[0]"),
        number(&cr1["value"], "cr1 value"),
        number(&cr1["ci95"][1], "cr1 ci95[1]"),
    );
    assert!(
        low < cr1_value && cr1_value < high,
        "the interval [{low}, {high}] holds the value {cr1_value}"
    );
    assert!(number(&cr1["std_error"], "cr1 std_error") > 0.0);
    let correlation = &fit["report"]["correlation"];
    assert!(
        correlation["names"]
            .as_array()
            .is_some_and(|n| n.contains(&json!("cr1")))
    );
    let swings = fit["report"]["details"]["pendulum"]["swings"]
        .as_array()
        .map(Vec::len)
        .unwrap_or(0);
    assert!(swings >= 5, "per-swing table present ({swings} rows)");

    let standards = &fit["standards"];
    assert_eq!(standards["parameter"], "cr1");
    let cr_n_per_kn = number(&standards["cr_n_per_kn"], "standards.cr_n_per_kn");
    assert!((cr_n_per_kn - 1000.0 * value(fit, "cr1")).abs() < 1e-9);
    assert!(
        number(&standards["drum_2m_n_per_kn"], "standards.drum_2m_n_per_kn") > cr_n_per_kn,
        "on a 2 m drum the value is higher than on the flat"
    );
    assert!(standards["corrected_25c_n_per_kn"].is_number());

    let fit_id = fit["fit_id"].as_i64().unwrap_or_default();
    let (status, again) = app.get_json(&format!("/api/v1/fits/{fit_id}")).await;
    assert_eq!(status, 200);
    assert_eq!(again["report"], fit["report"]);
    assert_eq!(again["rig_snapshot"]["mass_kg"], 8000.0);
    assert_eq!(again["model_version"], library.model_version.as_str());
    assert_eq!(again["trace_ids"], json!([body["trace"]["trace_id"]]));
}

#[tokio::test]
async fn fits_take_options_and_refuse_what_the_data_cannot_support() {
    let app = SERVER.app().await;
    let seed = app.seed_register_as("opt-").await;
    let sim = simulate(&PendulumSimConfig::reference(11)).expect("simulation");
    // No contact patch with the upload: no default fit, the client asks explicitly.
    let (status, _, body) = app
        .upload_csv(
            &seed.pendulum_query(),
            rrlab::sim::to_csv("t_s", "angle_rad", &sim.t_s, &sim.angle_rad),
        )
        .await;
    assert_eq!(status, 201);
    assert!(body["fit"].is_null());
    let trace_id = body["trace"]["trace_id"].as_i64().unwrap_or_default();

    let (status, problem) = app
        .post_json("/api/v1/fits", &json!({"trace_ids": [trace_id]}))
        .await;
    assert_eq!(status, 422);
    assert_eq!(problem["errors"][0]["field"], "options.contact_patch_m");

    let (status, fit) = app
        .post_json(
            "/api/v1/fits",
            &json!({"trace_ids": [trace_id], "model": "pendulum",
            "options": {"contact_patch_m": 0.22, "viscous": true, "noise_sigma_rad": 2e-5}}),
        )
        .await;
    assert_eq!(status, 201, "{fit}");
    assert!(
        param(&fit, "viscous_n_s_per_m").is_some()
            || fit["report"]["warnings"].to_string().contains("viscous")
    );
    assert_eq!(fit["options"]["viscous"], true);
    assert_eq!(fit["options"]["contact_patch_m"], 0.22);

    let (status, problem) = app
        .post_json(
            "/api/v1/fits",
            &json!({"trace_ids": [trace_id], "options": {"contact_patch_m": 0.22, "smoothing": 3}}),
        )
        .await;
    assert_eq!(status, 422);
    assert_eq!(problem["errors"][0]["field"], "options.smoothing");
    assert!(
        problem["errors"][0]["message"]
            .as_str()
            .unwrap_or_default()
            .contains("smoothing")
    );

    // No trace has this id: the shared server holds a few dozen.
    let (status, problem) = app
        .post_json(
            "/api/v1/fits",
            &json!({"trace_ids": [trace_id, 999_999_999]}),
        )
        .await;
    assert_eq!(status, 422);
    assert_eq!(problem["errors"][0]["field"], "trace_ids[1]");

    // A rig that never moved: the upload is stored, the fit is refused with a reason code.
    let flat: Vec<f64> = (0..2000)
        .map(|i| 0.3 + if i % 2 == 0 { 1e-5 } else { 0.0 })
        .collect();
    let times: Vec<f64> = (0..2000).map(|i| i as f64 / 500.0).collect();
    let (status, _, body) = app
        .upload_csv(
            &format!("{}&contact_patch_m=0.22", seed.pendulum_query()),
            rrlab::sim::to_csv("t_s", "angle_rad", &times, &flat),
        )
        .await;
    assert_eq!(
        status, 201,
        "the trace is stored even when it cannot be fitted"
    );
    assert!(body["fit"].is_null());
    let codes: Vec<_> = body["fit_problems"]
        .as_array()
        .into_iter()
        .flatten()
        .map(|p| p["code"].clone())
        .collect();
    assert!(codes.contains(&json!("no_motion")), "{body}");
    let flat_id = body["trace"]["trace_id"].as_i64().unwrap_or_default();
    let (status, problem) = app
        .post_json("/api/v1/fits", &json!({"trace_ids": [flat_id]}))
        .await;
    assert_eq!(status, 422);
    assert_eq!(problem["type"], "urn:rrlab:problem:fit-refused");
    let (status, _) = app.get_json("/api/v1/fits/999999999").await;
    assert_eq!(status, 404);
}

#[tokio::test]
async fn small_release_reports_cannot_separate_and_no_cr2() {
    let app = SERVER.app().await;
    let seed = app.seed_register_as("small-").await;
    let config = PendulumSimConfig {
        release_angle_rad: 0.15,
        ..PendulumSimConfig::reference(3)
    };
    let sim = simulate(&config).expect("simulation");
    let (status, _, body) = app
        .upload_csv(
            &format!("{}&contact_patch_m=0.22", seed.pendulum_query()),
            rrlab::sim::to_csv("t_s", "angle_rad", &sim.t_s, &sim.angle_rad),
        )
        .await;
    assert_eq!(status, 201, "{body}");
    let fit = &body["fit"];
    let codes: Vec<_> = fit["report"]["warnings"]
        .as_array()
        .into_iter()
        .flatten()
        .map(|w| w["code"].clone())
        .collect();
    assert!(
        codes.contains(&json!("cannot_separate_transient")),
        "{codes:?}"
    );
    assert!(
        param(fit, "cr2").is_none() && param(fit, "l2_m").is_none() && param(fit, "cr1").is_none()
    );
    let combined = value(fit, "cr_combined");
    let se = param(fit, "cr_combined")
        .and_then(|p| p["std_error"].as_f64())
        .unwrap_or(f64::NAN);
    assert!(
        (combined - 0.009).abs() < 3.0 * se + 1e-4,
        "Cr1 + Cr2 = 0.009, got {combined} ± {se}"
    );
    assert!(
        fit["standards"].is_null(),
        "no steady-state value, so nothing against the standards"
    );
}

#[tokio::test]
async fn demo_start_seeds_fitted_runs_once() {
    // A server of its own: the demo seeds an empty database, and the test counts its rows.
    let app = TestApp::spawn_with(|config| config.demo = true).await;
    let (_, tyres) = app.get_json("/api/v1/tyres").await;
    let ids: Vec<_> = tyres["items"]
        .as_array()
        .into_iter()
        .flatten()
        .map(|t| t["tyre_id"].clone())
        .collect();
    assert_eq!(ids.len(), 3, "{tyres}");
    let (_, traces) = app.get_json("/api/v1/traces?tyre_id=DEMO-ECO-001").await;
    assert_eq!(traces["items"].as_array().map(Vec::len), Some(3));
    // Each demo upload got its default fit; the ECO tyre's negative transient is recovered.
    let fit = app.records().await.count("select count(*) from fit").await;
    assert_eq!(
        fit,
        9 + 4 + 1,
        "nine pendulum runs, four drum runs and their joint fit"
    );
}

/// A tyre outside C1–C3 (a bicycle's, say) is registered as class `other`: its fits are
/// reported, but no EU label class and no 25 °C correction is claimed for it.
#[tokio::test]
async fn a_tyre_of_class_other_gets_no_label_class() {
    let app = SERVER.app().await;
    let seed = app.seed_register_as("other-").await;
    let (status, tyre) = app
        .post_json(
            "/api/v1/tyres",
            &json!({"tyre_id": "BIKE-1", "class": "other", "designation": "622-28"}),
        )
        .await;
    assert_eq!(status, 201, "{tyre}");
    assert_eq!(tyre["class"], "other");
    let sim = simulate(&PendulumSimConfig::reference(11)).expect("simulation");
    let csv = rrlab::sim::to_csv("t_s", "angle_rad", &sim.t_s, &sim.angle_rad);
    let query = format!(
        "kind=pendulum&tyre_id=BIKE-1&rig_id={}&contact_patch_m=0.22&ambient_c=24",
        seed.pendulum
    );
    let (status, _, body) = app.upload_csv(&query, csv).await;
    assert_eq!(status, 201, "{body}");
    let standards = &body["fit"]["standards"];
    assert_eq!(standards["label_class_indicative"], "none", "{standards}");
    assert!(standards["corrected_25c_n_per_kn"].is_null(), "{standards}");
    let notes = standards["notes"].to_string();
    assert!(notes.contains("outside C1–C3"), "{notes}");
}

/// A fit request naming 100 000 traces is refused whole, before any lookup, naming the limit
/// (it used to look each id up, for 10–14 s).
#[tokio::test]
async fn a_fit_of_a_hundred_thousand_traces_is_refused_before_any_lookup() {
    let app = SERVER.app().await;
    let ids: Vec<i64> = (1..=100_000).collect();
    let (status, problem) = app
        .post_json("/api/v1/fits", &json!({"trace_ids": ids}))
        .await;
    assert_eq!(status, 422, "{problem}");
    let errors = problem["errors"].as_array().cloned().unwrap_or_default();
    assert_eq!(errors.len(), 1, "one problem, not one per id: {problem}");
    assert_eq!(errors[0]["field"], "trace_ids");
    assert!(
        errors[0]["message"]
            .as_str()
            .is_some_and(|m| m.contains("50")),
        "{problem}"
    );
}

/// `GET /fits` lists fits newest first with their headline values, filtered by tyre, trace and
/// model, in pages; an unknown model is a 422 naming the field.
#[tokio::test]
async fn the_fit_list_filters_and_pages() {
    let app = SERVER.app().await;
    let seed = app.seed_register_as("FL").await;
    let mut trace_ids = Vec::new();
    for run in 0..3 {
        let csv = rrlab::sim::reference_pendulum_csv(40 + run).expect("sim");
        let (status, _, body) = app
            .upload_csv(
                &format!("{}&contact_patch_m=0.22", seed.pendulum_query()),
                csv,
            )
            .await;
        assert_eq!(status, 201, "{body}");
        assert!(body["fit"].is_object(), "a default fit: {body}");
        trace_ids.push(body["trace"]["trace_id"].as_i64().expect("id"));
    }
    let tyre = &seed.tyre;
    let (status, list) = app.get_json(&format!("/api/v1/fits?tyre_id={tyre}")).await;
    assert_eq!(status, 200, "{list}");
    let items = list["items"].as_array().cloned().unwrap_or_default();
    assert_eq!(items.len(), 3, "{list}");
    let ids: Vec<i64> = items.iter().filter_map(|f| f["fit_id"].as_i64()).collect();
    assert!(ids.windows(2).all(|w| w[0] > w[1]), "newest first: {ids:?}");
    assert!(items.iter().all(|f| f["tyre_id"] == tyre.as_str()
        && f["model"] == "pendulum"
        && f["cr_steady"].as_f64().is_some_and(|v| v > 0.0 && v < 0.05)));
    let (_, one) = app
        .get_json(&format!("/api/v1/fits?trace_id={}", trace_ids[1]))
        .await;
    assert_eq!(one["items"].as_array().map(Vec::len), Some(1), "{one}");
    assert_eq!(one["items"][0]["trace_ids"], json!([trace_ids[1]]));
    let (_, first) = app
        .get_json(&format!("/api/v1/fits?tyre_id={tyre}&limit=2"))
        .await;
    let after = first["next_after"].as_i64().expect("a next page");
    let (_, rest) = app
        .get_json(&format!(
            "/api/v1/fits?tyre_id={tyre}&limit=2&after={after}"
        ))
        .await;
    assert_eq!(rest["items"].as_array().map(Vec::len), Some(1), "{rest}");
    assert!(rest["next_after"].is_null());
    let (status, problem) = app.get_json("/api/v1/fits?model=pendulumm").await;
    assert_eq!(status, 422);
    assert_eq!(problem["errors"][0]["field"], "model");
}

/// `window_s` cuts a trace to `[t0, t1]`: the fit of a window equals the fit of an upload of
/// just those rows, the window is stored with the fit's options and its figure is drawn from
/// the cut trace, and a window that is no window, names another trace, misses the trace or
/// keeps too few samples is refused naming its field.
#[tokio::test]
async fn a_fit_of_a_window_is_the_fit_of_those_samples_alone() {
    let app = SERVER.app().await;
    let seed = app.seed_register_as("win-").await;
    let sim = simulate(&PendulumSimConfig::reference(9)).expect("sim");
    let query = format!("{}&contact_patch_m=0.22", seed.pendulum_query());
    let whole = rrlab::sim::to_csv("t_s", "angle_rad", &sim.t_s, &sim.angle_rad);
    let (status, _, body) = app.upload_csv(&query, whole).await;
    assert_eq!(status, 201, "{body}");
    let trace_id = body["trace"]["trace_id"].as_i64().expect("id");
    let end = *sim.t_s.last().expect("samples");
    let (t0, t1) = (0.2 * end, 0.9 * end);
    let (time, angle): (Vec<f64>, Vec<f64>) = sim
        .t_s
        .iter()
        .zip(&sim.angle_rad)
        .filter(|(t, _)| (t0..=t1).contains(*t))
        .map(|(t, a)| (*t, *a))
        .unzip();
    let (status, _, body) = app
        .upload_csv(
            &query,
            rrlab::sim::to_csv("t_s", "angle_rad", &time, &angle),
        )
        .await;
    assert_eq!(status, 201, "{body}");
    let cut_id = body["trace"]["trace_id"].as_i64().expect("id");

    let options = json!({"noise_sigma_rad": 2e-5});
    let (status, windowed) = app
        .post_json(
            "/api/v1/fits",
            &json!({"trace_ids": [trace_id], "window_s": [t0, t1], "options": options}),
        )
        .await;
    assert_eq!(status, 201, "{windowed}");
    assert_eq!(
        windowed["options"]["window_s"],
        json!({trace_id.to_string(): [t0, t1]})
    );
    let (status, alone) = app
        .post_json(
            "/api/v1/fits",
            &json!({"trace_ids": [cut_id], "options": options}),
        )
        .await;
    assert_eq!(status, 201, "{alone}");
    let cr1 = |fit: &Value| {
        fit["report"]["parameters"]
            .as_array()
            .and_then(|all| all.iter().find(|p| p["name"] == "cr1"))
            .and_then(|p| p["value"].as_f64())
            .unwrap_or_else(|| panic!("a cr1 in {fit}"))
    };
    assert!(
        (cr1(&windowed) - cr1(&alone)).abs() <= 1e-12 * cr1(&alone).abs(),
        "{} against {}",
        cr1(&windowed),
        cr1(&alone)
    );
    // The per-trace form, for the same window.
    let (status, by_id) = app
        .post_json(
            "/api/v1/fits",
            &json!({"trace_ids": [trace_id], "window_s": {trace_id.to_string(): [t0, t1]},
                    "options": options}),
        )
        .await;
    assert_eq!(status, 201, "{by_id}");
    assert!((cr1(&by_id) - cr1(&windowed)).abs() <= 1e-12 * cr1(&alone).abs());
    // The figure is drawn from the samples the fit used.
    let svg = |fit_id: &Value| {
        let url = app.url(&format!("/api/v1/fits/{fit_id}/plots/trace.svg"));
        let client = app.client.clone();
        async move {
            let answer = client.get(url).send().await.expect("figure");
            assert_eq!(answer.status(), 200);
            answer.text().await.expect("svg")
        }
    };
    assert_eq!(
        svg(&windowed["fit_id"]).await,
        svg(&alone["fit_id"]).await,
        "the windowed fit's trace figure is the cut trace's"
    );

    for (window, field) in [
        (json!([t1, t0]), "window_s".to_owned()),
        (json!({"999999": [t0, t1]}), "window_s.999999".to_owned()),
        (json!([end + 10.0, end + 20.0]), "window_s".to_owned()),
        (
            json!({trace_id.to_string(): [t0, t0 + 1e-4]}),
            format!("window_s.{trace_id}"),
        ),
    ] {
        let (status, problem) = app
            .post_json(
                "/api/v1/fits",
                &json!({"trace_ids": [trace_id], "window_s": window, "options": options}),
            )
            .await;
        assert_eq!(status, 422, "{window}: {problem}");
        let fields: Vec<&str> = problem["errors"]
            .as_array()
            .map(|all| all.iter().filter_map(|e| e["field"].as_str()).collect())
            .unwrap_or_default();
        assert_eq!(fields, [field.as_str()], "{window}: {problem}");
    }
}
