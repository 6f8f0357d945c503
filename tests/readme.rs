//! The README's curl examples, run verbatim (but for the port) against a fresh server, in
//! order: every one must succeed, except the one that shows an error, which must show it.

mod common;

use common::TestApp;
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
    let mut outputs = Vec::new();
    for (heading, block) in &blocks {
        let script = block.replace("localhost:8080", &address);
        let output = tokio::process::Command::new("bash")
            .args(["-euo", "pipefail", "-c", &script])
            .current_dir(work.path())
            .output()
            .await
            .expect("bash");
        let stdout = String::from_utf8_lossy(&output.stdout).into_owned();
        assert!(
            output.status.success(),
            "{heading}\n{block}\nfailed: {}",
            String::from_utf8_lossy(&output.stderr)
        );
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
        outputs.push(stdout);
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
        all.contains("TRK-0042 is lower than TRK-0043"),
        "the comparison gave its verdict"
    );
    for figure in ["trace.svg", "swings.svg", "force.svg", "history.svg"] {
        let svg = std::fs::read_to_string(work.path().join(figure)).unwrap_or_default();
        assert!(svg.starts_with("<svg"), "{figure} is an SVG");
    }
}
