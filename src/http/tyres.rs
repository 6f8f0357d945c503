//! `/api/v1/tyres`: the tyre register.

use crate::extract::ApiPath;
use axum::extract::State;
use axum::response::Response;
use axum::{Extension, Json};
use serde::Serialize;
use utoipa::ToSchema;

use super::{ApiJson, ApiQuery, PageParams, created};
use crate::auth::Principal;
use crate::db::Page;
use crate::domain::{NewTyre, Tyre};
use crate::error::{ApiResult, Problem};
use crate::issue::Issues;
use crate::service::register as service;
use crate::state::AppState;

/// One page of tyres.
#[derive(Debug, Serialize, ToSchema)]
pub struct TyreList {
    /// Tyres in `tyre_id` order.
    pub items: Vec<Tyre>,
    /// Pass as `after` to get the next page; absent on the last page.
    pub next_after: Option<String>,
}

/// Register a tyre.
#[utoipa::path(operation_id = "create_tyre", post, path = "/api/v1/tyres", tag = "tyres", request_body = NewTyre,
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
    let tyre = service::register_tyre(&state, new, Issues::new(), &principal.name).await?;
    Ok(created(format!("/api/v1/tyres/{}", tyre.tyre_id), tyre))
}

/// A registered tyre.
#[utoipa::path(operation_id = "get_tyre", get, path = "/api/v1/tyres/{tyre_id}", tag = "tyres",
    params(("tyre_id" = String, Path, description = "The lab's tyre identifier")),
    responses(
        (status = 200, description = "The tyre", body = Tyre),
        (status = 404, description = "No such tyre", body = Problem, content_type = "application/problem+json"),
    ))]
pub async fn get(
    State(state): State<AppState>,
    ApiPath(tyre_id): ApiPath<String>,
) -> ApiResult<Json<Tyre>> {
    service::tyre(&state, &tyre_id).await.map(Json)
}

/// Registered tyres, paginated by id.
#[utoipa::path(operation_id = "list_tyres", get, path = "/api/v1/tyres", tag = "tyres", params(PageParams),
    responses(
        (status = 200, description = "One page of tyres", body = TyreList),
        (status = 422, description = "Bad page parameters", body = Problem, content_type = "application/problem+json"),
    ))]
pub async fn list(
    State(state): State<AppState>,
    ApiQuery(params): ApiQuery<PageParams>,
) -> ApiResult<Json<TyreList>> {
    let limit = params.limit()?;
    let items = service::tyres(
        &state,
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
