//! Storage: one SQLite file through sqlx, with one migrator. Each table has its own module of
//! queries; nothing outside `db` writes SQL.

mod blob;
pub mod blobs;
pub mod fits;
pub mod history;
pub mod idempotency;
pub mod jobs;
pub mod rigs;
pub mod tokens;
pub mod traces;
pub mod tyres;

use std::str::FromStr;
use std::time::Duration;

use sqlx::SqlitePool;
use sqlx::sqlite::{SqliteConnectOptions, SqliteJournalMode, SqlitePoolOptions, SqliteSynchronous};

use crate::config::Config;

/// Everything the storage layer can fail with.
#[derive(Debug, thiserror::Error)]
pub enum DbError {
    /// A row with the same key exists; the text says which.
    #[error("{0}")]
    Duplicate(String),
    /// The request no longer holds its `Idempotency-Key` claim (its lease ran out and a retry
    /// took it over): its work is rolled back so that it is not stored twice.
    #[error(
        "this request's Idempotency-Key claim was taken over by a retry after its lease ran out; nothing was stored by this request"
    )]
    LeaseLost,
    /// The database has reached its size limit or the disk is full.
    #[error("the database or its disk is full")]
    Full,
    /// Another writer held the database for longer than the busy timeout.
    #[error("the database stayed locked by other writes past the busy timeout")]
    Busy,
    /// The blob store (a directory or a bucket) failed a read or a write.
    #[error("blob store: {0}")]
    Blob(String),
    /// Anything else: the server's problem, not the client's.
    #[error(transparent)]
    Other(sqlx::Error),
}

/// SQLite's default page size, which rrlab keeps.
const PAGE_SIZE: u64 = 4096;

/// SQLite's primary result code for "database or disk is full" (`SQLITE_FULL`).
const SQLITE_FULL: i64 = 13;
/// SQLite's primary result codes for a lock held past the busy timeout.
const SQLITE_BUSY: i64 = 5;
const SQLITE_LOCKED: i64 = 6;

impl From<sqlx::Error> for DbError {
    fn from(err: sqlx::Error) -> Self {
        // A full disk (or the `max_page_count` limit) is the operator's to fix and the client's
        // to retry: it is told apart so that it can be answered 507, not 500.
        // A busy database is the client's to retry (503), not the server's fault (500).
        let primary = match &err {
            sqlx::Error::Database(db) => db
                .code()
                .and_then(|code| code.parse::<i64>().ok())
                .map(|code| code & 0xff),
            _ => None,
        };
        match primary {
            Some(SQLITE_FULL) => Self::Full,
            Some(SQLITE_BUSY | SQLITE_LOCKED) => Self::Busy,
            _ => Self::Other(err),
        }
    }
}

impl DbError {
    /// Turns a unique-key violation into [`DbError::Duplicate`] with `message`, anything else
    /// into [`DbError::Other`]. SQLite does not report constraint names, so each insert says
    /// what its own key means.
    pub fn unique(err: sqlx::Error, message: impl FnOnce() -> String) -> Self {
        match &err {
            sqlx::Error::Database(db) if db.is_unique_violation() => Self::Duplicate(message()),
            _ => Self::from(err),
        }
    }
}

/// Result of every query.
pub type DbResult<T> = Result<T, DbError>;

/// Opens (creating if missing) the database file and brings its schema up to date.
///
/// WAL lets readers run beside the one writer; `synchronous = FULL` makes every answered
/// commit survive a power cut, which matters more for lab data than a few ms per upload.
pub async fn open(config: &Config) -> anyhow::Result<SqlitePool> {
    let options = SqliteConnectOptions::from_str("sqlite://")?
        .filename(&config.database)
        .create_if_missing(true)
        .journal_mode(SqliteJournalMode::Wal)
        .synchronous(SqliteSynchronous::Full)
        .foreign_keys(true)
        .busy_timeout(Duration::from_millis(config.busy_timeout_ms));
    // A size limit is SQLite's own page cap, set on every connection: a write past it fails
    // with SQLITE_FULL and rolls back whole, exactly as on a full disk.
    let options = match config.max_database_mb {
        Some(mb) => options.pragma(
            "max_page_count",
            (mb.saturating_mul(1024 * 1024) / PAGE_SIZE)
                .max(1)
                .to_string(),
        ),
        None => options,
    };
    let pool = SqlitePoolOptions::new()
        .max_connections(8)
        .connect_with(options)
        .await
        .map_err(|err| {
            anyhow::anyhow!("cannot open database {}: {err}", config.database.display())
        })?;
    sqlx::migrate!("./migrations/sqlite").run(&pool).await?;
    Ok(pool)
}

/// Encodes a value for a JSON text column.
pub(crate) fn to_json<T: serde::Serialize + ?Sized>(value: &T) -> Result<String, DbError> {
    serde_json::to_string(value).map_err(|err| DbError::Other(sqlx::Error::Encode(err.into())))
}

/// Reads a JSON text column.
pub(crate) fn json_column<T: serde::de::DeserializeOwned>(
    row: &sqlx::sqlite::SqliteRow,
    column: &str,
) -> Result<T, sqlx::Error> {
    use sqlx::Row;
    // A NULL column reads as JSON null, which only an `Option` accepts.
    let text: Option<String> = row.try_get(column)?;
    serde_json::from_str(text.as_deref().unwrap_or("null")).map_err(|err| {
        sqlx::Error::ColumnDecode {
            index: column.to_owned(),
            source: err.into(),
        }
    })
}

/// Keyset pagination: at most `limit` rows after `after`.
#[derive(Debug, Clone)]
pub struct Page<K> {
    /// Largest key of the previous page, if any.
    pub after: Option<K>,
    /// Rows wanted.
    pub limit: u32,
}

/// Writes a consistent copy of the whole database to `target` while the server may keep
/// running (`VACUUM INTO` reads one snapshot; writers are not blocked in WAL mode). The target
/// must not exist.
pub async fn backup(db: &SqlitePool, target: &std::path::Path) -> anyhow::Result<()> {
    anyhow::ensure!(
        !target.exists(),
        "{} exists already: choose a new file for the backup",
        target.display()
    );
    let path = target.to_str().ok_or_else(|| {
        anyhow::anyhow!("the backup path {} is not valid UTF-8", target.display())
    })?;
    sqlx::query("vacuum into ?").bind(path).execute(db).await?;
    Ok(())
}

/// The tables whose rows are deleted softly (kept, with who deleted them and when).
#[derive(Debug, Clone, Copy)]
pub(crate) enum SoftDeleted {
    Trace,
    Fit,
}

/// Marks one row deleted; false when there is none, or it is deleted already.
pub(crate) async fn soft_delete(
    db: &SqlitePool,
    table: SoftDeleted,
    id: i64,
    by: &str,
) -> DbResult<bool> {
    let sql = match table {
        SoftDeleted::Trace => {
            "update trace set deleted_at = strftime('%Y-%m-%dT%H:%M:%fZ', 'now'), deleted_by = ?
             where trace_id = ? and deleted_at is null"
        }
        SoftDeleted::Fit => {
            "update fit set deleted_at = strftime('%Y-%m-%dT%H:%M:%fZ', 'now'), deleted_by = ?
             where fit_id = ? and deleted_at is null"
        }
    };
    let done = sqlx::query(sql).bind(by).bind(id).execute(db).await?;
    Ok(done.rows_affected() == 1)
}

/// The SQLite library's version.
pub async fn engine_version(db: &SqlitePool) -> DbResult<String> {
    Ok(sqlx::query_scalar("select sqlite_version()")
        .fetch_one(db)
        .await?)
}
