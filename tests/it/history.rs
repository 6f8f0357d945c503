//! A tyre's history (filters, CSV, summary arithmetic), external results, and comparisons.

use crate::harness::{SharedServer, TestApp};
use rrlab::sim::pendulum::{PendulumSimConfig, simulate};
use serde_json::{Value, json};

/// The module's server; each test uses tyre ids of its own.
static SERVER: SharedServer = SharedServer::new();

async fn tyre(app: &TestApp, id: &str, class: &str) {
    let (status, body) = app
        .post_json(
            "/api/v1/tyres",
            &json!({"tyre_id": id, "class": class, "load_index": 156}),
        )
        .await;
    assert_eq!(status, 201, "{body}");
}

async fn external(
    app: &TestApp,
    tyre_id: &str,
    cr_n_per_kn: f64,
    se_n_per_kn: f64,
    measured_at: &str,
    pressure: f64,
) -> Value {
    let (status, body) = app
        .post_json(
            "/api/v1/results",
            &json!({"tyre_id": tyre_id, "method": "drum_coastdown", "cr": cr_n_per_kn / 1000.0,
                    "cr_std_error": se_n_per_kn / 1000.0, "pressure_kpa": pressure, "load_n": 33354.0,
                    "speed_kmh": 60.0, "source_system": "drum 2, ISO 28580 software", "measured_at": measured_at}),
        )
        .await;
    assert_eq!(status, 201, "{body}");
    body
}

fn summary<'a>(history: &'a Value, method: &str, external: bool) -> &'a Value {
    history["summaries"]
        .as_array()
        .and_then(|all| {
            all.iter()
                .find(|s| s["method"] == method && s["external"] == external)
        })
        .unwrap_or(&Value::Null)
}

#[tokio::test]
async fn external_results_are_summarised_by_hand_computable_arithmetic() {
    let app = SERVER.app().await;
    tyre(&app, "SUM-1", "C3").await;
    let first = external(&app, "SUM-1", 5.0, 0.1, "2026-03-01T09:00:00Z", 850.0).await;
    assert_eq!(first["source"], "external");
    assert_eq!(first["source_system"], "drum 2, ISO 28580 software");
    external(&app, "SUM-1", 5.2, 0.2, "2026-03-02", 850.0).await;
    external(&app, "SUM-1", 5.1, 0.1, "2026-03-03T09:00:00Z", 900.0).await;
    let (status, history) = app.get_json("/api/v1/tyres/SUM-1/history").await;
    assert_eq!(status, 200, "{history}");
    assert_eq!(history["total"], 3);
    assert_eq!(
        history["entries"][0]["measured_at"], "2026-03-03T09:00:00.000Z",
        "newest first"
    );
    let s = summary(&history, "drum_coastdown", true);
    // w = 100, 25, 100: mean = (500 + 130 + 510) / 225; internal se = 1/15; sd = 0.1.
    let close = |v: &Value, x: f64| (v.as_f64().unwrap_or(f64::NAN) - x).abs() < 1e-9;
    assert!(close(&s["weighted_mean_n_per_kn"], 1140.0 / 225.0), "{s}");
    assert!(close(&s["internal_std_error_n_per_kn"], 1.0 / 15.0));
    assert!(close(&s["between_run_sd_n_per_kn"], 0.1));
    assert_eq!(s["n_runs"], 3);
    assert!(
        close(&s["repeatability_target_n_per_kn"], 0.06),
        "C3 target"
    );
    assert_eq!(s["meets_repeatability_target"], false);

    // Filters: pressure, dates, method.
    let (_, only) = app
        .get_json("/api/v1/tyres/SUM-1/history?pressure_min_kpa=880")
        .await;
    assert_eq!(only["total"], 1);
    let (_, dated) = app
        .get_json("/api/v1/tyres/SUM-1/history?from=2026-03-02&to=2026-03-02")
        .await;
    assert_eq!(
        dated["total"], 1,
        "a bare date as `to` includes that whole day: {dated}"
    );
    let (_, none) = app
        .get_json("/api/v1/tyres/SUM-1/history?model=pendulum")
        .await;
    assert_eq!(none["total"], 0);
    let (_, paged) = app.get_json("/api/v1/tyres/SUM-1/history?limit=2").await;
    assert_eq!(paged["entries"].as_array().map(Vec::len), Some(2));
    assert_eq!(paged["next_offset"], 2);
    assert_eq!(
        paged["summaries"], history["summaries"],
        "the summary covers every page"
    );
    let (status, problem) = app
        .get_json("/api/v1/tyres/SUM-1/history?from=last-week")
        .await;
    assert_eq!(status, 422);
    assert_eq!(problem["errors"][0]["field"], "from");
    let (status, _) = app.get_json("/api/v1/tyres/NOPE/history").await;
    assert_eq!(status, 404);

    let (status, problem) = app
        .post_json(
            "/api/v1/results",
            &json!({"tyre_id": "SUM-1", "method": "drum_coastdown", "cr": 5.3, "cr_std_error": 0.0,
            "source_system": ""}),
        )
        .await;
    assert_eq!(status, 422);
    let fields: Vec<_> = problem["errors"]
        .as_array()
        .into_iter()
        .flatten()
        .map(|e| e["field"].clone())
        .collect();
    assert_eq!(
        fields,
        [json!("cr"), json!("cr_std_error"), json!("source_system")],
        "{problem}"
    );
}

