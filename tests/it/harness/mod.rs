//! Test harness: the real server on a random port, a real SQLite file in a temp dir, and a
//! real HTTP client. No component of ours is mocked.
//!
//! A test gets its server one of two ways:
//! - [`TestApp::spawn`] / [`TestApp::spawn_with`]: a server of its own on a fresh database,
//!   stopped when the test ends. For tests that count rows, change the settings, or need a
//!   first start.
//! - [`SharedServer::app`]: one server per module (a `static SharedServer`), started by the
//!   first test that asks and kept for the whole run. Tests on it use tyre and rig ids of their
//!   own, so they cannot see each other's data.
//!
//! Nothing here waits a fixed time: every wait polls the real condition (the health route, a
//! counter, a child process) against a deadline and panics saying what did not happen.

#![expect(dead_code, reason = "each test module uses part of the harness")]

pub mod browser;
pub mod operations;
pub mod postgres;
pub mod process;
pub mod s3;

use std::future::Future;
use std::net::SocketAddr;
use std::path::PathBuf;
use std::sync::{Mutex, OnceLock};
use std::time::{Duration, Instant};

use rrlab::config::Config;
use serde_json::{Value, json};
use tokio::sync::oneshot;

/// How long a server may take to open its database and answer its health route.
pub const START_TIMEOUT: Duration = Duration::from_secs(60);

/// How often [`wait_until`] looks again.
pub const POLL_INTERVAL: Duration = Duration::from_millis(5);

/// Polls `ready` until it gives a value, and returns that value; panics naming `what` when
/// `limit` passes first. The pause between polls is only the polling interval: the wait ends
/// as soon as the condition holds.
pub async fn wait_until<T, F, Fut>(what: &str, limit: Duration, mut ready: F) -> T
where
    F: FnMut() -> Fut,
    Fut: Future<Output = Option<T>>,
{
    let deadline = Instant::now() + limit;
    loop {
        if let Some(value) = ready().await {
            return value;
        }
        assert!(
            Instant::now() < deadline,
            "waited {limit:?} for {what}, in vain"
        );
        tokio::time::sleep(POLL_INTERVAL).await;
    }
}

/// A response's `Content-Type`, empty when it has none.
pub fn content_type(response: &reqwest::Response) -> String {
    response
        .headers()
        .get("content-type")
        .and_then(|v| v.to_str().ok())
        .unwrap_or_default()
        .to_owned()
}

/// A client that sends `token` as its bearer token.
pub fn client_with_token(token: &str) -> reqwest::Client {
    let mut headers = reqwest::header::HeaderMap::new();
    headers.insert(
        reqwest::header::AUTHORIZATION,
        format!("Bearer {token}").parse().expect("header"),
    );
    reqwest::Client::builder()
        .default_headers(headers)
        .build()
        .expect("client")
}

/// Reads the first-start admin token the server of `config` wrote.
fn read_admin_token(config: &Config) -> String {
    let file = rrlab::app::admin_token_file(config);
    let token = std::fs::read_to_string(&file)
        .unwrap_or_else(|e| panic!("no admin token file at {}: {e}", file.display()))
        .trim()
        .to_owned();
    assert!(
        !token.is_empty(),
        "the admin token file {} is empty",
        file.display()
    );
    token
}

/// A server of one test: stopped by [`TestApp::stop`], or cancelled with the test's runtime.
struct Owned {
    stop: Option<oneshot::Sender<()>>,
    server: Option<tokio::task::JoinHandle<anyhow::Result<()>>>,
    _dir: tempfile::TempDir,
}

/// A running server and what a test needs to talk to it.
pub struct TestApp {
    /// `http://127.0.0.1:port`.
    pub base: String,
    /// An HTTP client that sends the first-start admin token.
    pub client: reqwest::Client,
    /// The first-start admin token (read from its file, as an operator would).
    pub admin_token: String,
    /// The records database the server uses: a SQLite file, or (with
    /// `RRLAB_TEST_DATABASE=postgres`) a PostgreSQL URL.
    pub database: PathBuf,
    /// Where the server wrote its first-start admin token.
    pub admin_token_file: PathBuf,
    owned: Option<Owned>,
}

