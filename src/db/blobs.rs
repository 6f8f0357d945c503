//! Blobs by content address: the raw bytes of every upload and its parsed samples, each stored
//! once under the SHA-256 of its bytes.
//!
//! The bytes live in one of three places, chosen at start by `--blob-store`:
//! - this database's `blob` table (the default: one file holds everything, and a backup of it
//!   is complete);
//! - a directory (`file:///path` or a plain path), through `object_store`'s local store with
//!   fsync on every write;
//! - an S3-compatible bucket (`s3://bucket/prefix`), through `object_store`'s S3 client, with
//!   credentials, region and endpoint from the usual `AWS_*` environment variables.
//!
//! Whatever the store, every blob has a row in `blob` (its address, size and when it was last
//! written), so that the records say what the store must hold.
//!
//! # Order of writes, and the sweeper
//! In the database store an upload's blobs are written in its record's own transaction
//! (`write_in`). In an object store a blob is written and durable before the record that
//! refers to it commits ([`Blobs::write`] returns only then), so a record never points at a
//! missing blob. A failure in between leaves a blob no record refers to; [`sweep`] removes those once they are older
//! than `grace`, which must be longer than any request can run.
//!
//! The blob's row is the lock between uploads and the sweeper. Writing content refreshes the
//! row's time *before* the bytes are written (for an object store; for the database store the
//! row is the bytes). The sweeper removes a blob only after it has claimed the row in one
//! statement that checks its age and that no record refers to it: in the database store that
//! statement is the delete; for an object store it marks the row (`sweeping_at`), then the
//! object is deleted, then the row. An upload that finds the row claimed waits until the
//! removal is done and writes the blob afresh; a claim left by a sweeper that died is cleared
//! after a minute. The record's transaction checks that each blob's row is there and not
//! claimed.

use std::sync::Arc;
use std::time::Duration;

use super::{Db, DbRow, Tx, on_db, on_tx};
use crate::timestamp::Timestamp;
use bytes::Bytes;
use object_store::ObjectStoreExt;
use object_store::path::Path as ObjectPath;
use object_store::{ObjectStore, PutPayload};
use sha2::{Digest, Sha256};

use super::{DbError, DbResult};
pub use crate::config::BlobLocation;

/// A blob's content address: the SHA-256 of its bytes as 64 lowercase hex digits.
#[derive(Debug, Clone, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub struct Address(String);

impl Address {
    /// The address of `parts` concatenated.
    pub fn of(parts: &[Bytes]) -> Self {
        let mut hasher = Sha256::new();
        for part in parts {
            hasher.update(part);
        }
        Self(hex::encode(hasher.finalize()))
    }

    /// An address as stored (`raw_sha256`, `samples_sha256`); `None` unless it is 64 lowercase
    /// hex digits, so that no stored text can name a path outside the store.
    pub fn parse(text: &str) -> Option<Self> {
        (text.len() == 64 && text.bytes().all(|b| matches!(b, b'0'..=b'9' | b'a'..=b'f')))
            .then(|| Self(text.to_owned()))
    }

    /// The hex digits.
    pub fn as_str(&self) -> &str {
        &self.0
    }
}

impl std::fmt::Display for Address {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(&self.0)
    }
}

/// What every blob store does with bytes. Writes are idempotent (the address is the content),
/// and a returned write is durable. Which blobs exist, and which may be removed, is kept in the
/// records' `blob` table whatever the store (see [`Blobs::write`] and [`sweep`]).
pub trait BlobStore: Send + Sync {
    /// Stores `parts`, concatenated, under `address` (their SHA-256), or refreshes the time of
    /// the blob stored there already. Returns once the blob is durable.
    fn put(&self, address: &Address, parts: &[Bytes]) -> impl Future<Output = DbResult<()>> + Send;

    /// The blob at `address`, if stored.
    fn get(&self, address: &Address) -> impl Future<Output = DbResult<Option<Bytes>>> + Send;

    /// Whether the store answers (the readiness check).
    fn check(&self) -> impl Future<Output = DbResult<()>> + Send;
}

/// The blob store the server runs with.
#[derive(Clone)]
pub enum Blobs {
    /// In the records database.
    Database(DatabaseBlobs),
    /// In a directory or a bucket.
    Objects(ObjectBlobs),
}

