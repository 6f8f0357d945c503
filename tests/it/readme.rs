//! The README's curl examples, run verbatim (but for the port) against a fresh server, in
//! order: every one must succeed, except the one that shows an error, which must show it.

use crate::harness::TestApp;
use sha2::{Digest, Sha256};

/// The shell blocks of the README's "Using it with curl" section, with the heading above each.
fn curl_blocks() -> Vec<(String, String)> {
    let readme = std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/README.md"))
        .expect("README.md");
    let start = readme.find("## Using it with curl").expect("curl section");
    let end = readme[start..]
        .find("\n## Trace formats")
        .map_or(readme.len(), |i| start + i);
    let mut blocks = Vec::new();
    let mut heading = String::new();
    let mut lines = readme[start..end].lines();
    while let Some(line) = lines.next() {
        if line.starts_with('#') {
            heading = line.to_owned();
        }
        if line.trim() == "```sh" {
            let body: Vec<&str> = lines.by_ref().take_while(|l| l.trim() != "```").collect();
            blocks.push((heading.clone(), body.join("\n")));
        }
    }
    blocks
}

#[tokio::test]
async fn readme_curl_examples_work_verbatim() {
    // A server of its own: the README's commands name the ids a fresh database gives.
    let app = TestApp::spawn().await;
    let address = app.base.trim_start_matches("http://").to_owned();
    let blocks = curl_blocks();
    // Run where the README's relative paths work, without writing into the repository.
    let work = tempfile::tempdir().expect("temp dir");
    std::os::unix::fs::symlink(
        concat!(env!("CARGO_MANIFEST_DIR"), "/examples"),
        work.path().join("examples"),
    )
    .expect("symlink");
    assert!(blocks.len() >= 8, "found {} curl blocks", blocks.len());
    // The README's blocks run in one shell, in order, as a user pastes them; a marker line
    // between them splits the output again.
    std::fs::write(
        work.path().join("rrlab.sqlite.admin-token"),
        format!("{}\n", app.admin_token),
    )
    .expect("token file");
    const MARK: &str = "=====rrlab-readme-block=====";
    let script: String = blocks
        .iter()
        .map(|(_, block)| {
            format!(
                "{}\necho\necho {MARK}\n",
                block.replace("localhost:8080", &address)
            )
        })
        .collect();
    let output = tokio::process::Command::new("bash")
        .args(["-euo", "pipefail", "-c", &script])
        .current_dir(work.path())
        .output()
        .await
        .expect("bash");
    let stdout = String::from_utf8_lossy(&output.stdout).into_owned();
    assert!(
        output.status.success(),
        "the README's commands failed: {}",
        String::from_utf8_lossy(&output.stderr)
    );
    let outputs: Vec<String> = stdout.split(MARK).map(str::to_owned).collect();
    assert_eq!(outputs.len(), blocks.len() + 1, "every block ran");
    for ((heading, block), stdout) in blocks.iter().zip(&outputs) {
        let problem = stdout
            .find("\"type\":\"urn:rrlab:problem")
            .map(|at| &stdout[at.saturating_sub(20)..(at + 400).min(stdout.len())]);
        assert!(
            !stdout.contains("urn:rrlab:problem:internal"),
            "{heading}: a server error: {problem:?}"
        );
        if heading.contains("When something is wrong") {
            assert!(
                stdout.contains("\"line\":7") && stdout.contains("\"column\":2"),
                "the bad-cell example names line 7, column 2: {problem:?}"
            );
        } else {
            assert!(
                problem.is_none(),
                "{heading}\n{block}\nanswered with a problem: {problem:?}"
            );
        }
    }
    let all = outputs.join("\n");
    let example = std::fs::read(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/examples/pendulum.csv"
    ))
    .expect("example");
    let digest = hex::encode(Sha256::digest(&example));
    assert!(
        all.contains(&format!("{digest}  -")),
        "`/raw | sha256sum` prints the example's SHA-256"
    );
    assert!(
        all.contains("\"model\":\"drum_coastdown\""),
        "the joint drum fit ran"
    );
    assert!(
        all.contains("\"name\":\"tau_s\""),
        "the joint drum fit identified τ"
    );
    assert!(
        all.contains("\"code\":\"structured_residuals\"")
            && all.contains("\"label_class_indicative\":\"none\""),
        "the wrong contact patch was flagged and left unclassified"
    );
    assert!(
        all.contains("TRK-0042 is lower than TRK-0043"),
        "the comparison gave its verdict"
    );
    assert!(
        all.contains("HTTP 202") && all.contains("\"job_id\":1") && all.contains("\"items\":[{"),
        "the batch example is queued, and its first outcome is there two seconds later"
    );
    assert!(
        all.contains("\"status\":\"ready\"")
            && all.contains("route=\"/api/v1/health/ready\",status=\"200\"} 1"),
        "readiness answered and /metrics counted it"
    );
    assert!(
        all.contains("\"model\":\"sae_j2452_coastdown\"") && all.contains("\"name\":\"alpha\""),
        "the J2452 campaign was fitted with its exponents"
    );
    assert!(
        all.matches("200 application/vnd.openxmlformats-officedocument.spreadsheetml.sheet")
            .count()
            == 2,
        "both workbooks were written"
    );
    assert!(
        all.contains("\"not_recorded\":[") && all.contains("\"machine\":{\"rig_id\":\"drum-2m\""),
        "the test report of the drum fit"
    );
    assert!(
        all.contains("\"job_id\":2") && all.contains("\"totals\":{\"selected\":"),
        "the re-analysis was queued and reports"
    );
    assert!(
        all.contains("\"uncertainty_budget\":{\"parameter\":\"cr1\"")
            && all.contains("\"combined_uncertainty_runs\":1"),
        "the fit on the rig with uncertainties has a budget, and the history weights by it"
    );
    assert!(
        all.contains("\"alignment_id\":1") && all.contains("\"sigma_m_ok\":true"),
        "the alignment campaign was fitted and applies"
    );
    assert!(
        all.contains("\"file_format\":\"mdf4\"") && all.contains("\"file_format\":\"vbo\""),
        "the DAQ files were read"
    );
    assert!(
        all.contains("\"window_s\":{\"1\":[0.0,15.0]}"),
        "the windowed re-fit stored its window"
    );
    assert!(
        all.contains("\"model\":\"drum_coastdown\"") && all.contains("\"next_after\""),
        "the fit list answered"
    );
    assert!(
        all.contains("\"name\":\"DAQ bench 4\"") && all.contains("HTTP 204"),
        "the token API answered"
    );
    assert_eq!(
        all.matches("\"trace_id\":7,").count(),
        2,
        "the retried upload answered trace 7 twice"
    );
    for figure in ["trace.svg", "swings.svg", "force.svg", "history.svg"] {
        let svg = std::fs::read_to_string(work.path().join(figure)).unwrap_or_default();
        assert!(svg.starts_with("<svg"), "{figure} is an SVG");
    }
}
