//! The `idempotency` table: one row per claimed `Idempotency-Key` (scoped to token and route),
//! holding the request's hash, the lease of the request that holds it and, once answered, the
//! answer to replay.
//!
//! A claim is a lease: its holder renews `lease_until` while the request runs, and a claim
//! with no answer whose lease has run out may be taken over by a retry of the same request.
//! Work is committed together with its answer ([`answer_in`], in the work's own transaction)
//! only while its request still holds the claim, so a kill between the two cannot lose the
//! answer, and a takeover cannot store the work twice.

use sqlx::{Row, SqliteConnection, SqlitePool};

use super::{DbError, DbResult};

/// A claim held by one request: the key's scope and the holder's random name.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Lease {
    /// Token id, route and the client's key.
    pub scope: String,
    /// Names the request that holds the claim; a takeover writes a new one.
    pub holder: String,
    /// How long one renewal lasts, in seconds.
    pub seconds: u32,
}

/// A claimed key as stored.
#[derive(Debug, Clone)]
pub struct Claimed {
    /// SHA-256 of the request that claimed the key (URI, media type, body).
    pub request_hash: String,
    /// The answer, once there is one; `None` while the first request runs.
    pub answer: Option<Answer>,
    /// False for an answer stored with part of the work while the rest still runs.
    pub answer_final: bool,
    /// True while the holder's lease runs.
    pub lease_live: bool,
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

impl Answer {
    /// A `201 Created` answer with a JSON body, as the API's create routes send it.
    pub fn created(location: String, body: &impl serde::Serialize) -> DbResult<Self> {
        Ok(Self {
            status: 201,
            content_type: Some("application/json".to_owned()),
            location: Some(location),
            body: super::to_json(body)?.into_bytes(),
        })
    }

    /// A `202 Accepted` answer (a queued job) with a JSON body and the job's address.
    pub fn accepted(location: String, body: &impl serde::Serialize) -> DbResult<Self> {
        Ok(Self {
            status: 202,
            ..Self::created(location, body)?
        })
    }
}

/// An answer to store with the work it answers, in the work's own transaction: built from
/// the stored record (`answer`) and written only while `lease` still holds the key.
pub struct AnswerWith<'a, T> {
    /// The request's claim.
    pub lease: &'a Lease,
    /// The answer for the stored record.
    pub answer: &'a (dyn Fn(&T) -> DbResult<Answer> + Send + Sync),
    /// False when more work follows before the request answers (see `answer_final`).
    pub is_final: bool,
}

impl<T> AnswerWith<'_, T> {
    /// Writes the answer for `record` in `conn`'s transaction.
    pub async fn write(&self, conn: &mut SqliteConnection, record: &T) -> DbResult<()> {
        answer_in(conn, self.lease, &(self.answer)(record)?, self.is_final).await
    }
}

/// Forgets keys older than `ttl_hours`, but never one whose request still runs.
pub async fn purge_expired(db: &SqlitePool, ttl_hours: u32) -> DbResult<()> {
    sqlx::query(
        "delete from idempotency where created_at < strftime('%Y-%m-%dT%H:%M:%fZ', 'now', ?)
            and (lease_until is null or lease_until < strftime('%Y-%m-%dT%H:%M:%fZ', 'now'))",
    )
    .bind(format!("-{ttl_hours} hours"))
    .execute(db)
    .await?;
    Ok(())
}

fn lease_end(lease: &Lease) -> String {
    format!("+{} seconds", lease.seconds)
}

