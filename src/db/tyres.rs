//! Queries on `tyre`.

use super::{Db, DbRow, on_db};

use super::{DbError, DbResult, Page};
use crate::domain::{Tyre, TyreClass, ValidTyre};

fn from_row(row: &impl DbRow) -> Result<Tyre, sqlx::Error> {
    let class: String = row.col("class")?;
    let load_index: Option<i64> = row.col("load_index")?;
    Ok(Tyre {
        tyre_id: row.col("tyre_id")?,
        designation: row.col("designation")?,
        class: TyreClass::parse(&class)
            .ok_or_else(|| sqlx::Error::Decode(format!("tyre class {class}").into()))?,
        load_index: load_index.and_then(|li| u16::try_from(li).ok()),
        manufacturer: row.col("manufacturer")?,
        model: row.col("model")?,
        created_at: row.col("created_at")?,
        created_by: row.col("created_by")?,
    })
}

/// Registers a tyre; [`DbError::Duplicate`] when the id is taken.
pub async fn insert(db: &Db, tyre: &ValidTyre, created_by: &str) -> DbResult<Tyre> {
    on_db!(db, pool => {
        let row = sqlx::query(
            "insert into tyre (tyre_id, designation, class, load_index, manufacturer, model, created_by)
             values ($1, $2, $3, $4, $5, $6, $7) returning *",
        )
        .bind(&tyre.tyre_id)
        .bind(&tyre.designation)
        .bind(tyre.class.as_str())
        .bind(tyre.load_index.map(i64::from))
        .bind(&tyre.manufacturer)
        .bind(&tyre.model)
        .bind(created_by)
        .fetch_one(pool)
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
    })
}

/// One tyre by id.
pub async fn get(db: &Db, tyre_id: &str) -> DbResult<Option<Tyre>> {
    on_db!(db, pool => {
        let row = sqlx::query("select * from tyre where tyre_id = $1")
            .bind(tyre_id)
            .fetch_optional(pool)
            .await?;
        Ok(row.as_ref().map(from_row).transpose()?)
    })
}

/// Tyres in id order, one page.
pub async fn list(db: &Db, page: &Page<String>) -> DbResult<Vec<Tyre>> {
    on_db!(db, pool => {
        let rows = sqlx::query("select * from tyre where tyre_id > $1 order by tyre_id limit $2")
            .bind(page.after.as_deref().unwrap_or(""))
            .bind(i64::from(page.limit))
            .fetch_all(pool)
            .await?;
        Ok(rows.iter().map(from_row).collect::<Result<_, _>>()?)
    })
}

/// How many tyres are registered.
pub async fn count(db: &Db) -> DbResult<i64> {
    Ok(
        on_db!(db, pool => sqlx::query_scalar("select count(*) from tyre")
        .fetch_one(pool)
        .await?),
    )
}
