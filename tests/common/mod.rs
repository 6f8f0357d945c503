//! Test harness: the real server on a random port, a real SQLite file in a temp dir, and a
//! real HTTP client. No component of ours is mocked.

#![allow(dead_code)]

pub mod browser;
pub mod process;

use std::net::SocketAddr;
use std::path::PathBuf;

use rrlab::config::Config;
use serde_json::{Value, json};
use tokio::sync::oneshot;

/// A running server and what a test needs to talk to it.
pub struct TestApp {
    /// `http://127.0.0.1:port`.
    pub base: String,
    /// An HTTP client that sends the first-start admin token.
    pub client: reqwest::Client,
    /// The first-start admin token (read from its file, as an operator would).
    pub admin_token: String,
    /// The SQLite file the server uses.
    pub database: PathBuf,
    stop: Option<oneshot::Sender<()>>,
    server: Option<tokio::task::JoinHandle<anyhow::Result<()>>>,
    _dir: tempfile::TempDir,
}

impl TestApp {
    /// Starts a server with default settings on a fresh database.
    pub async fn spawn() -> Self {
        Self::spawn_with(|_| {}).await
    }

    /// Starts a server with settings changed by `adjust`.
    pub async fn spawn_with(adjust: impl FnOnce(&mut Config)) -> Self {
        let dir = tempfile::tempdir().expect("temp dir");
        let database = dir.path().join("rrlab-test.sqlite");
        let mut config = Config::for_database(&database);
        adjust(&mut config);
        let listener = tokio::net::TcpListener::bind(SocketAddr::from(([127, 0, 0, 1], 0)))
            .await
            .expect("bind");
        let base = format!("http://{}", listener.local_addr().expect("addr"));
        let (stop, stopped) = oneshot::channel::<()>();
        let server = tokio::spawn(rrlab::app::serve(listener, config, async {
            let _ = stopped.await;
        }));
        // The server writes its first-start admin token beside the database; wait for it.
        let token_file =
            rrlab::app::admin_token_file(&rrlab::config::Config::for_database(&database));
        let mut admin_token = String::new();
        for _ in 0..500 {
            let text = std::fs::read_to_string(&token_file).unwrap_or_default();
            if !text.trim().is_empty() {
                admin_token = text.trim().to_owned();
                break;
            }
            tokio::time::sleep(std::time::Duration::from_millis(10)).await;
        }
        assert!(
            !admin_token.is_empty(),
            "the server wrote no admin token file"
        );
        let mut headers = reqwest::header::HeaderMap::new();
        headers.insert(
            reqwest::header::AUTHORIZATION,
            format!("Bearer {admin_token}").parse().expect("header"),
        );
        let client = reqwest::Client::builder()
            .default_headers(headers)
            .build()
            .expect("client");
        let app = Self {
            base,
            client,
            admin_token,
            database,
            stop: Some(stop),
            server: Some(server),
            _dir: dir,
        };
        // The database opens inside `serve`; wait until the server answers.
        for _ in 0..200 {
            let answer = app.client.get(app.url("/api/v1/health")).send().await;
            if answer.is_ok_and(|r| r.status().is_success()) {
                return app;
            }
            tokio::time::sleep(std::time::Duration::from_millis(10)).await;
        }
        panic!("server did not come up");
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
        let content_type = response
            .headers()
            .get("content-type")
            .and_then(|v| v.to_str().ok())
            .unwrap_or_default()
            .to_owned();
        (
            status,
            content_type,
            response.json().await.unwrap_or(Value::Null),
        )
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
    pub async fn seed_register(&self) {
        let (status, body) = self
            .post_json(
                "/api/v1/tyres",
                &json!({"tyre_id": "T1", "class": "C3", "designation": "315/80R22.5 156/150L", "load_index": 156}),
            )
            .await;
        assert_eq!(status, 201, "{body}");
        let (status, body) = self
            .post_json(
                "/api/v1/rigs",
                &json!({"rig_id": "P1", "kind": "pendulum", "mass_kg": 8000.0, "cg_offset_m": 0.25,
                        "inertia_cm_kg_m2": 800.0, "rolling_radius_m": 0.52, "test_tyres": 2}),
            )
            .await;
        assert_eq!(status, 201, "{body}");
        let (status, body) = self
            .post_json(
                "/api/v1/rigs",
                &json!({"rig_id": "D1", "kind": "drum", "drum_radius_m": 1.0, "drum_inertia_kg_m2": 1000.0}),
            )
            .await;
        assert_eq!(status, 201, "{body}");
    }

    /// Rows in each trace table, read straight from the SQLite file.
    pub async fn stored_rows(&self) -> [i64; 3] {
        let pool = sqlx::SqlitePool::connect(&format!("sqlite://{}", self.database.display()))
            .await
            .expect("open test database");
        let mut counts = [0; 3];
        for (i, table) in ["trace", "trace_raw", "trace_samples"].iter().enumerate() {
            counts[i] =
                sqlx::query_scalar(sqlx::AssertSqlSafe(format!("select count(*) from {table}")))
                    .fetch_one(&pool)
                    .await
                    .expect("count");
        }
        pool.close().await;
        counts
    }

    /// Stops the server and waits for it to finish.
    pub async fn stop(mut self) {
        if let Some(stop) = self.stop.take() {
            let _ = stop.send(());
        }
        if let Some(server) = self.server.take() {
            server.await.expect("join").expect("server");
        }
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
