//! Browser harness: a real headless Chromium, driven over WebDriver through `chromedriver`
//! (Debian packages `chromium` and `chromium-driver`), for tests that use the pages as a
//! person would.
//!
//! ```ignore
//! let Some(browser) = harness::browser::start().await else { return };
//! browser.goto(&app.url("/")).await;
//! browser.fill("#name", "drum 3").await;
//! browser.click("button[type=submit]").await;
//! browser.wait_for("#result", Duration::from_secs(10)).await;
//! browser.screenshot("upload-result").await;
//! browser.close().await;
//! ```
//!
//! Without chromium or chromedriver, [`start`] prints why and returns `None`, so the test
//! passes as skipped; with `RRLAB_REQUIRE_BROWSER=1` (set by CI) it panics instead.
//! `RRLAB_CHROMEDRIVER` and `RRLAB_CHROMIUM` name the binaries where `PATH` would not find them.
//!
//! Every call has a timeout, and every failure panics with a message that says what was
//! being done. The driver runs in a process group of its own, and dropping a [`Browser`]
//! (a test that panicked) ends the session and kills that group.

#![expect(dead_code, reason = "only the browser test uses these helpers")]

use std::future::Future;
use std::io::{Read, Write};
use std::net::{Ipv4Addr, SocketAddr, TcpListener, TcpStream};
use std::os::unix::process::CommandExt;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use fantoccini::elements::Element;
use fantoccini::{Client, ClientBuilder, Locator};
use hyper_util::client::legacy::connect::HttpConnector;
use serde_json::{Value, json};

/// How long one browser command may take.
pub const CALL_TIMEOUT: Duration = Duration::from_secs(20);
/// How long the driver may take to listen and the browser to open a session.
pub const START_TIMEOUT: Duration = Duration::from_secs(30);
/// The printed (and, when required, panicked) message when no browser is installed.
pub const SKIP_MESSAGE: &str =
    "browser test skipped: chromium/chromedriver not installed; .ci/run installs them";

/// Width and height of the browser window, in CSS pixels.
pub const WINDOW: (u32, u32) = (1280, 900);

/// Flags that headless Chromium needs as root on a machine without outside network.
const CHROMIUM_FLAGS: &[&str] = &[
    "--headless",
    "--no-sandbox",
    "--disable-gpu",
    "--disable-quic",
    "--no-first-run",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
    "--disable-dev-shm-usage",
    "--disable-extensions",
    "--no-default-browser-check",
    "--password-store=basic",
    "--use-mock-keychain",
];

/// A running chromedriver with one open session on a headless Chromium.
pub struct Browser {
    client: Option<Client>,
    session_id: Option<String>,
    driver: Option<Child>,
    port: u16,
    dir: tempfile::TempDir,
}

/// Starts a browser, or returns `None` (after saying why on stderr) where chromium or
/// chromedriver is not installed. Panics instead when `RRLAB_REQUIRE_BROWSER=1`.
pub async fn start() -> Option<Browser> {
    start_with_env(|key| std::env::var(key).ok()).await
}

/// [`start`], reading the variables (`PATH`, `RRLAB_CHROMEDRIVER`, `RRLAB_CHROMIUM`,
/// `RRLAB_REQUIRE_BROWSER`) through `var` instead of the process environment, so a test can
/// check the skip without changing the environment of the tests beside it.
pub async fn start_with_env(var: impl Fn(&str) -> Option<String>) -> Option<Browser> {
    let Some((driver, chromium)) = locate(&var) else {
        if var("RRLAB_REQUIRE_BROWSER").is_some_and(|v| v == "1") {
            panic!("{SKIP_MESSAGE} (RRLAB_REQUIRE_BROWSER=1, so this is a failure)");
        }
        // Straight to the stderr handle: libtest captures `eprintln!` of passing tests, and a
        // skip should show in plain `cargo test` output.
        let _ = writeln!(std::io::stderr(), "{SKIP_MESSAGE}");
        return None;
    };
    Some(Browser::launch(&driver, &chromium).await)
}

