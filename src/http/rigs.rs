//! `/api/v1/rigs`: the rig register.

use axum::Json;
use axum::extract::{Path, State};
use axum::response::Response;
use serde::Serialize;
use utoipa::ToSchema;

use super::{ApiJson, ApiQuery, PageParams, created};
use crate::app::AppState;
use crate::db::{self, Page};
use crate::domain::{NewRig, Rig};
use crate::error::{ApiError, ApiResult, Problem};

/// One page of rigs.
#[derive(Debug, Serialize, ToSchema)]
pub struct RigList {
    /// Rigs in `rig_id` order.
    pub items: Vec<Rig>,
    /// Pass as `after` to get the next page; absent on the last page.
    pub next_after: Option<String>,
}

/// Register a rig.
#[utoipa::path(post, path = "/api/v1/rigs", tag = "rigs", request_body = NewRig,
    responses(
        (status = 201, description = "Registered", body = Rig),
        (status = 409, description = "The rig_id is taken", body = Problem, content_type = "application/problem+json"),
        (status = 415, description = "Body is not JSON", body = Problem, content_type = "application/problem+json"),
        (status = 422, description = "Invalid fields", body = Problem, content_type = "application/problem+json"),
    ))]
pub async fn create(
    State(state): State<AppState>,
    ApiJson(new): ApiJson<NewRig>,
) -> ApiResult<Response> {
    let rig = new.validate().map_err(|issues| ApiError::Validation {
        detail: "The rig cannot be registered as sent.".into(),
        issues,
    })?;
    let rig = db::rigs::insert(&state.db, &rig).await?;
    Ok(created(format!("/api/v1/rigs/{}", rig.rig_id), rig))
}

/// A registered rig with its calibration values.
#[utoipa::path(get, path = "/api/v1/rigs/{rig_id}", tag = "rigs",
    params(("rig_id" = String, Path, description = "The lab's rig identifier")),
    responses(
        (status = 200, description = "The rig", body = Rig),
        (status = 404, description = "No such rig", body = Problem, content_type = "application/problem+json"),
    ))]
pub async fn get(
    State(state): State<AppState>,
    Path(rig_id): Path<String>,
) -> ApiResult<Json<Rig>> {
    db::rigs::get(&state.db, &rig_id)
        .await?
        .map(Json)
        .ok_or(ApiError::NotFound {
            what: "rig",
            id: rig_id,
        })
}

/// Registered rigs, paginated by id.
#[utoipa::path(get, path = "/api/v1/rigs", tag = "rigs", params(PageParams),
    responses(
        (status = 200, description = "One page of rigs", body = RigList),
        (status = 422, description = "Bad page parameters", body = Problem, content_type = "application/problem+json"),
    ))]
pub async fn list(
    State(state): State<AppState>,
    ApiQuery(params): ApiQuery<PageParams>,
) -> ApiResult<Json<RigList>> {
    let limit = params.limit()?;
    let items = db::rigs::list(
        &state.db,
        &Page {
            after: params.after,
            limit,
        },
    )
    .await?;
    let next_after = (items.len() == limit as usize)
        .then(|| items.last().map(|t| t.rig_id.clone()))
        .flatten();
    Ok(Json(RigList { items, next_after }))
}