/// The ids [`TestApp::seed_register_as`] registered.
pub struct Seed {
    /// A C3 truck tyre.
    pub tyre: String,
    /// A pendulum rig (the reference truck rig).
    pub pendulum: String,
    /// A drum rig (2 m drum).
    pub drum: String,
}

impl Seed {
    /// The query of a pendulum upload of this seed's tyre on its pendulum rig.
    pub fn pendulum_query(&self) -> String {
        format!(
            "kind=pendulum&tyre_id={}&rig_id={}",
            self.tyre, self.pendulum
        )
    }
}

impl TestApp {
    /// Starts a server with default settings on a fresh database.
    pub async fn spawn() -> Self {
        Self::spawn_with(|_| {}).await
    }

    /// Starts a server with settings changed by `adjust`, on a fresh database.
    pub async fn spawn_with(adjust: impl FnOnce(&mut Config)) -> Self {
        let dir = tempfile::tempdir().expect("temp dir");
        let database = match database_under_test("app").await {
            Some(url) => PathBuf::from(url),
            None => dir.path().join("rrlab-test.sqlite"),
        };
        Self::spawn_in(dir, database, adjust).await
    }

    /// Starts a server on a fresh SQLite file whatever the suite runs on: for the tests about
    /// SQLite's own file (its backup, its size limit, rows edited behind the server's back in
    /// SQLite's SQL).
    pub async fn spawn_sqlite_with(adjust: impl FnOnce(&mut Config)) -> Self {
        let dir = tempfile::tempdir().expect("temp dir");
        let database = dir.path().join("rrlab-test.sqlite");
        Self::spawn_in(dir, database, adjust).await
    }

    /// Starts a server on the database file at `database` (which may hold data already),
    /// with settings changed by `adjust`.
    pub async fn spawn_on(database: PathBuf, adjust: impl FnOnce(&mut Config)) -> Self {
        let dir = tempfile::tempdir().expect("temp dir");
        Self::spawn_in(dir, database, adjust).await
    }

    async fn spawn_in(
        dir: tempfile::TempDir,
        database: PathBuf,
        adjust: impl FnOnce(&mut Config),
    ) -> Self {
        let mut config = Config::for_database(&database);
        configure_database(&mut config);
        // By the database's folder: a server started again on the same database finds the
        // blobs of the one before.
        let folder = database_folder(&database).unwrap_or_else(|| dir.path().to_owned());
        if let Some(store) = blob_store_under_test(&folder) {
            config.blob_store = store;
        }
        adjust(&mut config);
        // Opening the database and writing the first-start token happen here, before serving,
        // so the token file exists when this returns.
        let (db, _) = rrlab::app::prepare(&config)
            .await
            .expect("prepare the server");
        let admin_token = read_admin_token(&config);
        let admin_token_file = rrlab::app::admin_token_file(&config);
        let listener = tokio::net::TcpListener::bind(SocketAddr::from(([127, 0, 0, 1], 0)))
            .await
            .expect("bind");
        let base = format!("http://{}", listener.local_addr().expect("addr"));
        let (stop, stopped) = oneshot::channel::<()>();
        let server = tokio::spawn(rrlab::app::run(listener, db, config, async {
            let _ = stopped.await;
        }));
        let app = Self {
            base,
            client: client_with_token(&admin_token),
            admin_token,
            database,
            admin_token_file,
            owned: Some(Owned {
                stop: Some(stop),
                server: Some(server),
                _dir: dir,
            }),
        };
        app.wait_healthy().await;
        app
    }

