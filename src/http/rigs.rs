//! `/api/v1/rigs`: the rig register.

use crate::extract::ApiPath;
use axum::extract::State;
use axum::response::Response;
use axum::{Extension, Json};
use serde::Serialize;
use utoipa::ToSchema;

use super::{ApiJson, ApiQuery, PageParams, created};
use crate::auth::Principal;
use crate::db::Page;
use crate::db::rigs::{RigChannelMap, RigParasitic};
use crate::domain::{NewRig, Rig};
use crate::error::{ApiResult, Problem};
use crate::service::{calibration, register as service};
use crate::state::AppState;
use crate::trace::daq::ChannelMap;

/// One page of rigs.
#[derive(Debug, Serialize, ToSchema)]
pub struct RigList {
    /// Rigs in `rig_id` order.
    pub items: Vec<Rig>,
    /// Pass as `after` to get the next page; absent on the last page.
    pub next_after: Option<String>,
}

/// Register a rig.
#[utoipa::path(operation_id = "create_rig", post, path = "/api/v1/rigs", tag = "rigs", request_body = NewRig,
    responses(
        (status = 201, description = "Registered", body = Rig),
        (status = 409, description = "The rig_id is taken", body = Problem, content_type = "application/problem+json"),
        (status = 415, description = "Body is not JSON", body = Problem, content_type = "application/problem+json"),
        (status = 422, description = "Invalid fields", body = Problem, content_type = "application/problem+json"),
    ))]
pub async fn create(
    State(state): State<AppState>,
    Extension(principal): Extension<Principal>,
    ApiJson(new): ApiJson<NewRig>,
) -> ApiResult<Response> {
    let rig = service::register_rig(&state, new, &principal.name).await?;
    Ok(created(format!("/api/v1/rigs/{}", rig.rig_id), rig))
}

/// A registered rig with its calibration values.
#[utoipa::path(operation_id = "get_rig", get, path = "/api/v1/rigs/{rig_id}", tag = "rigs",
    params(("rig_id" = String, Path, description = "The lab's rig identifier")),
    responses(
        (status = 200, description = "The rig", body = Rig),
        (status = 404, description = "No such rig", body = Problem, content_type = "application/problem+json"),
    ))]
pub async fn get(
    State(state): State<AppState>,
    ApiPath(rig_id): ApiPath<String>,
) -> ApiResult<Json<Rig>> {
    service::rig(&state, &rig_id).await.map(Json)
}

/// Registered rigs, paginated by id.
#[utoipa::path(operation_id = "list_rigs", get, path = "/api/v1/rigs", tag = "rigs", params(PageParams),
    responses(
        (status = 200, description = "One page of rigs", body = RigList),
        (status = 422, description = "Bad page parameters", body = Problem, content_type = "application/problem+json"),
    ))]
pub async fn list(
    State(state): State<AppState>,
    ApiQuery(params): ApiQuery<PageParams>,
) -> ApiResult<Json<RigList>> {
    let limit = params.limit()?;
    let items = service::rigs(
        &state,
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

/// A request to calibrate a drum rig's parasitic losses.
#[derive(Debug, serde::Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct CalibrationRequest {
    /// Skim-run (or tyre-lifted) coast-downs recorded on this rig, all at one load.
    pub trace_ids: Vec<i64>,
    /// Speed-noise standard deviation, m/s (only scales the weights).
    #[serde(default)]
    pub speed_noise_m_s: Option<f64>,
}

/// Calibrate a drum rig's parasitic losses from skim runs.
///
/// Fits `p0 + p1 v + p2 v²` (with covariance) to skim-run or tyre-lifted coast-downs and
/// stores it as the rig's current calibration. Later single-load drum fits on this rig
/// subtract it, carrying its uncertainty into theirs, unless their options say
/// `"subtract_rig_calibration": false`. Earlier fits keep the calibration they used.
#[utoipa::path(post, path = "/api/v1/rigs/{rig_id}/parasitic-calibration", tag = "rigs",
    params(("rig_id" = String, Path, description = "A drum rig")),
    request_body = CalibrationRequest,
    responses(
        (status = 201, description = "Stored; now the rig's current calibration", body = RigParasitic),
        (status = 404, description = "No such rig", body = Problem, content_type = "application/problem+json"),
        (status = 422, description = "Not a drum rig, traces not on it, or the data cannot support the fit", body = Problem, content_type = "application/problem+json"),
    ))]
