//! `api/openapi.json` is generated from the code; this test fails when they drift apart.

#[test]
fn committed_openapi_document_matches_the_code() {
    let generated = rrlab::openapi::document();
    let path = concat!(env!("CARGO_MANIFEST_DIR"), "/api/openapi.json");
    if std::env::var_os("RRLAB_UPDATE_API").is_some() {
        std::fs::write(path, &generated).expect("write api/openapi.json");
    }
    let committed = std::fs::read_to_string(path).unwrap_or_default();
    assert!(
        committed == generated,
        "api/openapi.json is out of date with the code. Regenerate it with:\n\n    cargo run -- openapi > api/openapi.json\n\n(or RRLAB_UPDATE_API=1 cargo test --test openapi) and commit the result."
    );
}

#[test]
fn openapi_document_covers_every_route() {
    let doc: serde_json::Value = serde_json::from_str(&rrlab::openapi::document()).expect("json");
    let paths = doc["paths"].as_object().expect("paths");
    for route in [
        "/api/v1/health",
        "/api/v1/openapi.json",
        "/api/v1/tyres",
        "/api/v1/tyres/{tyre_id}",
        "/api/v1/rigs",
        "/api/v1/rigs/{rig_id}",
        "/api/v1/traces",
        "/api/v1/traces/{trace_id}",
        "/api/v1/traces/{trace_id}/samples",
        "/api/v1/traces/{trace_id}/raw",
    ] {
        assert!(
            paths.contains_key(route),
            "{route} is missing from the OpenAPI document"
        );
    }
}

#[test]
fn example_pendulum_csv_is_the_simulators_reference_run() {
    let path = concat!(env!("CARGO_MANIFEST_DIR"), "/examples/pendulum.csv");
    let committed = std::fs::read_to_string(path).unwrap_or_default();
    let generated = rrlab::sim::reference_pendulum_csv(1).expect("simulation");
    assert!(
        committed == generated,
        "examples/pendulum.csv differs from the simulator's reference run. Regenerate it with:\n\n    cargo run -- simulate-pendulum --seed 1 > examples/pendulum.csv\n"
    );
}

#[test]
fn example_drum_set_is_the_simulators_four_run_design() {
    for (name, upload) in rrlab::sim::drum_reference_set(1).expect("simulation") {
        let path = format!("{}/examples/drum/{name}.json", env!("CARGO_MANIFEST_DIR"));
        let committed = std::fs::read_to_string(&path).unwrap_or_default();
        let generated = serde_json::to_string(&upload).expect("json") + "\n";
        assert!(
            committed == generated,
            "{path} differs from the simulator. Regenerate with:\n\n    cargo run -- simulate-drum-set --dir examples/drum\n"
        );
    }
}