#[tokio::test]
async fn history_exports_as_csv_with_units_and_parses_back() {
    let app = SERVER.app().await;
    tyre(&app, "CSV-1", "C3").await;
    external(&app, "CSV-1", 5.0, 0.1, "2026-03-01T09:00:00Z", 850.0).await;
    external(&app, "CSV-1", 5.2, 0.2, "2026-03-02T09:00:00Z", 850.0).await;
    let response = app
        .client
        .get(app.url("/api/v1/tyres/CSV-1/history?format=csv"))
        .send()
        .await
        .expect("csv");
    assert!(
        response.headers()["content-type"]
            .to_str()
            .unwrap_or_default()
            .starts_with("text/csv")
    );
    let text = response.text().await.expect("text");
    let mut reader = csv::Reader::from_reader(text.as_bytes());
    let headers = reader.headers().expect("header").clone();
    assert!(headers.iter().any(|h| h == "cr_steady [N/kN]"));
    assert!(headers.iter().any(|h| h == "pressure [kPa]"));
    let column = |name: &str| headers.iter().position(|h| h == name).unwrap_or(usize::MAX);
    let rows: Vec<csv::StringRecord> = reader.records().collect::<Result<_, _>>().expect("rows");
    assert_eq!(rows.len(), 2);
    let value: f64 = rows[0][column("cr_steady [N/kN]")]
        .parse()
        .unwrap_or(f64::NAN);
    assert!((value - 5.2).abs() < 1e-9);
    assert_eq!(&rows[1][column("external")], "true");
    let via_accept = app
        .client
        .get(app.url("/api/v1/tyres/CSV-1/history"))
        .header("accept", "text/csv")
        .send()
        .await
        .expect("csv")
        .text()
        .await
        .expect("text");
    assert_eq!(via_accept, text);
}

#[tokio::test]
async fn refitting_the_same_run_is_listed_but_counted_once() {
    let app = SERVER.app().await;
    app.seed_register_as("refit-").await;
    let sim = simulate(&PendulumSimConfig::reference(21)).expect("sim");
    let (status, _, body) = app
        .upload_csv(
            "kind=pendulum&tyre_id=refit-T1&rig_id=refit-P1&contact_patch_m=0.22&load_n=39227&pressure_kpa=850",
            rrlab::sim::to_csv("t_s", "angle_rad", &sim.t_s, &sim.angle_rad),
        )
        .await;
    assert_eq!(status, 201);
    let trace_id = body["trace"]["trace_id"].as_i64().unwrap_or_default();
    let (status, _) = app
        .post_json(
            "/api/v1/fits",
            &json!({"trace_ids": [trace_id], "options": {"noise_sigma_rad": 2e-5}}),
        )
        .await;
    assert_eq!(status, 201);
    external(&app, "refit-T1", 6.1, 0.05, "2026-01-01", 850.0).await;
    let (_, history) = app.get_json("/api/v1/tyres/refit-T1/history").await;
    assert_eq!(history["total"], 3, "two fits and one external result");
    let fits = summary(&history, "pendulum", false);
    assert_eq!(
        fits["n_runs"], 1,
        "the same run fitted twice counts once: {history}"
    );
    assert_eq!(fits["coefficient"], "cr1");
    assert!((fits["weighted_mean_n_per_kn"].as_f64().unwrap_or(0.0) - 5.0).abs() < 0.05);
    let ext = summary(&history, "drum_coastdown", true);
    assert_eq!(
        ext["n_runs"], 1,
        "external results are never pooled with fits"
    );
    let entry = &history["entries"][0];
    assert_eq!(entry["source"], "fit");
    assert_eq!(entry["steady"]["name"], "cr1");
    assert_eq!(entry["transient"]["name"], "cr2");
    assert_eq!(entry["load_n"], 39227.0);
    let (_, loaded) = app
        .get_json("/api/v1/tyres/refit-T1/history?load_min_n=39000&load_max_n=40000")
        .await;
    assert_eq!(
        loaded["total"], 2,
        "the two fits carry 39227 N; the external result 33354 N"
    );
    let (_, heavy) = app
        .get_json("/api/v1/tyres/refit-T1/history?load_min_n=40000")
        .await;
    assert_eq!(heavy["total"], 0);
}

