//! The real `rrlab` binary as a child process, for tests that kill or signal it: start it on a
//! database, wait until it answers, and get a client that sends its first-start admin token.

use std::process::Stdio;
use std::time::{Duration, Instant};

use tokio::process::{Child, Command};

use super::{POLL_INTERVAL, START_TIMEOUT};

/// A running server process.
pub struct ServerProcess {
    /// The child; killed when dropped.
    pub child: Child,
    /// `http://127.0.0.1:port`.
    pub base: String,
    /// A client that sends the admin token.
    pub client: reqwest::Client,
}

/// Starts `binary` (pass `env!("CARGO_BIN_EXE_rrlab")`) on `database` at a free loopback port,
/// and returns once it answers its health route. Its stderr goes to `<database>.server.log`,
/// which the panic messages show.
pub async fn start(binary: &str, database: &std::path::Path) -> ServerProcess {
    start_with_args(binary, database, &[]).await
}

/// [`start`] with extra command-line arguments (limits, timeouts).
pub async fn start_with_args(
    binary: &str,
    database: &std::path::Path,
    args: &[&str],
) -> ServerProcess {
    start_with(binary, database, args, "warn").await
}

/// [`start`] with extra arguments and a log filter (`RUST_LOG`).
pub async fn start_with(
    binary: &str,
    database: &std::path::Path,
    args: &[&str],
    log_filter: &str,
) -> ServerProcess {
    start_with_env(binary, database, args, log_filter, &[]).await
}

/// [`start_with`] with environment variables for the server (the `AWS_*` settings of an S3
/// blob store, say).
pub async fn start_with_env(
    binary: &str,
    database: &std::path::Path,
    args: &[&str],
    log_filter: &str,
    env: &[(&str, &str)],
) -> ServerProcess {
    let token_file = rrlab::app::admin_token_file(&rrlab::config::Config::for_database(database));
    let mut all: Vec<String> = args.iter().map(|a| (*a).to_owned()).collect();
    all.extend(suite_blob_store(database, args));
    spawn(
        binary,
        database.as_os_str(),
        &server_log(database),
        &token_file,
        &all,
        log_filter,
        env,
    )
    .await
}

/// One of several instances on a shared database (a PostgreSQL URL): its log goes to
/// `folder/<name>.log`, and the instances share the admin token file `folder/admin-token`
/// (the first to start on the empty database writes it).
pub async fn start_instance(
    binary: &str,
    database: &str,
    folder: &std::path::Path,
    name: &str,
    args: &[&str],
    env: &[(&str, &str)],
) -> ServerProcess {
    let token_file = folder.join("admin-token");
    let mut all: Vec<String> = args.iter().map(|a| (*a).to_owned()).collect();
    all.push("--admin-token-file".to_owned());
    all.push(token_file.display().to_string());
    let log = folder.join(format!("{name}.log"));
    spawn(
        binary,
        std::ffi::OsStr::new(database),
        &log,
        &token_file,
        &all,
        "warn",
        env,
    )
    .await
}

/// [`start_instance`] on a database that has its tokens already: `token` is written to the
/// instance's token file (owner-only, as the server requires) for its client.
pub async fn start_instance_with_token(
    binary: &str,
    database: &str,
    folder: &std::path::Path,
    token: &str,
    args: &[&str],
    env: &[(&str, &str)],
) -> ServerProcess {
    use std::io::Write;
    #[cfg(unix)]
    use std::os::unix::fs::OpenOptionsExt;
    let mut options = std::fs::OpenOptions::new();
    options.write(true).create_new(true);
    #[cfg(unix)]
    options.mode(0o600);
    let mut file = options
        .open(folder.join("admin-token"))
        .expect("token file");
    writeln!(file, "{token}").expect("token written");
    start_instance(binary, database, folder, "server", args, env).await
}

