//! Queries on `token` and `session`.

use super::{Db, DbRow, on_db};
use serde::Serialize;
use utoipa::ToSchema;

use super::DbResult;
use crate::auth::{Principal, Role, hash_secret};
use crate::timestamp::Timestamp;

/// A token as listed (never its value).
#[derive(Debug, Clone, Serialize, ToSchema)]
pub struct TokenInfo {
    /// Identifier.
    pub token_id: i64,
    /// Its name, e.g. "DAQ bench 3".
    pub name: String,
    /// Its role.
    pub role: Role,
    /// Who created it.
    pub created_by: String,
    /// When it was created (UTC).
    pub created_at: crate::timestamp::Timestamp,
    /// When it was last used (UTC, to the minute).
    pub last_used_at: Option<crate::timestamp::Timestamp>,
    /// When it was revoked, if it was.
    pub revoked_at: Option<crate::timestamp::Timestamp>,
}

fn from_row(row: &impl DbRow) -> Result<TokenInfo, sqlx::Error> {
    let role: String = row.col("role")?;
    Ok(TokenInfo {
        token_id: row.col("token_id")?,
        name: row.col("name")?,
        role: Role::parse(&role)
            .ok_or_else(|| sqlx::Error::Decode(format!("role {role}").into()))?,
        created_by: row.col("created_by")?,
        created_at: row.col("created_at")?,
        last_used_at: row.col("last_used_at")?,
        revoked_at: row.col("revoked_at")?,
    })
}

/// Stores a new token (its hash) and returns its listing.
pub async fn create(
    db: &Db,
    name: &str,
    role: Role,
    token: &str,
    created_by: &str,
) -> DbResult<TokenInfo> {
    on_db!(db, pool => {
        let row = sqlx::query(
            "insert into token (name, role, token_hash, created_by) values ($1, $2, $3, $4) returning *",
        )
        .bind(name)
        .bind(role.as_str())
        .bind(hash_secret(token))
        .bind(created_by)
        .fetch_one(pool)
        .await?;
        Ok(from_row(&row)?)
    })
}

/// Every token, newest first.
pub async fn list(db: &Db) -> DbResult<Vec<TokenInfo>> {
    on_db!(db, pool => {
        let rows = sqlx::query("select * from token order by token_id desc")
            .fetch_all(pool)
            .await?;
        Ok(rows.iter().map(from_row).collect::<Result<_, _>>()?)
    })
}

/// How many tokens exist (revoked ones included).
pub async fn count(db: &Db) -> DbResult<i64> {
    on_db!(db, pool => {
        Ok(sqlx::query_scalar("select count(*) from token")
            .fetch_one(pool)
            .await?)
    })
}

/// Revokes a live token by id; false when there is no such live token.
pub async fn revoke(db: &Db, token_id: i64) -> DbResult<bool> {
    on_db!(db, pool => {
        let done = sqlx::query(
            "update token set revoked_at = $2
             where revoked_at is null and token_id = $1",
        )
        .bind(token_id)
        .bind(Timestamp::now())
        .execute(pool)
        .await?;
        Ok(done.rows_affected() == 1)
    })
}

/// The ids of the live tokens with this name (names are not unique).
pub async fn live_ids_named(db: &Db, name: &str) -> DbResult<Vec<i64>> {
    on_db!(db, pool => {
        Ok(sqlx::query_scalar(
            "select token_id from token where revoked_at is null and name = $1 order by token_id",
        )
        .bind(name)
        .fetch_all(pool)
        .await?)
    })
}

/// The principal of a row with `token_id`, `name` and `role`; `None` for an unknown role.
fn principal_of(row: &impl DbRow) -> Result<Option<Principal>, sqlx::Error> {
    let role: String = row.col("role")?;
    let Some(role) = Role::parse(&role) else {
        return Ok(None);
    };
    Ok(Some(Principal {
        token_id: row.col("token_id")?,
        name: row.col("name")?,
        role,
    }))
}

/// The principal of a live token, and whether its last-used time is older than a minute.
pub async fn authenticate(db: &Db, token: &str) -> DbResult<Option<(Principal, bool)>> {
    on_db!(db, pool => {
        let row = sqlx::query(
            "select token_id, name, role,
                (last_used_at is null or last_used_at < $2) as stale
         from token where token_hash = $1 and revoked_at is null",
        )
        .bind(hash_secret(token))
        .bind(Timestamp::now().plus_seconds(-60))
        .fetch_optional(pool)
        .await?;
        let Some(row) = row else { return Ok(None) };
        let stale: bool = row.col("stale")?;
        Ok(principal_of(&row)?.map(|principal| (principal, stale)))
    })
}

/// Records that a token was used (called at most once a minute per token, so reads stay reads).
pub async fn touch(db: &Db, token_id: i64) -> DbResult<()> {
    on_db!(db, pool => {
        sqlx::query(
            "update token set last_used_at = $2 where token_id = $1",
        )
        .bind(token_id)
        .bind(Timestamp::now())
        .execute(pool)
        .await?;
        Ok(())
    })
}

/// Removes the sessions that have expired (they no longer authenticate anything; purging
/// keeps the table from growing with every sign-in). Returns how many went.
pub async fn purge_expired_sessions(db: &Db) -> DbResult<u64> {
    on_db!(db, pool => {
        Ok(
            sqlx::query(
                "delete from session where expires_at <= $1",
            )
            .bind(Timestamp::now())
            .execute(pool)
            .await?
            .rows_affected(),
        )
    })
}

/// Opens a browser session for a token; returns the CSRF value.
pub async fn open_session(
    db: &Db,
    session_id: &str,
    token_id: i64,
    csrf: &str,
    hours: u32,
) -> DbResult<()> {
    on_db!(db, pool => {
        sqlx::query(
            "insert into session (session_hash, token_id, csrf, expires_at)
             values ($1, $2, $3, $4)",
        )
        .bind(hash_secret(session_id))
        .bind(token_id)
        .bind(csrf)
        .bind(Timestamp::now().plus_seconds(i64::from(hours) * 3600))
        .execute(pool)
        .await?;
        Ok(())
    })
}

/// The principal and CSRF value of a live session whose token is not revoked.
pub async fn session(db: &Db, session_id: &str) -> DbResult<Option<(Principal, String)>> {
    on_db!(db, pool => {
        let row = sqlx::query(
            "select t.token_id, t.name, t.role, s.csrf from session s join token t using (token_id)
         where s.session_hash = $1 and t.revoked_at is null
           and s.expires_at > $2",
        )
        .bind(hash_secret(session_id))
        .bind(Timestamp::now())
        .fetch_optional(pool)
        .await?;
        let Some(row) = row else { return Ok(None) };
        let csrf: String = row.col("csrf")?;
        Ok(principal_of(&row)?.map(|principal| (principal, csrf)))
    })
}

/// Ends a browser session.
pub async fn close_session(db: &Db, session_id: &str) -> DbResult<()> {
    on_db!(db, pool => {
        sqlx::query("delete from session where session_hash = $1")
            .bind(hash_secret(session_id))
            .execute(pool)
            .await?;
        Ok(())
    })
}