#[tokio::test]
async fn comparison_gives_verdicts_for_different_and_equal_tyres() {
    let app = SERVER.app().await;
    for id in ["A", "B", "C"] {
        tyre(&app, id, "C3").await;
    }
    for (day, (a, b, c)) in [(5.00, 5.40, 5.01), (5.02, 5.41, 4.99), (4.98, 5.39, 5.00)]
        .iter()
        .enumerate()
    {
        let at = format!("2026-02-0{}", day + 1);
        external(&app, "A", *a, 0.02, &at, 850.0).await;
        external(&app, "B", *b, 0.02, &at, 850.0).await;
        external(&app, "C", *c, 0.02, &at, 850.0).await;
    }
    let (status, comparison) = app.get_json("/api/v1/compare?tyre_ids=A,B,C").await;
    assert_eq!(status, 200, "{comparison}");
    let pair = |a: &str, b: &str| {
        comparison["pairs"]
            .as_array()
            .and_then(|p| p.iter().find(|v| v["a"] == a && v["b"] == b))
            .cloned()
            .unwrap_or_default()
    };
    let ab = pair("A", "B");
    assert_eq!(ab["difference"]["significant"], true);
    assert!(
        (ab["difference"]["difference_n_per_kn"]
            .as_f64()
            .unwrap_or(0.0)
            + 0.40)
            .abs()
            < 1e-9
    );
    assert!(
        ab["verdict"]
            .as_str()
            .unwrap_or_default()
            .starts_with("A is lower than B by 0.40"),
        "{ab}"
    );
    let ac = pair("A", "C");
    assert_eq!(ac["difference"]["significant"], false);
    assert!(
        ac["verdict"]
            .as_str()
            .unwrap_or_default()
            .contains("no significant difference at 95 %"),
        "{ac}"
    );
    let (status, problem) = app.get_json("/api/v1/compare?tyre_ids=A").await;
    assert_eq!(status, 422);
    assert_eq!(problem["errors"][0]["field"], "tyre_ids");
}