pub async fn calibrate(
    State(state): State<AppState>,
    ApiPath(rig_id): ApiPath<String>,
    ApiJson(request): ApiJson<CalibrationRequest>,
) -> ApiResult<Response> {
    let stored =
        calibration::calibrate(&state, &rig_id, &request.trace_ids, request.speed_noise_m_s)
            .await?;
    Ok(created(
        format!("/api/v1/rigs/{}/parasitic-calibration", stored.rig_id),
        stored,
    ))
}

/// A drum rig's current parasitic calibration.
#[utoipa::path(get, path = "/api/v1/rigs/{rig_id}/parasitic-calibration", tag = "rigs",
    params(("rig_id" = String, Path, description = "A drum rig")),
    responses(
        (status = 200, description = "The current calibration", body = RigParasitic),
        (status = 404, description = "No such rig, or it has no calibration", body = Problem, content_type = "application/problem+json"),
    ))]
pub async fn current_calibration(
    State(state): State<AppState>,
    ApiPath(rig_id): ApiPath<String>,
) -> ApiResult<Json<RigParasitic>> {
    service::current_calibration(&state, &rig_id)
        .await
        .map(Json)
}

/// Store a new version of a rig's channel map.
///
/// The map says which channels of the rig's DAQ files (MDF4, TDMS, VBO) are the signal and the
/// time, their units, scale and offset where the file's are missing or wrong, the marks per
/// revolution of a mark log, and the auxiliary channels to note. Uploads from this rig use the
/// current (highest) version, laid under the upload's own `signal_channel`/`time_channel`, and
/// each stored trace names the version it was read with. Earlier versions stay readable.
#[utoipa::path(post, path = "/api/v1/rigs/{rig_id}/channel-map", tag = "rigs",
    params(("rig_id" = String, Path, description = "The rig")),
    request_body = ChannelMap,
    responses(
        (status = 201, description = "Stored; now the rig's current channel map", body = RigChannelMap),
        (status = 404, description = "No such rig", body = Problem, content_type = "application/problem+json"),
        (status = 409, description = "Another request changed the map at the same moment: send it again", body = Problem, content_type = "application/problem+json"),
        (status = 422, description = "Invalid map", body = Problem, content_type = "application/problem+json"),
    ))]
pub async fn set_channel_map(
    State(state): State<AppState>,
    Extension(principal): Extension<Principal>,
    ApiPath(rig_id): ApiPath<String>,
    ApiJson(map): ApiJson<ChannelMap>,
) -> ApiResult<Response> {
    let stored = service::set_channel_map(&state, &rig_id, map, &principal.name).await?;
    Ok(created(
        format!(
            "/api/v1/rigs/{}/channel-map?version={}",
            stored.rig_id, stored.version
        ),
        stored,
    ))
}

/// Which version of a channel map to read.
#[derive(Debug, serde::Deserialize, utoipa::IntoParams)]
#[into_params(parameter_in = Query)]
pub struct ChannelMapQuery {
    /// A version; the current one when absent.
    pub version: Option<i64>,
}

/// A rig's channel map: the current version, or the one asked for.
#[utoipa::path(get, path = "/api/v1/rigs/{rig_id}/channel-map", tag = "rigs",
    params(("rig_id" = String, Path, description = "The rig"), ChannelMapQuery),
    responses(
        (status = 200, description = "The channel map", body = RigChannelMap),
        (status = 404, description = "No such rig, or no such map version", body = Problem, content_type = "application/problem+json"),
    ))]
pub async fn channel_map(
    State(state): State<AppState>,
    ApiPath(rig_id): ApiPath<String>,
    ApiQuery(query): ApiQuery<ChannelMapQuery>,
) -> ApiResult<Json<RigChannelMap>> {
    service::channel_map(&state, &rig_id, query.version)
        .await
        .map(Json)
}
