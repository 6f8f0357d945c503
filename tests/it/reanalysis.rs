//! Versioned re-analysis through HTTP: a thousand stored runs fitted again as new fits, the
//! old fits untouched, the report of old against new checked fit by fit against the fits
//! themselves, the history choosing the version by its filter, and a fit whose stored
//! options this version refuses reported, not dropped.

use std::collections::HashMap;
use std::time::Duration;

use futures::StreamExt;
use serde_json::{Value, json};

use crate::harness::{TestApp, wait_until};

/// Runs in the big re-analysis.
const RUNS: usize = 1000;

/// One pendulum release of the reference simulator, 60 s at 20 Hz: simulated once, since
/// the simulator is slow in a debug build.
fn release() -> &'static (Vec<f64>, Vec<f64>) {
    static RELEASE: std::sync::OnceLock<(Vec<f64>, Vec<f64>)> = std::sync::OnceLock::new();
    RELEASE.get_or_init(|| {
        let sim = rrlab::sim::pendulum::simulate(&rrlab::sim::pendulum::PendulumSimConfig {
            sample_rate_hz: 20.0,
            max_duration_s: 60.0,
            encoder_bits: None,
            noise_sigma_rad: 0.0,
            ..rrlab::sim::pendulum::PendulumSimConfig::reference(1)
        })
        .expect("sim");
        (sim.t_s, sim.angle_rad)
    })
}

/// The release with white noise of 2e-5 rad of its own (seeded): each seed is its own run,
/// with its own bytes.
fn pendulum_csv(seed: u64) -> String {
    use rand::SeedableRng;
    use rand_distr::Distribution;
    let (t, angle) = release();
    let mut rng = rand::rngs::StdRng::seed_from_u64(seed);
    let noise = rand_distr::Normal::new(0.0, 2e-5).expect("normal");
    let noisy: Vec<f64> = angle.iter().map(|a| a + noise.sample(&mut rng)).collect();
    rrlab::sim::to_csv("t_s", "angle_rad", t, &noisy)
}

/// Every fit of a tyre as listed (headline values), by id.
async fn listed_fits(app: &TestApp, tyre: &str) -> HashMap<i64, Value> {
    let mut fits = HashMap::new();
    let mut after = String::new();
    loop {
        let (status, page) = app
            .get_json(&format!("/api/v1/fits?tyre_id={tyre}&limit=500{after}"))
            .await;
        assert_eq!(status, 200, "{page}");
        for item in page["items"].as_array().expect("items") {
            fits.insert(item["fit_id"].as_i64().expect("id"), item.clone());
        }
        match page["next_after"].as_i64() {
            Some(next) => after = format!("&after={next}"),
            None => return fits,
        }
    }
}

/// Polls a re-analysis until its job has ended, and returns it.
async fn until_ended(app: &TestApp, path: &str) -> Value {
    wait_until(
        "the re-analysis to end",
        Duration::from_secs(900),
        || async {
            let (status, body) = app.get_json(path).await;
            (status == 200 && matches!(body["state"].as_str(), Some("done" | "failed")))
                .then_some(body)
        },
    )
    .await
}

/// The fit ids of a tyre's history entries, every page.
async fn entries_of(app: &TestApp, tyre: &str) -> Vec<i64> {
    let mut ids = Vec::new();
    let mut offset = 0;
    loop {
        let (status, page) = app
            .get_json(&format!(
                "/api/v1/tyres/{tyre}/history?limit=500&offset={offset}"
            ))
            .await;
        assert_eq!(status, 200, "{page}");
        ids.extend(
            page["entries"]
                .as_array()
                .expect("entries")
                .iter()
                .filter_map(|e| e["fit_id"].as_i64()),
        );
        match page["next_offset"].as_u64() {
            Some(next) => offset = next,
            None => return ids,
        }
    }
}

/// Every item of a re-analysis, page by page.
async fn all_items(app: &TestApp, path: &str) -> Vec<Value> {
    let mut items = Vec::new();
    let mut offset = 0;
    loop {
        let (status, page) = app
            .get_json(&format!("{path}?limit=500&offset={offset}"))
            .await;
        assert_eq!(status, 200, "{page}");
        items.extend(page["items"].as_array().expect("items").iter().cloned());
        match page["next_offset"].as_u64() {
            Some(next) => offset = next,
            None => return items,
        }
    }
}