#[tokio::test]
async fn the_same_file_uploaded_again_counts_once_and_rigs_are_never_pooled_silently() {
    let app = SERVER.app().await;
    let seed = app.seed_register_as("dup-").await;
    // A second pendulum rig with the same values: another machine in the hall.
    let (status, body) = app
        .post_json(
            "/api/v1/rigs",
            &json!({"rig_id": "dup-P2", "kind": "pendulum", "mass_kg": 8000.0, "cg_offset_m": 0.25,
                    "inertia_cm_kg_m2": 800.0, "rolling_radius_m": 0.52, "test_tyres": 2}),
        )
        .await;
    assert_eq!(status, 201, "{body}");
    let csv = |seed: u64| {
        let sim = simulate(&PendulumSimConfig::reference(seed)).expect("sim");
        rrlab::sim::to_csv("t_s", "angle_rad", &sim.t_s, &sim.angle_rad)
    };
    let query = |rig: &str| {
        format!(
            "kind=pendulum&tyre_id={}&rig_id={rig}&contact_patch_m=0.22&load_n=39227&pressure_kpa=850",
            seed.tyre
        )
    };
    // One file uploaded three times (a pipeline retrying without a key), one other run on
    // the second rig.
    let same = csv(31);
    for _ in 0..3 {
        let (status, _, body) = app.upload_csv(&query(&seed.pendulum), same.clone()).await;
        assert_eq!(status, 201, "{body}");
    }
    let (status, _, body) = app.upload_csv(&query("dup-P2"), csv(32)).await;
    assert_eq!(status, 201, "{body}");

    let (_, history) = app
        .get_json(&format!("/api/v1/tyres/{}/history", seed.tyre))
        .await;
    assert_eq!(history["total"], 4, "every upload is listed: {history}");
    let entries = history["entries"].as_array().cloned().unwrap_or_default();
    let originals: Vec<&Value> = entries
        .iter()
        .filter(|e| e["rig_id"] == seed.pendulum.as_str())
        .collect();
    assert_eq!(originals.len(), 3);
    let first_fit = originals
        .iter()
        .filter_map(|e| e["fit_id"].as_i64())
        .min()
        .unwrap_or_default();
    let marked: Vec<i64> = originals
        .iter()
        .filter_map(|e| e["duplicate_of_fit_id"].as_i64())
        .collect();
    assert_eq!(
        marked,
        vec![first_fit, first_fit],
        "the two repeats name the first upload's fit: {history}"
    );
    let pendulum = summary(&history, "pendulum", false);
    assert_eq!(pendulum["n_runs"], 2, "one content per rig: {pendulum}");
    assert_eq!(pendulum["duplicates_excluded"], 2);
    assert_eq!(pendulum["rig_ids"], json!([seed.pendulum, "dup-P2"]));
    let notes = pendulum["notes"].to_string();
    assert!(notes.contains("pools fits from 2 rigs"), "{notes}");
    assert!(notes.contains("counted once"), "{notes}");
    assert!(notes.contains("needed to judge repeatability"), "{notes}");
    assert!(pendulum["meets_repeatability_target"].is_null());

    let (status, one_rig) = app
        .get_json(&format!(
            "/api/v1/tyres/{}/history?rig_id=dup-P2",
            seed.tyre
        ))
        .await;
    assert_eq!(status, 200, "{one_rig}");
    assert_eq!(one_rig["total"], 1);
    let pendulum = summary(&one_rig, "pendulum", false);
    assert_eq!(pendulum["n_runs"], 1);
    assert_eq!(pendulum["rig_ids"], json!(["dup-P2"]));
    assert!(!pendulum["notes"].to_string().contains("rigs"));

    let (status, problem) = app
        .get_json(&format!(
            "/api/v1/tyres/{}/history?rig_id=dup-P9",
            seed.tyre
        ))
        .await;
    assert_eq!(status, 422, "{problem}");
    assert_eq!(problem["errors"][0]["field"], "rig_id", "{problem}");

    let csv_text = app
        .client
        .get(app.url(&format!("/api/v1/tyres/{}/history?format=csv", seed.tyre)))
        .send()
        .await
        .expect("csv")
        .text()
        .await
        .expect("text");
    let header = csv_text.lines().next().unwrap_or_default();
    assert!(
        header.ends_with("rig_id,duplicate_of_fit_id,cr_steady_uc [1]"),
        "{header}"
    );
    assert_eq!(
        csv_text
            .lines()
            // duplicate_of_fit_id, then an empty combined uncertainty (no budget).
            .filter(|l| l.ends_with(&format!(",{first_fit},")))
            .count(),
        2,
        "{csv_text}"
    );
}

