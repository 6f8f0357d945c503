//! `/api/v1/traces`: upload in three forms, summaries, samples and the raw bytes, delete.

use axum::extract::{FromRequest, Multipart, Query, Request, State};
use axum::http::{HeaderMap, HeaderValue, StatusCode, header};
use axum::response::{IntoResponse, Response};
use axum::{Extension, Json};
use serde::{Deserialize, Serialize};
use utoipa::{IntoParams, ToSchema};

use super::{ApiQuery, has_media_type, read_body};
use crate::auth::Principal;
use crate::db::Page;
use crate::db::idempotency::Lease;
use crate::db::traces::{TraceFilter, TraceSummary, UploadFormat};
use crate::error::{ApiError, ApiResult, Problem};
use crate::extract::read_multipart;
use crate::ids::TraceId;
use crate::issue::{Issue, Issues};
use crate::service::traces::{self as service, Body, Upload, UploadResponse};
use crate::state::AppState;
use crate::trace::meta::RawMeta;
use crate::trace::{self, TraceKind};

/// Media types of a file sent as the body, with the metadata in the query: CSV text, or a DAQ
/// file as it was written (recognised by its content: MDF4, TDMS, VBO).
const FILE_TYPES: &[&str] = &[
    "text/csv",
    "application/csv",
    "text/plain",
    "application/octet-stream",
    "application/x-mf4",
    "application/x-tdms",
];

fn query_pairs(uri: &axum::http::Uri) -> ApiResult<Vec<(String, String)>> {
    Query::<Vec<(String, String)>>::try_from_uri(uri)
        .map(|q| q.0)
        .map_err(|err| {
            ApiError::malformed(format!(
                "The query string could not be read: {}",
                err.body_text()
            ))
        })
}

async fn read_upload(state: &AppState, req: Request, issues: &mut Issues) -> ApiResult<Upload> {
    let limit = state.config.max_upload_bytes;
    let pairs = query_pairs(req.uri())?;
    let headers = req.headers().clone();
    if has_media_type(&headers, FILE_TYPES) {
        let meta = RawMeta::from_pairs(pairs.iter().map(|(k, v)| (k.as_str(), v.as_str())), issues);
        let raw = read_body(req, state, limit).await?;
        return Ok(Upload {
            meta,
            body: Body::file(raw),
            format: UploadFormat::Csv,
            file_name: None,
        });
    }
    if has_media_type(&headers, &["application/json"]) {
        if !pairs.is_empty() {
            issues.push(Issue::general(
                "a JSON upload carries its metadata in the body: move the query parameters into the JSON object",
            ));
        }
        let raw = read_body(req, state, limit).await?;
        let (meta, columns) =
            trace::json::parse(&raw).map_err(|err| super::json_error(&err, "a trace upload"))?;
        return Ok(Upload {
            meta,
            body: Body::Json { raw, columns },
            format: UploadFormat::Json,
            file_name: None,
        });
    }
    if has_media_type(&headers, &["multipart/form-data"]) {
        let multipart = Multipart::from_request(req, state)
            .await
            .map_err(|err| ApiError::malformed(format!("The form could not be read: {err}")))?;
        let form = read_multipart(multipart, limit).await?;
        let mut fields: Vec<(String, String)> = pairs;
        fields.extend(form.values);
        let file = form.file;
        let meta =
            RawMeta::from_pairs(fields.iter().map(|(k, v)| (k.as_str(), v.as_str())), issues);
        let Some((raw, file_name)) = file else {
            return Err(ApiError::invalid(
                "The form has no trace file.",
                Issue::field(
                    "file",
                    "missing: attach the CSV trace as the form field 'file'",
                ),
            ));
        };
        return Ok(Upload {
            meta,
            body: Body::file(raw),
            format: UploadFormat::Multipart,
            file_name: file_name.filter(|n| !n.is_empty()),
        });
    }
    let given = headers
        .get(header::CONTENT_TYPE)
        .and_then(|v| v.to_str().ok())
        .unwrap_or("none");
    Err(ApiError::UnsupportedMediaType(format!(
        "A trace upload is a file as the body (text/csv, or application/octet-stream for an MDF4, TDMS or VBO file; metadata in the query), multipart/form-data (a 'file' field plus metadata fields) or application/json (metadata and column arrays); this request's Content-Type is {given}."
    )))
}

