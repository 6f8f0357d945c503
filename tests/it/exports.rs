//! Exports: a tyre's history and a comparison as XLSX workbooks, read back with a spreadsheet
//! library (calamine) and checked cell by cell against the JSON answers.

use std::io::Cursor;

use calamine::{Data, Reader, Xlsx, open_workbook_from_rs};
use serde_json::json;

use crate::harness::TestApp;

const XLSX: &str = "application/vnd.openxmlformats-officedocument.spreadsheetml.sheet";

/// A pendulum run of the reference simulator, short and coarse (the simulator is slow in a
/// debug build).
fn pendulum_csv(seed: u64, cr1: f64) -> String {
    let sim = rrlab::sim::pendulum::simulate(&rrlab::sim::pendulum::PendulumSimConfig {
        sample_rate_hz: 20.0,
        max_duration_s: 40.0,
        cr1,
        ..rrlab::sim::pendulum::PendulumSimConfig::reference(seed)
    })
    .expect("sim");
    rrlab::sim::to_csv("t_s", "angle_rad", &sim.t_s, &sim.angle_rad)
}

async fn get_bytes(app: &TestApp, path: &str) -> (u16, String, Vec<u8>) {
    let response = app.client.get(app.url(path)).send().await.expect("get");
    let status = response.status().as_u16();
    let content_type = crate::harness::content_type(&response);
    (
        status,
        content_type,
        response.bytes().await.expect("body").to_vec(),
    )
}

/// A sheet as rows of cells.
fn sheet(bytes: &[u8], name: &str) -> Vec<Vec<Data>> {
    let mut workbook: Xlsx<_> = open_workbook_from_rs(Cursor::new(bytes.to_vec())).expect("xlsx");
    let range = workbook
        .worksheet_range(name)
        .unwrap_or_else(|e| panic!("sheet {name}: {e}"));
    range.rows().map(<[Data]>::to_vec).collect()
}

fn column(rows: &[Vec<Data>], header: &str) -> usize {
    rows[0]
        .iter()
        .position(|c| matches!(c, Data::String(s) if s == header))
        .unwrap_or_else(|| panic!("no column {header}: {:?}", rows[0]))
}

fn float(cell: &Data) -> Option<f64> {
    match cell {
        Data::Float(v) => Some(*v),
        Data::Int(v) => Some(*v as f64),
        _ => None,
    }
}

#[tokio::test]
async fn a_history_and_a_comparison_read_back_from_their_workbooks() {
    let app = TestApp::spawn().await;
    let seed = app.seed_register().await;
    let (status, body) = app
        .post_json(
            "/api/v1/tyres",
            &json!({"tyre_id": "-2-3", "class": "C3", "load_index": 156}),
        )
        .await;
    assert_eq!(status, 201, "{body}");
    let other = body["tyre_id"].as_str().expect("id").to_owned();
    for (i, (tyre, cr1)) in [
        (seed.tyre.as_str(), 0.005),
        (&seed.tyre, 0.005),
        (&seed.tyre, 0.005),
        (&other, 0.0065),
        (&other, 0.0065),
    ]
    .iter()
    .enumerate()
    {
        let query = format!(
            "kind=pendulum&tyre_id={}&rig_id={}&contact_patch_m=0.22&load_n=39000&pressure_kpa=850",
            urlencode(tyre),
            seed.pendulum
        );
        let (status, _, body) = app
            .upload_csv(&query, pendulum_csv(300 + i as u64, *cr1))
            .await;
        assert_eq!(status, 201, "{body}");
    }

    let (_, history) = app
        .get_json(&format!("/api/v1/tyres/{}/history", seed.tyre))
        .await;
    let (status, content_type, bytes) = get_bytes(
        &app,
        &format!("/api/v1/tyres/{}/history?format=xlsx", seed.tyre),
    )
    .await;
    assert_eq!(status, 200);
    assert_eq!(content_type, XLSX);
    let rows = sheet(&bytes, "History");
    let entries = history["entries"].as_array().expect("entries");
    assert_eq!(
        rows.len(),
        entries.len() + 1,
        "a header and one row per entry"
    );
    let (fit_id, cr, cr_kn, version, load) = (
        column(&rows, "fit_id"),
        column(&rows, "cr_steady [1]"),
        column(&rows, "cr_steady [N/kN]"),
        column(&rows, "model_version"),
        column(&rows, "load [N]"),
    );
    for (row, entry) in rows[1..].iter().zip(entries) {
        assert_eq!(float(&row[fit_id]), entry["fit_id"].as_f64());
        assert_eq!(
            float(&row[cr]),
            entry["steady"]["value"].as_f64(),
            "numbers stay numbers"
        );
        let n_per_kn = float(&row[cr_kn]).expect("N/kN");
        assert!((n_per_kn - 1000.0 * entry["steady"]["value"].as_f64().expect("cr")).abs() < 1e-9);
        assert_eq!(
            row[version].to_string(),
            entry["model_version"].as_str().unwrap_or_default()
        );
        assert_eq!(float(&row[load]), Some(39000.0));
    }
    let summaries = sheet(&bytes, "Summaries");
    assert_eq!(summaries.len(), 2, "{summaries:?}");
    let mean = column(&summaries, "weighted_mean [N/kN]");
    assert_eq!(
        float(&summaries[1][mean]),
        history["summaries"][0]["weighted_mean_n_per_kn"].as_f64()
    );
    let about = sheet(&bytes, "About");
    assert!(
        about.iter().any(|r| r[1]
            .to_string()
            .contains(rrlab::estimate::pendulum::MODEL_VERSION)),
        "the workbook names the model versions: {about:?}"
    );

    // The comparison: both tyres' summaries and the pair's verdict; a tyre id that looks like a
    // formula stays text.
    let path = format!(
        "/api/v1/compare?tyre_ids={},{}",
        seed.tyre,
        urlencode(&other)
    );
    let (_, comparison) = app.get_json(&path).await;
    let (status, content_type, bytes) = get_bytes(&app, &format!("{path}&format=xlsx")).await;
    assert_eq!(status, 200);
    assert_eq!(content_type, XLSX);
    let tyres = sheet(&bytes, "Summaries");
    assert_eq!(tyres.len(), 3, "{tyres:?}");
    assert_eq!(
        tyres[2][0],
        Data::String(other.clone()),
        "text, not a formula"
    );
    let pairs = sheet(&bytes, "Differences");
    let pair = &comparison["pairs"][0];
    let d = column(&pairs, "difference a − b [N/kN]");
    assert_eq!(
        float(&pairs[1][d]),
        pair["difference"]["difference_n_per_kn"].as_f64()
    );
    let verdict = column(&pairs, "verdict");
    assert_eq!(
        pairs[1][verdict].to_string(),
        pair["verdict"].as_str().unwrap_or_default()
    );

    // No CSV of a comparison; an unknown format is named.
    let (status, _, _) = get_bytes(&app, &format!("{path}&format=csv")).await;
    assert_eq!(status, 422);
    let (status, problem) = app
        .get_json(&format!("/api/v1/tyres/{}/history?format=ods", seed.tyre))
        .await;
    assert_eq!(status, 422);
    assert_eq!(problem["errors"][0]["field"], "format", "{problem}");
    app.stop().await;
}

fn urlencode(text: &str) -> String {
    url::form_urlencoded::byte_serialize(text.as_bytes()).collect()
}