/// The chromedriver and chromium binaries: from `RRLAB_CHROMEDRIVER` / `RRLAB_CHROMIUM` where
/// set (a path that is not an executable file counts as missing), else found on `PATH`.
pub fn locate(var: &impl Fn(&str) -> Option<String>) -> Option<(PathBuf, PathBuf)> {
    let path = var("PATH").unwrap_or_default();
    let find = |override_var: &str, names: &[&str]| -> Option<PathBuf> {
        if let Some(given) = var(override_var).filter(|v| !v.is_empty()) {
            let given = PathBuf::from(given);
            return is_executable(&given).then_some(given);
        }
        std::env::split_paths(&path)
            .flat_map(|dir| names.iter().map(move |name| dir.join(name)))
            .find(|candidate| is_executable(candidate))
    };
    let driver = find("RRLAB_CHROMEDRIVER", &["chromedriver"])?;
    let chromium = find(
        "RRLAB_CHROMIUM",
        &[
            "chromium",
            "chromium-browser",
            "google-chrome",
            "google-chrome-stable",
        ],
    )?;
    Some((driver, chromium))
}

fn is_executable(path: &Path) -> bool {
    use std::os::unix::fs::PermissionsExt;
    path.metadata()
        .is_ok_and(|m| m.is_file() && m.permissions().mode() & 0o111 != 0)
}

/// Runs `what` with a deadline; panics naming the step on timeout.
async fn timed<T>(what: &str, limit: Duration, fut: impl Future<Output = T>) -> T {
    match tokio::time::timeout(limit, fut).await {
        Ok(value) => value,
        Err(_) => panic!("browser: {what} did not finish within {limit:?}"),
    }
}

fn free_port() -> u16 {
    TcpListener::bind((Ipv4Addr::LOCALHOST, 0))
        .and_then(|l| l.local_addr())
        .expect("browser: no free local port for chromedriver")
        .port()
}

impl Browser {
    async fn launch(driver: &Path, chromium: &Path) -> Browser {
        let dir = tempfile::Builder::new()
            .prefix("rrlab-browser-")
            .tempdir()
            .expect("browser: temp dir");
        let profile = dir.path().join("profile");
        std::fs::create_dir(&profile).expect("browser: profile dir");
        let log_path = dir.path().join("chromedriver.log");
        let port = free_port();
        let log = std::fs::File::create(&log_path).expect("browser: chromedriver log file");
        let child = Command::new(driver)
            .arg(format!("--port={port}"))
            .arg(format!("--log-path={}", log_path.display()))
            .stdin(Stdio::null())
            .stdout(log.try_clone().expect("browser: log handle"))
            .stderr(log)
            // Its own process group, so Drop can end chromedriver and every chromium process.
            .process_group(0)
            .spawn()
            .unwrap_or_else(|e| panic!("browser: cannot run {}: {e}", driver.display()));
        let mut browser = Browser {
            client: None,
            session_id: None,
            driver: Some(child),
            port,
            dir,
        };
        browser.wait_until_listening(driver);

        let mut args: Vec<String> = CHROMIUM_FLAGS.iter().map(|s| s.to_string()).collect();
        args.push(format!("--user-data-dir={}", profile.display()));
        args.push(format!("--window-size={},{}", WINDOW.0, WINDOW.1));
        let capabilities = json!({
            "browserName": "chrome",
            "pageLoadStrategy": "normal",
            "timeouts": { "pageLoad": 30_000, "script": 10_000, "implicit": 0 },
            "goog:chromeOptions": {
                "binary": chromium.to_string_lossy(),
                "args": args,
            },
        });
        let Value::Object(capabilities) = capabilities else {
            unreachable!()
        };
        let url = format!("http://127.0.0.1:{port}");
        let connected = tokio::time::timeout(
            START_TIMEOUT,
            ClientBuilder::new(HttpConnector::new())
                .capabilities(capabilities)
                .connect(&url),
        )
        .await;
        let client = match connected {
            Ok(Ok(client)) => client,
            Ok(Err(e)) => panic!(
                "browser: chromedriver could not start {}: {e}\n{}",
                chromium.display(),
                browser.driver_log()
            ),
            Err(_) => panic!(
                "browser: no session within {START_TIMEOUT:?}\n{}",
                browser.driver_log()
            ),
        };
        browser.session_id = timed("session id", CALL_TIMEOUT, client.session_id())
            .await
            .ok()
            .flatten();
        browser.client = Some(client);
        browser.size_viewport().await;
        browser
    }

