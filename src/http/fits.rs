//! `/api/v1/fits`: run a model over stored traces, and read fits back.

use std::time::Duration;

use axum::extract::{Path, State};
use axum::response::Response;
use axum::{Extension, Json};
use serde::Deserialize;
use utoipa::ToSchema;

use super::{ApiJson, created};
use crate::analysis::{self, FitInput, FitRefusal, FitTrace, Model};
use crate::app::AppState;
use crate::auth::Principal;
use crate::db::fits::{Fit, NewFit};
use crate::db::{self};
use crate::domain::{Rig, RigCalibration, Tyre};
use crate::error::{ApiError, ApiResult, Problem};
use crate::issue::Issue;

/// How long a fit waits for a free worker before the server answers 503.
const FIT_QUEUE_WAIT: Duration = Duration::from_secs(10);

/// Most traces one fit may use.
const MAX_TRACES_PER_FIT: usize = 50;

/// A fit request.
#[derive(Debug, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct FitRequest {
    /// The traces to fit, all of one tyre on one rig.
    pub trace_ids: Vec<i64>,
    /// The model; defaults to the one the traces' kind and rig call for.
    #[serde(default)]
    pub model: Option<Model>,
    /// Model options (pendulum: `noise_sigma_rad`, `viscous`, `contact_patch_m`,
    /// `turning_points`, `slip_mu_threshold`, `min_half_swings`, `weight_floor_rad`).
    #[serde(default)]
    #[schema(value_type = Object)]
    pub options: serde_json::Value,
}

/// Runs CPU-bound estimation off the async runtime, at most one job per fit worker; waits
/// [`FIT_QUEUE_WAIT`] for a free worker, then answers 503.
pub async fn run_blocking<T: Send + 'static>(
    state: &AppState,
    job: impl FnOnce() -> T + Send + 'static,
) -> ApiResult<T> {
    let permit = tokio::time::timeout(FIT_QUEUE_WAIT, state.fit_workers.clone().acquire_owned())
        .await
        .map_err(|_| ApiError::Busy(5))?
        .map_err(|err| anyhow::anyhow!("fit worker pool closed: {err}"))?;
    tokio::task::spawn_blocking(move || {
        let _permit = permit;
        job()
    })
    .await
    .map_err(|err| ApiError::Internal(anyhow::anyhow!("fit task failed: {err}")))
}

/// The API error for a fit that was not made.
pub fn refusal_error(refusal: FitRefusal) -> ApiError {
    match refusal {
        FitRefusal::Request(issues) => ApiError::Validation {
            detail: "The fit request cannot be carried out as sent.".into(),
            issues,
        },
        FitRefusal::Data(reasons) => ApiError::FitRefused(
            reasons
                .into_iter()
                .map(|w| Issue::coded(w.code, w.message))
                .collect(),
        ),
    }
}

/// Runs a fit off the async runtime, bounded by the fit workers, and stores it.
/// One fit to run: the model, its traces with their rig and tyre, and the options as sent.
pub struct FitJob {
    /// The model.
    pub model: Model,
    /// The traces, in the order given.
    pub traces: Vec<FitTrace>,
    /// Their rig.
    pub rig: Rig,
    /// Their tyre.
    pub tyre: Tyre,
    /// Options as sent (`null` or `{}` for defaults).
    pub options: serde_json::Value,
}

pub async fn fit_and_store(state: &AppState, job: FitJob, created_by: &str) -> ApiResult<Fit> {
    let FitJob {
        model,
        traces,
        rig,
        tyre,
        options,
    } = job;
    let trace_ids: Vec<i64> = traces.iter().map(|t| t.summary.trace_id).collect();
    let Some(first) = traces.first().map(|t| &t.summary.meta) else {
        return Err(ApiError::invalid(
            "Nothing to fit.",
            Issue::field("trace_ids", "give at least one trace id"),
        ));
    };
    let conditions = [first.load_n, first.pressure_kpa, first.ambient_c];
    let measured_at = traces
        .iter()
        .map(|t| t.summary.uploaded_at.clone())
        .max()
        .unwrap_or_default();
    let parasitic = match rig.calibration {
        RigCalibration::Drum { .. } => db::rigs::current_parasitic(&state.db, &rig.rig_id).await?,
        _ => None,
    };
    let (outcome, rig, tyre) = run_blocking(state, move || {
        let options = if options.is_null() {
            serde_json::json!({})
        } else {
            options
        };
        let outcome = analysis::run(&FitInput {
            model,
            traces: &traces,
            rig: &rig,
            tyre: &tyre,
            options: &options,
            parasitic: parasitic.as_ref().map(|p| &p.calibration),
        });
        (outcome, rig, tyre)
    })
    .await?;
    let outcome = outcome.map_err(refusal_error)?;
    let fit = db::fits::insert(
        &state.db,
        NewFit {
            outcome: &outcome,
            model,
            tyre_id: &tyre.tyre_id,
            rig_id: &rig.rig_id,
            rig_snapshot: &rig.calibration,
            trace_ids: &trace_ids,
            conditions,
            measured_at: &measured_at,
            created_by,
        },
    )
    .await?;
    tracing::info!(fit_id = fit.fit_id, model = model.as_str(), "fit stored");
    Ok(fit)
}