impl Blobs {
    /// Opens the store at `location` beside the records in `db`; a request to it gives up
    /// after `request_timeout`.
    pub fn open(
        location: &BlobLocation,
        db: Db,
        request_timeout: Duration,
    ) -> anyhow::Result<Self> {
        Ok(match location {
            BlobLocation::Database => Self::Database(DatabaseBlobs { db }),
            BlobLocation::Directory(path) => {
                std::fs::create_dir_all(path).map_err(|err| {
                    anyhow::anyhow!("cannot create the blob directory {}: {err}", path.display())
                })?;
                let store = object_store::local::LocalFileSystem::new_with_prefix(path)?
                    .with_fsync(true)
                    .with_automatic_cleanup(false);
                Self::Objects(ObjectBlobs {
                    store: Arc::new(store),
                    prefix: ObjectPath::default(),
                    db,
                })
            }
            BlobLocation::S3 { bucket, prefix } => {
                // Credentials, region, endpoint and AWS_ALLOW_HTTP come from the environment,
                // as every S3 tool reads them.
                // A request may run for `request_timeout`; past that nobody waits for the
                // answer. Retries are bounded well inside it, so that a bucket that does not
                // answer is a 503 in seconds, not a request hanging for minutes.
                // Set key by key: replacing the client options whole would drop what the
                // environment set in them (AWS_ALLOW_HTTP, proxies).
                use object_store::ClientConfigKey;
                use object_store::aws::AmazonS3ConfigKey;
                let retry = object_store::RetryConfig {
                    max_retries: 3,
                    retry_timeout: Duration::from_secs(15).min(request_timeout),
                    ..object_store::RetryConfig::default()
                };
                let store = object_store::aws::AmazonS3Builder::from_env()
                    .with_bucket_name(bucket)
                    .with_config(
                        AmazonS3ConfigKey::Client(ClientConfigKey::ConnectTimeout),
                        "5s",
                    )
                    .with_config(
                        AmazonS3ConfigKey::Client(ClientConfigKey::Timeout),
                        format!("{}s", request_timeout.as_secs().max(1)),
                    )
                    .with_retry(retry)
                    .build()?;
                Self::Objects(ObjectBlobs {
                    store: Arc::new(store),
                    prefix: ObjectPath::from(prefix.as_str()),
                    db,
                })
            }
        })
    }

    /// Whether the bytes are in the records database (then a record's transaction need not
    /// write the blob's row, and a backup of the database holds them).
    pub fn in_database(&self) -> bool {
        matches!(self, Self::Database(_))
    }
}

impl Blobs {
    /// Writes a blob for a record that is about to refer to it, and returns once it is
    /// durable. For the database store that is the blob's row. For an object store the row is
    /// written (or its time refreshed) first, and only then the object: the row is what the
    /// sweeper claims before it removes anything, so a blob whose row an upload has just
    /// refreshed cannot be removed under it, and a blob the sweeper has claimed is waited for
    /// (its removal finishes, then the blob is written afresh).
    pub async fn write(&self, address: &Address, parts: &[Bytes]) -> DbResult<()> {
        match self {
            Self::Database(store) => store.put(address, parts).await,
            Self::Objects(store) => {
                let size: usize = parts.iter().map(Bytes::len).sum();
                store.reserve(address, size).await?;
                store.put(address, parts).await
            }
        }
    }

    /// In the transaction of the record that refers to `addresses`: fails unless each blob's
    /// row is there and not being swept. Written moments ago with a fresh time, so this holds
    /// unless something is badly wrong; checked because a record must never point at a
    /// missing blob.
    pub(crate) async fn check_rows(&self, tx: &mut Tx, addresses: &[&Address]) -> DbResult<()> {
        let object_store = !self.in_database();
        for address in addresses {
            // On PostgreSQL the row is also locked against a sweeper's claim until the record
            // commits (SQLite's one writer already keeps the sweeper out).
            let present: Option<i32> = on_tx!(&mut *tx, conn, backend => {
                let sql = backend.pick(
                    "select 1 from blob where sha256 = $1 and sweeping_at is null
                        and (bytes is not null or $2)",
                    "select 1 from blob where sha256 = $1 and sweeping_at is null
                        and (bytes is not null or $2) for share",
                );
                sqlx::query_scalar(sql)
                    .bind(address.as_str())
                    .bind(object_store)
                    .fetch_optional(&mut *conn)
                    .await?
            });
            if present.is_none() {
                return Err(DbError::Blob(format!(
                    "the blob {address} was removed before its record committed"
                )));
            }
        }
        Ok(())
    }
}

