//! `Idempotency-Key` on `POST /traces` and `POST /fits`: a retried request with the same key
//! and the same body gets the original answer (same status, same ids) and stores nothing new;
//! the same key with a different body is refused. Keys are scoped to the token and the route,
//! and expire after the configured time.
//!
//! The first request claims its key (a row with no answer yet) before it runs, so concurrent
//! retries wait for it instead of running twice. A 5xx answer releases the claim, so a retry
//! can try again. What this cannot cover: a server killed after storing a trace but before
//! recording the answer releases nothing and remembers nothing — a retry then stores a second
//! copy (the pair is visible by its identical `raw_sha256`).

use std::time::Duration;

use axum::body::{Body, to_bytes};
use axum::extract::{MatchedPath, Request, State};
use axum::http::{HeaderValue, StatusCode, header};
use axum::middleware::Next;
use axum::response::{IntoResponse, Response};
use sha2::{Digest, Sha256};
use sqlx::Row;

use crate::app::AppState;
use crate::auth::Principal;
use crate::error::ApiError;
use crate::issue::Issue;

/// The request header.
pub const HEADER: &str = "idempotency-key";

/// How long a retry waits for the first request with its key to finish.
const WAIT_FOR_FIRST: Duration = Duration::from_secs(120);

fn bad_key(message: &str) -> Response {
    ApiError::invalid(
        "The Idempotency-Key header is not usable.",
        Issue::field("Idempotency-Key", message),
    )
    .into_response()
}

/// The middleware; pass-through for requests without the header or other than POST.
pub async fn idempotent(
    State(state): State<AppState>,
    matched: Option<MatchedPath>,
    req: Request,
    next: Next,
) -> Response {
    if req.method() != axum::http::Method::POST {
        return next.run(req).await;
    }
    let Some(key) = req.headers().get(HEADER) else {
        return next.run(req).await;
    };
    let Ok(key) = key.to_str().map(str::to_owned) else {
        return bad_key("use printable ASCII");
    };
    if key.is_empty() || key.len() > 255 {
        return bad_key("give 1 to 255 characters, e.g. a UUID");
    }
    let token_id = req
        .extensions()
        .get::<Principal>()
        .map_or(0, |p| p.token_id);
    let route = matched
        .as_ref()
        .map_or_else(|| req.uri().path().to_owned(), |m| m.as_str().to_owned());
    let scope = format!("{token_id} {route} {key}");
    let (parts, body) = req.into_parts();
    let limit = state.config.max_upload_bytes;
    let bytes = match to_bytes(body, limit).await {
        Ok(bytes) => bytes,
        Err(_) => return ApiError::PayloadTooLarge(limit).into_response(),
    };
    let mut digest = Sha256::new();
    digest.update(parts.uri.to_string().as_bytes());
    digest.update([0]);
    if let Some(content_type) = parts.headers.get(header::CONTENT_TYPE) {
        digest.update(content_type.as_bytes());
    }
    digest.update([0]);
    digest.update(&bytes);
    let request_hash = hex::encode(digest.finalize());

    match claim(&state, &scope, &request_hash).await {
        Ok(Claim::Mine) => {}
        Ok(Claim::Replay(response)) => return response,
        Ok(Claim::Conflict) => {
            return ApiError::invalid(
                "This Idempotency-Key was already used for a different request.",
                Issue::field(
                    "Idempotency-Key",
                    "a retry must send the same body as the first request; use a new key for a new request",
                ),
            )
            .into_response();
        }
        Err(err) => return err.into_response(),
    }
    let response = next
        .run(Request::from_parts(parts, Body::from(bytes)))
        .await;
    let (parts, body) = response.into_parts();
    let body = match to_bytes(body, usize::MAX).await {
        Ok(body) => body,
        Err(err) => {
            release(&state, &scope).await;
            return ApiError::Internal(anyhow::anyhow!(
                "reading the response to remember it: {err}"
            ))
            .into_response();
        }
    };
    if parts.status.is_server_error() {
        release(&state, &scope).await;
    } else if let Err(err) = remember(&state, &scope, &parts, &body).await {
        tracing::error!(error = ?err, "could not record an idempotent answer");
    }
    Response::from_parts(parts, Body::from(body))
}

