//! The `idempotency` table: one row per claimed `Idempotency-Key` (scoped to token and route),
//! holding the request's hash, the lease of the request that holds it and, once answered, the
//! answer to replay.
//!
//! A claim is a lease: its holder renews `lease_until` while the request runs, and a claim
//! with no answer whose lease has run out may be taken over by a retry of the same request.
//! Work is committed together with its answer ([`answer_in`], in the work's own transaction)
//! only while its request still holds the claim, so a kill between the two cannot lose the
//! answer, and a takeover cannot store the work twice.

use super::{Db, DbRow, Tx, on_db, on_tx};
use crate::timestamp::Timestamp;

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
    pub async fn write(&self, tx: &mut Tx, record: &T) -> DbResult<()> {
        answer_in(tx, self.lease, &(self.answer)(record)?, self.is_final).await
    }
}

/// Forgets keys older than `ttl_hours`, but never one whose request still runs.
pub async fn purge_expired(db: &Db, ttl_hours: u32) -> DbResult<()> {
    on_db!(db, pool => {
        sqlx::query(
            "delete from idempotency where created_at < $1
                and (lease_until is null or lease_until < $2)",
        )
        .bind(Timestamp::now().plus_seconds(-i64::from(ttl_hours) * 3600))
        .bind(Timestamp::now())
        .execute(pool)
        .await?;
        Ok(())
    })
}

fn lease_end(lease: &Lease) -> Timestamp {
    Timestamp::now().plus_seconds(i64::from(lease.seconds))
}

/// Claims a key for a request: a new row, or the takeover of a claim that has no answer and
/// whose lease has run out (its request stored nothing, so any request may take it). False
/// when someone else holds it or it is answered.
pub async fn try_claim(db: &Db, lease: &Lease, request_hash: &str) -> DbResult<bool> {
    on_db!(db, pool => {
        let claimed = sqlx::query(
            "insert into idempotency (scope, request_hash, holder, lease_until)
             values ($1, $2, $3, $4)
         on conflict (scope) do update
            set holder = excluded.holder, lease_until = excluded.lease_until,
                request_hash = excluded.request_hash
          where idempotency.status is null
            and (idempotency.lease_until is null
                 or idempotency.lease_until < $5
                 or idempotency.lease_until > $6)",
        )
        .bind(&lease.scope)
        .bind(request_hash)
        .bind(&lease.holder)
        .bind(lease_end(lease))
        .bind(Timestamp::now())
        .bind(lease_end(lease).plus_seconds(super::CLOCK_SLACK_S))
        .execute(pool)
        .await?;
        Ok(claimed.rows_affected() == 1)
    })
}

/// Extends the holder's lease; false when the claim is no longer its own.
pub async fn renew(db: &Db, lease: &Lease) -> DbResult<bool> {
    on_db!(db, pool => {
        let renewed = sqlx::query(
            "update idempotency set lease_until = $1
              where scope = $2 and holder = $3 and lease_until is not null",
        )
        .bind(lease_end(lease))
        .bind(&lease.scope)
        .bind(&lease.holder)
        .execute(pool)
        .await?;
        Ok(renewed.rows_affected() == 1)
    })
}

/// The claim on a key, if there is one. A lease that ends further ahead than a whole lease
/// from now was written before the clock stepped back: it counts as run out.
pub async fn claimed(db: &Db, scope: &str, lease_s: u32) -> DbResult<Option<Claimed>> {
    on_db!(db, pool => {
        let row = sqlx::query(
            "select request_hash, status, content_type, location, body, answer_final,
                case when lease_until >= $3 and lease_until <= $1 then 1 else 0 end as lease_live
           from idempotency where scope = $2",
        )
        .bind(Timestamp::now().plus_seconds(i64::from(lease_s) + super::CLOCK_SLACK_S))
        .bind(scope)
        .bind(Timestamp::now())
        .fetch_optional(pool)
        .await?;
        let Some(row) = row else { return Ok(None) };
        let status: Option<i64> = row.col("status")?;
        let answer = match status {
            None => None,
            Some(status) => Some(Answer {
                status: u16::try_from(status).unwrap_or(500),
                content_type: row.col("content_type")?,
                location: row.col("location")?,
                body: row.col::<Option<Vec<u8>>>("body")?.unwrap_or_default(),
            }),
        };
        Ok(Some(Claimed {
            request_hash: row.col("request_hash")?,
            answer,
            answer_final: row.col::<i64>("answer_final")? != 0,
            // `case … then 1`: an int4 in PostgreSQL, read as such.
            lease_live: row.col::<i32>("lease_live")? != 0,
        }))
    })
}

/// Writes an answer in the transaction of the work it answers. Fails with
/// [`DbError::LeaseLost`] (so the work rolls back) when the request no longer holds the claim.
pub async fn answer_in(
    tx: &mut Tx,
    lease: &Lease,
    answer: &Answer,
    answer_final: bool,
) -> DbResult<()> {
    let written = on_tx!(tx, conn => sqlx::query(
        "update idempotency set status = $1, content_type = $2, location = $3, body = $4, answer_final = $5
          where scope = $6 and holder = $7",
    )
    .bind(i64::from(answer.status))
    .bind(&answer.content_type)
    .bind(&answer.location)
    .bind(&answer.body)
    .bind(i64::from(answer_final))
    .bind(&lease.scope)
    .bind(&lease.holder)
    .execute(&mut *conn)
    .await?
    .rows_affected());
    if written == 1 {
        Ok(())
    } else {
        Err(DbError::LeaseLost)
    }
}

/// Records the final answer of a request that holds its claim (a request whose work stored
/// nothing, or whose answer changed after the work was stored).
pub async fn remember(db: &Db, lease: &Lease, answer: &Answer) -> DbResult<()> {
    let mut tx = db.begin().await?;
    answer_in(&mut tx, lease, answer, true).await?;
    tx.commit().await
}

/// Ends a request's claim without a final answer: a claim with no answer is deleted (a retry
/// runs afresh); a partial answer stays, with its lease ended so that retries replay it at once.
pub async fn release(db: &Db, lease: &Lease) -> DbResult<()> {
    on_db!(db, pool => {
        sqlx::query("delete from idempotency where scope = $1 and holder = $2 and status is null")
            .bind(&lease.scope)
            .bind(&lease.holder)
            .execute(pool)
            .await?;
        sqlx::query("update idempotency set lease_until = null where scope = $1 and holder = $2")
            .bind(&lease.scope)
            .bind(&lease.holder)
            .execute(pool)
            .await?;
        Ok(())
    })
}
