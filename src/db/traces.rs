//! Queries on `trace`, `trace_raw` and `trace_samples`.

use super::{Db, DbRow, on_db, on_tx};
use serde::Serialize;
use utoipa::ToSchema;

use bytes::Bytes;

use super::blobs::{Address, BlobStore, Blobs};
use super::idempotency::AnswerWith;
use super::{DbError, DbResult, Page, json_column, to_json};
use crate::trace::daq::FileFormat;
use crate::trace::meta::TraceMeta;
use crate::trace::{SourceColumns, Trace, TraceKind};

/// How an upload arrived.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, ToSchema)]
#[serde(rename_all = "lowercase")]
pub enum UploadFormat {
    /// The file as the request body with the metadata in the query (a CSV, or a DAQ file as
    /// it was written: MDF4, TDMS, VBO; `file_format` says which).
    Csv,
    /// A `multipart/form-data` form with a file.
    Multipart,
    /// A JSON body with column arrays.
    Json,
}

impl UploadFormat {
    fn as_str(self) -> &'static str {
        match self {
            Self::Csv => "csv",
            Self::Multipart => "multipart",
            Self::Json => "json",
        }
    }

    fn parse(text: &str) -> Option<Self> {
        match text {
            "csv" => Some(Self::Csv),
            "multipart" => Some(Self::Multipart),
            "json" => Some(Self::Json),
            _ => None,
        }
    }
}

/// A stored trace as listed and summarised (no samples).
#[derive(Debug, Clone, Serialize, ToSchema)]
pub struct TraceSummary {
    /// Identifier assigned at upload.
    pub trace_id: i64,
    /// Metadata and test conditions.
    #[serde(flatten)]
    pub meta: TraceMeta,
    /// How it arrived.
    pub upload_format: UploadFormat,
    /// What the stored bytes are: `csv`, `json`, `mdf4`, `tdms` or `vbo`.
    pub file_format: FileFormat,
    /// Media type of the stored bytes (`text/csv`, `application/json`, `text/plain` for VBO,
    /// `application/octet-stream` for MDF4 and TDMS).
    pub content_type: String,
    /// File name given by the client, if any.
    pub file_name: Option<String>,
    /// The columns as uploaded and how they were converted.
    pub source_columns: SourceColumns,
    /// Number of samples.
    pub sample_count: i64,
    /// Time of the first sample, s.
    pub t_start_s: f64,
    /// Time from first to last sample, s.
    pub duration_s: f64,
    /// Mean sample rate, Hz.
    pub sample_rate_hz: f64,
    /// SHA-256 of the raw bytes, hex.
    pub raw_sha256: String,
    /// Size of the raw bytes.
    pub raw_bytes: i64,
    /// When it was stored (UTC, RFC 3339).
    pub uploaded_at: crate::timestamp::Timestamp,
    /// The token name that uploaded it (audit trail).
    pub created_by: Option<String>,
    /// A run cut from a session recording: the session's trace.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub source_trace_id: Option<i64>,
    /// A run cut from a session recording: its window `[t0, t1]` in the session's seconds.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub source_window_s: Option<[f64; 2]>,
    /// The content address of the stored samples (internal: how to find them in the blob
    /// store).
    #[serde(skip)]
    pub samples_sha256: Option<String>,
}

/// Everything stored for one upload.
#[derive(Clone, Copy)]
pub struct NewTrace<'a> {
    /// Validated metadata.
    pub meta: &'a TraceMeta,
    /// Validated samples.
    pub trace: &'a Trace,
    /// The bytes as received.
    pub raw: &'a bytes::Bytes,
    /// Their SHA-256, hex.
    pub raw_sha256: &'a str,
    /// How they arrived.
    pub upload_format: UploadFormat,
    /// What they are.
    pub file_format: FileFormat,
    /// A run cut from a session: the session's trace and the run's window in its seconds.
    pub source: Option<(i64, [f64; 2])>,
    /// Their media type.
    pub content_type: &'a str,
    /// File name, if given.
    pub file_name: Option<&'a str>,
    /// The token name uploading it.
    pub created_by: &'a str,
}

