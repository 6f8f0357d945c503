//! The binary's client commands: `rrlab fit FILE…` gives the server's numbers without a
//! server, and `rrlab upload FILE` stores a trace once however often it is run.

use std::process::Command;

use serde_json::{Value, json};

use crate::harness::TestApp;

const BINARY: &str = env!("CARGO_BIN_EXE_rrlab");

fn examples(path: &str) -> String {
    format!("{}/examples/{path}", env!("CARGO_MANIFEST_DIR"))
}

/// Runs the binary; (exit code, stdout as JSON or null, stderr).
fn run(args: &[&str], env: &[(&str, &str)]) -> (i32, Value, String) {
    let mut command = Command::new(BINARY);
    command.args(args).env("RUST_LOG", "warn");
    for (k, v) in env {
        command.env(k, v);
    }
    let out = command.output().expect("run rrlab");
    let stdout = String::from_utf8_lossy(&out.stdout).into_owned();
    (
        out.status.code().unwrap_or(-1),
        serde_json::from_str(&stdout).unwrap_or(Value::Null),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

fn parameter(report: &Value, name: &str) -> f64 {
    report["parameters"]
        .as_array()
        .and_then(|p| p.iter().find(|p| p["name"] == name))
        .and_then(|p| p["value"].as_f64())
        .unwrap_or_else(|| panic!("no parameter {name} in {report}"))
}

async fn register_reference(app: &TestApp) {
    for (path, file) in [
        ("/api/v1/tyres", "tyres/TRK-0042.json"),
        ("/api/v1/rigs", "rigs/pendulum-B.json"),
        ("/api/v1/rigs", "rigs/drum-2m.json"),
    ] {
        let body: Value =
            serde_json::from_str(&std::fs::read_to_string(examples(file)).expect("read"))
                .expect("json");
        let (status, answer) = app.post_json(path, &body).await;
        assert_eq!(status, 201, "{answer}");
    }
}

/// The offline fit is the server's fit: the same file, rig and options give the same
/// coefficients to the last bit, for a pendulum run and for a three-run drum fit.
#[tokio::test]
async fn the_offline_fit_gives_the_servers_numbers() {
    let app = TestApp::spawn().await;
    register_reference(&app).await;
    let csv = std::fs::read_to_string(examples("pendulum.csv")).expect("csv");
    let (status, _, uploaded) = app
        .upload_csv(
            "kind=pendulum&tyre_id=TRK-0042&rig_id=pendulum-B&contact_patch_m=0.22",
            csv,
        )
        .await;
    assert_eq!(status, 201, "{uploaded}");
    let server = &uploaded["fit"]["report"];
    let (code, offline, stderr) = run(
        &[
            "fit",
            &examples("pendulum.csv"),
            "--rig-json",
            &examples("rigs/pendulum-B.json"),
            "--tyre-json",
            &examples("tyres/TRK-0042.json"),
            "--meta",
            "kind=pendulum",
            "--meta",
            "contact_patch_m=0.22",
        ],
        &[],
    );
    assert_eq!(code, 0, "{stderr}");
    for name in ["cr1", "cr2"] {
        assert_eq!(
            parameter(&offline["report"], name).to_bits(),
            parameter(server, name).to_bits(),
            "{name}: offline and server agree exactly"
        );
    }
    assert_eq!(
        offline["standards"]["label_class_indicative"],
        uploaded["fit"]["standards"]["label_class_indicative"]
    );

    let runs = [
        "run-1-full-load",
        "run-2-60-percent-load",
        "run-3-full-load-late",
    ];
    let mut ids = Vec::new();
    for run_name in runs {
        let body: Value = serde_json::from_str(
            &std::fs::read_to_string(examples(&format!("drum/{run_name}.json"))).expect("read"),
        )
        .expect("json");
        let (status, answer) = app.post_json("/api/v1/traces", &body).await;
        assert_eq!(status, 201, "{answer}");
        ids.push(answer["trace"]["trace_id"].clone());
    }
    let (status, fit) = app
        .post_json(
            "/api/v1/fits",
            &json!({"trace_ids": ids, "options": {"transient": true}}),
        )
        .await;
    assert_eq!(status, 201, "{fit}");
    let files: Vec<String> = runs
        .iter()
        .map(|r| examples(&format!("drum/{r}.json")))
        .collect();
    let mut args = vec!["fit"];
    args.extend(files.iter().map(String::as_str));
    let (rig, tyre) = (
        examples("rigs/drum-2m.json"),
        examples("tyres/TRK-0042.json"),
    );
    args.extend([
        "--rig-json",
        &rig,
        "--tyre-json",
        &tyre,
        "--options",
        r#"{"transient": true}"#,
    ]);
    let (code, offline, stderr) = run(&args, &[]);
    assert_eq!(code, 0, "{stderr}");
    let steady = fit["report"]["parameters"][0]["name"]
        .as_str()
        .expect("a parameter")
        .to_owned();
    assert_eq!(
        parameter(&offline["report"], &steady).to_bits(),
        parameter(&fit["report"], &steady).to_bits(),
        "{steady} of the three-run drum fit"
    );
}

/// A file with a bad cell fails with exit code 1 and names the line and column; a rig file
/// that is not a rig names what is wrong.
#[test]
fn the_offline_fit_refuses_bad_input_clearly() {
    let dir = tempfile::tempdir().expect("dir");
    let bad = dir.path().join("bad.csv");
    std::fs::write(&bad, "t_s,angle_rad\n0,0.5\n0.01,0.49\n0.02,oops\n").expect("write");
    let (code, out, stderr) = run(
        &[
            "fit",
            bad.to_str().expect("path"),
            "--rig-json",
            &examples("rigs/pendulum-B.json"),
            "--meta",
            "kind=pendulum",
        ],
        &[],
    );
    assert_eq!(code, 1, "{stderr}");
    assert!(out.is_null());
    assert!(stderr.contains("line 4, column 2"), "{stderr}");
    let rig = dir.path().join("rig.json");
    std::fs::write(
        &rig,
        r#"{"rig_id": "x", "kind": "pendulum", "mass_kg": -1}"#,
    )
    .expect("write");
    let (code, _, stderr) = run(
        &[
            "fit",
            &examples("pendulum.csv"),
            "--rig-json",
            rig.to_str().expect("path"),
            "--meta",
            "kind=pendulum",
        ],
        &[],
    );
    assert_eq!(code, 1);
    assert!(stderr.contains("rig"), "{stderr}");
}

/// `rrlab upload` stores the file once however often it runs (the key comes from the file
/// and its metadata), and `--fit` fits it when the upload made no default fit.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn upload_stores_a_file_once_and_fits_it_on_request() {
    let app = TestApp::spawn().await;
    register_reference(&app).await;
    let token = app.token("technician", "bench pipeline").await;
    let server = app.url("");
    let env = [
        ("RRLAB_TOKEN", token.as_str()),
        ("RRLAB_URL", server.trim_end_matches('/')),
    ];
    let pendulum = examples("pendulum.csv");
    let args = [
        "upload",
        pendulum.as_str(),
        "--tyre",
        "TRK-0042",
        "--rig",
        "pendulum-B",
        "--meta",
        "operator=ana",
        "--fit",
        "--options",
        r#"{"contact_patch_m": 0.22}"#,
    ];
    let (code, first, stderr) = run(&args, &env);
    assert_eq!(code, 0, "{stderr}");
    assert_eq!(
        first["trace"]["kind"], "pendulum",
        "the kind came from the rig: {first}"
    );
    assert_eq!(first["trace"]["operator"], "ana");
    assert!(
        (parameter(&first["fit"]["report"], "cr1") - 0.005).abs() < 2e-4,
        "--fit made the fit: {first}"
    );
    let (code, again, stderr) = run(&args, &env);
    assert_eq!(code, 0, "{stderr}");
    assert_eq!(
        again["trace"]["trace_id"], first["trace"]["trace_id"],
        "the same trace"
    );
    assert!(stderr.contains("uploaded before"), "{stderr}");
    assert_eq!(
        app.stored_rows().await,
        [1, 1, 1],
        "one trace for two runs of the command"
    );

    let (code, _, stderr) = run(
        &[
            "upload",
            pendulum.as_str(),
            "--tyre",
            "NOPE",
            "--rig",
            "pendulum-B",
        ],
        &env,
    );
    assert_eq!(code, 2, "a refusal is exit code 2: {stderr}");
    assert!(stderr.contains("tyre_id"), "{stderr}");
}