    /// Waits until the health route answers 200 (demo seeding, for one, runs before that);
    /// panics with the server's error if it stopped instead.
    async fn wait_healthy(&self) {
        let url = self.url("/api/v1/health");
        let deadline = Instant::now() + START_TIMEOUT;
        loop {
            let answer = self.client.get(&url).send().await;
            if answer.is_ok_and(|r| r.status().is_success()) {
                return;
            }
            if let Some(server) = self.owned.as_ref().and_then(|o| o.server.as_ref())
                && server.is_finished()
            {
                panic!(
                    "the server at {} stopped before it answered {url}",
                    self.base
                );
            }
            assert!(
                Instant::now() < deadline,
                "the server at {} did not answer {url} within {START_TIMEOUT:?}",
                self.base
            );
            tokio::time::sleep(POLL_INTERVAL).await;
        }
    }

    /// Absolute URL of a path.
    pub fn url(&self, path: &str) -> String {
        format!("{}{path}", self.base)
    }

    /// POST JSON, returning status and body as JSON (or `Null`).
    pub async fn post_json(&self, path: &str, body: &Value) -> (u16, Value) {
        let response = self
            .client
            .post(self.url(path))
            .json(body)
            .send()
            .await
            .expect("request");
        let status = response.status().as_u16();
        (status, response.json().await.unwrap_or(Value::Null))
    }

    /// POST JSON that queues work: asserts `202 Accepted` and returns the body and the
    /// `Location` header.
    pub async fn post_accepted(&self, path: &str, body: &Value) -> (Value, String) {
        let response = self
            .client
            .post(self.url(path))
            .json(body)
            .send()
            .await
            .expect("request");
        assert_eq!(response.status().as_u16(), 202, "POST {path}");
        let location = response
            .headers()
            .get("location")
            .and_then(|v| v.to_str().ok())
            .expect("a Location")
            .to_owned();
        (response.json().await.unwrap_or(Value::Null), location)
    }

    /// GET, returning status and body as JSON (or `Null`).
    pub async fn get_json(&self, path: &str) -> (u16, Value) {
        let response = self
            .client
            .get(self.url(path))
            .send()
            .await
            .expect("request");
        let status = response.status().as_u16();
        (status, response.json().await.unwrap_or(Value::Null))
    }

    /// POST a CSV body with metadata in the query; returns status, content type and JSON body.
    pub async fn upload_csv(
        &self,
        query: &str,
        csv: impl Into<reqwest::Body>,
    ) -> (u16, String, Value) {
        let response = self
            .client
            .post(self.url(&format!("/api/v1/traces?{query}")))
            .header("content-type", "text/csv")
            .body(csv)
            .send()
            .await
            .expect("request");
        let status = response.status().as_u16();
        let content_type = content_type(&response);
        (
            status,
            content_type,
            response.json().await.unwrap_or(Value::Null),
        )
    }

    /// Uploads a file as the request body with its metadata in the query, as a DAQ export
    /// script does: `(status, JSON answer)`.
    pub async fn upload_file(
        &self,
        query: &str,
        content_type: &str,
        bytes: impl Into<reqwest::Body>,
    ) -> (u16, Value) {
        let response = self
            .client
            .post(self.url(&format!("/api/v1/traces?{query}")))
            .header("content-type", content_type)
            .body(bytes)
            .send()
            .await
            .expect("request");
        let status = response.status().as_u16();
        (status, response.json().await.unwrap_or(Value::Null))
    }

    /// Creates a token with `role` through the admin API and returns its value.
    pub async fn token(&self, role: &str, name: &str) -> String {
        let (status, body) = self
            .post_json("/api/v1/tokens", &json!({"name": name, "role": role}))
            .await;
        assert_eq!(status, 201, "{body}");
        body["token"].as_str().unwrap_or_default().to_owned()
    }

    /// Registers the standard tyre `T1` (C3), pendulum rig `P1` and drum rig `D1`.
    pub async fn seed_register(&self) -> Seed {
        self.seed_register_as("").await
    }

