//! PostgreSQL for tests: a fresh database of its own for each test, on the server that
//! `RRLAB_TEST_POSTGRES_URL` names (`postgres://user@host:port/database`, a database on which
//! the user may `create database`). `source .ci/services.sh` starts a throwaway server and sets
//! the variable.
//!
//! ```ignore
//! let Some(url) = harness::postgres::fresh_database("schema").await else { return };
//! let pool = harness::postgres::connect(&url).await;
//! ```
//!
//! Without the variable, [`fresh_database`] prints [`SKIP_MESSAGE`] and returns `None`, so the
//! test passes as skipped; with `RRLAB_REQUIRE_POSTGRES=1` (set by `.ci/services.sh`, so in CI)
//! it panics instead.

use std::io::Write;
use std::sync::atomic::{AtomicU32, Ordering};

use sqlx::Connection;
use sqlx::postgres::{PgConnection, PgPool, PgPoolOptions};

/// The variable that names the server (and a database on it the test user may connect to).
pub const URL_VAR: &str = "RRLAB_TEST_POSTGRES_URL";
/// With this set to `1`, a missing [`URL_VAR`] is a failure, not a skip.
pub const REQUIRE_VAR: &str = "RRLAB_REQUIRE_POSTGRES";
/// What a test prints when it skips.
pub const SKIP_MESSAGE: &str = "skipped: RRLAB_TEST_POSTGRES_URL is not set (see README)";

/// Creates a database with a unique name (starting with `rrlab_` and `name_hint`) on the server
/// of `RRLAB_TEST_POSTGRES_URL` and returns its URL; `None` (after printing why) where the
/// variable is not set. Panics when the server cannot be reached or refuses, and when the
/// variable is missing while `RRLAB_REQUIRE_POSTGRES=1`.
pub async fn fresh_database(name_hint: &str) -> Option<String> {
    fresh_database_with_env(|key| std::env::var(key).ok(), name_hint).await
}

/// [`fresh_database`], reading the variables through `var` instead of the process environment,
/// so a test can check the skip without changing the environment of the tests beside it.
pub async fn fresh_database_with_env(
    var: impl Fn(&str) -> Option<String>,
    name_hint: &str,
) -> Option<String> {
    let server = server_url_with_env(&var)?;
    let name = unique_name(name_hint);
    let mut admin = PgConnection::connect(&server)
        .await
        .unwrap_or_else(|e| panic!("postgres: cannot connect to {URL_VAR} ({server}): {e}"));
    sqlx::query(sqlx::AssertSqlSafe(format!("create database \"{name}\"")))
        .execute(&mut admin)
        .await
        .unwrap_or_else(|e| panic!("postgres: create database {name} on {server}: {e}"));
    let _ = admin.close().await;
    Some(database_url(&server, &name))
}

/// The server URL from `RRLAB_TEST_POSTGRES_URL`, or `None` after printing [`SKIP_MESSAGE`];
/// panics instead of skipping when `RRLAB_REQUIRE_POSTGRES=1`.
pub fn server_url_with_env(var: &impl Fn(&str) -> Option<String>) -> Option<String> {
    match var(URL_VAR).filter(|v| !v.trim().is_empty()) {
        Some(url) => Some(url),
        None => {
            if var(REQUIRE_VAR).is_some_and(|v| v == "1") {
                panic!("{URL_VAR} is not set (see README); {REQUIRE_VAR}=1, so this is a failure");
            }
            // Straight to the stderr handle: libtest captures `eprintln!` of passing tests,
            // and a skip should show in plain `cargo test` output.
            let _ = writeln!(std::io::stderr(), "{SKIP_MESSAGE}");
            None
        }
    }
}

/// A pool on the database at `url` (from [`fresh_database`]).
pub async fn connect(url: &str) -> PgPool {
    PgPoolOptions::new()
        .max_connections(4)
        .connect(url)
        .await
        .unwrap_or_else(|e| panic!("postgres: connect to {url}: {e}"))
}

/// Drops the database at `url` (made by [`fresh_database`] on the server of
/// `RRLAB_TEST_POSTGRES_URL`), closing any connection still open on it. A test calls it at its
/// end, so a failed test leaves its database behind to be looked at.
pub async fn drop_database(url: &str) {
    let server = std::env::var(URL_VAR)
        .unwrap_or_else(|_| panic!("postgres: drop_database needs {URL_VAR}"));
    let name = reqwest::Url::parse(url)
        .ok()
        .and_then(|u| u.path().strip_prefix('/').map(str::to_owned))
        .filter(|name| name.starts_with("rrlab_"))
        .unwrap_or_else(|| panic!("postgres: {url} does not name a test database"));
    let mut admin = PgConnection::connect(&server)
        .await
        .unwrap_or_else(|e| panic!("postgres: cannot connect to {URL_VAR} ({server}): {e}"));
    sqlx::query(sqlx::AssertSqlSafe(format!(
        "drop database if exists \"{name}\" with (force)"
    )))
    .execute(&mut admin)
    .await
    .unwrap_or_else(|e| panic!("postgres: drop database {name}: {e}"));
    let _ = admin.close().await;
}

/// `rrlab_<hint>_<pid>_<n>_<time>`: lowercase letters, digits and `_`, at most 63 bytes
/// (PostgreSQL's limit), unique across the tests of a run and across runs on one server.
pub fn unique_name(name_hint: &str) -> String {
    static NEXT: AtomicU32 = AtomicU32::new(0);
    let hint: String = name_hint
        .chars()
        .map(|c| {
            if c.is_ascii_alphanumeric() {
                c.to_ascii_lowercase()
            } else {
                '_'
            }
        })
        .take(24)
        .collect();
    let nanos = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.as_nanos() % 1_000_000_000_000);
    format!(
        "rrlab_{hint}_{}_{}_{nanos}",
        std::process::id(),
        NEXT.fetch_add(1, Ordering::Relaxed)
    )
}

/// `server` with its database replaced by `name` (user, host, port and parameters kept).
fn database_url(server: &str, name: &str) -> String {
    let mut url = reqwest::Url::parse(server)
        .unwrap_or_else(|e| panic!("postgres: {URL_VAR} is not a URL ({server}): {e}"));
    url.set_path(&format!("/{name}"));
    url.to_string()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_are_unique_and_valid_identifiers() {
        let a = unique_name("Schema compare: all versions, step by step");
        let b = unique_name("Schema compare: all versions, step by step");
        assert_ne!(a, b);
        for name in [&a, &b] {
            assert!(name.len() <= 63, "{name} is longer than 63 bytes");
            assert!(
                name.chars()
                    .all(|c| c.is_ascii_lowercase() || c.is_ascii_digit() || c == '_'),
                "{name}"
            );
        }
        assert_eq!(
            database_url(
                "postgres://u@127.0.0.1:5432/postgres?sslmode=disable",
                "rrlab_x"
            ),
            "postgres://u@127.0.0.1:5432/rrlab_x?sslmode=disable"
        );
    }
}