#[tokio::test]
async fn a_thousand_runs_are_reanalysed_beside_their_old_fits_and_the_report_is_right() {
    let app = TestApp::spawn().await;
    let seed = app.seed_register().await;
    let query = format!("{}&contact_patch_m=0.22", seed.pendulum_query());
    let uploads: Vec<Value> = futures::stream::iter(0..RUNS as u64)
        .map(|i| {
            let (app, query) = (&app, &query);
            async move {
                let (status, _, body) = app.upload_csv(query, pendulum_csv(9000 + i)).await;
                assert_eq!(status, 201, "{body}");
                body
            }
        })
        .buffer_unordered(4)
        .collect()
        .await;
    let mut old_ids: Vec<i64> = uploads
        .iter()
        .map(|u| u["fit"]["fit_id"].as_i64().expect("the upload's fit"))
        .collect();
    old_ids.sort_unstable();

    let original = listed_fits(&app, &seed.tyre).await;
    assert_eq!(original.len(), RUNS);

    // As an earlier server would have left them: another version, which answered a little
    // differently (1 % higher, and 0.3 SE higher on every tenth) and warned of something
    // this one does not. Written behind the server's back, since no request can make a fit
    // of another version.
    let records = app.records().await;
    records
        .execute(
            "update fit set model_version = 'pendulum-energy/0',
                 cr_steady = case when fit_id % 10 = 0 then cr_steady + 0.3 * cr_steady_se
                                  else cr_steady * 1.01 end,
                 warnings = '[{\"code\":\"angle_clipped\",\"message\":\"clipped at the old limit\"}]'",
        )
        .await;
    // One old fit whose options this version no longer has: it is reported, not dropped.
    let odd = old_ids[RUNS / 2];
    records
        .execute_built(format!(
            "update fit_detail set options = '{{\"old_knob\": 1}}' where fit_id = {odd}"
        ))
        .await;
    // The kept history summary is rebuilt after records are written behind the server's back,
    // as after a bulk load.
    let db = match app.records().await {
        crate::harness::Records::Sqlite(pool) => rrlab::db::Db::Sqlite(pool),
        crate::harness::Records::Postgres(pool) => rrlab::db::Db::Postgres(pool),
    };
    rrlab::db::summary::rebuild(&db).await.expect("rebuilt");
    let before = listed_fits(&app, &seed.tyre).await;
    let sampled: Vec<i64> = old_ids.iter().step_by(97).copied().collect();
    let mut before_whole = HashMap::new();
    for id in &sampled {
        let (status, fit) = app.get_json(&format!("/api/v1/fits/{id}")).await;
        assert_eq!(status, 200);
        before_whole.insert(*id, fit);
    }

    let (queued, location) = app
        .post_accepted("/api/v1/reanalyses", &json!({"tyre_id": seed.tyre}))
        .await;
    assert_eq!(queued["total"], RUNS);
    assert_eq!(location, format!("/api/v1/reanalyses/{}", queued["job_id"]));

    let done = until_ended(&app, &location).await;
    assert_eq!(done["state"], "done", "{done}");
    let totals = &done["totals"];
    assert_eq!(totals["selected"], RUNS);
    assert_eq!(totals["done"], RUNS);
    assert_eq!(totals["refitted"], RUNS - 1, "{totals}");
    assert_eq!(totals["refused"], 1, "{totals}");
    assert_eq!(
        totals["versions"],
        json!([{"from": "pendulum-energy/0", "to": rrlab::estimate::pendulum::MODEL_VERSION, "fits": RUNS - 1}])
    );
    assert_eq!(totals["warnings_vanished"]["angle_clipped"], RUNS - 1);

    // Item by item, against the fits themselves.
    let items = all_items(&app, &location).await;
    assert_eq!(items.len(), RUNS);
    let after = listed_fits(&app, &seed.tyre).await;
    assert_eq!(
        after.len(),
        2 * RUNS - 1,
        "one new fit per run but the refused one"
    );
    let (mut beyond_1, mut beyond_3, mut sum_d) = (0, 0, 0.0);
    for (position, item) in items.iter().enumerate() {
        assert_eq!(item["position"], position);
        let source = item["source_fit_id"].as_i64().expect("source");
        assert_eq!(source, old_ids[position], "oldest first");
        if source == odd {
            assert!(item["fit_id"].is_null(), "{item}");
            let problem = item["problem"].to_string();
            assert!(problem.contains("options.old_knob"), "{problem}");
            continue;
        }
        let new_id = item["fit_id"].as_i64().unwrap_or_else(|| panic!("{item}"));
        let new = &after[&new_id];
        assert_eq!(new["trace_ids"], before[&source]["trace_ids"]);
        assert_eq!(
            new["model_version"],
            rrlab::estimate::pendulum::MODEL_VERSION
        );
        assert_eq!(
            item["new_version"],
            rrlab::estimate::pendulum::MODEL_VERSION
        );
        assert_eq!(item["old_version"], "pendulum-energy/0");
        assert_eq!(item["steady"]["name"], before[&source]["steady_name"]);
        // Old as the earlier version left it; new as this version answers, which on the same
        // runs is the first answer again, bit for bit.
        let old_value = before[&source]["cr_steady"].as_f64().expect("old");
        let old_se = before[&source]["cr_steady_se"].as_f64().expect("old se");
        let first = original[&source]["cr_steady"].as_f64().expect("first");
        assert_eq!(item["steady"]["old"].as_f64(), Some(old_value));
        assert_eq!(item["steady"]["old_se"].as_f64(), Some(old_se));
        assert_eq!(item["steady"]["new"].as_f64(), Some(first), "{item}");
        assert_eq!(new["cr_steady"].as_f64(), Some(first));
        let d = first - old_value;
        assert!((item["steady"]["difference"].as_f64().expect("d") - d).abs() <= 1e-15);
        let z = item["steady"]["difference_in_se"].as_f64().expect("z");
        let expected = if source % 10 == 0 {
            -0.3
        } else {
            -0.01 * first / old_se
        };
        assert!((z - expected).abs() < 1e-6, "{z} vs {expected}: {item}");
        beyond_1 += usize::from(z.abs() > 1.0);
        beyond_3 += usize::from(z.abs() > 3.0);
        sum_d += d;
        assert_eq!(item["warnings_vanished"], json!(["angle_clipped"]));
        let mut new_codes: Vec<&str> = new["warning_codes"]
            .as_array()
            .expect("codes")
            .iter()
            .filter_map(Value::as_str)
            .collect();
        new_codes.sort_unstable();
        new_codes.dedup();
        assert_eq!(item["warnings_appeared"], json!(new_codes), "{item}");
    }
    assert_eq!(totals["steady"]["compared"], RUNS - 1);
    assert_eq!(totals["steady"]["beyond_1_se"], beyond_1);
    assert_eq!(totals["steady"]["beyond_3_se"], beyond_3);
    let mean = totals["steady"]["mean_difference"].as_f64().expect("mean");
    assert!((mean - sum_d / (RUNS - 1) as f64).abs() < 1e-12);

    // The old fits are as they were.
    for id in &old_ids {
        assert_eq!(after[id], before[id], "fit {id} changed");
    }
    for (id, whole) in &before_whole {
        let (status, fit) = app.get_json(&format!("/api/v1/fits/{id}")).await;
        assert_eq!(status, 200);
        assert_eq!(&fit, whole, "fit {id} changed");
    }

    // The history shows each run once, by its newest fit; the version filter shows the old.
    let (_, history) = app
        .get_json(&format!("/api/v1/tyres/{}/history?limit=500", seed.tyre))
        .await;
    assert_eq!(history["total"], RUNS, "one entry per run");
    let entries = history["entries"].as_array().expect("entries");
    let current = entries
        .iter()
        .filter(|e| e["model_version"] == rrlab::estimate::pendulum::MODEL_VERSION)
        .count();
    assert!(
        current >= entries.len() - 1,
        "newest fits shown: {current} of {}",
        entries.len()
    );
    let (_, old_history) = app
        .get_json(&format!(
            "/api/v1/tyres/{}/history?model_version=pendulum-energy/0&limit=5",
            seed.tyre
        ))
        .await;
    assert_eq!(old_history["total"], RUNS);
    let old_summary = &old_history["summaries"][0];
    let new_summary = &history["summaries"][0];
    assert_eq!(old_summary["n_runs"], RUNS);
    assert_eq!(new_summary["n_runs"], RUNS);
    assert!(
        old_summary["weighted_mean_n_per_kn"].as_f64()
            > new_summary["weighted_mean_n_per_kn"].as_f64(),
        "the old version's (1 % higher) values: {old_summary} vs {new_summary}"
    );

    // Deleting a re-analysis gives the run back its old fit.
    let undone = items[1]["fit_id"].as_i64().expect("a new fit");
    let response = app
        .client
        .delete(app.url(&format!("/api/v1/fits/{undone}")))
        .send()
        .await
        .expect("delete");
    assert_eq!(response.status(), 204);
    let (_, history) = app
        .get_json(&format!("/api/v1/tyres/{}/history?limit=500", seed.tyre))
        .await;
    assert_eq!(history["total"], RUNS, "still one entry per run");
    let source = items[1]["source_fit_id"].as_i64().expect("source");
    let back = entries_of(&app, &seed.tyre).await;
    assert!(back.contains(&source), "the old fit is shown again");
    assert!(!back.contains(&undone));

    // Asked again, the runs still on an old version are taken: the one whose re-analysis was
    // deleted and the one that was refused; the rest are left alone.
    let (status, again) = app
        .post_json("/api/v1/reanalyses", &json!({"tyre_id": seed.tyre}))
        .await;
    assert_eq!(status, 202, "{again}");
    let again = until_ended(&app, &format!("/api/v1/reanalyses/{}", again["job_id"])).await;
    let mut sources: Vec<i64> = again["items"]
        .as_array()
        .expect("items")
        .iter()
        .filter_map(|i| i["source_fit_id"].as_i64())
        .collect();
    sources.sort_unstable();
    let mut expected = vec![source, odd];
    expected.sort_unstable();
    assert_eq!(sources, expected, "{again}");
    assert_eq!(again["totals"]["refitted"], 1, "{again}");

    // The kept summary, rebuilt from what is stored, agrees with the one kept up to date.
    let path = format!("/api/v1/tyres/{}/history?limit=1", seed.tyre);
    let kept = app.get_json(&path).await.1;
    rrlab::db::summary::rebuild(&db).await.expect("rebuilt");
    let rebuilt = app.get_json(&path).await.1;
    assert_eq!(rebuilt["total"], RUNS);
    assert_eq!(rebuilt["total"], kept["total"]);
    // Sums kept step by step and sums made at once agree to rounding.
    let (a, b) = (&rebuilt["summaries"][0], &kept["summaries"][0]);
    assert_eq!(a["n_runs"], b["n_runs"]);
    for field in [
        "weighted_mean_n_per_kn",
        "between_run_sd_n_per_kn",
        "std_error_n_per_kn",
    ] {
        let (x, y) = (
            a[field].as_f64().expect(field),
            b[field].as_f64().expect(field),
        );
        assert!((x - y).abs() <= 1e-6 * y.abs(), "{field}: {x} vs {y}");
    }
    records.close().await;
    app.stop().await;
}