fn from_row(row: &impl DbRow) -> Result<TraceSummary, sqlx::Error> {
    let kind: String = row.col("kind")?;
    let format: String = row.col("upload_format")?;
    let file_format: String = row.col("file_format")?;
    let t0: Option<f64> = row.col("source_t0_s")?;
    let t1: Option<f64> = row.col("source_t1_s")?;
    Ok(TraceSummary {
        trace_id: row.col("trace_id")?,
        meta: TraceMeta {
            kind: TraceKind::parse(&kind)
                .ok_or_else(|| sqlx::Error::Decode(format!("trace kind {kind}").into()))?,
            tyre_id: row.col("tyre_id")?,
            rig_id: row.col("rig_id")?,
            load_n: row.col("load_n")?,
            pressure_kpa: row.col("pressure_kpa")?,
            ambient_c: row.col("ambient_c")?,
            contact_patch_m: row.col("contact_patch_m")?,
            tyre_inertia_kg_m2: row.col("tyre_inertia_kg_m2")?,
            tyre_rolling_radius_m: row.col("tyre_rolling_radius_m")?,
            t_since_warmup_s: row.col("t_since_warmup_s")?,
            direction: row.col("direction")?,
            operator: row.col("operator")?,
            notes: row.col("notes")?,
        },
        upload_format: UploadFormat::parse(&format)
            .ok_or_else(|| sqlx::Error::Decode(format!("upload format {format}").into()))?,
        file_format: FileFormat::parse(&file_format)
            .ok_or_else(|| sqlx::Error::Decode(format!("file format {file_format}").into()))?,
        source_trace_id: row.col("source_trace_id")?,
        source_window_s: t0.zip(t1).map(|(a, b)| [a, b]),
        content_type: row.col("content_type")?,
        file_name: row.col("file_name")?,
        source_columns: json_column(row, "source_columns")?,
        sample_count: row.col("sample_count")?,
        t_start_s: row.col("t_start_s")?,
        duration_s: row.col("duration_s")?,
        sample_rate_hz: row.col("sample_rate_hz")?,
        raw_sha256: row.col("raw_sha256")?,
        raw_bytes: row.col("raw_bytes")?,
        uploaded_at: row.col("uploaded_at")?,
        created_by: row.col("created_by")?,
        samples_sha256: row.col("samples_sha256")?,
    })
}

/// Stores an upload: its raw bytes and samples in the blob store, and its summary (and, with
/// `answer`, the request's idempotent answer) in one transaction. With the database store the
/// blobs are written in that same transaction; with a directory or a bucket they are durable
/// before it begins, so a stored trace never points at a missing blob, and a failure in between
/// leaves only blobs that no record refers to, which the sweeper removes.
pub async fn insert(
    db: &Db,
    blobs: &Blobs,
    new: NewTrace<'_>,
    answer: Option<AnswerWith<'_, TraceSummary>>,
) -> DbResult<TraceSummary> {
    let raw_address = Address::parse(new.raw_sha256)
        .ok_or_else(|| DbError::Blob(format!("{:?} is not a SHA-256", new.raw_sha256)))?;
    let raw_parts = split(new.raw);
    let samples = SampleBlob::of(new.trace);
    // A directory or a bucket: the blobs are written, and durable, before the record's
    // transaction begins. The database store writes them in that transaction instead, so the
    // blobs and the record commit together, once.
    if !blobs.in_database() {
        blobs.write(&raw_address, &raw_parts).await?;
        blobs.write(&samples.address, &samples.parts).await?;
    }
    let mut tx = db.begin().await?;
    if blobs.in_database() {
        super::blobs::write_in(&mut tx, &raw_address, &raw_parts).await?;
        super::blobs::write_in(&mut tx, &samples.address, &samples.parts).await?;
    }
    let summary = insert_row(&mut tx, &new, &samples.address).await?;
    // After the first write: a transaction that read first could not take the write lock
    // once another writer had committed (SQLite answers BUSY at once, without waiting).
    blobs
        .check_rows(&mut tx, &[&raw_address, &samples.address])
        .await?;
    if let Some(answer) = answer {
        answer.write(&mut tx, &summary).await?;
    }
    tx.commit().await?;
    Ok(summary)
}

/// A session recording and the runs cut from it, as stored together.
#[derive(Debug, Clone)]
pub struct StoredSession {
    /// The whole recording's trace.
    pub session: TraceSummary,
    /// Each run's trace, in time order, its `source_trace_id` the session's.
    pub runs: Vec<TraceSummary>,
}