impl BlobStore for Blobs {
    async fn put(&self, address: &Address, parts: &[Bytes]) -> DbResult<()> {
        self.write(address, parts).await
    }

    async fn get(&self, address: &Address) -> DbResult<Option<Bytes>> {
        match self {
            Self::Database(store) => store.get(address).await,
            Self::Objects(store) => store.get(address).await,
        }
    }

    async fn check(&self) -> DbResult<()> {
        match self {
            Self::Database(store) => store.check().await,
            Self::Objects(store) => store.check().await,
        }
    }
}

/// No record refers to the blob `$1` (the trace columns that hold addresses, both indexed).
const UNREFERENCED: &str = "not exists (select 1 from trace where raw_sha256 = $1)
     and not exists (select 1 from trace where samples_sha256 = $1)";

/// Blobs in the records database's `blob` table.
#[derive(Clone)]
pub struct DatabaseBlobs {
    db: Db,
}

impl BlobStore for DatabaseBlobs {
    async fn put(&self, address: &Address, parts: &[Bytes]) -> DbResult<()> {
        let mut tx = self.db.begin().await?;
        write_in(&mut tx, address, parts).await?;
        tx.commit().await?;
        Ok(())
    }

    async fn get(&self, address: &Address) -> DbResult<Option<Bytes>> {
        let bytes: Option<Option<Vec<u8>>> = on_db!(&self.db, pool => {
            sqlx::query_scalar("select bytes from blob where sha256 = $1")
                .bind(address.as_str())
                .fetch_optional(pool)
                .await?
        });
        Ok(bytes.flatten().map(Bytes::from))
    }

    async fn check(&self) -> DbResult<()> {
        on_db!(&self.db, pool => {
            sqlx::query("select count(*) from (select 1 from blob limit 1) as b")
                .execute(pool)
                .await?;
        });
        Ok(())
    }
}

/// Writes a blob into the database store within `tx` (the record's own transaction, for an
/// upload: the blobs and the record then commit together, once). A blob stored already only
/// has its time refreshed.
pub(crate) async fn write_in(tx: &mut Tx, address: &Address, parts: &[Bytes]) -> DbResult<()> {
    match tx {
        Tx::Sqlite(tx) => write_in_sqlite(tx, address, parts).await,
        Tx::Postgres(tx) => write_in_postgres(tx, address, parts).await,
    }
}

/// [`write_in`] on SQLite, with no copy of the bytes.
async fn write_in_sqlite(
    conn: &mut sqlx::SqliteConnection,
    address: &Address,
    parts: &[Bytes],
) -> DbResult<()> {
    use sqlx::Row;
    let size = parts.iter().map(Bytes::len).sum::<usize>() as i64;
    // The first statement writes, so the transaction holds the write lock from the start
    // (a read first could not be upgraded once another writer has committed). A new blob
    // is made as a zeroblob of its size and filled in place, with no copy of the bytes
    // into a bound parameter.
    let inserted = sqlx::query(
        "insert into blob (sha256, size, bytes) values ($1, $2, zeroblob($2))
         on conflict (sha256) do nothing",
    )
    .bind(address.as_str())
    .bind(size)
    .execute(&mut *conn)
    .await?;
    let rowid = if inserted.rows_affected() == 1 {
        Some(inserted.last_insert_rowid())
    } else {
        // Stored already: its time is refreshed. A row without bytes (the store was a
        // directory or a bucket before) or of another size is written afresh.
        let row = sqlx::query(
            "update blob set created_at = $2
         where sha256 = $1 returning rowid, size, bytes is null as empty",
        )
        .bind(address.as_str())
        .bind(Timestamp::now())
        .fetch_one(&mut *conn)
        .await?;
        let empty: bool = row.try_get("empty")?;
        let stored: i64 = row.try_get("size")?;
        let rowid: i64 = row.try_get("rowid")?;
        if empty || stored != size {
            sqlx::query("update blob set size = $1, bytes = zeroblob($1) where rowid = $2")
                .bind(size)
                .bind(rowid)
                .execute(&mut *conn)
                .await?;
            Some(rowid)
        } else {
            None
        }
    };
    if let Some(rowid) = rowid {
        super::blob::fill(&mut *conn, c"blob", c"bytes", rowid, parts.iter()).await?;
    }
    Ok(())
}

