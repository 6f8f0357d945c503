//! Trace upload in its three forms, verbatim storage, and the bad inputs a lab will send.

use crate::harness::{Seed, SharedServer, TestApp, pendulum_csv};
use serde_json::{Value, json};
use sha2::{Digest, Sha256};

const PENDULUM_QUERY: &str =
    "kind=pendulum&tyre_id=T1&rig_id=P1&contact_patch_m=0.22&pressure_kpa=850&operator=ana";

/// The module's server, for the tests that neither count rows nor change settings; each of
/// them registers ids of its own.
static SERVER: SharedServer = SharedServer::new();

/// [`PENDULUM_QUERY`] for the tyre and pendulum rig of `seed`.
fn pendulum_query(seed: &Seed) -> String {
    format!(
        "{}&contact_patch_m=0.22&pressure_kpa=850&operator=ana",
        seed.pendulum_query()
    )
}

#[tokio::test]
async fn csv_upload_round_trips_raw_bytes_and_si_samples() {
    let app = SERVER.app().await;
    let seed = app.seed_register_as("round-").await;
    // Degrees and milliseconds, semicolons and decimal commas, a BOM, CRLF and comments.
    let mut csv = String::from("\u{feff}# pendulum hall B\r\ntime [ms];angle [deg]\r\n");
    for i in 0..50 {
        let t_ms = i as f64 * 10.0;
        let deg = 30.0 * (t_ms / 300.0).cos();
        csv.push_str(&format!(
            "{};{}\r\n",
            t_ms,
            format!("{deg:.4}").replace('.', ",")
        ));
    }
    let (status, _, body) = app.upload_csv(&pendulum_query(&seed), csv.clone()).await;
    assert_eq!(status, 201, "{body}");
    let trace = &body["trace"];
    assert_eq!(trace["sample_count"], 50);
    assert_eq!(trace["source_columns"]["signal_unit"], "deg");
    assert_eq!(trace["contact_patch_m"], 0.22);
    assert!((trace["duration_s"].as_f64().unwrap_or(0.0) - 0.49).abs() < 1e-12);
    assert!((trace["sample_rate_hz"].as_f64().unwrap_or(0.0) - 100.0).abs() < 1e-9);
    let expected_sha = hex::encode(Sha256::digest(csv.as_bytes()));
    assert_eq!(trace["raw_sha256"], expected_sha.as_str());

    let id = trace["trace_id"].as_i64().unwrap_or_default();
    let raw = app
        .client
        .get(app.url(&format!("/api/v1/traces/{id}/raw")))
        .send()
        .await
        .expect("raw");
    assert_eq!(raw.headers()["content-type"], "text/csv");
    let raw = raw.bytes().await.expect("bytes");
    assert_eq!(
        hex::encode(Sha256::digest(&raw)),
        expected_sha,
        "raw bytes must come back identical"
    );

    let (status, samples) = app.get_json(&format!("/api/v1/traces/{id}/samples")).await;
    assert_eq!(status, 200);
    let angles = samples["columns"]["angle_rad"]
        .as_array()
        .cloned()
        .unwrap_or_default();
    let times = samples["columns"]["t_s"]
        .as_array()
        .cloned()
        .unwrap_or_default();
    assert_eq!(angles.len(), 50);
    assert!((times[7].as_f64().unwrap_or(0.0) - 0.07).abs() < 1e-15);
    let deg7 = format!("{:.4}", 30.0 * (70.0_f64 / 300.0).cos())
        .parse::<f64>()
        .unwrap_or(0.0);
    assert!((angles[7].as_f64().unwrap_or(0.0) - deg7.to_radians()).abs() < 1e-15);

    let csv_back = app
        .client
        .get(app.url(&format!("/api/v1/traces/{id}/samples")))
        .header("accept", "text/csv")
        .send()
        .await
        .expect("csv")
        .text()
        .await
        .expect("text");
    let mut lines = csv_back.lines();
    assert_eq!(lines.next(), Some("t_s,angle_rad"));
    let row7: Vec<f64> = lines
        .nth(7)
        .unwrap_or_default()
        .split(',')
        .map(|c| c.parse().unwrap_or(f64::NAN))
        .collect();
    assert_eq!(row7.len(), 2);
    assert!(
        (row7[1] - angles[7].as_f64().unwrap_or(0.0)).abs() < 1e-18,
        "CSV export is exact"
    );
}