/// Stores a session recording and the runs cut from it in one transaction (all or none): the
/// session's trace, then each run as a trace of its own with `source_trace_id` the session's
/// and its window. All share the session's raw bytes (one blob by content address); each has
/// its own samples. `runs` give their trace and window; their `raw`, `source` and format fields
/// are taken from `session`.
pub async fn insert_session(
    db: &Db,
    blobs: &Blobs,
    session: NewTrace<'_>,
    runs: &[(&Trace, [f64; 2])],
    answer: Option<AnswerWith<'_, StoredSession>>,
) -> DbResult<StoredSession> {
    let raw_address = Address::parse(session.raw_sha256)
        .ok_or_else(|| DbError::Blob(format!("{:?} is not a SHA-256", session.raw_sha256)))?;
    let raw_parts = split(session.raw);
    let session_samples = SampleBlob::of(session.trace);
    let run_samples: Vec<SampleBlob> = runs
        .iter()
        .map(|(trace, _)| SampleBlob::of(trace))
        .collect();
    if !blobs.in_database() {
        blobs.write(&raw_address, &raw_parts).await?;
        for samples in std::iter::once(&session_samples).chain(&run_samples) {
            blobs.write(&samples.address, &samples.parts).await?;
        }
    }
    let mut tx = db.begin().await?;
    if blobs.in_database() {
        super::blobs::write_in(&mut tx, &raw_address, &raw_parts).await?;
        for samples in std::iter::once(&session_samples).chain(&run_samples) {
            super::blobs::write_in(&mut tx, &samples.address, &samples.parts).await?;
        }
    }
    let stored_session = insert_row(&mut tx, &session, &session_samples.address).await?;
    let mut stored_runs = Vec::with_capacity(runs.len());
    for ((trace, window), samples) in runs.iter().zip(&run_samples) {
        let run = NewTrace {
            trace,
            source: Some((stored_session.trace_id, *window)),
            ..session
        };
        stored_runs.push(insert_row(&mut tx, &run, &samples.address).await?);
    }
    let mut addresses = vec![&raw_address, &session_samples.address];
    addresses.extend(run_samples.iter().map(|s| &s.address));
    blobs.check_rows(&mut tx, &addresses).await?;
    let stored = StoredSession {
        session: stored_session,
        runs: stored_runs,
    };
    if let Some(answer) = answer {
        answer.write(&mut tx, &stored).await?;
    }
    tx.commit().await?;
    Ok(stored)
}

/// A trace's samples in their stored form, and their content address.
struct SampleBlob {
    parts: Vec<Bytes>,
    address: Address,
}

impl SampleBlob {
    fn of(trace: &Trace) -> Self {
        let parts: Vec<Bytes> = trace
            .encoded_sample_chunks(1 << 16)
            .map(Bytes::from)
            .collect();
        let address = Address::of(&parts);
        Self { parts, address }
    }
}

/// Writes one trace's row in `tx`, its blobs already written.
async fn insert_row(
    tx: &mut super::Tx,
    new: &NewTrace<'_>,
    samples_address: &Address,
) -> DbResult<TraceSummary> {
    let raw_len = new.raw.len() as i64;
    let source = to_json(new.trace.source())?;
    let meta = new.meta;
    let summary = on_tx!(tx, conn => {
    let row = sqlx::query(
        "insert into trace (kind, tyre_id, rig_id, load_n, pressure_kpa, ambient_c, contact_patch_m,
             tyre_inertia_kg_m2, tyre_rolling_radius_m, t_since_warmup_s, direction, operator, notes,
             upload_format, content_type, file_name, source_columns, sample_count, t_start_s,
             duration_s, sample_rate_hz, raw_sha256, raw_bytes, created_by, samples_sha256,
             file_format, source_trace_id, source_t0_s, source_t1_s)
         values ($1, $2, $3, $4, $5, $6, $7, $8, $9, $10, $11, $12, $13, $14, $15, $16, $17, $18, $19, $20, $21, $22, $23, $24, $25,
             $26, $27, $28, $29) returning *",
    )
    .bind(meta.kind.as_str())
    .bind(&meta.tyre_id)
    .bind(&meta.rig_id)
    .bind(meta.load_n)
    .bind(meta.pressure_kpa)
    .bind(meta.ambient_c)
    .bind(meta.contact_patch_m)
    .bind(meta.tyre_inertia_kg_m2)
    .bind(meta.tyre_rolling_radius_m)
    .bind(meta.t_since_warmup_s)
    .bind(&meta.direction)
    .bind(&meta.operator)
    .bind(&meta.notes)
    .bind(new.upload_format.as_str())
    .bind(new.content_type)
    .bind(new.file_name)
    .bind(source)
    .bind(new.trace.len() as i64)
    .bind(new.trace.time_s()[0])
    .bind(new.trace.duration_s())
    .bind(new.trace.sample_rate_hz())
    .bind(new.raw_sha256)
    .bind(raw_len)
    .bind(new.created_by)
    .bind(samples_address.as_str())
    .bind(new.file_format.as_str())
    .bind(new.source.map(|(id, _)| id))
    .bind(new.source.map(|(_, w)| w[0]))
    .bind(new.source.map(|(_, w)| w[1]))
    .fetch_one(&mut *conn)
    .await?;
    from_row(&row)?
    });
    Ok(summary)
}

/// `bytes` as slices of at most 1 MiB (no copy), so that no single blob write is huge.
fn split(bytes: &Bytes) -> Vec<Bytes> {
    const PART: usize = 1 << 20;
    (0..bytes.len())
        .step_by(PART)
        .map(|start| bytes.slice(start..(start + PART).min(bytes.len())))
        .collect()
}