#[tokio::test]
async fn a_reanalysis_must_say_what_and_names_each_bad_field() {
    let app = TestApp::spawn().await;
    let seed = app.seed_register().await;
    let (status, problem) = app.post_json("/api/v1/reanalyses", &json!({})).await;
    assert_eq!(status, 422, "{problem}");
    assert_eq!(problem["errors"][0]["field"], "all", "{problem}");
    let (status, problem) = app
        .post_json(
            "/api/v1/reanalyses",
            &json!({"tyre_id": "nope", "rig_id": "nope", "from": "yesterday"}),
        )
        .await;
    assert_eq!(status, 422, "{problem}");
    let fields: Vec<&str> = problem["errors"]
        .as_array()
        .expect("errors")
        .iter()
        .filter_map(|e| e["field"].as_str())
        .collect();
    assert_eq!(fields, ["tyre_id", "rig_id", "from"], "{problem}");
    let (status, problem) = app
        .post_json("/api/v1/reanalyses", &json!({"all": true, "colour": "red"}))
        .await;
    assert_eq!(status, 422, "{problem}");
    // A tyre without fits: nothing to do.
    let (status, problem) = app
        .post_json(
            "/api/v1/reanalyses",
            &json!({"tyre_id": seed.tyre, "include_current": true}),
        )
        .await;
    assert_eq!(status, 422, "{problem}");
    // A job of fit requests is not a re-analysis.
    let (status, _, body) = app
        .upload_csv(&seed.pendulum_query(), pendulum_csv(1))
        .await;
    assert_eq!(status, 201, "{body}");
    let trace = body["trace"]["trace_id"].as_i64().expect("id");
    let (status, job) = app
        .post_json("/api/v1/jobs", &json!({"fits": [{"trace_ids": [trace]}]}))
        .await;
    assert_eq!(status, 202, "{job}");
    let (status, _) = app
        .get_json(&format!("/api/v1/reanalyses/{}", job["job_id"]))
        .await;
    assert_eq!(status, 404);
    let (status, _) = app.get_json("/api/v1/reanalyses/999999").await;
    assert_eq!(status, 404);
    // A bad page parameter is a problem document naming it, as on every list.
    let (status, problem) = app.get_json("/api/v1/reanalyses/1?offset=-1").await;
    assert_eq!(status, 422, "{problem}");
    assert!(problem.to_string().contains("offset"), "{problem}");
    app.stop().await;
}