    /// Makes the viewport (what a screenshot shows) WINDOW, not the window with its frame.
    async fn size_viewport(&self) {
        let frame = self
            .execute(
                "return [window.outerWidth - window.innerWidth, window.outerHeight - window.innerHeight];",
                vec![],
            )
            .await;
        let extra = |i: usize| frame[i].as_u64().unwrap_or(0) as u32;
        let (width, height) = (WINDOW.0 + extra(0), WINDOW.1 + extra(1));
        timed(
            "set window size",
            CALL_TIMEOUT,
            self.client().set_window_size(width, height),
        )
        .await
        .unwrap_or_else(|e| panic!("browser: set window size {width}x{height}: {e}"));
    }

    /// Waits until chromedriver accepts connections, or panics with its log.
    fn wait_until_listening(&mut self, driver: &Path) {
        let addr = SocketAddr::from((Ipv4Addr::LOCALHOST, self.port));
        let deadline = Instant::now() + START_TIMEOUT;
        loop {
            if TcpStream::connect_timeout(&addr, Duration::from_millis(200)).is_ok() {
                return;
            }
            if let Some(status) = self
                .driver
                .as_mut()
                .and_then(|c| c.try_wait().ok().flatten())
            {
                panic!(
                    "browser: {} exited ({status}) before listening\n{}",
                    driver.display(),
                    self.driver_log()
                );
            }
            if Instant::now() > deadline {
                panic!(
                    "browser: chromedriver not listening on {addr} within {START_TIMEOUT:?}\n{}",
                    self.driver_log()
                );
            }
            std::thread::sleep(Duration::from_millis(25));
        }
    }

    /// The tail of chromedriver's log, for panic messages.
    fn driver_log(&self) -> String {
        let text =
            std::fs::read_to_string(self.dir.path().join("chromedriver.log")).unwrap_or_default();
        let lines: Vec<&str> = text.lines().collect();
        let tail = lines[lines.len().saturating_sub(40)..].join("\n");
        format!("--- chromedriver log (last 40 lines) ---\n{tail}")
    }

    /// The process id of chromedriver, which is also the id of the process group that holds
    /// it and the Chromium processes it started.
    pub fn driver_pid(&self) -> u32 {
        self.driver.as_ref().map_or(0, Child::id)
    }

    /// The underlying fantoccini client, for anything this harness does not wrap.
    pub fn client(&self) -> &Client {
        self.client.as_ref().expect("browser: already closed")
    }

    /// Opens `url` and waits for the page to load.
    pub async fn goto(&self, url: &str) {
        timed(
            &format!("goto {url}"),
            CALL_TIMEOUT,
            self.client().goto(url),
        )
        .await
        .unwrap_or_else(|e| panic!("browser: goto {url}: {e}"));
    }

    /// The current page's URL.
    pub async fn current_url(&self) -> String {
        timed("current_url", CALL_TIMEOUT, self.client().current_url())
            .await
            .unwrap_or_else(|e| panic!("browser: current_url: {e}"))
            .to_string()
    }

    /// The page's title.
    pub async fn title(&self) -> String {
        timed("title", CALL_TIMEOUT, self.client().title())
            .await
            .unwrap_or_else(|e| panic!("browser: title: {e}"))
    }

    /// The first element matching `css` now; panics if there is none.
    pub async fn find(&self, css: &str) -> Element {
        let found = timed(
            &format!("find {css}"),
            CALL_TIMEOUT,
            self.client().find(Locator::Css(css)),
        )
        .await;
        match found {
            Ok(element) => element,
            Err(e) => panic!("browser: find {css:?} on {}: {e}", self.url_for_msg().await),
        }
    }