/// Upload a trace.
///
/// Three forms: a file as the body with the metadata as query parameters (curl, a DAQ's
/// export script), a `multipart/form-data` form with the file as field `file` plus metadata
/// fields (web forms), or a JSON object with the metadata and `columns` (pipelines). The file
/// is CSV, or a DAQ file as it was written (ASAM MDF4, NI TDMS, Racelogic VBO), recognised by
/// its content; its channels are chosen by `signal_channel`/`time_channel` or the rig's channel
/// map. A mark log (`marks_per_rev`) becomes the drum's speed. The bytes are stored exactly as
/// received, with their SHA-256; the samples are converted to SI. Every problem is reported at
/// once with its line and column (CSV), field (JSON) or block and channel (DAQ files), and a
/// refused upload stores nothing.
#[utoipa::path(post, path = "/api/v1/traces", tag = "traces",
    params(RawMeta),
    request_body(description = "The trace: a CSV or DAQ file (metadata in the query), a multipart form, or JSON",
        content(
            (String = "text/csv", example = "t_s,angle_rad\n0.000,0.6000\n0.002,0.5999\n"),
            (Vec<u8> = "application/octet-stream"),
            (crate::trace::json::JsonUpload = "application/json"),
            (MultipartUpload = "multipart/form-data"),
        )),
    responses(
        (status = 201, description = "Stored (a session: the recording and its runs)", body = UploadResponse),
        (status = 200, description = "dry_run=true: the runs a session split would store; nothing was stored", body = service::SessionPreview),
        (status = 400, description = "The body cannot be read as its media type", body = Problem, content_type = "application/problem+json"),
        (status = 413, description = "Body over the size limit", body = Problem, content_type = "application/problem+json"),
        (status = 415, description = "Not a file, JSON or a multipart form", body = Problem, content_type = "application/problem+json"),
        (status = 422, description = "Invalid metadata or samples; each error names its line/column or field", body = Problem, content_type = "application/problem+json"),
        (status = 409, description = "Another request with this Idempotency-Key is still running (retry later), or took the key over from this one", body = Problem, content_type = "application/problem+json"),
        (status = 507, description = "The server's storage is full; nothing was stored", body = Problem, content_type = "application/problem+json"),
    ))]
pub async fn upload(
    State(state): State<AppState>,
    Extension(principal): Extension<Principal>,
    lease: Option<Extension<Lease>>,
    req: Request,
) -> ApiResult<Response> {
    let mut issues = Issues::new();
    let upload = read_upload(&state, req, &mut issues).await?;
    if upload.meta.dry_run == Some(true) {
        let preview = service::preview(&state, upload, issues).await?;
        return Ok(Json(preview).into_response());
    }
    let lease = lease.map(|Extension(lease)| lease);
    let stored = service::ingest(&state, upload, issues, &principal, lease.as_ref()).await?;
    Ok(super::created(
        service::trace_location(&stored.trace),
        stored,
    ))
}

/// The fields of a multipart upload (documentation only: the handler reads the form directly).
#[derive(Debug, ToSchema)]
#[expect(
    dead_code,
    reason = "read by the OpenAPI derive only: the handler reads the form itself"
)]
pub struct MultipartUpload {
    /// The CSV trace file.
    #[schema(format = Binary, value_type = String)]
    file: Vec<u8>,
    /// Trace kind and the other metadata fields, as for the CSV upload's query parameters.
    kind: String,
    /// The tyre tested.
    tyre_id: String,
    /// The rig used.
    rig_id: String,
}

/// A stored trace's summary: kind, tyre, rig, conditions, sample count, duration, rate, SHA-256.
#[utoipa::path(operation_id = "get_trace", get, path = "/api/v1/traces/{trace_id}", tag = "traces",
    params(("trace_id" = i64, Path, description = "Trace identifier")),
    responses(
        (status = 200, description = "The trace summary", body = TraceSummary),
        (status = 404, description = "No such trace", body = Problem, content_type = "application/problem+json"),
    ))]
pub async fn get(
    State(state): State<AppState>,
    trace_id: TraceId,
) -> ApiResult<Json<TraceSummary>> {
    service::summary(&state, trace_id).await.map(Json)
}

/// Sample columns in SI, as JSON.
#[derive(Debug, Serialize, ToSchema)]
pub struct Samples {
    /// Trace identifier.
    pub trace_id: i64,
    /// `t_s` and `angle_rad` (pendulum) or `speed_m_s` (coast-down), equally long.
    #[schema(value_type = Object)]
    pub columns: serde_json::Map<String, serde_json::Value>,
}

/// Output format of `/samples`.
#[derive(Debug, Deserialize, IntoParams)]
#[into_params(parameter_in = Query)]
pub struct SamplesParams {
    /// `csv` or `json`; overrides the Accept header.
    pub format: Option<String>,
}

/// The parsed samples in SI, as CSV (`Accept: text/csv` or `?format=csv`) or JSON.
#[utoipa::path(get, path = "/api/v1/traces/{trace_id}/samples", tag = "traces",
    params(("trace_id" = i64, Path, description = "Trace identifier"), SamplesParams),
    responses(
        (status = 200, description = "The samples", content(
            (Samples = "application/json"),
            (String = "text/csv", example = "t_s,angle_rad\n0,0.6\n0.002,0.5999\n"))),
        (status = 404, description = "No such trace", body = Problem, content_type = "application/problem+json"),
        (status = 422, description = "Unknown format", body = Problem, content_type = "application/problem+json"),
    ))]