#[tokio::test]
async fn multipart_upload_keeps_the_file_and_its_name() {
    let app = SERVER.app().await;
    let seed = app.seed_register_as("multi-").await;
    let csv = pendulum_csv(200);
    let form = reqwest::multipart::Form::new()
        .text("kind", "pendulum")
        .text("tyre_id", seed.tyre.clone())
        .text("rig_id", seed.pendulum.clone())
        .text("ambient_c", "22.5")
        .part(
            "file",
            reqwest::multipart::Part::text(csv.clone()).file_name("run-04.csv"),
        );
    let response = app
        .client
        .post(app.url("/api/v1/traces"))
        .multipart(form)
        .send()
        .await
        .expect("upload");
    assert_eq!(response.status(), 201);
    let body: Value = response.json().await.unwrap_or_default();
    assert_eq!(body["trace"]["file_name"], "run-04.csv");
    assert_eq!(body["trace"]["upload_format"], "multipart");
    assert_eq!(body["trace"]["ambient_c"], 22.5);
    let id = body["trace"]["trace_id"].as_i64().unwrap_or_default();
    let raw = app
        .client
        .get(app.url(&format!("/api/v1/traces/{id}/raw")))
        .send()
        .await
        .expect("raw");
    assert_eq!(raw.text().await.unwrap_or_default(), csv);
}

#[tokio::test]
async fn json_upload_converts_units_and_lists_by_tyre_and_kind() {
    let app = SERVER.app().await;
    let seed = app.seed_register_as("json-").await;
    let times: Vec<f64> = (0..100).map(|i| i as f64 * 0.1).collect();
    let rpm: Vec<f64> = times.iter().map(|t| 212.0 - 2.0 * t).collect();
    let upload = json!({"kind": "coastdown", "tyre_id": seed.tyre, "rig_id": seed.drum, "load_n": 33354.0,
                        "t_since_warmup_s": 1800, "columns": {"t_s": times, "drum [rpm]": rpm}});
    let (status, body) = app.post_json("/api/v1/traces", &upload).await;
    assert_eq!(status, 201, "{body}");
    let trace = &body["trace"];
    assert_eq!(trace["upload_format"], "json");
    assert_eq!(
        trace["source_columns"]["surface_speed_from_drum_radius_m"],
        1.0
    );
    let id = trace["trace_id"].as_i64().unwrap_or_default();
    let (_, samples) = app.get_json(&format!("/api/v1/traces/{id}/samples")).await;
    let v0 = samples["columns"]["speed_m_s"][0].as_f64().unwrap_or(0.0);
    assert!(
        (v0 - 212.0 * std::f64::consts::TAU / 60.0).abs() < 1e-12,
        "rpm × drum radius = surface speed"
    );

    let (status, _, _) = app
        .upload_csv(&pendulum_query(&seed), pendulum_csv(100))
        .await;
    assert_eq!(status, 201);
    // On the shared server every list is narrowed to this test's tyre.
    let mine = format!("/api/v1/traces?tyre_id={}", seed.tyre);
    let (_, all) = app.get_json(&mine).await;
    assert_eq!(all["items"].as_array().map(Vec::len), Some(2));
    let (_, only) = app.get_json(&format!("{mine}&kind=coastdown")).await;
    assert_eq!(only["items"].as_array().map(Vec::len), Some(1));
    assert_eq!(only["items"][0]["trace_id"], id);
    let (_, page) = app.get_json(&format!("{mine}&limit=1")).await;
    let after = page["next_after"]
        .as_i64()
        .unwrap_or_else(|| panic!("a second page: {page}"));
    let (_, next) = app.get_json(&format!("{mine}&limit=1&after={after}")).await;
    assert_eq!(
        next["items"][0]["trace_id"], id,
        "newest first, then the older one"
    );
    let (status, _) = app.get_json("/api/v1/traces?kind=sideways").await;
    assert_eq!(status, 422);
}

