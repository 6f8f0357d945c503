//! `/api/v1/traces`: upload in three forms, summaries, samples and the raw bytes.

use axum::body::Bytes;
use axum::extract::{FromRequest, Multipart, Path, Query, Request, State};
use axum::http::{HeaderMap, HeaderValue, StatusCode, header};
use axum::response::{IntoResponse, Response};
use axum::{Extension, Json};
use serde::{Deserialize, Serialize};
use sha2::{Digest, Sha256};
use utoipa::{IntoParams, ToSchema};

use super::fits::FitJob;
use super::{ApiQuery, has_media_type, read_body};
use crate::analysis::{FitTrace, Model};
use crate::app::AppState;
use crate::auth::Principal;
use crate::db::fits::Fit;
use crate::db::traces::{NewTrace, TraceFilter, TraceSummary, UploadFormat};
use crate::db::{self, Page};
use crate::domain::{Rig, Tyre};
use crate::error::{ApiError, ApiResult, Problem};
use crate::issue::{Issue, Issues};
use crate::trace::meta::{RawMeta, TraceMeta};
use crate::trace::{self, Trace, TraceKind};

/// The answer to an upload.
#[derive(Debug, Serialize, ToSchema)]
pub struct UploadResponse {
    /// The stored trace.
    pub trace: TraceSummary,
    /// The default fit of this trace on its own, when one trace suffices (a pendulum trace
    /// with its contact-patch length).
    pub fit: Option<Fit>,
    /// Why the default fit was not made, when it was attempted and could not be (the trace
    /// is stored all the same).
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub fit_problems: Vec<Issue>,
}

/// What an upload carried, before anything is checked.
pub struct Upload {
    /// Metadata as sent.
    pub meta: RawMeta,
    /// The trace itself.
    pub body: Body,
    /// How it arrived.
    pub format: UploadFormat,
    /// The file name a form gave, if any.
    pub file_name: Option<String>,
}

/// The trace bytes of an upload.
pub enum Body {
    /// CSV text (a `text/csv` body or a form's file).
    Csv(Bytes),
    /// A JSON upload: its bytes and its column arrays.
    Json {
        /// The bytes as received.
        raw: Bytes,
        /// Column arrays by header.
        columns: std::collections::BTreeMap<String, Vec<f64>>,
    },
}

impl Body {
    fn raw(&self) -> &Bytes {
        match self {
            Self::Csv(raw) | Self::Json { raw, .. } => raw,
        }
    }

    fn content_type(&self) -> &'static str {
        match self {
            Self::Csv(_) => "text/csv",
            Self::Json { .. } => "application/json",
        }
    }
}

const CSV_TYPES: &[&str] = &["text/csv", "application/csv", "text/plain"];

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
    if has_media_type(&headers, CSV_TYPES) {
        let meta = RawMeta::from_pairs(pairs.iter().map(|(k, v)| (k.as_str(), v.as_str())), issues);
        let raw = read_body(req, state, limit).await?;
        return Ok(Upload {
            meta,
            body: Body::Csv(raw),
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
        let mut multipart = Multipart::from_request(req, state)
            .await
            .map_err(|err| ApiError::malformed(format!("The form could not be read: {err}")))?;
        let mut fields: Vec<(String, String)> = pairs;
        let mut file: Option<(Bytes, Option<String>)> = None;
        while let Some(field) = multipart
            .next_field()
            .await
            .map_err(|err| multipart_error(&err, limit))?
        {
            let name = field.name().unwrap_or_default().to_owned();
            if name == "file" {
                let file_name = field.file_name().map(str::to_owned);
                let bytes = field
                    .bytes()
                    .await
                    .map_err(|err| multipart_error(&err, limit))?;
                file = Some((bytes, file_name));
            } else {
                let value = field
                    .text()
                    .await
                    .map_err(|err| multipart_error(&err, limit))?;
                fields.push((name, value));
            }
        }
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
            body: Body::Csv(raw),
            format: UploadFormat::Multipart,
            file_name: file_name.filter(|n| !n.is_empty()),
        });
    }
    let given = headers
        .get(header::CONTENT_TYPE)
        .and_then(|v| v.to_str().ok())
        .unwrap_or("none");
    Err(ApiError::UnsupportedMediaType(format!(
        "A trace upload is text/csv (metadata in the query), multipart/form-data (a 'file' field plus metadata fields) or application/json (metadata and column arrays); this request's Content-Type is {given}."
    )))
}