    /// Registers the standard tyre (C3), pendulum rig and drum rig as `{prefix}T1`,
    /// `{prefix}P1` and `{prefix}D1`: with a prefix of its own, a test on a shared server has
    /// ids no other test uses.
    pub async fn seed_register_as(&self, prefix: &str) -> Seed {
        let seed = Seed {
            tyre: format!("{prefix}T1"),
            pendulum: format!("{prefix}P1"),
            drum: format!("{prefix}D1"),
        };
        let (status, body) = self
            .post_json(
                "/api/v1/tyres",
                &json!({"tyre_id": seed.tyre, "class": "C3", "designation": "315/80R22.5 156/150L", "load_index": 156}),
            )
            .await;
        assert_eq!(status, 201, "{body}");
        let (status, body) = self
            .post_json(
                "/api/v1/rigs",
                &json!({"rig_id": seed.pendulum, "kind": "pendulum", "mass_kg": 8000.0, "cg_offset_m": 0.25,
                        "inertia_cm_kg_m2": 800.0, "rolling_radius_m": 0.52, "test_tyres": 2}),
            )
            .await;
        assert_eq!(status, 201, "{body}");
        let (status, body) = self
            .post_json(
                "/api/v1/rigs",
                &json!({"rig_id": seed.drum, "kind": "drum", "drum_radius_m": 1.0, "drum_inertia_kg_m2": 1000.0}),
            )
            .await;
        assert_eq!(status, 201, "{body}");
        seed
    }

    /// Traces, and traces with their raw and sample blobs, read straight from the SQLite file. Only meaningful on a
    /// server of the test's own.
    pub async fn stored_rows(&self) -> [i64; 3] {
        assert!(
            self.owned.is_some(),
            "row counts need a database of the test's own (TestApp::spawn)"
        );
        let records = self.records().await;
        let mut counts = [0; 3];
        // Traces, and traces whose raw bytes and whose samples the blob table holds.
        let queries = [
            "select count(*) from trace",
            "select count(*) from trace t join blob b on b.sha256 = t.raw_sha256",
            "select count(*) from trace t join blob b on b.sha256 = t.samples_sha256",
        ];
        for (i, query) in queries.iter().enumerate() {
            counts[i] = records.count(query).await;
        }
        records.close().await;
        counts
    }

    /// A connection pool on this server's records database, whichever engine it is.
    pub async fn records(&self) -> Records {
        Records::open(&self.database).await
    }

    /// Stops the server of this test and waits for it to finish (a shared server keeps
    /// running).
    pub async fn stop(mut self) {
        let Some(mut owned) = self.owned.take() else {
            return;
        };
        if let Some(stop) = owned.stop.take() {
            let _ = stop.send(());
        }
        if let Some(server) = owned.server.take() {
            server.await.expect("join").expect("server");
        }
    }
}

/// Where a running shared server is.
struct SharedInfo {
    base: String,
    admin_token: String,
    database: PathBuf,
    admin_token_file: PathBuf,
}

/// One server for all the tests of a module: `static SERVER: SharedServer = SharedServer::new();`
/// then `SERVER.app().await` in each test.
///
/// The server runs on a thread of its own with its own tokio runtime, so it outlives the
/// runtime of the test that started it (each `#[tokio::test]` has one, and what it spawns dies
/// with it). Every [`TestApp`] it hands out has a new HTTP client for the same reason: a
/// client's pooled connections belong to the runtime that opened them. The database directory
/// is removed when the test binary exits.
pub struct SharedServer {
    info: OnceLock<SharedInfo>,
}

impl SharedServer {
    /// A server not yet started.
    pub const fn new() -> Self {
        Self {
            info: OnceLock::new(),
        }
    }

