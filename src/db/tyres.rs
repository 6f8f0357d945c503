//! Queries on `tyre`.

use sqlx::{Row, SqlitePool, sqlite::SqliteRow};

use super::{DbError, DbResult, Page};
use crate::domain::{Tyre, TyreClass, ValidTyre};

fn from_row(row: &SqliteRow) -> Result<Tyre, sqlx::Error> {
    let class: String = row.try_get("class")?;
    let load_index: Option<i64> = row.try_get("load_index")?;
    Ok(Tyre {
        tyre_id: row.try_get("tyre_id")?,
        designation: row.try_get("designation")?,
        class: TyreClass::parse(&class)
            .ok_or_else(|| sqlx::Error::Decode(format!("tyre class {class}").into()))?,
        load_index: load_index.and_then(|li| u16::try_from(li).ok()),
        manufacturer: row.try_get("manufacturer")?,
        model: row.try_get("model")?,
        created_at: row.try_get("created_at")?,
        created_by: row.try_get("created_by")?,
    })
}

/// Registers a tyre; [`DbError::Duplicate`] when the id is taken.
pub async fn insert(db: &SqlitePool, tyre: &ValidTyre, created_by: &str) -> DbResult<Tyre> {
    let row = sqlx::query(
        "insert into tyre (tyre_id, designation, class, load_index, manufacturer, model, created_by)
         values (?, ?, ?, ?, ?, ?, ?) returning *",
    )
    .bind(&tyre.tyre_id)
    .bind(&tyre.designation)
    .bind(tyre.class.as_str())
    .bind(tyre.load_index.map(i64::from))
    .bind(&tyre.manufacturer)
    .bind(&tyre.model)
    .bind(created_by)
    .fetch_one(db)
    .await
    .map_err(|err| {
        DbError::unique(err, || {
            format!(
                "a tyre with tyre_id '{}' is already registered",
                tyre.tyre_id
            )
        })
    })?;
    Ok(from_row(&row)?)
}

/// One tyre by id.
pub async fn get(db: &SqlitePool, tyre_id: &str) -> DbResult<Option<Tyre>> {
    let row = sqlx::query("select * from tyre where tyre_id = ?")
        .bind(tyre_id)
        .fetch_optional(db)
        .await?;
    Ok(row.as_ref().map(from_row).transpose()?)
}

/// Tyres in id order, one page.
pub async fn list(db: &SqlitePool, page: &Page<String>) -> DbResult<Vec<Tyre>> {
    let rows = sqlx::query("select * from tyre where tyre_id > ? order by tyre_id limit ?")
        .bind(page.after.as_deref().unwrap_or(""))
        .bind(i64::from(page.limit))
        .fetch_all(db)
        .await?;
    Ok(rows.iter().map(from_row).collect::<Result<_, _>>()?)
}