    /// Waits up to `timeout` for an element matching `css` to appear, and returns it.
    pub async fn wait_for(&self, css: &str, timeout: Duration) -> Element {
        let waited = self
            .client()
            .wait()
            .at_most(timeout)
            .every(Duration::from_millis(50))
            .for_element(Locator::Css(css));
        match timed(&format!("wait_for {css}"), timeout + CALL_TIMEOUT, waited).await {
            Ok(element) => element,
            Err(e) => panic!(
                "browser: {css:?} did not appear within {timeout:?} on {}: {e}",
                self.url_for_msg().await
            ),
        }
    }

    /// How many elements match `css` now.
    pub async fn count(&self, css: &str) -> usize {
        timed(
            &format!("count {css}"),
            CALL_TIMEOUT,
            self.client().find_all(Locator::Css(css)),
        )
        .await
        .unwrap_or_else(|e| panic!("browser: count {css:?}: {e}"))
        .len()
    }

    /// Clears the text field matching `css` and types `text` into it.
    pub async fn fill(&self, css: &str, text: &str) {
        let element = self.find(css).await;
        timed(&format!("clear {css}"), CALL_TIMEOUT, element.clear())
            .await
            .unwrap_or_else(|e| panic!("browser: clear {css:?}: {e}"));
        timed(
            &format!("type into {css}"),
            CALL_TIMEOUT,
            element.send_keys(text),
        )
        .await
        .unwrap_or_else(|e| panic!("browser: type into {css:?}: {e}"));
    }

    /// Chooses the `<option value="value">` of the `<select>` matching `css` (fires `change`).
    pub async fn select_option(&self, css: &str, value: &str) {
        let element = self.find(css).await;
        timed(
            &format!("select {value} in {css}"),
            CALL_TIMEOUT,
            element.select_by_value(value),
        )
        .await
        .unwrap_or_else(|e| panic!("browser: select value {value:?} in {css:?}: {e}"));
    }

    /// Puts the local file `path` into the `<input type=file>` matching `css`.
    /// (WebDriver uploads by typing the absolute path into the input.)
    pub async fn upload_file(&self, css: &str, path: impl AsRef<Path>) {
        let path = path.as_ref();
        let absolute = std::fs::canonicalize(path)
            .unwrap_or_else(|e| panic!("browser: upload file {}: {e}", path.display()));
        let absolute = absolute
            .to_str()
            .unwrap_or_else(|| panic!("browser: upload path is not UTF-8: {}", path.display()));
        let element = self.find(css).await;
        timed(
            &format!("upload into {css}"),
            CALL_TIMEOUT,
            element.send_keys(absolute),
        )
        .await
        .unwrap_or_else(|e| panic!("browser: upload {absolute} into {css:?}: {e}"));
    }

    /// Clicks the element matching `css`. A click that submits a form returns once the next
    /// page has loaded (page load strategy "normal"); use [`Browser::wait_for`] for script-driven
    /// updates.
    pub async fn click(&self, css: &str) {
        let element = self.find(css).await;
        timed(&format!("click {css}"), CALL_TIMEOUT, element.click())
            .await
            .unwrap_or_else(|e| panic!("browser: click {css:?}: {e}"));
    }

    /// The visible text of the element matching `css`.
    pub async fn text(&self, css: &str) -> String {
        let element = self.find(css).await;
        timed(&format!("text of {css}"), CALL_TIMEOUT, element.text())
            .await
            .unwrap_or_else(|e| panic!("browser: text of {css:?}: {e}"))
    }

    /// The attribute `name` of the element matching `css` (`None` when it has none).
    pub async fn attribute(&self, css: &str, name: &str) -> Option<String> {
        let element = self.find(css).await;
        timed(
            &format!("attribute {name} of {css}"),
            CALL_TIMEOUT,
            element.attr(name),
        )
        .await
        .unwrap_or_else(|e| panic!("browser: attribute {name:?} of {css:?}: {e}"))
    }

    /// The current value (the DOM property, as typed or chosen) of the field matching `css`.
    pub async fn value(&self, css: &str) -> Option<String> {
        let element = self.find(css).await;
        timed(
            &format!("value of {css}"),
            CALL_TIMEOUT,
            element.prop("value"),
        )
        .await
        .unwrap_or_else(|e| panic!("browser: value of {css:?}: {e}"))
    }

