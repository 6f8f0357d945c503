//! Queries on `rig`.

use sqlx::{Row, SqlitePool, sqlite::SqliteRow};

use super::{DbError, DbResult, Page};
use crate::domain::{Rig, RigCalibration, ValidRig};

fn from_row(row: &SqliteRow) -> Result<Rig, sqlx::Error> {
    let calibration: String = row.try_get("calibration")?;
    Ok(Rig {
        rig_id: row.try_get("rig_id")?,
        name: row.try_get("name")?,
        calibration: serde_json::from_str::<RigCalibration>(&calibration)
            .map_err(|err| sqlx::Error::Decode(err.into()))?,
        created_at: row.try_get("created_at")?,
    })
}

/// Registers a rig; [`DbError::Duplicate`] when the id is taken.
pub async fn insert(db: &SqlitePool, rig: &ValidRig) -> DbResult<Rig> {
    let calibration = serde_json::to_string(&rig.calibration)
        .map_err(|err| DbError::Other(sqlx::Error::Encode(err.into())))?;
    let row = sqlx::query(
        "insert into rig (rig_id, kind, name, calibration) values (?, ?, ?, ?) returning *",
    )
    .bind(&rig.rig_id)
    .bind(rig.calibration.kind().as_str())
    .bind(&rig.name)
    .bind(calibration)
    .fetch_one(db)
    .await
    .map_err(|err| {
        DbError::unique(err, || {
            format!("a rig with rig_id '{}' is already registered", rig.rig_id)
        })
    })?;
    Ok(from_row(&row)?)
}

/// One rig by id.
pub async fn get(db: &SqlitePool, rig_id: &str) -> DbResult<Option<Rig>> {
    let row = sqlx::query("select * from rig where rig_id = ?")
        .bind(rig_id)
        .fetch_optional(db)
        .await?;
    Ok(row.as_ref().map(from_row).transpose()?)
}

/// Rigs in id order, one page.
pub async fn list(db: &SqlitePool, page: &Page<String>) -> DbResult<Vec<Rig>> {
    let rows = sqlx::query("select * from rig where rig_id > ? order by rig_id limit ?")
        .bind(page.after.as_deref().unwrap_or(""))
        .bind(i64::from(page.limit))
        .fetch_all(db)
        .await?;
    Ok(rows.iter().map(from_row).collect::<Result<_, _>>()?)
}