/// [`write_in`] on PostgreSQL: one `bytea` value (PostgreSQL has no incremental writes into
/// a value). A deployment whose raw traces run to hundreds of MB keeps them in a bucket.
async fn write_in_postgres(
    conn: &mut sqlx::PgConnection,
    address: &Address,
    parts: &[Bytes],
) -> DbResult<()> {
    let size = parts.iter().map(Bytes::len).sum::<usize>();
    // Stored already with its bytes: only the time is refreshed, and the bytes are not sent.
    let refreshed = sqlx::query(
        "update blob set created_at = $2 where sha256 = $1 and bytes is not null and size = $3",
    )
    .bind(address.as_str())
    .bind(Timestamp::now())
    .bind(size as i64)
    .execute(&mut *conn)
    .await?;
    if refreshed.rows_affected() == 1 {
        return Ok(());
    }
    let mut bytes = Vec::with_capacity(size);
    for part in parts {
        bytes.extend_from_slice(part);
    }
    sqlx::query(
        "insert into blob (sha256, size, bytes, created_at) values ($1, $2, $3, $4)
         on conflict (sha256) do update
            set size = excluded.size, bytes = excluded.bytes, created_at = excluded.created_at,
                sweeping_at = null",
    )
    .bind(address.as_str())
    .bind(size as i64)
    .bind(bytes)
    .bind(Timestamp::now())
    .execute(&mut *conn)
    .await?;
    Ok(())
}

/// Blobs larger than this go to an object store as a multipart upload.
const MULTIPART_ABOVE: usize = 64 << 20;
/// The part size of a multipart upload (S3 takes 5 MiB to 5 GiB).
const MULTIPART_PART: usize = 16 << 20;

/// How long a sweeper's claim on a blob holds off an upload of the same content. Its removal
/// of the object takes at most the store's retry time (15 s); a claim older than this was left
/// by a sweeper that died, and is cleared.
const SWEEP_CLAIM_S: i64 = 60;

/// Blobs in an object store (a directory or an S3 bucket), with their rows in the records
/// database.
#[derive(Clone)]
pub struct ObjectBlobs {
    store: Arc<dyn ObjectStore>,
    prefix: ObjectPath,
    db: Db,
}

impl ObjectBlobs {
    /// `prefix/sha256/ab/abcdef…`: two hex digits of fan-out keep a directory store's
    /// directories small.
    fn path(&self, address: &Address) -> ObjectPath {
        let hex = address.as_str();
        let mut path = self.prefix.clone();
        for part in ["sha256", &hex[..2], hex] {
            path = path.clone().join(part);
        }
        path
    }

    /// Writes the blob's row with a fresh time before its object is written; waits while a
    /// sweeper holds a claim on it (and clears a claim whose sweeper died).
    async fn reserve(&self, address: &Address, size: usize) -> DbResult<()> {
        let deadline = std::time::Instant::now() + Duration::from_secs(SWEEP_CLAIM_S as u64 + 5);
        loop {
            let now = Timestamp::now();
            let written = on_db!(&self.db, pool => sqlx::query(
                "insert into blob (sha256, size, created_at) values ($1, $2, $4)
                 on conflict (sha256) do update
                    set created_at = excluded.created_at, sweeping_at = null
                  where blob.sweeping_at is null or blob.sweeping_at < $3",
            )
            .bind(address.as_str())
            .bind(size as i64)
            .bind(now.plus_seconds(-SWEEP_CLAIM_S))
            .bind(now)
            .execute(pool)
            .await?
            .rows_affected());
            if written == 1 {
                return Ok(());
            }
            if std::time::Instant::now() > deadline {
                return Err(DbError::Blob(format!(
                    "the blob {address} stayed claimed by the sweeper"
                )));
            }
            tokio::time::sleep(Duration::from_millis(200)).await;
        }
    }

