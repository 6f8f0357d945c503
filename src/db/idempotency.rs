//! The `idempotency` table: one row per claimed `Idempotency-Key` (scoped to token and route),
//! holding the request's hash and, once answered, the answer to replay.

use sqlx::{Row, SqlitePool};

use super::DbResult;

/// A claimed key as stored.
#[derive(Debug, Clone)]
pub struct Claimed {
    /// SHA-256 of the request that claimed the key (URI, media type, body).
    pub request_hash: String,
    /// The answer, once the first request has finished; `None` while it runs.
    pub answer: Option<Answer>,
}

/// A remembered answer.
#[derive(Debug, Clone)]
pub struct Answer {
    /// HTTP status.
    pub status: u16,
    /// Its `Content-Type`.
    pub content_type: Option<String>,
    /// Its `Location`.
    pub location: Option<String>,
    /// Its body.
    pub body: Vec<u8>,
}

/// Forgets keys older than `ttl_hours`.
pub async fn purge_expired(db: &SqlitePool, ttl_hours: u32) -> DbResult<()> {
    sqlx::query(
        "delete from idempotency where created_at < strftime('%Y-%m-%dT%H:%M:%fZ', 'now', ?)",
    )
    .bind(format!("-{ttl_hours} hours"))
    .execute(db)
    .await?;
    Ok(())
}

/// Claims a key for a request; false when someone holds it already.
pub async fn try_claim(db: &SqlitePool, scope: &str, request_hash: &str) -> DbResult<bool> {
    let inserted = sqlx::query(
        "insert into idempotency (scope, request_hash) values (?, ?) on conflict do nothing",
    )
    .bind(scope)
    .bind(request_hash)
    .execute(db)
    .await?;
    Ok(inserted.rows_affected() == 1)
}

/// The claim on a key, if there is one.
pub async fn claimed(db: &SqlitePool, scope: &str) -> DbResult<Option<Claimed>> {
    let row = sqlx::query(
        "select request_hash, status, content_type, location, body from idempotency where scope = ?",
    )
    .bind(scope)
    .fetch_optional(db)
    .await?;
    let Some(row) = row else { return Ok(None) };
    let status: Option<i64> = row.try_get("status")?;
    let answer = match status {
        None => None,
        Some(status) => Some(Answer {
            status: u16::try_from(status).unwrap_or(500),
            content_type: row.try_get("content_type")?,
            location: row.try_get("location")?,
            body: row
                .try_get::<Option<Vec<u8>>, _>("body")?
                .unwrap_or_default(),
        }),
    };
    Ok(Some(Claimed {
        request_hash: row.try_get("request_hash")?,
        answer,
    }))
}

/// Records the answer to a claimed key.
pub async fn remember(db: &SqlitePool, scope: &str, answer: &Answer) -> DbResult<()> {
    sqlx::query(
        "update idempotency set status = ?, content_type = ?, location = ?, body = ? where scope = ?",
    )
    .bind(i64::from(answer.status))
    .bind(&answer.content_type)
    .bind(&answer.location)
    .bind(&answer.body)
    .bind(scope)
    .execute(db)
    .await?;
    Ok(())
}

/// Releases a claim, so that a retry runs the request again.
pub async fn release(db: &SqlitePool, scope: &str) -> DbResult<()> {
    sqlx::query("delete from idempotency where scope = ?")
        .bind(scope)
        .execute(db)
        .await?;
    Ok(())
}
