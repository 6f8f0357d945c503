//! The register of tyres and rigs.

use crate::db::rigs::{RigChannelMap, RigParasitic};
use crate::db::{self, Page};
use crate::domain::{NewRig, NewTyre, Rig, Tyre};
use crate::error::{ApiError, ApiResult};
use crate::issue::{Issue, Issues};
use crate::state::AppState;
use crate::trace::daq::ChannelMap;

/// Registers a tyre. `issues` holds problems already found while reading the request (a form's
/// unreadable numbers); every problem is reported at once, and nothing is stored unless there
/// are none.
pub async fn register_tyre(
    state: &AppState,
    new: NewTyre,
    issues: Issues,
    by: &str,
) -> ApiResult<Tyre> {
    let refused = |issues| ApiError::Validation {
        detail: "The tyre cannot be registered as sent.".into(),
        issues,
    };
    let valid = match new.validate() {
        Ok(valid) if issues.is_empty() => valid,
        Ok(_) => return Err(refused(issues.into_vec())),
        Err(found) => return Err(refused([issues.into_vec(), found].concat())),
    };
    Ok(db::tyres::insert(&state.db, &valid, by).await?)
}

/// A registered tyre.
pub async fn tyre(state: &AppState, tyre_id: &str) -> ApiResult<Tyre> {
    db::tyres::get(&state.db, tyre_id)
        .await?
        .ok_or(ApiError::NotFound {
            what: "tyre",
            id: tyre_id.to_owned(),
        })
}

/// One page of tyres in id order.
pub async fn tyres(state: &AppState, page: &Page<String>) -> ApiResult<Vec<Tyre>> {
    Ok(db::tyres::list(&state.db, page).await?)
}

/// Registers a rig with its calibration values.
pub async fn register_rig(state: &AppState, new: NewRig, by: &str) -> ApiResult<Rig> {
    let valid = new.validate().map_err(|issues| ApiError::Validation {
        detail: "The rig cannot be registered as sent.".into(),
        issues,
    })?;
    Ok(db::rigs::insert(&state.db, &valid, by).await?)
}

/// A registered rig.
pub async fn rig(state: &AppState, rig_id: &str) -> ApiResult<Rig> {
    db::rigs::get(&state.db, rig_id)
        .await?
        .ok_or(ApiError::NotFound {
            what: "rig",
            id: rig_id.to_owned(),
        })
}

/// One page of rigs in id order.
pub async fn rigs(state: &AppState, page: &Page<String>) -> ApiResult<Vec<Rig>> {
    Ok(db::rigs::list(&state.db, page).await?)
}

/// A drum rig's current parasitic calibration.
pub async fn current_calibration(state: &AppState, rig_id: &str) -> ApiResult<RigParasitic> {
    db::rigs::current_parasitic(&state.db, rig_id)
        .await?
        .ok_or(ApiError::NotFound {
            what: "parasitic calibration of rig",
            id: rig_id.to_owned(),
        })
}

/// Stores a new version of a rig's channel map, checked first.
pub async fn set_channel_map(
    state: &AppState,
    rig_id: &str,
    map: ChannelMap,
    by: &str,
) -> ApiResult<RigChannelMap> {
    let rig = rig(state, rig_id).await?;
    let mut issues = map.check("map");
    issues.extend(map.check_for(rig.calibration.kind()));
    if map.signal.is_none() && map.time.is_none() && map.marks_per_rev.is_none() {
        issues.push(Issue::field(
            "map",
            "the map names no channel: give at least signal (the angle, speed or mark channel)",
        ));
    }
    if !issues.is_empty() {
        return Err(ApiError::Validation {
            detail: "The channel map was not stored.".into(),
            issues,
        });
    }
    Ok(db::rigs::insert_channel_map(&state.db, rig_id, &map, by).await?)
}

/// A rig's channel map: `version`, or the current one.
pub async fn channel_map(
    state: &AppState,
    rig_id: &str,
    version: Option<i64>,
) -> ApiResult<RigChannelMap> {
    rig(state, rig_id).await?;
    db::rigs::channel_map(&state.db, rig_id, version)
        .await?
        .ok_or(ApiError::NotFound {
            what: "channel map of rig",
            id: match version {
                Some(v) => format!("{rig_id} (version {v})"),
                None => rig_id.to_owned(),
            },
        })
}