    /// The module's server (started on first use, with default settings), with a new client.
    pub async fn app(&'static self) -> TestApp {
        let info = self.info.get_or_init(start_shared);
        let app = TestApp {
            base: info.base.clone(),
            client: client_with_token(&info.admin_token),
            admin_token: info.admin_token.clone(),
            database: info.database.clone(),
            admin_token_file: info.admin_token_file.clone(),
            owned: None,
        };
        app.wait_healthy().await;
        app
    }
}

/// Temp dirs of shared servers, removed at exit (statics are never dropped).
static SHARED_DIRS: Mutex<Vec<tempfile::TempDir>> = Mutex::new(Vec::new());

extern "C" fn remove_shared_dirs() {
    if let Ok(mut dirs) = SHARED_DIRS.lock() {
        dirs.clear();
    }
}

fn start_shared() -> SharedInfo {
    static AT_EXIT: std::sync::Once = std::sync::Once::new();
    AT_EXIT.call_once(|| {
        // SAFETY: registers a plain function without arguments to run at process exit.
        let registered = unsafe { libc::atexit(remove_shared_dirs) };
        assert_eq!(registered, 0, "atexit");
    });
    let dir = tempfile::tempdir().expect("temp dir");
    let database = match database_under_test_blocking("shared") {
        Some(url) => PathBuf::from(url),
        None => dir.path().join("rrlab-shared.sqlite"),
    };
    let mut config = Config::for_database(&database);
    configure_database(&mut config);
    if let Some(store) = blob_store_under_test(dir.path()) {
        config.blob_store = store;
    }
    let listener =
        std::net::TcpListener::bind(SocketAddr::from(([127, 0, 0, 1], 0))).expect("bind");
    listener
        .set_nonblocking(true)
        .expect("non-blocking listener");
    let base = format!("http://{}", listener.local_addr().expect("addr"));
    let config_for_token = config.clone();
    let (ready, prepared) = std::sync::mpsc::channel::<Result<(), String>>();
    std::thread::Builder::new()
        .name("shared rrlab server".into())
        .spawn(move || {
            let runtime = tokio::runtime::Builder::new_multi_thread()
                .worker_threads(2)
                .enable_all()
                .build()
                .expect("server runtime");
            runtime.block_on(async move {
                let db = match rrlab::app::prepare(&config).await {
                    Ok((db, _)) => db,
                    Err(err) => {
                        let _ = ready.send(Err(format!("{err:#}")));
                        return;
                    }
                };
                let _ = ready.send(Ok(()));
                let listener = tokio::net::TcpListener::from_std(listener).expect("listener");
                if let Err(err) =
                    rrlab::app::run(listener, db, config, std::future::pending()).await
                {
                    eprintln!("the shared test server stopped: {err:#}");
                }
            });
        })
        .expect("server thread");
    match prepared.recv_timeout(START_TIMEOUT) {
        Ok(Ok(())) => {}
        Ok(Err(err)) => panic!("the shared server could not open its database: {err}"),
        Err(_) => panic!("the shared server did not open its database within {START_TIMEOUT:?}"),
    }
    let admin_token = read_admin_token(&config_for_token);
    SHARED_DIRS.lock().expect("shared dirs").push(dir);
    SharedInfo {
        base,
        admin_token,
        database,
        admin_token_file: rrlab::app::admin_token_file(&config_for_token),
    }
}

/// A small pendulum CSV: a decaying swing sampled at 100 Hz for `rows` samples.
pub fn pendulum_csv(rows: usize) -> String {
    let mut out = String::from("t_s,angle_rad\n");
    for i in 0..rows {
        let t = i as f64 * 0.01;
        let angle = 0.5 * (-0.05 * t).exp() * (std::f64::consts::TAU * t / 1.8).cos();
        out.push_str(&format!("{t:.3},{angle:.6}\n"));
    }
    out
}