/// Starts the binary and waits for its health route; see [`start`].
async fn spawn(
    binary: &str,
    database: &std::ffi::OsStr,
    log_path: &std::path::Path,
    token_file: &std::path::Path,
    args: &[String],
    log_filter: &str,
    env: &[(&str, &str)],
) -> ServerProcess {
    let log_path = log_path.to_owned();
    let port = std::net::TcpListener::bind("127.0.0.1:0")
        .and_then(|l| l.local_addr())
        .map(|a| a.port())
        .expect("port");
    let log = std::fs::OpenOptions::new()
        .create(true)
        .append(true)
        .open(&log_path)
        .expect("server log file");
    let mut child = Command::new(binary)
        .arg("--database")
        .arg(database)
        .arg("--bind")
        .arg(format!("127.0.0.1:{port}"))
        .args(args)
        .env("RUST_LOG", log_filter)
        .envs(env.iter().copied())
        .stdout(Stdio::null())
        .stderr(log)
        .kill_on_drop(true)
        .spawn()
        .expect("start rrlab");
    let base = format!("http://127.0.0.1:{port}");
    let probe = reqwest::Client::new();
    let deadline = Instant::now() + START_TIMEOUT;
    loop {
        if probe
            .get(format!("{base}/api/v1/health"))
            .send()
            .await
            .is_ok_and(|r| r.status().is_success())
        {
            break;
        }
        if let Ok(Some(status)) = child.try_wait() {
            panic!(
                "rrlab exited ({status}) before answering on {base}; its log:\n{}",
                std::fs::read_to_string(&log_path).unwrap_or_default()
            );
        }
        assert!(
            Instant::now() < deadline,
            "rrlab did not answer {base}/api/v1/health within {START_TIMEOUT:?}; its log:\n{}",
            std::fs::read_to_string(&log_path).unwrap_or_default()
        );
        tokio::time::sleep(POLL_INTERVAL).await;
    }
    let token = std::fs::read_to_string(token_file)
        .expect("token file")
        .trim()
        .to_owned();
    let client = reqwest::Client::builder()
        .default_headers(
            [(
                reqwest::header::AUTHORIZATION,
                format!("Bearer {token}").parse().expect("header"),
            )]
            .into_iter()
            .collect(),
        )
        .timeout(Duration::from_secs(60))
        .pool_max_idle_per_host(32)
        .build()
        .expect("client");
    ServerProcess {
        child,
        base,
        client,
    }
}

/// `--blob-store` for the suite's blob store ([`super::BLOB_STORE_VAR`]), unless the test
/// names one itself.
fn suite_blob_store(database: &std::path::Path, args: &[&str]) -> Vec<String> {
    if args.contains(&"--blob-store") {
        return Vec::new();
    }
    let dir = database.parent().unwrap_or(std::path::Path::new("."));
    super::blob_store_under_test(dir)
        .map(|store| vec!["--blob-store".to_owned(), store.to_string()])
        .unwrap_or_default()
}

/// The file the server's stderr goes to.
pub fn server_log(database: &std::path::Path) -> std::path::PathBuf {
    let mut name = database.as_os_str().to_owned();
    name.push(".server.log");
    name.into()
}

/// Bytes the process `pid` has read so far, from sockets and files alike (`rchar` of
/// `/proc/<pid>/io`).
pub fn bytes_read(pid: u32) -> u64 {
    let io = std::fs::read_to_string(format!("/proc/{pid}/io"))
        .unwrap_or_else(|e| panic!("/proc/{pid}/io: {e}"));
    io.lines()
        .find_map(|line| line.strip_prefix("rchar:"))
        .and_then(|n| n.trim().parse().ok())
        .unwrap_or_else(|| panic!("no rchar in /proc/{pid}/io"))
}

impl ServerProcess {
    /// Registers what a test needs (tyres, rigs), asserting each is created.
    pub async fn register(&self, items: &[(&str, serde_json::Value)]) {
        for (path, body) in items {
            let status = self
                .client
                .post(format!("{}{path}", self.base))
                .json(body)
                .send()
                .await
                .expect("post")
                .status();
            assert_eq!(status, 201, "{path}");
        }
    }
}

/// The standard pendulum set-up of the process tests: tyre `T1` and pendulum rig `P1`.
pub fn pendulum_register() -> Vec<(&'static str, serde_json::Value)> {
    vec![
        (
            "/api/v1/tyres",
            serde_json::json!({"tyre_id": "T1", "class": "C3"}),
        ),
        (
            "/api/v1/rigs",
            serde_json::json!({"rig_id": "P1", "kind": "pendulum", "mass_kg": 8000.0, "cg_offset_m": 0.25,
                "inertia_cm_kg_m2": 800.0, "rolling_radius_m": 0.52, "test_tyres": 2}),
        ),
    ]
}
