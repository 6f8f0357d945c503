//! `/api/v1/tyres`: the tyre register.

use axum::extract::{Path, State};
use axum::response::Response;
use axum::{Extension, Json};
use serde::Serialize;
use utoipa::ToSchema;

use super::{ApiJson, ApiQuery, PageParams, created};
use crate::app::AppState;
use crate::auth::Principal;
use crate::db::{self, Page};
use crate::domain::{NewTyre, Tyre};
use crate::error::{ApiError, ApiResult, Problem};

/// One page of tyres.
#[derive(Debug, Serialize, ToSchema)]
pub struct TyreList {
    /// Tyres in `tyre_id` order.
    pub items: Vec<Tyre>,
    /// Pass as `after` to get the next page; absent on the last page.
    pub next_after: Option<String>,
}

/// Register a tyre.
#[utoipa::path(post, path = "/api/v1/tyres", tag = "tyres", request_body = NewTyre,
    responses(
        (status = 201, description = "Registered", body = Tyre),
        (status = 409, description = "The tyre_id is taken", body = Problem, content_type = "application/problem+json"),
        (status = 415, description = "Body is not JSON", body = Problem, content_type = "application/problem+json"),
        (status = 422, description = "Invalid fields", body = Problem, content_type = "application/problem+json"),
    ))]
pub async fn create(
    State(state): State<AppState>,
    Extension(principal): Extension<Principal>,
    ApiJson(new): ApiJson<NewTyre>,
) -> ApiResult<Response> {
    let tyre = new.validate().map_err(|issues| ApiError::Validation {
        detail: "The tyre cannot be registered as sent.".into(),
        issues,
    })?;
    let tyre = db::tyres::insert(&state.db, &tyre, &principal.name).await?;
    Ok(created(format!("/api/v1/tyres/{}", tyre.tyre_id), tyre))
}

/// A registered tyre.
#[utoipa::path(get, path = "/api/v1/tyres/{tyre_id}", tag = "tyres",
    params(("tyre_id" = String, Path, description = "The lab's tyre identifier")),
    responses(
        (status = 200, description = "The tyre", body = Tyre),
        (status = 404, description = "No such tyre", body = Problem, content_type = "application/problem+json"),
    ))]
pub async fn get(
    State(state): State<AppState>,
    Path(tyre_id): Path<String>,
) -> ApiResult<Json<Tyre>> {
    db::tyres::get(&state.db, &tyre_id)
        .await?
        .map(Json)
        .ok_or(ApiError::NotFound {
            what: "tyre",
            id: tyre_id,
        })
}

/// Registered tyres, paginated by id.
#[utoipa::path(get, path = "/api/v1/tyres", tag = "tyres", params(PageParams),
    responses(
        (status = 200, description = "One page of tyres", body = TyreList),
        (status = 422, description = "Bad page parameters", body = Problem, content_type = "application/problem+json"),
    ))]
pub async fn list(
    State(state): State<AppState>,
    ApiQuery(params): ApiQuery<PageParams>,
) -> ApiResult<Json<TyreList>> {
    let limit = params.limit()?;
    let items = db::tyres::list(
        &state.db,
        &Page {
            after: params.after,
            limit,
        },
    )
    .await?;
    let next_after = (items.len() == limit as usize)
        .then(|| items.last().map(|t| t.tyre_id.clone()))
        .flatten();
    Ok(Json(TyreList { items, next_after }))
}
