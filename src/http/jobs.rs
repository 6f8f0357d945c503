//! `/api/v1/jobs`: queue a batch of fits and follow it.

use axum::extract::State;
use axum::http::{StatusCode, header};
use axum::response::{IntoResponse, Response};
use axum::{Extension, Json};
use serde::Deserialize;
use utoipa::ToSchema;

use super::ApiJson;
use crate::auth::Principal;
use crate::db::idempotency::Lease;
use crate::db::jobs::Job;
use crate::domain::fit::Model;
use crate::error::{ApiError, ApiResult, Problem};
use crate::ids::JobId;
use crate::issue::Issue;
use crate::service::jobs::{self as service, JobRequest, JobView, QueuedFit};
use crate::state::AppState;

/// A batch of fits: either `fits` (a list of fit requests, each as for `POST /api/v1/fits`),
/// or `tyre_id` (every stored trace of that tyre, each fitted on its own, with `model` and
/// `options` for all of them).
#[derive(Debug, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct NewJob {
    /// The fit requests, in order (at most 10,000).
    #[serde(default)]
    pub fits: Option<Vec<QueuedFit>>,
    /// Or: fit every stored trace of this tyre on its own.
    #[serde(default)]
    pub tyre_id: Option<String>,
    /// With `tyre_id`: the model for every trace (each trace's default when absent).
    #[serde(default)]
    pub model: Option<Model>,
    /// With `tyre_id`: the options for every fit.
    #[serde(default)]
    #[schema(value_type = Option<Object>)]
    pub options: Option<serde_json::Value>,
}

/// Queue a batch of fits.
///
/// Answers 202 at once with the job and its address (`Location`); poll `GET` on it for its
/// progress (`done` of `total`, `eta_s`) and each fit request's outcome: the fit made, or the
/// problem that refused it. The workers of every instance sharing the database take jobs from
/// one queue; a job whose instance stops is taken over by another worker and goes on where it
/// stopped, without making any fit twice.
#[utoipa::path(operation_id = "create_job", post, path = "/api/v1/jobs", tag = "jobs", request_body = NewJob, security(("bearer" = [])),
    responses(
        (status = 202, description = "The job, queued", body = Job),
        (status = 415, description = "Body is not JSON", body = Problem, content_type = "application/problem+json"),
        (status = 422, description = "Neither or both of `fits` and `tyre_id`, an empty or too long list, or an unknown tyre", body = Problem, content_type = "application/problem+json"),
        (status = 409, description = "Another request with this Idempotency-Key is still running (retry later), or took the key over from this one", body = Problem, content_type = "application/problem+json"),
        (status = 507, description = "The server's storage is full; nothing was stored", body = Problem, content_type = "application/problem+json"),
    ))]
pub async fn create(
    State(state): State<AppState>,
    Extension(principal): Extension<Principal>,
    lease: Option<Extension<Lease>>,
    ApiJson(body): ApiJson<NewJob>,
) -> ApiResult<Response> {
    let request = match (body.fits, body.tyre_id) {
        (Some(fits), None) if body.model.is_none() && body.options.is_none() => {
            JobRequest::Fits(fits)
        }
        (Some(_), None) => {
            return Err(ApiError::invalid(
                "A list of fit requests carries its models and options in each request.",
                Issue::field(
                    "model",
                    "with `fits`, give `model` and `options` in each fit request",
                ),
            ));
        }
        (None, Some(tyre_id)) => JobRequest::Tyre {
            tyre_id,
            model: body.model,
            options: body.options,
        },
        _ => {
            return Err(ApiError::invalid(
                "The job must say what to fit.",
                Issue::field(
                    "fits",
                    "give either `fits` (a list of fit requests) or `tyre_id` (every trace of a tyre), not both",
                ),
            ));
        }
    };
    let lease = lease.map(|Extension(lease)| lease);
    let job = service::enqueue(&state, request, &principal.name, lease.as_ref()).await?;
    Ok((
        StatusCode::ACCEPTED,
        [(header::LOCATION, service::job_location(&job))],
        Json(job),
    )
        .into_response())
}

/// A queued job: its progress and the outcome of each fit request done so far.
#[utoipa::path(operation_id = "get_job", get, path = "/api/v1/jobs/{job_id}", tag = "jobs", security(("bearer" = [])),
    params(("job_id" = i64, Path, description = "Job identifier")),
    responses(
        (status = 200, description = "The job", body = JobView),
        (status = 404, description = "No such job", body = Problem, content_type = "application/problem+json"),
    ))]
pub async fn get(State(state): State<AppState>, job_id: JobId) -> ApiResult<Json<JobView>> {
    service::get(&state, job_id.get()).await.map(Json)
}