/// Loads the traces of a request with their samples, checking they share a tyre and a rig.
pub async fn load_traces(
    state: &AppState,
    trace_ids: &[i64],
) -> ApiResult<(Vec<FitTrace>, Rig, Tyre)> {
    let mut issues = Vec::new();
    if trace_ids.is_empty() {
        issues.push(Issue::field("trace_ids", "give at least one trace id"));
    }
    if trace_ids.len() > MAX_TRACES_PER_FIT {
        issues.push(Issue::field(
            "trace_ids",
            format!(
                "{} traces: one fit uses at most {MAX_TRACES_PER_FIT}",
                trace_ids.len()
            ),
        ));
    }
    let mut summaries = Vec::with_capacity(trace_ids.len());
    for (i, &id) in trace_ids.iter().enumerate() {
        if trace_ids[..i].contains(&id) {
            issues.push(Issue::field(
                format!("trace_ids[{i}]"),
                format!("trace {id} is listed twice"),
            ));
            continue;
        }
        match db::traces::get(&state.db, id).await? {
            Some(summary) => summaries.push(summary),
            None => issues.push(Issue::field(
                format!("trace_ids[{i}]"),
                format!("there is no trace {id}"),
            )),
        }
    }
    if let Some(first) = summaries.first() {
        for other in &summaries[1..] {
            if other.meta.tyre_id != first.meta.tyre_id || other.meta.rig_id != first.meta.rig_id {
                issues.push(Issue::field(
                    "trace_ids",
                    format!(
                        "trace {} is tyre '{}' on rig '{}' but trace {} is tyre '{}' on rig '{}': one fit covers one tyre on one rig",
                        first.trace_id, first.meta.tyre_id, first.meta.rig_id, other.trace_id, other.meta.tyre_id, other.meta.rig_id
                    ),
                ));
            }
        }
    }
    if !issues.is_empty() {
        return Err(ApiError::Validation {
            detail: "The fit request names traces that cannot be fitted together.".into(),
            issues,
        });
    }
    let first = &summaries[0];
    let rig = db::rigs::get(&state.db, &first.meta.rig_id)
        .await?
        .ok_or_else(|| {
            anyhow::anyhow!(
                "rig {} of trace {} vanished",
                first.meta.rig_id,
                first.trace_id
            )
        })?;
    let tyre = db::tyres::get(&state.db, &first.meta.tyre_id)
        .await?
        .ok_or_else(|| {
            anyhow::anyhow!(
                "tyre {} of trace {} vanished",
                first.meta.tyre_id,
                first.trace_id
            )
        })?;
    let mut traces = Vec::with_capacity(summaries.len());
    for summary in summaries {
        let trace = db::traces::samples(&state.db, &summary)
            .await?
            .ok_or_else(|| anyhow::anyhow!("trace {} has no samples", summary.trace_id))?;
        traces.push(FitTrace { summary, trace });
    }
    Ok((traces, rig, tyre))
}

/// Fit a model to one or more traces.
///
/// A pendulum fit uses one trace. The answer carries the parameters with standard errors,
/// 95 % intervals and covariance, diagnostics, warnings with reason codes, per-swing details
/// and the steady-state value against the standards. A fit the data cannot support answers
/// 422 with the reasons.
#[utoipa::path(post, path = "/api/v1/fits", tag = "fits", request_body = FitRequest,
    responses(
        (status = 201, description = "The fit", body = Fit),
        (status = 415, description = "Body is not JSON", body = Problem, content_type = "application/problem+json"),
        (status = 422, description = "Invalid request, or the data cannot support the fit (reasons with codes)", body = Problem, content_type = "application/problem+json"),
        (status = 503, description = "Every fit worker is busy; retry after the Retry-After seconds", body = Problem, content_type = "application/problem+json"),
    ))]
pub async fn create(
    State(state): State<AppState>,
    Extension(principal): Extension<Principal>,
    ApiJson(request): ApiJson<FitRequest>,
) -> ApiResult<Response> {
    let (traces, rig, tyre) = load_traces(&state, &request.trace_ids).await?;
    let kind = traces[0].trace.kind();
    let model = match request.model {
        Some(model) => model,
        None => Model::default_for(kind, &rig.calibration).ok_or_else(|| {
            ApiError::invalid(
                "No model fits these traces.",
                Issue::field(
                    "model",
                    "name the model: pendulum, drum_coastdown or vehicle_coastdown",
                ),
            )
        })?,
    };
    let job = FitJob {
        model,
        traces,
        rig,
        tyre,
        options: request.options,
    };
    let fit = fit_and_store(&state, job, &principal.name).await?;
    Ok(created(format!("/api/v1/fits/{}", fit.fit_id), fit))
}

/// A stored fit.
#[utoipa::path(get, path = "/api/v1/fits/{fit_id}", tag = "fits",
    params(("fit_id" = i64, Path, description = "Fit identifier")),
    responses(
        (status = 200, description = "The fit", body = Fit),
        (status = 404, description = "No such fit", body = Problem, content_type = "application/problem+json"),
    ))]
pub async fn get(
    State(state): State<AppState>,
    Path(fit_id): Path<String>,
) -> ApiResult<Json<Fit>> {
    let not_found = || ApiError::NotFound {
        what: "fit",
        id: fit_id.clone(),
    };
    let id: i64 = fit_id.parse().map_err(|_| not_found())?;
    db::fits::get(&state.db, id)
        .await?
        .map(Json)
        .ok_or_else(not_found)
}