/// The variable that runs the suite on another blob store: `database` (the default),
/// `directory` (a directory in each test's temporary folder) or `s3` (the bucket of
/// [`s3::s3_settings`], under a prefix named by the server's folder; the server reads the endpoint from
/// `AWS_ENDPOINT`, which `.ci/run` sets for that pass).
pub const BLOB_STORE_VAR: &str = "RRLAB_TEST_BLOB_STORE";

/// The blob store the suite runs on ([`BLOB_STORE_VAR`]), for a server whose files go in `dir`;
/// `None` for the default. A test about one store sets it after this, and wins.
pub fn blob_store_under_test(dir: &std::path::Path) -> Option<rrlab::config::BlobLocation> {
    use rrlab::config::BlobLocation;
    match std::env::var(BLOB_STORE_VAR).ok().as_deref() {
        None | Some("" | "database") => None,
        Some("directory") => Some(BlobLocation::Directory(dir.join("blobs"))),
        Some("s3") => {
            let s3 = s3::s3_settings().unwrap_or_else(|| {
                panic!("{BLOB_STORE_VAR}=s3 needs RRLAB_TEST_S3_ENDPOINT (see README)")
            });
            // Named by the folder, so that a server restarted on the same database (the crash
            // tests) finds its blobs again, and two servers on one database share them.
            let folder = hex::encode(<sha2::Sha256 as sha2::Digest>::digest(
                dir.as_os_str().as_encoded_bytes(),
            ));
            Some(BlobLocation::S3 {
                bucket: s3.bucket,
                prefix: format!("tests/suite-{}", &folder[..16]),
            })
        }
        Some(other) => panic!("{BLOB_STORE_VAR}={other}: give database, directory or s3"),
    }
}

/// The variable that runs the suite on another records database: `sqlite` (the default: a
/// file in each test's temporary folder) or `postgres` (a fresh database for each server on
/// the server of `RRLAB_TEST_POSTGRES_URL`, see [`postgres`]).
pub const DATABASE_VAR: &str = "RRLAB_TEST_DATABASE";

/// Whether the suite runs on PostgreSQL ([`DATABASE_VAR`]).
pub fn on_postgres() -> bool {
    match std::env::var(DATABASE_VAR).ok().as_deref() {
        None | Some("" | "sqlite") => false,
        Some("postgres") => true,
        Some(other) => panic!("{DATABASE_VAR}={other}: give sqlite or postgres"),
    }
}

/// A fresh PostgreSQL database's URL when the suite runs on PostgreSQL, else `None`.
pub async fn database_under_test(hint: &str) -> Option<String> {
    if !on_postgres() {
        return None;
    }
    let url = postgres::fresh_database(hint).await;
    assert!(
        url.is_some(),
        "{DATABASE_VAR}=postgres needs {} (see README)",
        postgres::URL_VAR
    );
    url
}

/// [`database_under_test`] from outside a runtime (the shared server's start).
fn database_under_test_blocking(hint: &str) -> Option<String> {
    if !on_postgres() {
        return None;
    }
    let hint = hint.to_owned();
    std::thread::spawn(move || {
        tokio::runtime::Builder::new_current_thread()
            .enable_all()
            .build()
            .expect("runtime")
            .block_on(database_under_test(&hint))
    })
    .join()
    .expect("create the test database")
}

/// For a PostgreSQL database, where its server keeps its files: a folder named by the
/// database, so that a server started again on it finds its admin token and blobs.
fn database_folder(database: &std::path::Path) -> Option<PathBuf> {
    let text = database.to_str()?;
    if !text.starts_with("postgres://") {
        return database.parent().map(std::path::Path::to_owned);
    }
    let name = text.rsplit('/').next().unwrap_or("db");
    let folder = std::env::temp_dir().join("rrlab-test-postgres").join(name);
    std::fs::create_dir_all(&folder).expect("test folder");
    Some(folder)
}