fn multipart_error(err: &axum::extract::multipart::MultipartError, limit: usize) -> ApiError {
    if err.status() == StatusCode::PAYLOAD_TOO_LARGE {
        ApiError::PayloadTooLarge(limit)
    } else {
        ApiError::malformed(format!("The form could not be read: {}", err.body_text()))
    }
}

/// Looks up the rig and tyre a trace names, recording what is missing or mismatched.
async fn lookup(
    state: &AppState,
    meta: &TraceMeta,
    issues: &mut Issues,
) -> ApiResult<(Option<Rig>, Option<Tyre>)> {
    let tyre = db::tyres::get(&state.db, &meta.tyre_id).await?;
    if tyre.is_none() {
        issues.push(Issue::field(
            "tyre_id",
            format!(
                "no tyre '{}' is registered: register it with POST /api/v1/tyres first",
                meta.tyre_id
            ),
        ));
    }
    let rig = db::rigs::get(&state.db, &meta.rig_id).await?;
    match &rig {
        None => issues.push(Issue::field(
            "rig_id",
            format!("no rig '{}' is registered: register it with POST /api/v1/rigs first", meta.rig_id),
        )),
        Some(rig) if !meta.kind.runs_on(rig.calibration.kind()) => issues.push(Issue::field(
            "kind",
            format!(
                "a {} trace cannot come from rig '{}', which is a {} rig: pendulum traces come from pendulum rigs, coast-downs from drum or vehicle rigs",
                meta.kind.as_str(),
                rig.rig_id,
                rig.calibration.kind().as_str()
            ),
        )),
        Some(_) => {}
    }
    Ok((rig, tyre))
}

/// The model a freshly uploaded trace is fitted with on its own, if one trace suffices.
fn default_model(summary: &TraceSummary, rig: Option<Rig>) -> Option<(Model, Rig)> {
    let rig = rig?;
    let meta = &summary.meta;
    let model = match Model::default_for(meta.kind, &rig.calibration)? {
        // Without L_cp a pendulum fit cannot separate Cr1 from Cr2; the client asks for it
        // explicitly then (POST /fits with options.contact_patch_m).
        Model::Pendulum => meta.contact_patch_m.map(|_| Model::Pendulum),
        // A drum run needs its load and the tyre's inertia and radius for the equivalent mass.
        Model::DrumCoastdown => (meta.load_n.is_some()
            && meta.tyre_inertia_kg_m2.is_some()
            && meta.tyre_rolling_radius_m.is_some())
        .then_some(Model::DrumCoastdown),
        Model::VehicleCoastdown => Some(Model::VehicleCoastdown),
    }?;
    Some((model, rig))
}

/// Parses and validates the samples. CPU-bound for large files, so it runs off the runtime.
fn parse_samples(
    kind: TraceKind,
    body: Body,
    rig: Option<Rig>,
) -> (Result<Option<Trace>, Vec<Issue>>, Body, String) {
    let sha256 = hex::encode(Sha256::digest(body.raw()));
    let parsed = match &body {
        Body::Csv(raw) => trace::csv::parse(raw, kind),
        Body::Json { columns, .. } => trace::json::columns(kind, columns.clone()),
    };
    let result = match (parsed, rig) {
        (Err(issues), _) => Err(issues),
        (Ok(_), None) => Ok(None),
        (Ok((columns, locator)), Some(rig)) => {
            Trace::build(kind, columns, &rig.calibration, &locator).map(Some)
        }
    };
    (result, body, sha256)
}