    /// Removes an unreferenced blob's object and then its row, after claiming the row (one
    /// statement that checks the age and the references); false when the claim fails.
    async fn remove(&self, address: &Address, cutoff: Timestamp) -> DbResult<bool> {
        // Built from constants only.
        let claimed = on_db!(&self.db, pool => sqlx::query(sqlx::AssertSqlSafe(format!(
            "update blob set sweeping_at = $3
              where sha256 = $1 and created_at < $2 and sweeping_at is null and {UNREFERENCED}"
        )))
        .bind(address.as_str())
        .bind(cutoff)
        .bind(Timestamp::now())
        .execute(pool)
        .await?
        .rows_affected());
        if claimed != 1 {
            return Ok(false);
        }
        match self.store.delete(&self.path(address)).await {
            Ok(()) | Err(object_store::Error::NotFound { .. }) => {}
            Err(err) => {
                // The claim stays and runs out; the next sweep tries again.
                return Err(object_error(err));
            }
        }
        on_db!(&self.db, pool => {
            sqlx::query("delete from blob where sha256 = $1 and sweeping_at is not null")
                .bind(address.as_str())
                .execute(pool)
                .await?;
        });
        Ok(true)
    }
}

impl BlobStore for ObjectBlobs {
    async fn put(&self, address: &Address, parts: &[Bytes]) -> DbResult<()> {
        // Always written, even when stored already: content-addressed, so rewriting is
        // harmless, and it refreshes the last-modified time the sweeper reads.
        let path = self.path(address);
        let size: usize = parts.iter().map(Bytes::len).sum();
        if size <= MULTIPART_ABOVE {
            let payload: PutPayload = parts.iter().cloned().collect();
            self.store.put(&path, payload).await.map_err(object_error)?;
            return Ok(());
        }
        // A large blob goes up in parts, so that a failed part is retried alone and no single
        // request carries hundreds of MB.
        let upload = self
            .store
            .put_multipart(&path)
            .await
            .map_err(object_error)?;
        let mut writer = object_store::WriteMultipart::new_with_chunk_size(upload, MULTIPART_PART);
        for part in parts {
            writer.wait_for_capacity(4).await.map_err(object_error)?;
            writer.put(part.clone());
        }
        writer.finish().await.map_err(object_error)?;
        Ok(())
    }

    async fn get(&self, address: &Address) -> DbResult<Option<Bytes>> {
        match self.store.get(&self.path(address)).await {
            Ok(found) => Ok(Some(found.bytes().await.map_err(object_error)?)),
            Err(object_store::Error::NotFound { .. }) => Ok(None),
            Err(err) => Err(object_error(err)),
        }
    }

    async fn check(&self) -> DbResult<()> {
        self.store
            .list_with_delimiter(Some(&self.prefix))
            .await
            .map_err(object_error)?;
        Ok(())
    }
}

/// An object store's failure is the server's (or its operator's) problem, not the client's.
fn object_error(err: object_store::Error) -> DbError {
    DbError::Blob(err.to_string())
}

/// What one sweep did.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Swept {
    /// Blobs older than the grace time that no record refers to.
    pub candidates: usize,
    /// Of those, removed.
    pub removed: usize,
}

/// Removes every blob that no record refers to and that was last written more than `grace`
/// ago. `grace` must exceed the longest a request can run (see the module notes). The blobs'
/// rows say what exists: an object in the store without a row is not this database's and is
/// left alone.
pub async fn sweep(db: &Db, blobs: &Blobs, grace: Duration) -> DbResult<Swept> {
    let cutoff = jiff::Timestamp::now()
        .checked_sub(jiff::SignedDuration::try_from(grace).unwrap_or(jiff::SignedDuration::MAX))
        .unwrap_or(jiff::Timestamp::MIN);
    let cutoff = Timestamp::from_jiff(cutoff);
    let candidates: Vec<String> = on_db!(db, pool => sqlx::query_scalar(
        "select sha256 from blob b where created_at < $1 and sweeping_at is null
            and not exists (select 1 from trace where raw_sha256 = b.sha256)
            and not exists (select 1 from trace where samples_sha256 = b.sha256)",
    )
    .bind(cutoff)
    .fetch_all(pool)
    .await?);
    let mut swept = Swept {
        candidates: candidates.len(),
        removed: 0,
    };
    for address in candidates.iter().filter_map(|text| Address::parse(text)) {
        let removed = match blobs {
            // One statement: the age and the references are checked in the write that
            // removes the row (and with it the bytes), so an upload that refreshed it keeps it.
            Blobs::Database(_) => {
                // Built from constants only.
                on_db!(db, pool => sqlx::query(sqlx::AssertSqlSafe(format!(
                    "delete from blob where sha256 = $1 and created_at < $2 and {UNREFERENCED}"
                )))
                .bind(address.as_str())
                .bind(cutoff)
                .execute(pool)
                .await?
                .rows_affected())
                    == 1
            }
            Blobs::Objects(store) => store.remove(&address, cutoff).await?,
        };
        if removed {
            tracing::info!(%address, "removed a blob no record refers to");
            swept.removed += 1;
        }
    }
    Ok(swept)
}

