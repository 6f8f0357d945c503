//! No token value ever reaches the log: the whole role matrix and a page sign-in run with every
//! log line captured, and no token (nor its secret part) appears in them.
//!
//! A binary of its own, not a module of `tests/it`: it installs the process-wide tracing
//! subscriber (at `trace` level, writing into memory). In the shared binary that subscriber
//! would capture, and slow down, every other test's servers, and a test there that installed
//! one first would leave this test without its log.

#[path = "it/harness/mod.rs"]
mod harness;

use std::sync::{Arc, Mutex};

use harness::{TestApp, operations};

/// Everything logged by this test binary.
#[derive(Clone, Default)]
struct Captured(Arc<Mutex<Vec<u8>>>);

impl std::io::Write for Captured {
    fn write(&mut self, buf: &[u8]) -> std::io::Result<usize> {
        if let Ok(mut log) = self.0.lock() {
            log.extend_from_slice(buf);
        }
        Ok(buf.len())
    }
    fn flush(&mut self) -> std::io::Result<()> {
        Ok(())
    }
}

fn capture_logs() -> Captured {
    static LOG: std::sync::OnceLock<Captured> = std::sync::OnceLock::new();
    LOG.get_or_init(|| {
        let captured = Captured::default();
        let writer = captured.clone();
        tracing_subscriber::fmt()
            .with_env_filter("trace")
            .with_writer(move || writer.clone())
            .try_init()
            .expect("this binary installs the only tracing subscriber");
        captured
    })
    .clone()
}

#[tokio::test]
async fn no_token_value_reaches_the_log() {
    let log = capture_logs();
    let app = TestApp::spawn().await;
    let tokens = operations::run_matrix(&app).await;

    // Sign in through the page too, so the session path is in the log.
    let signin = reqwest::Client::new()
        .post(app.url("/signin"))
        .form(&[("token", tokens.technician.as_str()), ("next", "/")])
        .send()
        .await
        .expect("signin");
    assert!(signin.status().is_success() || signin.status().is_redirection());

    let text =
        String::from_utf8_lossy(&log.0.lock().map(|l| l.clone()).unwrap_or_default()).into_owned();
    assert!(
        text.len() > 1000,
        "the log captured the run ({} bytes)",
        text.len()
    );
    for token in [
        &tokens.reader,
        &tokens.technician,
        &tokens.admin,
        &tokens.revoked,
    ] {
        assert!(
            !text.contains(token.as_str()),
            "a token value appeared in the log"
        );
        assert!(
            !text.contains(&token[6..]),
            "a token's secret part appeared in the log"
        );
    }
}