/// Upload a trace.
///
/// Three forms: a `text/csv` body with the metadata as query parameters (curl), a
/// `multipart/form-data` form with the CSV as field `file` plus metadata fields (web forms),
/// or a JSON object with the metadata and `columns` (pipelines). The bytes are stored exactly as
/// received, with their SHA-256; the samples are converted to SI. Every problem is reported at
/// once with its line and column (CSV) or field (JSON), and a refused upload stores nothing.
#[utoipa::path(post, path = "/api/v1/traces", tag = "traces",
    params(RawMeta),
    request_body(description = "The trace: CSV text (metadata in the query), a multipart form, or JSON",
        content(
            (String = "text/csv", example = "t_s,angle_rad\n0.000,0.6000\n0.002,0.5999\n"),
            (crate::trace::json::JsonUpload = "application/json"),
            (MultipartUpload = "multipart/form-data"),
        )),
    responses(
        (status = 201, description = "Stored", body = UploadResponse),
        (status = 400, description = "The body cannot be read as its media type", body = Problem, content_type = "application/problem+json"),
        (status = 413, description = "Body over the size limit", body = Problem, content_type = "application/problem+json"),
        (status = 415, description = "Not CSV, JSON or a multipart form", body = Problem, content_type = "application/problem+json"),
        (status = 422, description = "Invalid metadata or samples; each error names its line/column or field", body = Problem, content_type = "application/problem+json"),
    ))]
pub async fn upload(
    State(state): State<AppState>,
    Extension(principal): Extension<Principal>,
    req: Request,
) -> ApiResult<Response> {
    let mut issues = Issues::new();
    let upload = read_upload(&state, req, &mut issues).await?;
    let stored = ingest(&state, upload, issues, &principal).await?;
    Ok(super::created(
        format!("/api/v1/traces/{}", stored.trace.trace_id),
        stored,
    ))
}

/// Validates, parses and stores an upload, then runs its default fit. `issues` may already
/// hold problems found while reading the request; nothing is stored unless there are none.
/// The web form uses this too, so both refuse and accept exactly the same uploads.
pub async fn ingest(
    state: &AppState,
    upload: Upload,
    mut issues: Issues,
    principal: &Principal,
) -> ApiResult<UploadResponse> {
    let meta = upload.meta.validate(&mut issues);
    let (rig, tyre) = match &meta {
        Some(meta) => lookup(state, meta, &mut issues).await?,
        None => (None, None),
    };
    let rig_for_fit = rig.clone();
    let Some(kind) = meta.as_ref().map(|m| m.kind) else {
        return Err(refused(issues.into_vec()));
    };
    let (parsed, body, sha256) =
        tokio::task::spawn_blocking(move || parse_samples(kind, upload.body, rig))
            .await
            .map_err(|err| anyhow::anyhow!("trace parsing task failed: {err}"))?;
    let trace = match parsed {
        Ok(trace) => trace,
        Err(found) => {
            found.into_iter().for_each(|issue| issues.push(issue));
            None
        }
    };
    let (Some(meta), Some(trace), true) = (meta, trace, issues.is_empty()) else {
        return Err(refused(issues.into_vec()));
    };
    let content_type = body.content_type();
    let summary = db::traces::insert(
        &state.db,
        NewTrace {
            meta: &meta,
            trace: &trace,
            raw: body.raw(),
            raw_sha256: &sha256,
            upload_format: upload.format,
            content_type,
            file_name: upload.file_name.as_deref(),
            created_by: &principal.name,
        },
    )
    .await?;
    tracing::info!(
        trace_id = summary.trace_id,
        samples = summary.sample_count,
        "trace stored"
    );
    let (fit, fit_problems) = match (default_model(&summary, rig_for_fit), tyre) {
        (Some((model, rig)), Some(tyre)) => {
            let traces = vec![FitTrace {
                summary: summary.clone(),
                trace,
            }];
            let job = FitJob {
                model,
                traces,
                rig,
                tyre,
                options: serde_json::json!({}),
            };
            default_fit(state, job, &principal.name).await
        }
        _ => (None, vec![]),
    };
    Ok(UploadResponse {
        trace: summary,
        fit,
        fit_problems,
    })
}

