//! `/api/v1/tokens` (admin): create, list and revoke access tokens; and admin deletion.

use axum::extract::{Path, State};
use axum::http::StatusCode;
use axum::response::{IntoResponse, Response};
use axum::{Extension, Json};
use serde::{Deserialize, Serialize};
use utoipa::ToSchema;

use super::{ApiJson, created};
use crate::app::AppState;
use crate::auth::{Principal, Role, new_token};
use crate::db::tokens::TokenInfo;
use crate::db::{self};
use crate::domain::clean_text;
use crate::error::{ApiError, ApiResult, Problem};
use crate::issue::{Issue, Issues};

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
#[utoipa::path(post, path = "/api/v1/tokens", tag = "access", request_body = NewToken,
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
    let mut issues = Issues::new();
    let name = clean_text("name", Some(new.name), 100, &mut issues);
    let Some(name) = name.filter(|_| issues.is_empty()) else {
        let mut found = issues.into_vec();
        if found.is_empty() {
            found.push(Issue::field(
                "name",
                "give the token a name that says whose it is",
            ));
        }
        return Err(ApiError::Validation {
            detail: "The token cannot be created as sent.".into(),
            issues: found,
        });
    };
    let token = new_token();
    let info = db::tokens::create(&state.db, &name, new.role, &token, &principal.name).await?;
    tracing::info!(token_id = info.token_id, name = %info.name, role = info.role.as_str(), by = %principal.name, "token created");
    Ok(created(
        format!("/api/v1/tokens/{}", info.token_id),
        CreatedToken { token, info },
    ))
}

/// Every token (never their values).
#[utoipa::path(get, path = "/api/v1/tokens", tag = "access", security(("bearer" = [])),
    responses(
        (status = 200, description = "The tokens, newest first", body = Vec<TokenInfo>),
        (status = 401, description = "No valid token", body = Problem, content_type = "application/problem+json"),
        (status = 403, description = "Not an admin token", body = Problem, content_type = "application/problem+json"),
    ))]
pub async fn list(State(state): State<AppState>) -> ApiResult<Json<Vec<TokenInfo>>> {
    Ok(Json(db::tokens::list(&state.db).await?))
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
pub async fn revoke(
    State(state): State<AppState>,
    Path(token_id): Path<String>,
) -> ApiResult<Response> {
    if token_id.parse::<i64>().is_err() || db::tokens::revoke(&state.db, &token_id).await? == 0 {
        return Err(ApiError::NotFound {
            what: "active token",
            id: token_id,
        });
    }
    Ok(StatusCode::NO_CONTENT.into_response())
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
    Path(trace_id): Path<String>,
) -> ApiResult<Response> {
    soft_delete(&state, "trace", &trace_id, &principal).await
}

/// Delete a fit (soft: it leaves the tyre's history; the record is kept).
#[utoipa::path(delete, path = "/api/v1/fits/{fit_id}", tag = "fits", security(("bearer" = [])),
    params(("fit_id" = i64, Path, description = "Fit identifier")),
    responses(
        (status = 204, description = "Deleted (the record is kept)"),
        (status = 401, description = "No valid token", body = Problem, content_type = "application/problem+json"),
        (status = 403, description = "Not an admin token", body = Problem, content_type = "application/problem+json"),
        (status = 404, description = "No such fit", body = Problem, content_type = "application/problem+json"),
    ))]
pub async fn delete_fit(
    State(state): State<AppState>,
    Extension(principal): Extension<Principal>,
    Path(fit_id): Path<String>,
) -> ApiResult<Response> {
    soft_delete(&state, "fit", &fit_id, &principal).await
}

async fn soft_delete(
    state: &AppState,
    what: &'static str,
    id: &str,
    principal: &Principal,
) -> ApiResult<Response> {
    let not_found = || ApiError::NotFound {
        what,
        id: id.to_owned(),
    };
    let numeric: i64 = id.parse().map_err(|_| not_found())?;
    if !db::tokens::soft_delete(&state.db, what, numeric, &principal.name).await? {
        return Err(not_found());
    }
    tracing::info!(what, id = numeric, by = %principal.name, "soft-deleted");
    Ok(StatusCode::NO_CONTENT.into_response())
}