/// One bad upload and what the answer must say.
struct Bad {
    name: &'static str,
    content_type: &'static str,
    query: &'static str,
    body: String,
    status: u16,
    /// (line, column, field, text in the message)
    expect: (Option<u64>, Option<u64>, Option<&'static str>, &'static str),
}

fn bad_cases() -> Vec<Bad> {
    let good = pendulum_csv(40);
    let mut with_bad_line7 = good.lines().map(str::to_owned).collect::<Vec<_>>();
    with_bad_line7[6] = "0.050,0.4x9".into();
    let with_bad_line7 = with_bad_line7.join("\n");
    let replace_line = |line: usize, text: &str| {
        let mut lines: Vec<_> = good.lines().map(str::to_owned).collect();
        lines[line - 1] = text.to_owned();
        lines.join("\n") + "\n"
    };
    vec![
        Bad { name: "empty body", content_type: "text/csv", query: PENDULUM_QUERY, body: String::new(), status: 422,
              expect: (Some(1), None, None, "empty") },
        Bad { name: "header only", content_type: "text/csv", query: PENDULUM_QUERY, body: "t_s,angle_rad\n".into(), status: 422,
              expect: (Some(1), None, None, "no samples") },
        Bad { name: "non-numeric cell at line 7", content_type: "text/csv", query: PENDULUM_QUERY, body: with_bad_line7, status: 422,
              expect: (Some(7), Some(2), None, "'0.4x9' is not a number") },
        Bad { name: "NaN", content_type: "text/csv", query: PENDULUM_QUERY, body: replace_line(5, "0.03,NaN"), status: 422,
              expect: (Some(5), Some(2), None, "not a finite number") },
        Bad { name: "decreasing time", content_type: "text/csv", query: PENDULUM_QUERY, body: replace_line(9, "0.01,0.1"), status: 422,
              expect: (Some(9), Some(1), None, "goes back") },
        Bad { name: "repeated time", content_type: "text/csv", query: PENDULUM_QUERY, body: replace_line(9, "0.06,0.1"), status: 422,
              expect: (Some(9), Some(1), None, "repeats") },
        Bad { name: "unknown unit", content_type: "text/csv", query: PENDULUM_QUERY, body: "t_s,angle [grad]\n0,1\n".into(), status: 422,
              expect: (Some(1), Some(2), None, "unknown unit 'grad'") },
        Bad { name: "missing angle column", content_type: "text/csv", query: PENDULUM_QUERY, body: "t_s,drum_temp_c\n0,1\n".into(), status: 422,
              expect: (Some(1), None, None, "no signal column") },
        Bad { name: "ragged row", content_type: "text/csv", query: PENDULUM_QUERY, body: replace_line(4, "0.02,0.3,9"), status: 422,
              expect: (Some(4), None, None, "3 fields but the header has 2") },
        Bad { name: "unknown tyre", content_type: "text/csv", query: "kind=pendulum&tyre_id=NOPE&rig_id=P1", body: good.clone(), status: 422,
              expect: (None, None, Some("tyre_id"), "no tyre 'NOPE'") },
        Bad { name: "unknown rig", content_type: "text/csv", query: "kind=pendulum&tyre_id=T1&rig_id=NOPE", body: good.clone(), status: 422,
              expect: (None, None, Some("rig_id"), "no rig 'NOPE'") },
        Bad { name: "kind/rig mismatch", content_type: "text/csv", query: "kind=pendulum&tyre_id=T1&rig_id=D1", body: good.clone(), status: 422,
              expect: (None, None, Some("kind"), "drum rig") },
        Bad { name: "wrong content type", content_type: "application/xml", query: PENDULUM_QUERY, body: "<trace/>".into(), status: 415,
              expect: (None, None, None, "Content-Type is application/xml") },
        Bad { name: "bad JSON", content_type: "application/json", query: "", body: "{\"kind\": \"pendulum\",\n \"columns\": {\"t_s\": [0, 1,]}}".into(), status: 400,
              expect: (Some(2), None, None, "trailing comma") },
        Bad { name: "JSON with null sample", content_type: "application/json", query: "",
              body: json!({"kind": "pendulum", "tyre_id": "T1", "rig_id": "P1", "columns": {"t_s": [0, 1], "angle_rad": [0.1, null]}}).to_string(), status: 422,
              expect: (Some(1), None, None, "invalid type: null") },
        Bad { name: "JSON columns of unequal length", content_type: "application/json", query: "",
              body: json!({"kind": "pendulum", "tyre_id": "T1", "rig_id": "P1", "columns": {"t_s": [0, 1, 2], "angle_rad": [0.1, 0.2]}}).to_string(), status: 422,
              expect: (None, None, Some("columns.angle_rad"), "has 2 values") },
        Bad { name: "missing kind", content_type: "text/csv", query: "tyre_id=T1&rig_id=P1", body: good.clone(), status: 422,
              expect: (None, None, Some("kind"), "missing") },
        Bad { name: "misspelt parameter", content_type: "text/csv", query: "kind=pendulum&tyre_id=T1&rig_id=P1&load=300", body: good.clone(), status: 422,
              expect: (None, None, Some("load"), "unknown parameter 'load'") },
        Bad { name: "time beyond any recording", content_type: "text/csv", query: PENDULUM_QUERY,
              body: "t_s,angle_rad\n-1.7e308,0.5\n1.7e308,0.4\n".into(), status: 422,
              expect: (Some(2), Some(1), None, "beyond") },
        Bad { name: "field given twice", content_type: "text/csv", query: "kind=pendulum&tyre_id=T1&rig_id=P1&load_n=300&load_n=3000", body: good.clone(), status: 422,
              expect: (None, None, Some("load_n"), "given more than once") },
        Bad { name: "implausible pressure", content_type: "text/csv", query: "kind=pendulum&tyre_id=T1&rig_id=P1&pressure_kpa=-3", body: good.clone(), status: 422,
              expect: (None, None, Some("pressure_kpa"), "not a plausible pressure") },
        Bad { name: "too few samples", content_type: "text/csv", query: PENDULUM_QUERY, body: pendulum_csv(5), status: 422,
              expect: (None, None, None, "at least 20") },
        Bad { name: "decimal comma with comma separator", content_type: "text/csv", query: PENDULUM_QUERY, body: "t_s,angle_rad\n0,\"0,5\"\n".into(), status: 422,
              expect: (Some(2), Some(2), None, "decimal commas need semicolon") },
        Bad { name: "header missing", content_type: "text/csv", query: PENDULUM_QUERY, body: "0,0.5\n0.01,0.49\n".into(), status: 422,
              expect: (Some(1), None, None, "not a header") },
    ]
}