/// One trace's summary.
pub async fn get(db: &Db, trace_id: i64) -> DbResult<Option<TraceSummary>> {
    on_db!(db, pool => {
        let row = sqlx::query("select * from trace where trace_id = $1 and deleted_at is null")
            .bind(trace_id)
            .fetch_optional(pool)
            .await?;
        Ok(row.as_ref().map(from_row).transpose()?)
    })
}

/// The stored samples of a trace, rebuilt as a [`Trace`]; `None` when the blob store does not
/// hold them.
pub async fn samples(blobs: &Blobs, summary: &TraceSummary) -> DbResult<Option<Trace>> {
    let Some(address) = summary.samples_sha256.as_deref().and_then(Address::parse) else {
        return Ok(None);
    };
    let Some(bytes) = blobs.get(&address).await? else {
        return Ok(None);
    };
    // Damage, not an outage: a 500 (retrying cannot help), not the blob store's 503.
    let (time_s, signal) = crate::trace::decode_samples(&bytes).ok_or_else(|| {
        DbError::Other(sqlx::Error::Decode(
            format!("samples of trace {} have a torn length", summary.trace_id).into(),
        ))
    })?;
    Ok(Some(Trace::from_stored(
        summary.meta.kind,
        time_s,
        signal,
        summary.source_columns.clone(),
    )))
}

/// The raw bytes of a trace as uploaded; `None` when the blob store does not hold them.
pub async fn raw(blobs: &Blobs, summary: &TraceSummary) -> DbResult<Option<Bytes>> {
    match Address::parse(&summary.raw_sha256) {
        Some(address) => blobs.get(&address).await,
        None => Ok(None),
    }
}

/// Filters of the trace list.
#[derive(Debug, Clone, Default)]
pub struct TraceFilter {
    /// Only this tyre's traces.
    pub tyre_id: Option<String>,
    /// Only this kind.
    pub kind: Option<TraceKind>,
    /// Only this rig's traces.
    pub rig_id: Option<String>,
}

/// Traces newest first, one page (`after` is the smallest id of the previous page).
pub async fn list(db: &Db, filter: &TraceFilter, page: &Page<i64>) -> DbResult<Vec<TraceSummary>> {
    on_db!(db, pool => {
        let rows = sqlx::query(
            "select * from trace
         where deleted_at is null and ($1 is null or tyre_id = $1) and ($2 is null or kind = $2)
           and ($5 is null or rig_id = $5) and trace_id < $3
         order by trace_id desc limit $4",
        )
        .bind(&filter.tyre_id)
        .bind(filter.kind.map(TraceKind::as_str))
        .bind(page.after.unwrap_or(i64::MAX))
        .bind(i64::from(page.limit))
        .bind(&filter.rig_id)
        .fetch_all(pool)
        .await?;
        Ok(rows.iter().map(from_row).collect::<Result<_, _>>()?)
    })
}

/// Marks a trace deleted by `by` (soft: the row stays, it leaves lists and histories);
/// false when there is no such trace, or it is deleted already.
pub async fn soft_delete(db: &Db, trace_id: i64, by: &str) -> DbResult<bool> {
    super::soft_delete(db, super::SoftDeleted::Trace, trace_id, by).await
}

/// The ids of the traces uploaded with `operator`, oldest first.
pub async fn ids_by_operator(db: &Db, operator: &str) -> DbResult<Vec<i64>> {
    Ok(on_db!(db, pool => sqlx::query_scalar(
        "select trace_id from trace where operator = $1 order by trace_id",
    )
    .bind(operator)
    .fetch_all(pool)
    .await?))
}

/// Rewrites the upload times of `times`' traces, and the measured times of the fits that used
/// them as the fit service sets them (their traces' latest upload), in one transaction. Only
/// the demo data uses this: the API gives a trace no measurement time of its own.
pub async fn set_upload_times(
    db: &Db,
    times: &[(i64, crate::timestamp::Timestamp)],
) -> DbResult<()> {
    let mut tx = db.begin().await?;
    on_tx!(&mut tx, conn => {
        for (id, at) in times {
            sqlx::query("update trace set uploaded_at = $1 where trace_id = $2")
                .bind(at)
                .bind(id)
                .execute(&mut *conn)
                .await?;
        }
        for (id, _) in times {
            sqlx::query(
                "update fit set measured_at = (select max(t.uploaded_at) from fit_trace ft
                     join trace t on t.trace_id = ft.trace_id where ft.fit_id = fit.fit_id)
                  where fit_id in (select fit_id from fit_trace where trace_id = $1)",
            )
            .bind(id)
            .execute(&mut *conn)
            .await?;
        }
    });
    tx.commit().await
}
