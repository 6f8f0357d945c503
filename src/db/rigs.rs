//! Queries on `rig`.

use super::{Db, DbRow, on_db};

use super::{DbError, DbResult, Page, json_column, to_json};
use crate::domain::{Rig, RigCalibration, ValidRig};
use crate::estimate::coastdown::ParasiticCalibration;
use crate::estimate::report::FitReport;
use crate::trace::daq::ChannelMap;

fn from_row(row: &impl DbRow) -> Result<Rig, sqlx::Error> {
    Ok(Rig {
        rig_id: row.col("rig_id")?,
        name: row.col("name")?,
        calibration: json_column::<RigCalibration>(row, "calibration")?,
        created_at: row.col("created_at")?,
        created_by: row.col("created_by")?,
    })
}

/// Registers a rig; [`DbError::Duplicate`] when the id is taken.
pub async fn insert(db: &Db, rig: &ValidRig, created_by: &str) -> DbResult<Rig> {
    on_db!(db, pool => {
        let calibration = to_json(&rig.calibration)?;
        let row = sqlx::query(
            "insert into rig (rig_id, kind, name, calibration, created_by) values ($1, $2, $3, $4, $5) returning *",
        )
        .bind(&rig.rig_id)
        .bind(rig.calibration.kind().as_str())
        .bind(&rig.name)
        .bind(calibration)
        .bind(created_by)
        .fetch_one(pool)
        .await
        .map_err(|err| {
            DbError::unique(err, || {
                format!("a rig with rig_id '{}' is already registered", rig.rig_id)
            })
        })?;
        Ok(from_row(&row)?)
    })
}

/// One rig by id.
pub async fn get(db: &Db, rig_id: &str) -> DbResult<Option<Rig>> {
    on_db!(db, pool => {
        let row = sqlx::query("select * from rig where rig_id = $1")
            .bind(rig_id)
            .fetch_optional(pool)
            .await?;
        Ok(row.as_ref().map(from_row).transpose()?)
    })
}

/// Rigs in id order, one page.
pub async fn list(db: &Db, page: &Page<String>) -> DbResult<Vec<Rig>> {
    on_db!(db, pool => {
        let rows = sqlx::query("select * from rig where rig_id > $1 order by rig_id limit $2")
            .bind(page.after.as_deref().unwrap_or(""))
            .bind(i64::from(page.limit))
            .fetch_all(pool)
            .await?;
        Ok(rows.iter().map(from_row).collect::<Result<_, _>>()?)
    })
}

/// A stored parasitic calibration of a drum rig.
#[derive(Debug, Clone, serde::Serialize, utoipa::ToSchema)]
pub struct RigParasitic {
    /// Identifier.
    pub rig_parasitic_id: i64,
    /// The rig.
    pub rig_id: String,
    /// The calibration: p0, p1, p2 with covariance, skim load, speed range.
    pub calibration: ParasiticCalibration,
    /// The fit of the skim runs it came from.
    pub report: FitReport,
    /// The skim traces.
    pub trace_ids: Vec<i64>,
    /// When it was stored (UTC, RFC 3339).
    pub created_at: crate::timestamp::Timestamp,
}

fn parasitic_from_row(row: &impl DbRow) -> Result<RigParasitic, sqlx::Error> {
    Ok(RigParasitic {
        rig_parasitic_id: row.col("rig_parasitic_id")?,
        rig_id: row.col("rig_id")?,
        calibration: json_column(row, "calibration")?,
        report: json_column(row, "report")?,
        trace_ids: json_column(row, "trace_ids")?,
        created_at: row.col("created_at")?,
    })
}