#[tokio::test]
async fn bad_uploads_name_the_place_and_store_nothing() {
    // A server of its own: the test counts the stored rows.
    let app = TestApp::spawn().await;
    app.seed_register().await;
    let cases = bad_cases();
    assert!(cases.len() >= 15);
    for case in cases {
        let response = app
            .client
            .post(app.url(&format!("/api/v1/traces?{}", case.query)))
            .header("content-type", case.content_type)
            .body(case.body.clone())
            .send()
            .await
            .expect("request");
        let status = response.status().as_u16();
        let content_type = crate::harness::content_type(&response);
        let body: Value = response.json().await.unwrap_or_default();
        assert_eq!(status, case.status, "{}: {body}", case.name);
        assert_eq!(content_type, "application/problem+json", "{}", case.name);
        let (line, column, field, text) = case.expect;
        let matching = body["errors"]
            .as_array()
            .into_iter()
            .flatten()
            .chain(std::iter::once(&body))
            .any(|e| {
                let message = format!(
                    "{} {}",
                    e["message"].as_str().unwrap_or_default(),
                    e["detail"].as_str().unwrap_or_default()
                );
                message.contains(text)
                    && line.is_none_or(|l| e["line"] == l)
                    && column.is_none_or(|c| e["column"] == c)
                    && field.is_none_or(|f| e["field"] == f)
            });
        assert!(
            matching,
            "{}: expected {:?} in {body:#}",
            case.name, case.expect
        );
        assert_eq!(
            app.stored_rows().await,
            [0, 0, 0],
            "{}: nothing may be stored",
            case.name
        );
    }
}