enum Claim {
    Mine,
    Replay(Response),
    Conflict,
}

async fn claim(state: &AppState, scope: &str, request_hash: &str) -> Result<Claim, ApiError> {
    let ttl = format!("-{} hours", state.config.idempotency_ttl_hours);
    sqlx::query(
        "delete from idempotency where created_at < strftime('%Y-%m-%dT%H:%M:%fZ', 'now', ?)",
    )
    .bind(&ttl)
    .execute(&state.db)
    .await
    .map_err(|err| ApiError::Internal(err.into()))?;
    let started = tokio::time::Instant::now();
    loop {
        let inserted = sqlx::query(
            "insert into idempotency (scope, request_hash) values (?, ?) on conflict do nothing",
        )
        .bind(scope)
        .bind(request_hash)
        .execute(&state.db)
        .await
        .map_err(|err| ApiError::Internal(err.into()))?;
        if inserted.rows_affected() == 1 {
            return Ok(Claim::Mine);
        }
        let row = sqlx::query("select request_hash, status, content_type, location, body from idempotency where scope = ?")
            .bind(scope)
            .fetch_optional(&state.db)
            .await
            .map_err(|err| ApiError::Internal(err.into()))?;
        let Some(row) = row else { continue };
        let stored_hash: String = row
            .try_get("request_hash")
            .map_err(|err| ApiError::Internal(err.into()))?;
        if stored_hash != request_hash {
            return Ok(Claim::Conflict);
        }
        let status: Option<i64> = row
            .try_get("status")
            .map_err(|err| ApiError::Internal(err.into()))?;
        if let Some(status) = status {
            let content_type: Option<String> = row
                .try_get("content_type")
                .map_err(|err| ApiError::Internal(err.into()))?;
            let location: Option<String> = row
                .try_get("location")
                .map_err(|err| ApiError::Internal(err.into()))?;
            let body: Option<Vec<u8>> = row
                .try_get("body")
                .map_err(|err| ApiError::Internal(err.into()))?;
            let mut response = (
                StatusCode::from_u16(u16::try_from(status).unwrap_or(500))
                    .unwrap_or(StatusCode::INTERNAL_SERVER_ERROR),
                body.unwrap_or_default(),
            )
                .into_response();
            let headers = response.headers_mut();
            if let Some(value) = content_type.and_then(|v| HeaderValue::from_str(&v).ok()) {
                headers.insert(header::CONTENT_TYPE, value);
            }
            if let Some(value) = location.and_then(|v| HeaderValue::from_str(&v).ok()) {
                headers.insert(header::LOCATION, value);
            }
            headers.insert("idempotent-replayed", HeaderValue::from_static("true"));
            return Ok(Claim::Replay(response));
        }
        if started.elapsed() > WAIT_FOR_FIRST {
            return Err(ApiError::Conflict(
                "The first request with this Idempotency-Key is still running; retry later.".into(),
            ));
        }
        tokio::time::sleep(Duration::from_millis(50)).await;
    }
}

async fn remember(
    state: &AppState,
    scope: &str,
    parts: &axum::http::response::Parts,
    body: &[u8],
) -> Result<(), sqlx::Error> {
    let text = |name| {
        parts
            .headers
            .get(name)
            .and_then(|v: &HeaderValue| v.to_str().ok())
            .map(str::to_owned)
    };
    sqlx::query("update idempotency set status = ?, content_type = ?, location = ?, body = ? where scope = ?")
        .bind(i64::from(parts.status.as_u16()))
        .bind(text(header::CONTENT_TYPE))
        .bind(text(header::LOCATION))
        .bind(body)
        .bind(scope)
        .execute(&state.db)
        .await?;
    Ok(())
}

async fn release(state: &AppState, scope: &str) {
    if let Err(err) = sqlx::query("delete from idempotency where scope = ?")
        .bind(scope)
        .execute(&state.db)
        .await
    {
        tracing::error!(%err, "could not release an idempotency claim");
    }
}
