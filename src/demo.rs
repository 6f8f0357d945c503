//! `--demo`: fills an empty database with simulated tyres, rigs and runs, so a newcomer sees
//! real results at once. Everything goes through the real router (in-process, no network),
//! so the demo data is exactly what uploads through the API would produce — but for the
//! upload times, which the demo spreads afterwards (`spread_run_times`), since the API cannot
//! give a run a measurement time.

use axum::body::Body;
use axum::http::{Request, StatusCode};
use tower::ServiceExt;

use crate::estimate::pendulum::PendulumRig;
use crate::sim::pendulum::{PendulumSimConfig, simulate};
use crate::state::AppState;

/// A demo tyre: id, designation, maker, model, true steady and transient coefficients.
const TYRES: &[(&str, &str, &str, &str, f64, f64)] = &[
    (
        "DEMO-LH3-001",
        "315/80R22.5 156/150L",
        "Acme",
        "LongHaul 3",
        0.0050,
        0.0040,
    ),
    (
        "DEMO-LH3-002",
        "315/80R22.5 156/150L",
        "Acme",
        "LongHaul 3",
        0.0051,
        0.0035,
    ),
    (
        "DEMO-ECO-001",
        "315/70R22.5 154/150L",
        "Borealis",
        "EcoDrive",
        0.0042,
        -0.0010,
    ),
];

/// What the demo seeds through: the server's state and its router (the real routes,
/// in-process).
pub struct Target {
    /// The server's state.
    pub state: AppState,
    /// Its router.
    pub router: axum::Router,
}

impl std::ops::Deref for Target {
    type Target = AppState;

    fn deref(&self) -> &AppState {
        &self.state
    }
}

async fn call(state: &Target, mut request: Request<Body>) -> anyhow::Result<(StatusCode, String)> {
    // The demo acts as the server itself: an in-process principal, no token involved.
    request
        .extensions_mut()
        .insert(crate::auth::Principal::server("demo"));
    let response = state.router.clone().oneshot(request).await?;
    let status = response.status();
    let bytes = axum::body::to_bytes(response.into_body(), usize::MAX).await?;
    Ok((status, String::from_utf8_lossy(&bytes).into_owned()))
}

async fn post_json(state: &Target, path: &str, body: serde_json::Value) -> anyhow::Result<()> {
    let request = Request::post(path)
        .header("content-type", "application/json")
        .body(Body::from(body.to_string()))?;
    let (status, text) = call(state, request).await?;
    anyhow::ensure!(status.is_success(), "demo {path}: {status} {text}");
    Ok(())
}

/// Seeds the demo data unless the database already has tyres.
pub async fn seed(state: &Target) -> anyhow::Result<()> {
    let existing = crate::db::tyres::count(&state.db).await?;
    if existing > 0 {
        tracing::info!("demo: the database already has tyres; nothing seeded");
        return Ok(());
    }
    let rig = PendulumRig {
        mass_kg: 8000.0,
        cg_offset_m: 0.25,
        inertia_cm_kg_m2: 800.0,
        rolling_radius_m: 0.52,
        test_tyres: 2,
    };
    post_json(
        state,
        "/api/v1/rigs",
        serde_json::json!({"rig_id": "DEMO-PENDULUM", "name": "Demo pendulum (simulated)", "kind": "pendulum",
            "mass_kg": rig.mass_kg, "cg_offset_m": rig.cg_offset_m, "inertia_cm_kg_m2": rig.inertia_cm_kg_m2,
            "rolling_radius_m": rig.rolling_radius_m, "test_tyres": rig.test_tyres}),
    )
    .await?;
    for (index, &(tyre_id, designation, maker, model, cr1, cr2)) in TYRES.iter().enumerate() {
        post_json(
            state,
            "/api/v1/tyres",
            serde_json::json!({"tyre_id": tyre_id, "designation": designation, "class": "C3", "load_index": 156,
                "manufacturer": maker, "model": model}),
        )
        .await?;
        for run in 0..3u64 {
            let config = PendulumSimConfig {
                rig,
                cr1,
                cr2,
                release_angle_rad: 0.55 + 0.05 * run as f64,
                ..PendulumSimConfig::reference(100 * index as u64 + run)
            };
            let sim = tokio::task::spawn_blocking(move || simulate(&config)).await??;
            let csv = crate::sim::to_csv("t_s", "angle_rad", &sim.t_s, &sim.angle_rad);
            let path = format!(
                "/api/v1/traces?kind=pendulum&tyre_id={tyre_id}&rig_id=DEMO-PENDULUM&contact_patch_m=0.22&pressure_kpa=850&ambient_c={}&tyre_rolling_radius_m=0.52&operator=demo&notes=simulated%20run%20{}",
                23.0 + run as f64,
                run + 1
            );
            let request = Request::post(path)
                .header("content-type", "text/csv")
                .body(Body::from(csv))?;
            let (status, text) = call(state, request).await?;
            anyhow::ensure!(
                status == StatusCode::CREATED,
                "demo upload: {status} {text}"
            );
        }
    }
    seed_drum(state).await?;
    spread_run_times(state).await?;
    tracing::info!(
        tyres = TYRES.len(),
        "demo: seeded simulated tyres, a pendulum rig, a drum and their runs"
    );
    Ok(())
}