    /// Runs JavaScript in the page and returns its result.
    pub async fn execute(&self, script: &str, args: Vec<Value>) -> Value {
        timed("execute", CALL_TIMEOUT, self.client().execute(script, args))
            .await
            .unwrap_or_else(|e| panic!("browser: execute script: {e}"))
    }

    /// Saves a PNG of the viewport to `target/browser-screenshots/<name>.png` (under the
    /// crate's manifest dir) and returns its path.
    pub async fn screenshot(&self, name: &str) -> PathBuf {
        let png = timed("screenshot", CALL_TIMEOUT, self.client().screenshot())
            .await
            .unwrap_or_else(|e| panic!("browser: screenshot {name}: {e}"));
        let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("target/browser-screenshots");
        std::fs::create_dir_all(&dir)
            .unwrap_or_else(|e| panic!("browser: create {}: {e}", dir.display()));
        let path = dir.join(format!("{name}.png"));
        std::fs::write(&path, png)
            .unwrap_or_else(|e| panic!("browser: write {}: {e}", path.display()));
        path
    }

    /// Ends the session (closing Chromium) and stops chromedriver.
    pub async fn close(mut self) {
        if let Some(client) = self.client.take() {
            let closed = tokio::time::timeout(CALL_TIMEOUT, client.close()).await;
            if matches!(closed, Ok(Ok(()))) {
                self.session_id = None;
            }
        }
        // Drop does the rest: the session if it is still open, then the process group.
    }

    async fn url_for_msg(&self) -> String {
        match tokio::time::timeout(Duration::from_secs(2), self.client().current_url()).await {
            Ok(Ok(url)) => url.to_string(),
            _ => "(url unknown)".to_string(),
        }
    }

    /// `DELETE /session/<id>` over a plain blocking socket: works in Drop, even while the
    /// async runtime is being torn down by a panicking test.
    fn delete_session_blocking(&self, id: &str) {
        let addr = SocketAddr::from((Ipv4Addr::LOCALHOST, self.port));
        let Ok(mut stream) = TcpStream::connect_timeout(&addr, Duration::from_secs(1)) else {
            return;
        };
        let _ = stream.set_read_timeout(Some(Duration::from_secs(10)));
        let _ = stream.set_write_timeout(Some(Duration::from_secs(2)));
        let request = format!(
            "DELETE /session/{id} HTTP/1.1\r\nHost: 127.0.0.1:{}\r\nContent-Length: 0\r\nConnection: close\r\n\r\n",
            self.port
        );
        if stream.write_all(request.as_bytes()).is_err() {
            return;
        }
        // chromedriver keeps the connection open despite `Connection: close`: read just the
        // headers and the Content-Length body, then hang up.
        let mut answer = Vec::new();
        let mut chunk = [0u8; 1024];
        while let Ok(n @ 1..) = stream.read(&mut chunk) {
            answer.extend_from_slice(&chunk[..n]);
            let text = String::from_utf8_lossy(&answer);
            if let Some((head, body)) = text.split_once("\r\n\r\n") {
                let length = head
                    .lines()
                    .find_map(|l| {
                        let (k, v) = l.split_once(':')?;
                        k.eq_ignore_ascii_case("content-length")
                            .then(|| v.trim().parse().ok())?
                    })
                    .unwrap_or(0usize);
                if body.len() >= length {
                    return;
                }
            }
        }
    }
}

impl Drop for Browser {
    fn drop(&mut self) {
        if let Some(id) = self.session_id.take() {
            self.delete_session_blocking(&id);
        }
        if let Some(mut child) = self.driver.take() {
            // The group holds chromedriver and every Chromium process it started.
            let group = child.id() as libc::pid_t;
            // SAFETY: kill(2) with a negative pid signals the process group we created.
            unsafe {
                libc::kill(-group, libc::SIGKILL);
            }
            let _ = child.kill();
            let _ = child.wait();
        }
    }
}