/// Text a pipeline posted cannot run as a spreadsheet formula when the history is opened in
/// Excel or LibreOffice; the numbers stay numbers.
#[tokio::test]
async fn history_csv_neutralises_formula_cells() {
    let app = SERVER.app().await;
    tyre(&app, "CSV-INJ", "C1").await;
    let payloads = [
        "=HYPERLINK(\"http://evil.example\",\"x\")",
        "+cmd|' /C calc'!A0",
        "-2+3",
        "@SUM(A1:A9)",
    ];
    for (i, system) in payloads.iter().enumerate() {
        let (status, body) = app
            .post_json(
                "/api/v1/results",
                &json!({"tyre_id": "CSV-INJ", "method": "other", "cr": 0.005 + i as f64 * 1e-4,
                        "cr_std_error": 0.0001, "source_system": system,
                        "measured_at": format!("2026-03-0{}T09:00:00Z", i + 1)}),
            )
            .await;
        assert_eq!(status, 201, "{body}");
    }
    let text = app
        .client
        .get(app.url("/api/v1/tyres/CSV-INJ/history?format=csv"))
        .send()
        .await
        .expect("csv")
        .text()
        .await
        .expect("text");
    let mut reader = csv::Reader::from_reader(text.as_bytes());
    let headers = reader.headers().expect("header").clone();
    let column = |name: &str| headers.iter().position(|h| h == name).expect(name);
    let (system, cr) = (column("source_system"), column("cr_steady [1]"));
    let rows: Vec<csv::StringRecord> = reader.records().collect::<Result<_, _>>().expect("rows");
    assert_eq!(rows.len(), payloads.len());
    for row in &rows {
        let cell = &row[system];
        assert!(cell.starts_with('\''), "{cell:?} would run as a formula");
        assert!(payloads.contains(&&cell[1..]), "the text is kept: {cell:?}");
        let value: f64 = row[cr].parse().expect("the coefficient stays a number");
        assert!(value > 0.004);
    }
}

/// Deleting a trace takes its fits out of the history and the summaries; the fit stays
/// readable by id, marked, and its trace figure is a 404, not an empty 200.
#[tokio::test]
async fn a_deleted_trace_takes_its_fits_out_of_the_history() {
    let app = SERVER.app().await;
    let seed = app.seed_register_as("del-").await;
    let mut fits = Vec::new();
    let mut traces = Vec::new();
    for s in [41u64, 42] {
        let sim = simulate(&PendulumSimConfig::reference(s)).expect("sim");
        let (status, _, body) = app
            .upload_csv(
                &format!(
                    "kind=pendulum&tyre_id={}&rig_id={}&contact_patch_m=0.22",
                    seed.tyre, seed.pendulum
                ),
                rrlab::sim::to_csv("t_s", "angle_rad", &sim.t_s, &sim.angle_rad),
            )
            .await;
        assert_eq!(status, 201, "{body}");
        traces.push(body["trace"]["trace_id"].as_i64().unwrap_or_default());
        fits.push(body["fit"]["fit_id"].as_i64().unwrap_or_default());
    }
    let history_path = format!("/api/v1/tyres/{}/history", seed.tyre);
    let (_, before) = app.get_json(&history_path).await;
    assert_eq!(summary(&before, "pendulum", false)["n_runs"], 2, "{before}");
    let status = app
        .client
        .delete(app.url(&format!("/api/v1/traces/{}", traces[0])))
        .send()
        .await
        .expect("delete")
        .status();
    assert_eq!(status.as_u16(), 204);
    let (_, after) = app.get_json(&history_path).await;
    assert_eq!(after["total"], 1, "{after}");
    assert_eq!(after["entries"][0]["fit_id"], fits[1]);
    assert_eq!(summary(&after, "pendulum", false)["n_runs"], 1, "{after}");
    let (status, fit) = app.get_json(&format!("/api/v1/fits/{}", fits[0])).await;
    assert_eq!(status, 200, "the fit stays readable: {fit}");
    assert_eq!(fit["deleted_trace_ids"], json!([traces[0]]));
    let figure = app
        .client
        .get(app.url(&format!("/api/v1/fits/{}/plots/trace.svg", fits[0])))
        .send()
        .await
        .expect("figure");
    assert_eq!(figure.status().as_u16(), 404);
    assert!(
        figure
            .headers()
            .get("content-type")
            .and_then(|v| v.to_str().ok())
            .unwrap_or_default()
            .starts_with("application/problem+json")
    );
}