/// Settings a test server needs for its database: with PostgreSQL, the admin token goes in the
/// database's folder (beside a SQLite file it goes by default).
pub fn configure_database(config: &mut Config) {
    if config.postgres_url().is_some() {
        let folder = database_folder(&config.database).expect("a folder");
        config.admin_token_file = Some(folder.join("admin-token"));
    }
}

/// A pool on a test server's records database, for the counts and edits a test makes behind
/// the server's back, in SQL both engines read.
pub enum Records {
    /// A SQLite file.
    Sqlite(sqlx::SqlitePool),
    /// A PostgreSQL database.
    Postgres(sqlx::PgPool),
}

impl Records {
    /// Opens the database at `database` (a file, or a PostgreSQL URL).
    pub async fn open(database: &std::path::Path) -> Self {
        match database.to_str() {
            Some(url) if url.starts_with("postgres://") => {
                Self::Postgres(postgres::connect(url).await)
            }
            _ => Self::Sqlite(
                sqlx::SqlitePool::connect(&format!("sqlite://{}", database.display()))
                    .await
                    .expect("open test database"),
            ),
        }
    }

    /// The one integer `sql` selects.
    pub async fn count(&self, sql: &'static str) -> i64 {
        match self {
            Self::Sqlite(pool) => sqlx::query_scalar(sql).fetch_one(pool).await,
            Self::Postgres(pool) => sqlx::query_scalar(sql).fetch_one(pool).await,
        }
        .unwrap_or_else(|e| panic!("{sql}: {e}"))
    }

    /// The two integers `sql` selects.
    pub async fn pair(&self, sql: &'static str) -> (i64, i64) {
        match self {
            Self::Sqlite(pool) => sqlx::query_as(sql).fetch_one(pool).await,
            Self::Postgres(pool) => sqlx::query_as(sql).fetch_one(pool).await,
        }
        .unwrap_or_else(|e| panic!("{sql}: {e}"))
    }

    /// [`Records::count`] of a statement built by the test (its values written in, as
    /// literals both engines read: hex addresses, numbers, times as quoted text).
    pub async fn count_built(&self, sql: String) -> i64 {
        let shown = sql.clone();
        match self {
            Self::Sqlite(pool) => {
                sqlx::query_scalar(sqlx::AssertSqlSafe(sql))
                    .fetch_one(pool)
                    .await
            }
            Self::Postgres(pool) => {
                sqlx::query_scalar(sqlx::AssertSqlSafe(sql))
                    .fetch_one(pool)
                    .await
            }
        }
        .unwrap_or_else(|e| panic!("{shown}: {e}"))
    }

    /// [`Records::execute`] of a statement built by the test (see [`Records::count_built`]).
    pub async fn execute_built(&self, sql: String) -> u64 {
        let shown = sql.clone();
        match self {
            Self::Sqlite(pool) => sqlx::query(sqlx::AssertSqlSafe(sql))
                .execute(pool)
                .await
                .map(|r| r.rows_affected()),
            Self::Postgres(pool) => sqlx::query(sqlx::AssertSqlSafe(sql))
                .execute(pool)
                .await
                .map(|r| r.rows_affected()),
        }
        .unwrap_or_else(|e| panic!("{shown}: {e}"))
    }

    /// Runs `sql`; returns the rows it changed.
    pub async fn execute(&self, sql: &'static str) -> u64 {
        match self {
            Self::Sqlite(pool) => sqlx::query(sql)
                .execute(pool)
                .await
                .map(|r| r.rows_affected()),
            Self::Postgres(pool) => sqlx::query(sql)
                .execute(pool)
                .await
                .map(|r| r.rows_affected()),
        }
        .unwrap_or_else(|e| panic!("{sql}: {e}"))
    }

    /// Closes the pool.
    pub async fn close(self) {
        match self {
            Self::Sqlite(pool) => pool.close().await,
            Self::Postgres(pool) => pool.close().await,
        }
    }
}