/// Moves the bytes of traces stored before blobs had addresses (the `trace_raw` and
/// `trace_samples` tables) into `blobs`, one trace at a time, and returns how many traces were
/// moved. Each trace is moved whole or not at all: its blobs are written first, then its
/// `samples_sha256` is set and its old rows deleted in one transaction. Safe to stop at any
/// point and to run again; one trace's bytes are in memory at a time.
///
/// A trace whose raw bytes no longer match their stored SHA-256 is left where it is and logged:
/// a damaged record is for a person to look at, not to paper over.
pub async fn adopt_legacy(db: &Db, blobs: &Blobs) -> anyhow::Result<u64> {
    let mut after = 0_i64;
    let mut moved = 0_u64;
    loop {
        let ids: Vec<i64> = on_db!(db, pool => sqlx::query_scalar(
            "select trace_id from trace_raw where trace_id > $1 order by trace_id limit 64",
        )
        .bind(after)
        .fetch_all(pool)
        .await?);
        let Some(&last) = ids.last() else { break };
        after = last;
        for trace_id in ids {
            let (stored, raw, samples): (String, Vec<u8>, Option<Vec<u8>>) = on_db!(db, pool => {
                let row = sqlx::query(
                    "select t.raw_sha256, r.bytes, s.samples
                       from trace_raw r join trace t using (trace_id)
                       left join trace_samples s using (trace_id)
                      where r.trace_id = $1",
                )
                .bind(trace_id)
                .fetch_one(pool)
                .await?;
                (row.col("raw_sha256")?, row.col("bytes")?, row.col("samples")?)
            });
            let raw = vec![Bytes::from(raw)];
            let Some(samples) = samples else {
                tracing::error!(
                    trace_id,
                    "trace has raw bytes but no samples row: left in place"
                );
                continue;
            };

            let samples = vec![Bytes::from(samples)];
            let raw_address = Address::of(&raw);
            if raw_address.as_str() != stored {
                tracing::error!(trace_id, stored, actual = %raw_address, "raw bytes do not match their SHA-256: left in place");
                continue;
            }
            let samples_address = Address::of(&samples);
            blobs.write(&raw_address, &raw).await?;
            blobs.write(&samples_address, &samples).await?;
            let mut tx = db.begin().await?;
            on_tx!(&mut tx, conn => {
                sqlx::query("update trace set samples_sha256 = $1 where trace_id = $2")
                    .bind(samples_address.as_str())
                    .bind(trace_id)
                    .execute(&mut *conn)
                    .await?;
            });
            blobs
                .check_rows(&mut tx, &[&raw_address, &samples_address])
                .await?;
            on_tx!(&mut tx, conn => {
                sqlx::query("delete from trace_samples where trace_id = $1")
                    .bind(trace_id)
                    .execute(&mut *conn)
                    .await?;
                sqlx::query("delete from trace_raw where trace_id = $1")
                    .bind(trace_id)
                    .execute(&mut *conn)
                    .await?;
            });
            tx.commit().await?;
            moved += 1;
        }
    }
    if moved > 0 {
        tracing::info!(traces = moved, store = %describe(blobs), "moved stored traces into the blob store");
    }
    Ok(moved)
}

/// The store's kind, for logs.
fn describe(blobs: &Blobs) -> &'static str {
    match blobs {
        Blobs::Database(_) => "database",
        Blobs::Objects(_) => "objects",
    }
}