/// Stores a new parasitic calibration; it becomes the rig's current one.
pub async fn insert_parasitic(
    db: &Db,
    rig_id: &str,
    calibration: &ParasiticCalibration,
    report: &FitReport,
    trace_ids: &[i64],
) -> DbResult<RigParasitic> {
    on_db!(db, pool => {
        let row = sqlx::query(
            "insert into rig_parasitic (rig_id, calibration, report, trace_ids) values ($1, $2, $3, $4) returning *",
        )
        .bind(rig_id)
        .bind(to_json(calibration)?)
        .bind(to_json(report)?)
        .bind(to_json(trace_ids)?)
        .fetch_one(pool)
        .await?;
        Ok(parasitic_from_row(&row)?)
    })
}

/// The rig's current (newest) parasitic calibration.
pub async fn current_parasitic(db: &Db, rig_id: &str) -> DbResult<Option<RigParasitic>> {
    on_db!(db, pool => {
        let row = sqlx::query(
            "select * from rig_parasitic where rig_id = $1 order by rig_parasitic_id desc limit 1",
        )
        .bind(rig_id)
        .fetch_optional(pool)
        .await?;
        Ok(row.as_ref().map(parasitic_from_row).transpose()?)
    })
}

/// A version of a rig's channel map.
#[derive(Debug, Clone, serde::Serialize, utoipa::ToSchema)]
pub struct RigChannelMap {
    /// The rig.
    pub rig_id: String,
    /// 1 for the first map of the rig, then one more for each change; the highest is current.
    pub version: i64,
    /// Which channels of the rig's DAQ files a trace uses.
    pub map: ChannelMap,
    /// When it was stored (UTC, RFC 3339).
    pub created_at: crate::timestamp::Timestamp,
    /// The token name that stored it.
    pub created_by: Option<String>,
}

fn channel_map_from_row(row: &impl DbRow) -> Result<RigChannelMap, sqlx::Error> {
    Ok(RigChannelMap {
        rig_id: row.col("rig_id")?,
        version: row.col("version")?,
        map: json_column(row, "map")?,
        created_at: row.col("created_at")?,
        created_by: row.col("created_by")?,
    })
}

/// Stores a new version of a rig's channel map (one more than its highest); it becomes
/// current. Two writers at once: the second's version collides on the key and is refused as
/// a [`DbError::Duplicate`] the client can retry.
pub async fn insert_channel_map(
    db: &Db,
    rig_id: &str,
    map: &ChannelMap,
    created_by: &str,
) -> DbResult<RigChannelMap> {
    on_db!(db, pool => {
        let row = sqlx::query(
            "insert into rig_channel_map (rig_id, version, map, created_at, created_by) \
             select $1, coalesce(max(version), 0) + 1, $2, $3, $4 from rig_channel_map where rig_id = $1 \
             returning *",
        )
        .bind(rig_id)
        .bind(to_json(map)?)
        .bind(crate::timestamp::Timestamp::now())
        .bind(created_by)
        .fetch_one(pool)
        .await
        .map_err(|err| {
            DbError::unique(err, || {
                format!("rig '{rig_id}''s channel map was changed by another request at the same moment: send it again")
            })
        })?;
        Ok(channel_map_from_row(&row)?)
    })
}

/// A rig's channel map: `version`, or the current (highest) one when `None`.
pub async fn channel_map(
    db: &Db,
    rig_id: &str,
    version: Option<i64>,
) -> DbResult<Option<RigChannelMap>> {
    on_db!(db, pool => {
        let row = sqlx::query(
            "select * from rig_channel_map where rig_id = $1 and ($2 is null or version = $2) \
             order by version desc limit 1",
        )
        .bind(rig_id)
        .bind(version)
        .fetch_optional(pool)
        .await?;
        Ok(row.as_ref().map(channel_map_from_row).transpose()?)
    })
}

/// Every version of a rig's channel map, oldest first.
pub async fn channel_maps(db: &Db, rig_id: &str) -> DbResult<Vec<RigChannelMap>> {
    on_db!(db, pool => {
        let rows = sqlx::query("select * from rig_channel_map where rig_id = $1 order by version")
            .bind(rig_id)
            .fetch_all(pool)
            .await?;
        Ok(rows.iter().map(channel_map_from_row).collect::<Result<_, _>>()?)
    })
}