#[tokio::test]
async fn oversized_body_is_413_and_stores_nothing() {
    // A server of its own: a smaller body limit, and the test counts the stored rows.
    let app = TestApp::spawn_with(|config| config.max_upload_bytes = 64 * 1024).await;
    app.seed_register().await;
    let (status, content_type, body) = app.upload_csv(PENDULUM_QUERY, pendulum_csv(10_000)).await;
    assert_eq!(status, 413, "{body}");
    assert_eq!(content_type, "application/problem+json");
    assert!(
        body["detail"]
            .as_str()
            .unwrap_or_default()
            .contains("65536 bytes")
    );
    let (status, _, _) = app.upload_csv(PENDULUM_QUERY, pendulum_csv(100)).await;
    assert_eq!(status, 201, "a body under the limit still goes through");
    assert_eq!(app.stored_rows().await, [1, 1, 1]);
}

#[tokio::test]
async fn pathological_bodies_get_clear_answers() {
    // A server of its own: the test counts the stored rows.
    let app = TestApp::spawn().await;
    app.seed_register().await;
    // Deeply nested JSON: refused with a place, never a stack overflow.
    let nested = format!("{}{}", "[".repeat(100_000), "]".repeat(100_000));
    let response = app
        .client
        .post(app.url("/api/v1/traces"))
        .header("content-type", "application/json")
        .body(nested)
        .send()
        .await
        .expect("request");
    // The shape is wrong from the first byte, so the answer comes before any deep parsing.
    assert_eq!(response.status(), 422);
    let body: Value = response.json().await.unwrap_or_default();
    assert_eq!(body["errors"][0]["line"], 1, "{body}");
    let nested_member = format!(
        "{{\"kind\": \"pendulum\", \"notes\": {}{}}}",
        "[".repeat(100_000),
        "]".repeat(100_000)
    );
    let response = app
        .client
        .post(app.url("/api/v1/traces"))
        .header("content-type", "application/json")
        .body(nested_member)
        .send()
        .await
        .expect("request");
    assert!(response.status().is_client_error(), "{}", response.status());
    // One row.
    let (status, _, body) = app
        .upload_csv(PENDULUM_QUERY, "t_s,angle_rad\n0,0.5\n")
        .await;
    assert_eq!(status, 422);
    assert!(body.to_string().contains("at least 20"), "{body}");
    // Huge but finite values are data; beyond f64 they are refused.
    let mut huge = String::from("t_s,speed_kmh\n");
    for i in 0..30 {
        huge.push_str(&format!("{i},1e300\n"));
    }
    let (status, _, body) = app
        .upload_csv("kind=coastdown&tyre_id=T1&rig_id=D1", huge.clone())
        .await;
    assert_eq!(status, 201, "{body}");
    let (status, _, body) = app
        .upload_csv(
            "kind=coastdown&tyre_id=T1&rig_id=D1",
            huge.replace("1e300", "1e400"),
        )
        .await;
    assert_eq!(status, 422);
    assert!(body.to_string().contains("not a finite number"), "{body}");
    assert_eq!(app.stored_rows().await, [1, 1, 1]);
}

