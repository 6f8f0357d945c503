//! Liveness, and the OpenAPI document.

use axum::Json;
use axum::extract::State;
use axum::response::IntoResponse;
use serde::Serialize;
use utoipa::ToSchema;

use crate::error::ApiResult;
use crate::state::AppState;

/// Health of the server and its database.
#[derive(Debug, Serialize, ToSchema)]
pub struct Health {
    /// `ok` when the database answers.
    pub status: String,
    /// The rrlab version.
    pub version: String,
    /// The SQLite library version in use.
    pub sqlite_version: String,
}

/// Liveness and database check.
#[utoipa::path(get, path = "/api/v1/health", tag = "service", security(()),
    responses((status = 200, description = "The server and its database answer", body = Health)))]
pub async fn health(State(state): State<AppState>) -> ApiResult<Json<Health>> {
    let sqlite_version = crate::service::database_version(&state).await?;
    Ok(Json(Health {
        status: "ok".into(),
        version: env!("CARGO_PKG_VERSION").into(),
        sqlite_version,
    }))
}

/// The OpenAPI document of this server (the same as `api/openapi.json`).
#[utoipa::path(get, path = "/api/v1/openapi.json", tag = "service", security(()),
    responses((status = 200, description = "OpenAPI 3.1 document", content_type = "application/json")))]
pub async fn openapi() -> impl IntoResponse {
    Json(super::openapi::api())
}