/// The default fit of a stored upload. The trace is stored whatever happens here, so a fit
/// that cannot be made is reported beside it, never as a failed upload.
async fn default_fit(state: &AppState, job: FitJob, created_by: &str) -> (Option<Fit>, Vec<Issue>) {
    match super::fits::fit_and_store(state, job, created_by).await {
        Ok(fit) => (Some(fit), vec![]),
        Err(ApiError::FitRefused(issues) | ApiError::Validation { issues, .. }) => (None, issues),
        Err(ApiError::Busy(_)) => (
            None,
            vec![Issue::coded(
                "busy",
                "every fit worker was busy: run the fit later with POST /api/v1/fits",
            )],
        ),
        Err(other) => {
            tracing::error!(error = ?other, "default fit failed after the trace was stored");
            (
                None,
                vec![Issue::coded(
                    "fit_failed",
                    "the default fit failed on the server; the trace is stored",
                )],
            )
        }
    }
}

fn refused(issues: Vec<Issue>) -> ApiError {
    ApiError::Validation {
        detail: format!(
            "The trace was not stored: {} problem{} found. Nothing was written.",
            issues.len(),
            if issues.len() == 1 { "" } else { "s" }
        ),
        issues,
    }
}

/// The fields of a multipart upload (documentation only: the handler reads the form directly).
#[derive(Debug, ToSchema)]
#[allow(dead_code)]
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

fn parse_trace_id(text: &str) -> ApiResult<i64> {
    text.parse::<i64>().map_err(|_| ApiError::NotFound {
        what: "trace",
        id: text.to_owned(),
    })
}

async fn summary(state: &AppState, trace_id: &str) -> ApiResult<TraceSummary> {
    let id = parse_trace_id(trace_id)?;
    db::traces::get(&state.db, id)
        .await?
        .ok_or(ApiError::NotFound {
            what: "trace",
            id: trace_id.to_owned(),
        })
}

/// A stored trace's summary: kind, tyre, rig, conditions, sample count, duration, rate, SHA-256.
#[utoipa::path(get, path = "/api/v1/traces/{trace_id}", tag = "traces",
    params(("trace_id" = i64, Path, description = "Trace identifier")),
    responses(
        (status = 200, description = "The trace summary", body = TraceSummary),
        (status = 404, description = "No such trace", body = Problem, content_type = "application/problem+json"),
    ))]
pub async fn get(
    State(state): State<AppState>,
    Path(trace_id): Path<String>,
) -> ApiResult<Json<TraceSummary>> {
    summary(&state, &trace_id).await.map(Json)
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
    Path(trace_id): Path<String>,
    ApiQuery(params): ApiQuery<SamplesParams>,
    headers: HeaderMap,
) -> ApiResult<Response> {
    let csv = super::wants_csv(params.format.as_deref(), &headers)?;
    let summary = summary(&state, &trace_id).await?;
    let trace = db::traces::samples(&state.db, &summary)
        .await?
        .ok_or_else(|| anyhow::anyhow!("trace {} has no samples row", summary.trace_id))?;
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
            (String = "text/csv"), (String = "application/json"))),
        (status = 404, description = "No such trace", body = Problem, content_type = "application/problem+json"),
    ))]
pub async fn raw(
    State(state): State<AppState>,
    Path(trace_id): Path<String>,
) -> ApiResult<Response> {
    let summary = summary(&state, &trace_id).await?;
    let bytes = db::traces::raw(&state.db, summary.trace_id)
        .await?
        .ok_or_else(|| anyhow::anyhow!("trace {} has no raw row", summary.trace_id))?;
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
#[utoipa::path(get, path = "/api/v1/traces", tag = "traces", params(TraceListParams),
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
    let kind = match params.kind.as_deref() {
        None => None,
        Some(text) => Some(TraceKind::parse(text).ok_or_else(|| {
            ApiError::invalid(
                "Unknown trace kind.",
                Issue::field(
                    "kind",
                    format!("'{text}' is not a trace kind: use pendulum or coastdown"),
                ),
            )
        })?),
    };
    let filter = TraceFilter {
        tyre_id: params.tyre_id,
        kind,
    };
    let items = db::traces::list(
        &state.db,
        &filter,
        &Page {
            after: params.after,
            limit,
        },
    )
    .await?;
    let next_after = (items.len() == limit as usize)
        .then(|| items.last().map(|t| t.trace_id))
        .flatten();
    Ok(Json(TraceList { items, next_after }))
}
