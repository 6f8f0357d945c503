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
    /// The records database's engine: `sqlite` or `postgresql`.
    pub database: String,
    /// That engine's version.
    pub database_version: String,
    /// The SQLite library version, when the records are in SQLite.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub sqlite_version: Option<String>,
}

/// Liveness and database check.
#[utoipa::path(get, path = "/api/v1/health", tag = "service", security(()),
    responses((status = 200, description = "The server and its database answer", body = Health)))]
pub async fn health(State(state): State<AppState>) -> ApiResult<Json<Health>> {
    let database_version = crate::service::database_version(&state).await?;
    let sqlite = state.db.backend() == crate::db::Backend::Sqlite;
    Ok(Json(Health {
        status: "ok".into(),
        version: env!("CARGO_PKG_VERSION").into(),
        database: if sqlite { "sqlite" } else { "postgresql" }.into(),
        sqlite_version: sqlite.then(|| database_version.clone()),
        database_version,
    }))
}

/// Liveness: the process answers (no dependency is checked).
#[derive(Debug, Serialize, ToSchema)]
pub struct Live {
    /// Always `live`.
    pub status: String,
}

/// Liveness: answered by the process itself, for a supervisor's restart decision.
#[utoipa::path(get, path = "/api/v1/health/live", tag = "service", security(()),
    responses((status = 200, description = "The process answers", body = Live)))]
pub async fn live() -> Json<Live> {
    Json(Live {
        status: "live".into(),
    })
}

/// Readiness: the checks a load balancer routes on.
#[derive(Debug, Serialize, ToSchema)]
pub struct Ready {
    /// `ready`.
    pub status: String,
    /// Each dependency checked, with `ok`.
    pub checks: Vec<Check>,
}

/// One readiness check.
#[derive(Debug, Serialize, ToSchema)]
pub struct Check {
    /// What was checked: `database`, `blob_store`.
    pub name: String,
    /// `ok`.
    pub status: String,
}

/// Readiness: the database answers, and so does the blob store (raw traces; in the SQLite
/// default they are in the database, so both checks read it). 503 with the failing check
/// otherwise, so a load balancer sends no requests here.
#[utoipa::path(get, path = "/api/v1/health/ready", tag = "service", security(()),
    responses(
        (status = 200, description = "Ready for requests", body = Ready),
        (status = 503, description = "A dependency does not answer", body = crate::error::Problem, content_type = "application/problem+json"),
    ))]
pub async fn ready(State(state): State<AppState>) -> ApiResult<Json<Ready>> {
    crate::service::readiness(&state).await?;
    Ok(Json(Ready {
        status: "ready".into(),
        checks: ["database", "blob_store"]
            .into_iter()
            .map(|name| Check {
                name: name.into(),
                status: "ok".into(),
            })
            .collect(),
    }))
}

/// The OpenAPI document of this server (the same as `api/openapi.json`).
#[utoipa::path(get, path = "/api/v1/openapi.json", tag = "service", security(()),
    responses((status = 200, description = "OpenAPI 3.1 document", content_type = "application/json")))]
pub async fn openapi() -> impl IntoResponse {
    Json(super::openapi::api())
}