/// Minutes between two demo runs in their stored times.
const RUN_SPACING_MIN: f64 = 20.0;

/// Spreads the demo's runs over distinct times, [`RUN_SPACING_MIN`] apart in upload order and
/// ending now, so that a tyre's "over time" chart has a point per run rather than one stack.
///
/// A fit's measured time is its traces' latest upload time, and the API has no way to give a
/// trace a measurement time of its own: the demo therefore rewrites the upload times of the
/// rows it has just seeded (its traces, `operator = 'demo'`) and its fits' measured times,
/// directly in the database, after everything went through the router. Spreading them over
/// days or weeks would need a measurement time on the upload (see the report on this branch);
/// until then the runs look like one bench session, which upload times can honestly be.
async fn spread_run_times(state: &Target) -> anyhow::Result<()> {
    let ids = crate::db::traces::ids_by_operator(&state.db, "demo").await?;
    let now = crate::timestamp::Timestamp::now().unix_seconds();
    let mut times = Vec::with_capacity(ids.len());
    for (k, &id) in ids.iter().enumerate() {
        let back_s = (ids.len() - 1 - k) as f64 * RUN_SPACING_MIN * 60.0;
        let at = crate::timestamp::Timestamp::from_unix_seconds(now - back_s)
            .ok_or_else(|| anyhow::anyhow!("demo: no time {back_s} s before now"))?;
        times.push((id, at));
    }
    crate::db::traces::set_upload_times(&state.db, &times).await?;
    Ok(())
}