/// Claims a key for a request: a new row, or the takeover of a claim that has no answer and
/// whose lease has run out (its request stored nothing, so any request may take it). False
/// when someone else holds it or it is answered.
pub async fn try_claim(db: &SqlitePool, lease: &Lease, request_hash: &str) -> DbResult<bool> {
    let claimed = sqlx::query(
        "insert into idempotency (scope, request_hash, holder, lease_until)
             values (?1, ?2, ?3, strftime('%Y-%m-%dT%H:%M:%fZ', 'now', ?4))
         on conflict (scope) do update
            set holder = excluded.holder, lease_until = excluded.lease_until,
                request_hash = excluded.request_hash
          where idempotency.status is null
            and (idempotency.lease_until is null
                 or idempotency.lease_until < strftime('%Y-%m-%dT%H:%M:%fZ', 'now')
                 or idempotency.lease_until > excluded.lease_until)",
    )
    .bind(&lease.scope)
    .bind(request_hash)
    .bind(&lease.holder)
    .bind(lease_end(lease))
    .execute(db)
    .await?;
    Ok(claimed.rows_affected() == 1)
}

/// Extends the holder's lease; false when the claim is no longer its own.
pub async fn renew(db: &SqlitePool, lease: &Lease) -> DbResult<bool> {
    let renewed = sqlx::query(
        "update idempotency set lease_until = strftime('%Y-%m-%dT%H:%M:%fZ', 'now', ?)
          where scope = ? and holder = ? and lease_until is not null",
    )
    .bind(lease_end(lease))
    .bind(&lease.scope)
    .bind(&lease.holder)
    .execute(db)
    .await?;
    Ok(renewed.rows_affected() == 1)
}

/// The claim on a key, if there is one. A lease that ends further ahead than a whole lease
/// from now was written before the clock stepped back: it counts as run out.
pub async fn claimed(db: &SqlitePool, scope: &str, lease_s: u32) -> DbResult<Option<Claimed>> {
    let row = sqlx::query(
        "select request_hash, status, content_type, location, body, answer_final,
                coalesce(lease_until >= strftime('%Y-%m-%dT%H:%M:%fZ', 'now')
                     and lease_until <= strftime('%Y-%m-%dT%H:%M:%fZ', 'now', ?), 0) as lease_live
           from idempotency where scope = ?",
    )
    .bind(format!("+{lease_s} seconds"))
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
        answer_final: row.try_get::<i64, _>("answer_final")? != 0,
        lease_live: row.try_get::<i64, _>("lease_live")? != 0,
    }))
}

/// Writes an answer in the transaction of the work it answers. Fails with
/// [`DbError::LeaseLost`] (so the work rolls back) when the request no longer holds the claim.
pub async fn answer_in(
    conn: &mut SqliteConnection,
    lease: &Lease,
    answer: &Answer,
    answer_final: bool,
) -> DbResult<()> {
    let written = sqlx::query(
        "update idempotency set status = ?, content_type = ?, location = ?, body = ?, answer_final = ?
          where scope = ? and holder = ?",
    )
    .bind(i64::from(answer.status))
    .bind(&answer.content_type)
    .bind(&answer.location)
    .bind(&answer.body)
    .bind(answer_final)
    .bind(&lease.scope)
    .bind(&lease.holder)
    .execute(&mut *conn)
    .await?;
    if written.rows_affected() == 1 {
        Ok(())
    } else {
        Err(DbError::LeaseLost)
    }
}

/// Records the final answer of a request that holds its claim (a request whose work stored
/// nothing, or whose answer changed after the work was stored).
pub async fn remember(db: &SqlitePool, lease: &Lease, answer: &Answer) -> DbResult<()> {
    let mut conn = db.acquire().await?;
    answer_in(&mut conn, lease, answer, true).await
}

/// Ends a request's claim without a final answer: a claim with no answer is deleted (a retry
/// runs afresh); a partial answer stays, with its lease ended so that retries replay it at once.
pub async fn release(db: &SqlitePool, lease: &Lease) -> DbResult<()> {
    sqlx::query("delete from idempotency where scope = ? and holder = ? and status is null")
        .bind(&lease.scope)
        .bind(&lease.holder)
        .execute(db)
        .await?;
    sqlx::query("update idempotency set lease_until = null where scope = ? and holder = ?")
        .bind(&lease.scope)
        .bind(&lease.holder)
        .execute(db)
        .await?;
    Ok(())
}
