//! `Idempotency-Key` on `POST /traces` and `POST /fits`: a retried request with the same key
//! and the same body gets the original answer (same status, same ids) and stores nothing new;
//! the same key with a different body is refused. Keys are scoped to the token and the route,
//! and expire after the configured time.
//!
//! The first request claims its key before it runs, so concurrent retries wait for it instead
//! of running twice. The claim is a lease (`--idempotency-lease-s`, 60 s), renewed every
//! sixth of it while the request runs; the handler stores its answer in the same transaction as its work
//! ([`crate::db::idempotency::answer_in`]), and only while it still holds the claim. So:
//! - a client that disconnects, or a request that fails (5xx) before storing anything,
//!   releases the claim at once, and a retry runs afresh;
//! - a server killed mid-request leaves a claim whose lease runs out within the lease: a retry then gets the answer stored with the work, or runs afresh if nothing
//!   was stored — never a second copy of the work, and never a 409 past the lease.

use std::time::Duration;

use crate::auth::Principal;
use crate::db;
use crate::db::idempotency::Lease;
use crate::error::ApiError;
use crate::issue::Issue;
use crate::state::AppState;
use axum::body::{Body, to_bytes};
use axum::extract::{MatchedPath, Request, State};
use axum::http::{HeaderValue, StatusCode, header};
use axum::middleware::Next;
use axum::response::{IntoResponse, Response};
use sha2::{Digest, Sha256};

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

    let lease = Lease {
        scope,
        holder: random_holder(),
        seconds: state.config.idempotency_lease_s,
    };
    match claim(&state, &lease, &request_hash).await {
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
    // From here the claim is ours: the guard renews it while the request runs and releases it
    // if the request ends without a final answer — dropped by a disconnect or a timeout
    // included, which a plain `release` after `next.run` would miss.
    let mut guard = Held::new(&state, lease.clone());
    let mut req = Request::from_parts(parts, Body::from(bytes));
    req.extensions_mut().insert(lease.clone());
    let response = next.run(req).await;
    let (parts, body) = response.into_parts();
    let body = match to_bytes(body, usize::MAX).await {
        Ok(body) => body,
        Err(err) => {
            return ApiError::Internal(anyhow::anyhow!(
                "reading the response to remember it: {err}"
            ))
            .into_response();
        }
    };
    if !parts.status.is_server_error() {
        match remember(&state, &lease, &parts, &body).await {
            Ok(()) => guard.answered(),
            Err(err) => tracing::error!(error = ?err, "could not record an idempotent answer"),
        }
    }
    drop(guard);
    Response::from_parts(parts, Body::from(body))
}

/// A random holder name: 128 bits, so two requests never share one.
fn random_holder() -> String {
    hex::encode(rand::random::<[u8; 16]>())
}

/// A claim held by the running request: renewed every third of its lease; released on drop
/// unless the request recorded its final answer.
struct Held {
    state: AppState,
    lease: Lease,
    renewing: tokio::task::JoinHandle<()>,
    answered: bool,
}

impl Held {
    fn new(state: &AppState, lease: Lease) -> Self {
        let (db, renewed) = (state.db.clone(), lease.clone());
        let renewing = tokio::spawn(async move {
            // Every sixth of the lease: five renewals may be late (a busy database) before a
            // live request's claim could run out.
            let every = Duration::from_secs(u64::from(renewed.seconds)) / 6;
            loop {
                tokio::time::sleep(every).await;
                match db::idempotency::renew(&db, &renewed).await {
                    Ok(true) => {}
                    Ok(false) => return,
                    Err(err) => tracing::warn!(%err, "could not renew an idempotency lease"),
                }
            }
        });
        Self {
            state: state.clone(),
            lease,
            renewing,
            answered: false,
        }
    }

    fn answered(&mut self) {
        self.answered = true;
    }
}

impl Drop for Held {
    fn drop(&mut self) {
        self.renewing.abort();
        if self.answered {
            return;
        }
        let (state, lease) = (self.state.clone(), self.lease.clone());
        if let Ok(runtime) = tokio::runtime::Handle::try_current() {
            runtime.spawn(async move {
                if let Err(err) = db::idempotency::release(&state.db, &lease).await {
                    tracing::error!(%err, "could not release an idempotency claim");
                }
            });
        }
    }
}

enum Claim {
    Mine,
    Replay(Response),
    Conflict,
}

fn replay(answer: db::idempotency::Answer) -> Response {
    let status = StatusCode::from_u16(answer.status).unwrap_or(StatusCode::INTERNAL_SERVER_ERROR);
    let mut response = (status, answer.body).into_response();
    let headers = response.headers_mut();
    if let Some(value) = answer
        .content_type
        .and_then(|v| HeaderValue::from_str(&v).ok())
    {
        headers.insert(header::CONTENT_TYPE, value);
    }
    if let Some(value) = answer.location.and_then(|v| HeaderValue::from_str(&v).ok()) {
        headers.insert(header::LOCATION, value);
    }
    headers.insert("idempotent-replayed", HeaderValue::from_static("true"));
    response
}

async fn claim(state: &AppState, lease: &Lease, request_hash: &str) -> Result<Claim, ApiError> {
    db::idempotency::purge_expired(&state.db, state.config.idempotency_ttl_hours).await?;
    let started = tokio::time::Instant::now();
    loop {
        if db::idempotency::try_claim(&state.db, lease, request_hash).await? {
            return Ok(Claim::Mine);
        }
        // Released between the two statements: claim again.
        let Some(claimed) =
            db::idempotency::claimed(&state.db, &lease.scope, lease.seconds).await?
        else {
            continue;
        };
        // An unanswered claim whose lease ran out stored nothing: any request may take it
        // (a multipart retry differs in its boundary, so its hash does too).
        if claimed.answer.is_none() && !claimed.lease_live {
            continue;
        }
        if claimed.request_hash != request_hash {
            return Ok(Claim::Conflict);
        }
        match claimed.answer {
            // A partial answer (the work stored, its request gone) is the answer once its
            // lease has run out; while it runs, the final one is worth the wait.
            Some(answer) if claimed.answer_final || !claimed.lease_live => {
                return Ok(Claim::Replay(replay(answer)));
            }
            _ => {}
        }
        if started.elapsed() > WAIT_FOR_FIRST {
            return Err(ApiError::KeyInUse(
                "The first request with this Idempotency-Key is still running; retry later.".into(),
            ));
        }
        tokio::time::sleep(Duration::from_millis(50)).await;
    }
}

async fn remember(
    state: &AppState,
    lease: &Lease,
    parts: &axum::http::response::Parts,
    body: &[u8],
) -> Result<(), db::DbError> {
    let text = |name| {
        parts
            .headers
            .get(name)
            .and_then(|v: &HeaderValue| v.to_str().ok())
            .map(str::to_owned)
    };
    let answer = db::idempotency::Answer {
        status: parts.status.as_u16(),
        content_type: text(header::CONTENT_TYPE),
        location: text(header::LOCATION),
        body: body.to_vec(),
    };
    db::idempotency::remember(&state.db, lease, &answer).await
}
