//! The web interface in headless Chromium: a new lab starts from the browser only — creates a
//! tyre and a rig through the forms, uploads a simulated pendulum trace, reads the fit with its
//! plots, and sees a bad file's line-numbered error beside the form. Screenshots are saved under
//! `target/browser-screenshots/`.
//!
//! Skipped (with a message) where Chromium and ChromeDriver are not installed; `.ci/run`
//! installs them and sets `RRLAB_REQUIRE_BROWSER=1`, so in CI a missing browser fails.

use std::time::Duration;

use crate::harness::TestApp;
use crate::harness::browser;
use rrlab::sim::pendulum::{PendulumSimConfig, simulate};

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_new_lab_works_from_the_browser_alone() {
    let Some(browser) = browser::start().await else {
        return;
    };
    // A server of its own: the test counts the stored rows at the end.
    let app = TestApp::spawn().await;
    let files = tempfile::tempdir().expect("temp dir");

    // Signing in: a page without a session leads to the sign-in form, a wrong token is
    // refused there, a valid token opens a session and returns to the page.
    let admin = app.token("admin", "lab admin at the bench").await;
    browser.goto(&app.url("/tyres/new")).await;
    browser.wait_for("#signin", Duration::from_secs(10)).await;
    browser.fill("#token", "rrlab_not_a_token").await;
    browser.click("#signin button[type=submit]").await;
    let refused = browser
        .wait_for("#signin-error", Duration::from_secs(10))
        .await;
    assert!(refused.text().await.unwrap_or_default().contains("unknown"));
    browser.fill("#token", &admin).await;
    browser.screenshot("00-sign-in").await;
    browser.click("#signin button[type=submit]").await;
    browser.wait_for("#new-tyre", Duration::from_secs(10)).await;
    assert!(
        browser.current_url().await.ends_with("/tyres/new"),
        "back where the browser wanted to go"
    );

    // A tyre, through its form.
    browser.fill("#tyre_id", "BT-1").await;
    browser.select_option("#class", "C3").await;
    browser.fill("#load_index", "156").await;
    browser.fill("#designation", "315/80R22.5 156/150L").await;
    browser.screenshot("01-new-tyre").await;
    browser.click("#new-tyre button[type=submit]").await;
    browser.wait_for("h1", Duration::from_secs(10)).await;
    assert!(browser.current_url().await.ends_with("/tyres/BT-1"));
    assert_eq!(browser.text("h1").await, "Tyre BT-1");

    // A pendulum rig, through its form; a missing value is shown next to its field first.
    browser.goto(&app.url("/rigs/new")).await;
    browser.fill("#rig_id", "P-BT").await;
    browser.select_option("#kind", "pendulum").await;
    browser.fill("#mass_kg", "8000").await;
    browser.fill("#cg_offset_m", "0.25").await;
    browser.fill("#inertia_cm_kg_m2", "800").await;
    browser.fill("#test_tyres", "2").await;
    browser.click("#new-rig button[type=submit]").await;
    let error = browser
        .wait_for("#error-rolling_radius_m", Duration::from_secs(10))
        .await;
    assert!(error.text().await.unwrap_or_default().contains("needed"));
    assert_eq!(
        browser.value("#mass_kg").await.as_deref(),
        Some("8000"),
        "entered values are kept"
    );
    browser.fill("#rolling_radius_m", "0.52").await;
    browser.click("#new-rig button[type=submit]").await;
    browser.wait_for("#upload", Duration::from_secs(10)).await;
    assert!(browser.current_url().await.ends_with("/upload"));

    // Upload a simulated run and land on its fit.
    let sim = simulate(&PendulumSimConfig::reference(31)).expect("simulation");
    let good = files.path().join("pendulum-run.csv");
    std::fs::write(
        &good,
        rrlab::sim::to_csv("t_s", "angle_rad", &sim.t_s, &sim.angle_rad),
    )
    .expect("write");
    browser.upload_file("#file", &good).await;
    browser.select_option("#kind", "pendulum").await;
    browser.select_option("#tyre_id", "BT-1").await;
    browser.select_option("#rig_id", "P-BT").await;
    browser.fill("#contact_patch_m", "0.22").await;
    browser.fill("#ambient_c", "23").await;
    browser.screenshot("02-upload-form").await;
    browser.click("#upload button[type=submit]").await;
    browser
        .wait_for("#parameters", Duration::from_secs(20))
        .await;
    let url = browser.current_url().await;
    let fit_id: i64 = url
        .rsplit('/')
        .next()
        .and_then(|id| id.parse().ok())
        .expect("on a fit page");
    browser.screenshot("03-fit-page").await;

    let (status, fit) = app.get_json(&format!("/api/v1/fits/{fit_id}")).await;
    assert_eq!(status, 200);
    let api_cr1 = fit["report"]["parameters"]
        .as_array()
        .and_then(|p| p.iter().find(|p| p["name"] == "cr1"))
        .and_then(|p| p["value"].as_f64())
        .expect("cr1 in the API");
    let shown = browser.text("tr[data-parameter=cr1] td.value").await;
    assert_eq!(
        shown,
        rrlab::web::pages::number(api_cr1),
        "the page shows the API's Cr1"
    );
    let figures = browser.count("figure svg").await;
    assert_eq!(figures, 3, "trace, apparent Cr and residual figures");
    let drawn =
        browser.count("figure svg polyline").await + browser.count("figure svg circle").await;
    assert!(drawn > 20, "the figures have drawn data ({drawn} marks)");
    assert!(
        browser.count("#swings tr").await > 5,
        "the per-swing table is there"
    );

    // The tyre's page shows the run in its history and chart.
    browser.goto(&app.url("/tyres/BT-1")).await;
    assert_eq!(browser.count("#history tr").await, 2, "header and one run");
    assert_eq!(browser.count("figure svg").await, 1);
    browser.screenshot("04-tyre-page").await;

    // A bad file: line 7, column 2 is not a number. The error is shown beside the form.
    let bad = files.path().join("bad.csv");
    std::fs::write(
        &bad,
        "t_s,angle_rad\n0,0.5\n0.01,0.49\n0.02,0.47\n0.03,0.44\n0.04,0.41\n0.05,oops\n",
    )
    .expect("write");
    browser.goto(&app.url("/upload")).await;
    browser.upload_file("#file", &bad).await;
    browser.select_option("#tyre_id", "BT-1").await;
    browser.select_option("#rig_id", "P-BT").await;
    browser.fill("#operator", "ana").await;
    browser.click("#upload button[type=submit]").await;
    let errors = browser
        .wait_for("#form-errors", Duration::from_secs(10))
        .await;
    let text = errors.text().await.unwrap_or_default();
    assert!(
        text.contains("line 7, column 2"),
        "the error names the line and column: {text}"
    );
    assert_eq!(
        browser.value("#operator").await.as_deref(),
        Some("ana"),
        "entered values are kept"
    );
    browser.screenshot("05-bad-file").await;

    // Signing out ends the session: pages lead to the sign-in form again.
    browser.goto(&app.url("/signout")).await;
    browser.click("#signout button[type=submit]").await;
    browser.wait_for("#signin", Duration::from_secs(10)).await;
    browser.goto(&app.url("/tyres/BT-1")).await;
    browser.wait_for("#signin", Duration::from_secs(10)).await;
    browser.close().await;
    assert_eq!(
        app.stored_rows().await,
        [1, 1, 1],
        "the bad file stored nothing"
    );
}