/// Asserts that two histories have the same summaries: the same runs, rigs and repeats, and
/// means and errors equal to 1e-9 (sums kept and sums read may add in another order).
fn same_summaries(kept: &Value, read: &Value, label: &str) {
    assert_eq!(kept["total"], read["total"], "{label}: total");
    let (a, b) = (
        kept["summaries"].as_array().expect("summaries"),
        read["summaries"].as_array().expect("summaries"),
    );
    assert_eq!(a.len(), b.len(), "{label}: {kept} vs {read}");
    for (a, b) in a.iter().zip(b) {
        for key in [
            "method",
            "external",
            "coefficient",
            "n_runs",
            "rig_ids",
            "duplicates_excluded",
        ] {
            assert_eq!(a[key], b[key], "{label}: {key}: {a} vs {b}");
        }
        for key in ["weighted_mean_n_per_kn", "internal_std_error_n_per_kn"] {
            match (a[key].as_f64(), b[key].as_f64()) {
                (Some(x), Some(y)) => assert!(
                    (x - y).abs() <= 1e-9 * y.abs().max(1.0),
                    "{label}: {key}: {x} vs {y}"
                ),
                (x, y) => assert_eq!(x, y, "{label}: {key}"),
            }
        }
    }
}

/// The summary the server keeps up to date (an unfiltered history) agrees with the one
/// computed from the fits (the same history filtered from 1970, which reads every fit), and so
/// does the entry count, through a seeded random sequence of uploads on two rigs (some of the
/// same file again), re-fits, deletions of fits and of traces, and external results.
#[tokio::test]
async fn the_maintained_summary_agrees_with_the_one_read_from_the_fits() {
    use rand::{Rng, SeedableRng};
    let app = SERVER.app().await;
    let seed = app.seed_register_as("mnt-").await;
    let (status, body) = app
        .post_json(
            "/api/v1/rigs",
            &json!({"rig_id": "mnt-P2", "kind": "pendulum", "mass_kg": 8000.0, "cg_offset_m": 0.25,
                    "inertia_cm_kg_m2": 800.0, "rolling_radius_m": 0.52, "test_tyres": 2}),
        )
        .await;
    assert_eq!(status, 201, "{body}");
    let files: Vec<String> = (0..4)
        .map(|k| {
            let sim = simulate(&PendulumSimConfig::reference(40 + k)).expect("sim");
            rrlab::sim::to_csv("t_s", "angle_rad", &sim.t_s, &sim.angle_rad)
        })
        .collect();
    let mut rng = rand::rngs::StdRng::seed_from_u64(7);
    let (mut traces, mut fits) = (Vec::<i64>::new(), Vec::<i64>::new());
    let compare = |label: String| {
        let app = &app;
        let tyre = seed.tyre.clone();
        async move {
            for filter in ["", "&rig_id=mnt-P2", "&model=pendulum"] {
                let (_, kept) = app
                    .get_json(&format!("/api/v1/tyres/{tyre}/history?limit=1{filter}"))
                    .await;
                let (_, read) = app
                    .get_json(&format!(
                        "/api/v1/tyres/{tyre}/history?limit=1&from=1970-01-01{filter}"
                    ))
                    .await;
                assert_eq!(kept["total"], read["total"], "{label} {filter}: total");
                same_summaries(&kept, &read, &format!("{label} {filter}"));
            }
        }
    };
    for step in 0..24 {
        let action = if traces.is_empty() {
            0
        } else {
            rng.random_range(0..6)
        };
        let label = format!("step {step}, action {action}");
        match action {
            // An upload (its default fit with it), on either rig, of one of four files.
            0 | 1 => {
                let rig = if rng.random_bool(0.5) {
                    "mnt-P1"
                } else {
                    "mnt-P2"
                };
                let file = &files[rng.random_range(0..files.len())];
                let (status, _, body) = app
                    .upload_csv(
                        &format!(
                            "kind=pendulum&tyre_id={}&rig_id={rig}&contact_patch_m=0.22",
                            seed.tyre
                        ),
                        file.clone(),
                    )
                    .await;
                assert_eq!(status, 201, "{body}");
                traces.push(body["trace"]["trace_id"].as_i64().expect("id"));
                if let Some(fit) = body["fit"]["fit_id"].as_i64() {
                    fits.push(fit);
                }
            }
            // A re-fit with other options: a newer fit of the same run set.
            2 => {
                let trace = traces[rng.random_range(0..traces.len())];
                let sigma = 1e-5 * f64::from(rng.random_range(1..50_u32));
                let (status, body) = app
                    .post_json(
                        "/api/v1/fits",
                        &json!({"trace_ids": [trace], "options": {"noise_sigma_rad": sigma}}),
                    )
                    .await;
                if status == 201 {
                    fits.push(body["fit_id"].as_i64().expect("id"));
                }
            }
            // A fit deleted.
            3 if !fits.is_empty() => {
                let fit = fits.swap_remove(rng.random_range(0..fits.len()));
                let status = app
                    .client
                    .delete(app.url(&format!("/api/v1/fits/{fit}")))
                    .send()
                    .await
                    .expect("delete")
                    .status();
                assert!(status.is_success() || status == 404, "{status}");
            }
            // A trace deleted (its fits leave the history).
            4 => {
                let trace = traces.swap_remove(rng.random_range(0..traces.len()));
                let status = app
                    .client
                    .delete(app.url(&format!("/api/v1/traces/{trace}")))
                    .send()
                    .await
                    .expect("delete")
                    .status();
                assert!(status.is_success(), "{status}");
            }
            // An external result.
            _ => {
                let cr = 4.0 + rng.random::<f64>();
                external(
                    &app,
                    &seed.tyre,
                    cr,
                    0.05 + 0.1 * rng.random::<f64>(),
                    "2026-02-01",
                    850.0,
                )
                .await;
            }
        }
        compare(label).await;
    }
}

