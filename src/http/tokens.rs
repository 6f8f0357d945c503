//! `/api/v1/tokens` (admin): create, list and revoke access tokens.

use axum::extract::State;
use axum::http::StatusCode;
use axum::response::{IntoResponse, Response};
use axum::{Extension, Json};
use serde::{Deserialize, Serialize};
use utoipa::ToSchema;

use super::{ApiJson, created};
use crate::auth::{Principal, Role};
use crate::db::tokens::TokenInfo;
use crate::error::{ApiResult, Problem};
use crate::ids::TokenId;
use crate::service::tokens as service;
use crate::state::AppState;

/// A token to create.
#[derive(Debug, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct NewToken {
    /// Whose it is, e.g. "DAQ bench 3".
    pub name: String,
    /// What it may do.
    pub role: Role,
}

/// A created token: its value is shown only here, once.
#[derive(Debug, Serialize, ToSchema)]
pub struct CreatedToken {
    /// The token; send it as `Authorization: Bearer <token>`.
    pub token: String,
    /// Its listing.
    #[serde(flatten)]
    pub info: TokenInfo,
}

/// Create a token.
#[utoipa::path(operation_id = "create_token", post, path = "/api/v1/tokens", tag = "access", request_body = NewToken,
    security(("bearer" = [])),
    responses(
        (status = 201, description = "Created; the value is shown only this once", body = CreatedToken),
        (status = 401, description = "No valid token", body = Problem, content_type = "application/problem+json"),
        (status = 403, description = "Not an admin token", body = Problem, content_type = "application/problem+json"),
        (status = 422, description = "Invalid name or role", body = Problem, content_type = "application/problem+json"),
    ))]
pub async fn create(
    State(state): State<AppState>,
    Extension(principal): Extension<Principal>,
    ApiJson(new): ApiJson<NewToken>,
) -> ApiResult<Response> {
    let (token, info) = service::create(&state, new.name, new.role, &principal).await?;
    Ok(created(
        format!("/api/v1/tokens/{}", info.token_id),
        CreatedToken { token, info },
    ))
}

/// Every token (never their values).
#[utoipa::path(operation_id = "list_tokens", get, path = "/api/v1/tokens", tag = "access", security(("bearer" = [])),
    responses(
        (status = 200, description = "The tokens, newest first", body = Vec<TokenInfo>),
        (status = 401, description = "No valid token", body = Problem, content_type = "application/problem+json"),
        (status = 403, description = "Not an admin token", body = Problem, content_type = "application/problem+json"),
    ))]
pub async fn list(State(state): State<AppState>) -> ApiResult<Json<Vec<TokenInfo>>> {
    service::list(&state).await.map(Json)
}

/// Revoke a token.
#[utoipa::path(delete, path = "/api/v1/tokens/{token_id}", tag = "access", security(("bearer" = [])),
    params(("token_id" = i64, Path, description = "Token identifier")),
    responses(
        (status = 204, description = "Revoked"),
        (status = 401, description = "No valid token", body = Problem, content_type = "application/problem+json"),
        (status = 403, description = "Not an admin token", body = Problem, content_type = "application/problem+json"),
        (status = 404, description = "No such active token", body = Problem, content_type = "application/problem+json"),
    ))]
pub async fn revoke(State(state): State<AppState>, token_id: TokenId) -> ApiResult<Response> {
    service::revoke(&state, token_id).await?;
    Ok(StatusCode::NO_CONTENT.into_response())
}