/// The first demo tyre also goes on a 2 m drum: the four-run design, fitted jointly,
/// and its skim run stored as the drum's parasitic calibration.
async fn seed_drum(state: &Target) -> anyhow::Result<()> {
    post_json(
        state,
        "/api/v1/rigs",
        serde_json::json!({"rig_id": "DEMO-DRUM", "name": "Demo 2 m drum (simulated)", "kind": "drum",
            "drum_radius_m": 1.0, "drum_inertia_kg_m2": 1000.0}),
    )
    .await?;
    let set = tokio::task::spawn_blocking(|| crate::sim::drum_reference_set(500)).await??;
    let mut ids = Vec::new();
    for (_, mut upload) in set {
        upload["tyre_id"] = serde_json::json!(TYRES[0].0);
        upload["rig_id"] = serde_json::json!("DEMO-DRUM");
        upload["operator"] = serde_json::json!("demo");
        let request = Request::post("/api/v1/traces")
            .header("content-type", "application/json")
            .body(Body::from(upload.to_string()))?;
        let (status, text) = call(state, request).await?;
        anyhow::ensure!(
            status == StatusCode::CREATED,
            "demo drum upload: {status} {text}"
        );
        let answer: serde_json::Value = serde_json::from_str(&text)?;
        ids.push(answer["trace"]["trace_id"].clone());
    }
    post_json(
        state,
        "/api/v1/fits",
        serde_json::json!({"trace_ids": ids, "model": "drum_coastdown", "options": {"transient": true}}),
    )
    .await?;
    post_json(
        state,
        "/api/v1/rigs/DEMO-DRUM/parasitic-calibration",
        serde_json::json!({"trace_ids": [ids[3]]}),
    )
    .await
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The demo's runs get distinct times, 20 minutes apart, and its first tyre's chart draws
    /// a marker per run (not one stack) on an axis with times of day.
    #[tokio::test(flavor = "multi_thread")]
    async fn demo_runs_are_spread_over_distinct_times() {
        let dir = tempfile::tempdir().expect("a temporary directory");
        let config = crate::config::Config::for_database(dir.path().join("demo.db"));
        let db = crate::db::open(&config).await.expect("a database");
        let pool = db.as_sqlite().expect("a SQLite file").clone();
        let state = AppState::new(db.clone(), config).expect("state");
        let target = Target {
            router: crate::app::router(state.clone()),
            state,
        };
        seed(&target).await.expect("seeded");
        let times: Vec<String> =
            sqlx::query_scalar("select uploaded_at from trace order by trace_id")
                .fetch_all(&pool)
                .await
                .expect("times");
        assert_eq!(times.len(), 13);
        let secs: Vec<f64> = times
            .iter()
            .map(|t| {
                crate::timestamp::Timestamp::parse(t)
                    .expect("a stored time")
                    .unix_seconds()
            })
            .collect();
        for w in secs.windows(2) {
            assert!((w[1] - w[0] - 1200.0).abs() < 1e-6, "{times:?}");
        }
        // Every fit is measured at its latest trace's time: 13 distinct times for 14 fits
        // (the joint drum fit shares its last run's).
        let fits: Vec<String> =
            sqlx::query_scalar("select distinct measured_at from fit order by measured_at")
                .fetch_all(&pool)
                .await
                .expect("fit times");
        assert_eq!(fits, times);
        let entries = crate::db::history::entries(
            &db,
            TYRES[0].0,
            &crate::db::history::HistoryFilter::default(),
            None,
            0,
        )
        .await
        .expect("history");
        let svg = crate::figures::history_figure(&entries).expect("a chart");
        // Three pendulum runs (circles), four drum runs and their joint fit (squares), each
        // with its legend glyph: the markers are at distinct x.
        let xs: std::collections::BTreeSet<&str> = svg
            .split("<circle ")
            .skip(1)
            .filter_map(|c| c.split("cx=\"").nth(1)?.split('"').next())
            .collect();
        // Three pendulum runs and the legend's circle.
        assert!(xs.len() >= 4, "{xs:?}");
        assert!(svg.contains("not directly comparable"));
        if let Ok(dir) = std::env::var("RRLAB_FIGURE_DIR") {
            std::fs::write(format!("{dir}/history.svg"), &svg).expect("written");
        }
        // The joint drum fit has a residuals figure at its own URL, drawn from its traces.
        let joint: i64 =
            sqlx::query_scalar("select fit_id from fit_trace group by fit_id having count(*) = 4")
                .fetch_one(&pool)
                .await
                .expect("the joint fit");
        let fit_id = crate::ids::FitId::parse(&joint.to_string()).expect("an id");
        for name in ["residuals.svg", "force.svg", "speed.svg"] {
            let svg = crate::service::figures::of_fit(&target.state, fit_id, name)
                .await
                .expect("a figure");
            if let Ok(dir) = std::env::var("RRLAB_FIGURE_DIR") {
                std::fs::write(format!("{dir}/{name}"), &svg).expect("written");
            }
            if name == "residuals.svg" {
                for text in [
                    "Coast-down speed residuals (measured − fitted) vs time",
                    "run 1 (",
                    "run 4 (",
                    "(σ: the fit&apos;s speed noise)",
                ] {
                    assert!(svg.contains(text), "{text}");
                }
                assert!(svg.matches("<circle").count() > 4 * 50);
            }
        }
    }
}