/// A summary rebuilt from what is stored (`rrlab::db::summary::rebuild`, the statements that
/// filled it when the schema was added) equals the one kept up to date through uploads on two
/// rigs, a repeat, a re-fit and deletions.
#[tokio::test]
async fn a_rebuilt_summary_equals_the_one_kept_up_to_date() {
    let app = TestApp::spawn().await;
    let seed = app.seed_register_as("rb-").await;
    let (status, _) = app
        .post_json(
            "/api/v1/rigs",
            &json!({"rig_id": "rb-P2", "kind": "pendulum", "mass_kg": 8000.0, "cg_offset_m": 0.25,
                    "inertia_cm_kg_m2": 800.0, "rolling_radius_m": 0.52, "test_tyres": 2}),
        )
        .await;
    assert_eq!(status, 201);
    let mut traces = Vec::new();
    for (k, rig) in [(60, "rb-P1"), (61, "rb-P2"), (60, "rb-P2"), (62, "rb-P1")] {
        let sim = simulate(&PendulumSimConfig::reference(k)).expect("sim");
        let (status, _, body) = app
            .upload_csv(
                &format!(
                    "kind=pendulum&tyre_id={}&rig_id={rig}&contact_patch_m=0.22",
                    seed.tyre
                ),
                rrlab::sim::to_csv("t_s", "angle_rad", &sim.t_s, &sim.angle_rad),
            )
            .await;
        assert_eq!(status, 201, "{body}");
        traces.push(body["trace"]["trace_id"].as_i64().expect("id"));
    }
    let (status, refit) = app
        .post_json(
            "/api/v1/fits",
            &json!({"trace_ids": [traces[1]], "options": {"noise_sigma_rad": 3e-5}}),
        )
        .await;
    assert_eq!(status, 201, "{refit}");
    let status = app
        .client
        .delete(app.url(&format!("/api/v1/traces/{}", traces[3])))
        .send()
        .await
        .expect("delete")
        .status();
    assert!(status.is_success());
    external(&app, &seed.tyre, 5.1, 0.08, "2026-02-01", 850.0).await;
    let paths: Vec<String> = ["", "&rig_id=rb-P2", "&model=pendulum"]
        .iter()
        .map(|filter| format!("/api/v1/tyres/{}/history?limit=1{filter}", seed.tyre))
        .collect();
    let mut kept = Vec::new();
    for path in &paths {
        kept.push(app.get_json(path).await.1);
    }
    let db = match app.records().await {
        crate::harness::Records::Sqlite(pool) => rrlab::db::Db::Sqlite(pool),
        crate::harness::Records::Postgres(pool) => rrlab::db::Db::Postgres(pool),
    };
    rrlab::db::summary::rebuild(&db).await.expect("rebuilt");
    for (path, kept) in paths.iter().zip(&kept) {
        let rebuilt = app.get_json(path).await.1;
        same_summaries(&rebuilt, kept, path);
        assert!(
            !rebuilt["summaries"]
                .as_array()
                .expect("summaries")
                .is_empty(),
            "{path}: something to compare"
        );
    }
}
