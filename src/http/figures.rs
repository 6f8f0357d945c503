//! SVG figures at their own URLs, so a pipeline or a report can embed them.

use crate::extract::ApiPath;
use axum::extract::State;
use axum::http::header;
use axum::response::{IntoResponse, Response};

use super::ApiQuery;
use crate::error::{ApiError, ApiResult, Problem};
use crate::ids::{FitId, TraceId};
use crate::service::figures as service;
use crate::service::history::HistoryParams;
use crate::state::AppState;

fn svg(svg: String) -> Response {
    ([(header::CONTENT_TYPE, "image/svg+xml")], svg).into_response()
}

/// A figure of a fit as SVG.
#[utoipa::path(get, path = "/api/v1/fits/{fit_id}/plots/{name}", tag = "figures",
    params(("fit_id" = i64, Path, description = "Fit identifier"),
           ("name" = String, Path, description = "pendulum: `trace.svg`, `apparent-cr.svg`, `residuals.svg`; coast-down: `speed.svg`, `force.svg`, `residuals.svg`")),
    responses(
        (status = 200, description = "The figure", content_type = "image/svg+xml", body = String),
        (status = 404, description = "No such fit or figure", body = Problem, content_type = "application/problem+json"),
    ))]
pub async fn fit_plot(
    State(state): State<AppState>,
    ApiPath((fit_id, name)): ApiPath<(String, String)>,
) -> ApiResult<Response> {
    let fit_id = FitId::parse(&fit_id).ok_or(ApiError::NotFound {
        what: FitId::WHAT,
        id: fit_id,
    })?;
    service::of_fit(&state, fit_id, &name).await.map(svg)
}

/// A trace as uploaded, as SVG.
#[utoipa::path(get, path = "/api/v1/traces/{trace_id}/plot.svg", tag = "figures",
    params(("trace_id" = i64, Path, description = "Trace identifier")),
    responses(
        (status = 200, description = "The figure", content_type = "image/svg+xml", body = String),
        (status = 404, description = "No such trace", body = Problem, content_type = "application/problem+json"),
    ))]
pub async fn trace_plot(State(state): State<AppState>, trace_id: TraceId) -> ApiResult<Response> {
    service::trace(&state, trace_id).await.map(svg)
}

/// A tyre's history chart as SVG (same filters as the history).
#[utoipa::path(get, path = "/api/v1/tyres/{tyre_id}/history.svg", tag = "figures",
    params(("tyre_id" = String, Path, description = "The tyre"), HistoryParams),
    responses(
        (status = 200, description = "The figure", content_type = "image/svg+xml", body = String),
        (status = 404, description = "No such tyre", body = Problem, content_type = "application/problem+json"),
    ))]
pub async fn history_plot(
    State(state): State<AppState>,
    ApiPath(tyre_id): ApiPath<String>,
    ApiQuery(params): ApiQuery<HistoryParams>,
) -> ApiResult<Response> {
    service::history(&state, &tyre_id, &params).await.map(svg)
}
