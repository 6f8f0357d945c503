//! `api/openapi.json` is generated from the code; these tests fail when they drift apart, when
//! an operation is documented without a role and request in the tests' operation table, or
//! when a documented operation is not served. The committed examples are the simulators' runs.

use crate::harness::{TestApp, operations};

/// The problem type of the router's fallback for a path nothing serves.
const NO_ROUTE: &str = "urn:rrlab:problem:no-route";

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
        "api/openapi.json is out of date with the code. Regenerate it with:\n\n    cargo run -- openapi > api/openapi.json\n\n(or RRLAB_UPDATE_API=1 cargo test --test it openapi::) and commit the result."
    );
}

/// Operation ids are unique, as OpenAPI requires: a client generator names its methods by
/// them, and a contract tester resolves the links it infers (a `Location` to the operation
/// that reads it) by them, so two operations called `get` send it to the wrong one.
#[test]
fn operation_ids_are_unique() {
    let document: serde_json::Value =
        serde_json::from_str(&rrlab::openapi::document()).expect("the document is JSON");
    let mut seen = std::collections::BTreeMap::new();
    for (path, operations) in document["paths"].as_object().expect("paths") {
        for (method, operation) in operations.as_object().expect("operations") {
            let id = operation["operationId"]
                .as_str()
                .unwrap_or_default()
                .to_owned();
            assert!(!id.is_empty(), "{method} {path} has no operationId");
            if let Some(other) = seen.insert(id.clone(), format!("{method} {path}")) {
                panic!("operationId {id} is both {other} and {method} {path}");
            }
        }
    }
}

/// Every operation the document lists has an expected role and a request in the tests'
/// operation table (which the role matrix in `access` runs), the table has nothing the
/// document lacks, and the role each operation's description states is the expected one.
#[test]
fn openapi_document_covers_every_route() {
    let cases = operations::cases_for_documented(&operations::Fixture::default());
    let documented = operations::documented();
    assert!(
        documented.len() >= 28,
        "the document lists {} operations; the API has at least 28",
        documented.len()
    );
    for op in &documented {
        let case = cases
            .iter()
            .find(|c| c.method == op.method && c.template == op.path)
            .expect("cases_for_documented has a case for every documented operation");
        let stated = match case.need.role() {
            None => "Public: no token needed.".to_owned(),
            Some(role) => format!("Needs a token with role `{role}` or higher"),
        };
        assert!(
            op.description.contains(&stated),
            "{} {}: the document should say {stated:?}; it says {:?}",
            op.method,
            op.path,
            op.description
        );
        assert!(
            operations::path_matches(case.template, &case.path),
            "{} {}: the table's request {} is not for this operation",
            op.method,
            op.path,
            case.path
        );
    }
}

/// Every documented operation is served: as admin, none answers the router's "no such route"
/// ([`NO_ROUTE`]) or 405.
#[tokio::test]
async fn every_documented_operation_is_routed() {
    let app = TestApp::spawn().await;
    for case in operations::cases_for_documented(&operations::Fixture::default()) {
        let path = case
            .path
            .replace("{fresh_trace}", "1")
            .replace("{fresh_fit}", "1")
            .replace("{fresh_token}", "999");
        let method = reqwest::Method::from_bytes(case.method.as_bytes()).expect("method");
        let mut request = app.client.request(method, app.url(&path));
        if let Some((content_type, body)) = &case.body {
            request = request
                .header("content-type", *content_type)
                .body(body.clone());
        }
        let response = request.send().await.expect("request");
        let status = response.status().as_u16();
        let body: serde_json::Value = response.json().await.unwrap_or_default();
        assert_ne!(status, 405, "{} {path}: {body}", case.method);
        assert!(
            status != 404 || body["type"] != NO_ROUTE,
            "{} {path} is documented but not routed: {body}",
            case.method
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