/// A full database (here its configured size limit, which SQLite enforces exactly as a full
/// disk) answers 507 problem+json, stores nothing partial and keeps serving reads.
#[tokio::test]
async fn a_full_database_answers_507_and_keeps_every_trace_whole() {
    // The bytes of traces fill the database only when they are kept in it.
    let app = TestApp::spawn_sqlite_with(|config| {
        config.max_database_mb = Some(2);
        config.blob_store = rrlab::config::BlobLocation::Database;
    })
    .await;
    app.seed_register().await;
    let mut stored = 0;
    let mut full = None;
    for run in 0..40 {
        let response = app
            .client
            .post(app.url(&format!(
                "/api/v1/traces?kind=pendulum&tyre_id=T1&rig_id=P1&notes=run{run}"
            )))
            .header("content-type", "text/csv")
            .body(pendulum_csv(8000 + run))
            .send()
            .await
            .expect("upload");
        match response.status().as_u16() {
            201 => stored += 1,
            507 => {
                full = Some(response);
                break;
            }
            other => panic!(
                "upload {run}: {other} {}",
                response.text().await.unwrap_or_default()
            ),
        }
    }
    let full = full.expect("the 2 MiB limit is reached within 40 uploads of ~200 kB");
    assert!(stored > 0, "some uploads fit before the limit");
    assert_eq!(
        full.headers()
            .get("content-type")
            .and_then(|v| v.to_str().ok()),
        Some("application/problem+json")
    );
    let problem: Value = full.json().await.expect("json");
    assert_eq!(
        problem["type"], "urn:rrlab:problem:storage-full",
        "{problem}"
    );
    assert!(
        problem["detail"]
            .as_str()
            .is_some_and(|d| d.contains("nothing was stored")),
        "{problem}"
    );
    assert_eq!(
        app.stored_rows().await,
        [stored; 3],
        "the refused upload left no row in any trace table"
    );
    let (status, listed) = app.get_json("/api/v1/traces?limit=100").await;
    assert_eq!(status, 200, "reads still work: {listed}");
    let (status, _) = app.get_json("/api/v1/health").await;
    assert_eq!(status, 200);
}

/// One simulated pendulum run written with its time in seconds, in microseconds since the DAQ
/// started, and as ISO 8601 times: the three uploads store the same samples (to rounding) and
/// their default fits give the same coefficients.
#[tokio::test]
async fn time_in_microseconds_or_iso_8601_gives_the_fit_of_seconds() {
    let app = SERVER.app().await;
    let seed = app.seed_register_as("units-").await;
    let sim =
        rrlab::sim::pendulum::simulate(&rrlab::sim::pendulum::PendulumSimConfig::reference(5))
            .expect("sim");
    let start = jiff::Timestamp::from_second(1_796_000_000).expect("a time");
    let mut seconds = String::from("t_s,angle_rad\n");
    let mut micros = String::from("time [µs],angle_rad\n");
    let mut iso = String::from("time [ISO 8601],angle_rad\n");
    for (t, angle) in sim.t_s.iter().zip(&sim.angle_rad) {
        // The DAQ's clock ticks in microseconds: every form carries the same instants.
        let us = (t * 1e6).round() as i64;
        seconds.push_str(&format!("{},{angle}\n", us as f64 / 1e6));
        micros.push_str(&format!("{us},{angle}\n"));
        let at = start
            .checked_add(jiff::SignedDuration::from_micros(us))
            .expect("a time");
        iso.push_str(&format!("{at},{angle}\n"));
    }
    let mut cr1 = Vec::new();
    for (label, csv) in [("seconds", seconds), ("µs", micros), ("ISO 8601", iso)] {
        let (status, _, body) = app.upload_csv(&pendulum_query(&seed), csv).await;
        assert_eq!(status, 201, "{label}: {body}");
        let trace = &body["trace"];
        assert_eq!(trace["sample_count"], sim.t_s.len(), "{label}");
        let fit = &body["fit"];
        let steady = fit["report"]["parameters"]
            .as_array()
            .and_then(|all| all.iter().find(|p| p["name"] == "cr1"))
            .and_then(|p| p["value"].as_f64())
            .unwrap_or_else(|| panic!("{label}: a cr1 in {fit}"));
        cr1.push((
            label,
            steady,
            trace["duration_s"].as_f64().unwrap_or_default(),
        ));
    }
    let (_, reference, duration) = cr1[0];
    for (label, value, span) in &cr1[1..] {
        assert!(
            (value - reference).abs() <= 1e-9 * reference.abs(),
            "{label}: cr1 {value} against {reference} from seconds"
        );
        assert!(
            (span - duration).abs() < 1e-9,
            "{label}: duration {span} against {duration}"
        );
    }
}