pub async fn samples(
    State(state): State<AppState>,
    trace_id: TraceId,
    ApiQuery(params): ApiQuery<SamplesParams>,
    headers: HeaderMap,
) -> ApiResult<Response> {
    let csv = super::wants_csv(params.format.as_deref(), &headers)?;
    let (summary, trace) = service::with_samples(&state, trace_id).await?;
    let signal_name = trace.kind().signal_name();
    if csv {
        let mut out = String::with_capacity(trace.len() * 24 + 32);
        out.push_str("t_s,");
        out.push_str(signal_name);
        out.push('\n');
        for (t, x) in trace.time_s().iter().zip(trace.signal()) {
            // `{}` prints the shortest text that parses back to the same f64.
            use std::fmt::Write;
            let _ = writeln!(out, "{t},{x}");
        }
        return Ok((
            [(
                header::CONTENT_TYPE,
                HeaderValue::from_static("text/csv; charset=utf-8"),
            )],
            out,
        )
            .into_response());
    }
    let mut columns = serde_json::Map::new();
    columns.insert("t_s".into(), serde_json::json!(trace.time_s()));
    columns.insert(signal_name.into(), serde_json::json!(trace.signal()));
    Ok(Json(Samples {
        trace_id: summary.trace_id,
        columns,
    })
    .into_response())
}

/// The bytes exactly as uploaded, with their original media type; the ETag is their SHA-256.
#[utoipa::path(get, path = "/api/v1/traces/{trace_id}/raw", tag = "traces",
    params(("trace_id" = i64, Path, description = "Trace identifier")),
    responses(
        (status = 200, description = "The uploaded bytes", content(
            (String = "text/csv"), (serde_json::Value = "application/json"))),
        (status = 404, description = "No such trace", body = Problem, content_type = "application/problem+json"),
    ))]
pub async fn raw(State(state): State<AppState>, trace_id: TraceId) -> ApiResult<Response> {
    let (summary, bytes) = service::raw(&state, trace_id).await?;
    let content_type = HeaderValue::from_str(&summary.content_type)
        .unwrap_or(HeaderValue::from_static("application/octet-stream"));
    let etag = HeaderValue::from_str(&format!("\"{}\"", summary.raw_sha256))
        .unwrap_or(HeaderValue::from_static("\"\""));
    Ok((
        [(header::CONTENT_TYPE, content_type), (header::ETAG, etag)],
        bytes,
    )
        .into_response())
}

/// Filters and page of the trace list.
#[derive(Debug, Deserialize, IntoParams)]
#[into_params(parameter_in = Query)]
pub struct TraceListParams {
    /// Only this tyre's traces.
    pub tyre_id: Option<String>,
    /// Only this kind (`pendulum` or `coastdown`).
    pub kind: Option<String>,
    /// Only this rig's traces.
    pub rig_id: Option<String>,
    /// Rows per page, 1–500 (default 50).
    pub limit: Option<u32>,
    /// The `next_after` value of the previous page.
    pub after: Option<i64>,
}

/// One page of traces, newest first.
#[derive(Debug, Serialize, ToSchema)]
pub struct TraceList {
    /// Trace summaries, newest first.
    pub items: Vec<TraceSummary>,
    /// Pass as `after` to get the next page; absent on the last page.
    pub next_after: Option<i64>,
}

/// Stored traces, newest first, filtered by tyre and kind.
#[utoipa::path(operation_id = "list_traces", get, path = "/api/v1/traces", tag = "traces", params(TraceListParams),
    responses(
        (status = 200, description = "One page of traces", body = TraceList),
        (status = 422, description = "Bad filter or page parameters", body = Problem, content_type = "application/problem+json"),
    ))]
pub async fn list(
    State(state): State<AppState>,
    ApiQuery(params): ApiQuery<TraceListParams>,
) -> ApiResult<Json<TraceList>> {
    let limit = super::PageParams {
        limit: params.limit,
        after: None,
    }
    .limit()?;
    let kind = super::filter(
        "kind",
        params.kind.as_deref(),
        TraceKind::parse,
        "pendulum or coastdown",
    )?;
    let filter = TraceFilter {
        tyre_id: params.tyre_id,
        kind,
        rig_id: params.rig_id,
    };
    let items = service::list(
        &state,
        &filter,
        &Page {
            after: params.after,
            limit,
        },
    )
    .await?;
    let next_after = super::next_after(&items, limit, |t| t.trace_id);
    Ok(Json(TraceList { items, next_after }))
}

/// Delete a trace (soft: it leaves every list and history; its raw bytes are kept).
#[utoipa::path(delete, path = "/api/v1/traces/{trace_id}", tag = "traces", security(("bearer" = [])),
    params(("trace_id" = i64, Path, description = "Trace identifier")),
    responses(
        (status = 204, description = "Deleted (the bytes are kept)"),
        (status = 401, description = "No valid token", body = Problem, content_type = "application/problem+json"),
        (status = 403, description = "Not an admin token", body = Problem, content_type = "application/problem+json"),
        (status = 404, description = "No such trace", body = Problem, content_type = "application/problem+json"),
    ))]
pub async fn delete_trace(
    State(state): State<AppState>,
    Extension(principal): Extension<Principal>,
    trace_id: TraceId,
) -> ApiResult<Response> {
    service::delete(&state, trace_id, &principal.name).await?;
    Ok(StatusCode::NO_CONTENT.into_response())
}
