//! The API's one error type and the only place that knows HTTP status codes.
//!
//! Every failure a client can see leaves here as an RFC 9457 `application/problem+json` body.
//! Server-side failures are logged with their cause chain and reach the client only as a
//! generic 500 with no internal text.

use axum::http::{HeaderValue, StatusCode, header};
use axum::response::{IntoResponse, Response};
use serde::Serialize;
use utoipa::ToSchema;

use crate::db::DbError;
use crate::issue::Issue;

/// The media type of every error body.
pub const PROBLEM_JSON: &str = "application/problem+json";

/// An RFC 9457 problem document, as every error response carries it.
#[derive(Debug, Serialize, ToSchema)]
pub struct Problem {
    /// A URI reference naming the kind of problem (a stable tag under `urn:rrlab:problem:`).
    #[serde(rename = "type")]
    pub problem_type: String,
    /// A short, fixed summary of the kind of problem.
    pub title: String,
    /// The HTTP status code, repeated for clients that only see the body.
    pub status: u16,
    /// What happened in this request, in plain words.
    pub detail: String,
    /// The individual problems found, each with where it is (field, or line and column).
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub errors: Vec<Issue>,
    /// The request's `x-request-id` (the load balancer's, or one the server made), as in the
    /// server's log lines for this request.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub request_id: Option<String>,
}

tokio::task_local! {
    /// The `x-request-id` of the request being answered, for its problem answers.
    pub static REQUEST_ID: String;
}

/// Everything a request can fail with.
#[derive(Debug, thiserror::Error)]
pub enum ApiError {
    /// The input was understood but is not acceptable; each issue says where and why.
    #[error("validation failed")]
    Validation {
        /// What the request tried to do, e.g. "the trace upload".
        detail: String,
        /// The individual problems.
        issues: Vec<Issue>,
    },
    /// The body could not be read as the declared format at all (e.g. broken JSON syntax).
    #[error("malformed request: {detail}")]
    Malformed {
        /// What could not be read.
        detail: String,
        /// Where, when known (line and column of the body).
        issues: Vec<Issue>,
    },
    /// A resource named in the path does not exist.
    #[error("{what} {id} not found")]
    NotFound {
        /// Kind of resource, e.g. "tyre".
        what: &'static str,
        /// The identifier that was asked for.
        id: String,
    },
    /// No route matches the path.
    #[error("no such route")]
    NoRoute(String),
    /// The route exists but not for this method.
    #[error("method not allowed")]
    MethodNotAllowed,
    /// The resource already exists.
    #[error("conflict: {0}")]
    Conflict(String),
    /// The body is larger than the configured limit.
    #[error("body too large")]
    PayloadTooLarge(usize),
    /// The body's media type is not one this route reads.
    #[error("unsupported media type")]
    UnsupportedMediaType(String),
    /// A fit that the data cannot support; each issue carries a reason code.
    #[error("fit refused")]
    FitRefused(Vec<Issue>),
    /// No valid credentials: no token, an unknown one, or a revoked one.
    #[error("unauthorized")]
    Unauthorized(String),
    /// Valid credentials without the right for this request.
    #[error("forbidden")]
    Forbidden(String),
    /// Too many fits are running; the client should retry after the given seconds.
    #[error("busy")]
    Busy(u64),
    /// Too many failed token checks from this address; retry after the given seconds.
    #[error("too many requests")]
    TooManyRequests(u64),
    /// The request took longer than the server's limit (seconds) and was abandoned.
    #[error("request timeout")]
    Timeout(u64),
    /// Another request with the same `Idempotency-Key` holds the key (it still runs), or took
    /// it over from this one.
    #[error("idempotency key in use: {0}")]
    KeyInUse(String),
    /// The database has reached its configured size or its disk is full.
    #[error("storage full")]
    StorageFull,
    /// The database stayed locked by other writes past the busy timeout; retry shortly.
    #[error("database busy")]
    DatabaseBusy,
    /// The blob store (a directory or a bucket) failed a read or a write; the detail is logged,
    /// not shown. Nothing was stored by the request.
    #[error("blob store unavailable: {0}")]
    BlobStore(String),
    /// A dependency the server needs does not answer (readiness).
    #[error("not ready: {0}")]
    NotReady(String),
    /// Anything that is the server's fault; logged, never shown.
    #[error(transparent)]
    Internal(#[from] anyhow::Error),
}

impl ApiError {
    /// A validation failure with one issue.
    pub fn invalid(detail: impl Into<String>, issue: Issue) -> Self {
        Self::Validation {
            detail: detail.into(),
            issues: vec![issue],
        }
    }

    /// A malformed request with no location.
    pub fn malformed(detail: impl Into<String>) -> Self {
        Self::Malformed {
            detail: detail.into(),
            issues: vec![],
        }
    }

    /// The status code this error answers with.
    pub fn status(&self) -> StatusCode {
        match self {
            Self::Validation { .. } => StatusCode::UNPROCESSABLE_ENTITY,
            Self::Malformed { .. } => StatusCode::BAD_REQUEST,
            Self::NotFound { .. } | Self::NoRoute(_) => StatusCode::NOT_FOUND,
            Self::MethodNotAllowed => StatusCode::METHOD_NOT_ALLOWED,
            Self::Conflict(_) => StatusCode::CONFLICT,
            Self::PayloadTooLarge(_) => StatusCode::PAYLOAD_TOO_LARGE,
            Self::UnsupportedMediaType(_) => StatusCode::UNSUPPORTED_MEDIA_TYPE,
            Self::FitRefused(_) => StatusCode::UNPROCESSABLE_ENTITY,
            Self::Unauthorized(_) => StatusCode::UNAUTHORIZED,
            Self::Forbidden(_) => StatusCode::FORBIDDEN,
            Self::Busy(_) => StatusCode::SERVICE_UNAVAILABLE,
            Self::Timeout(_) => StatusCode::REQUEST_TIMEOUT,
            Self::TooManyRequests(_) => StatusCode::TOO_MANY_REQUESTS,
            Self::KeyInUse(_) => StatusCode::CONFLICT,
            Self::StorageFull => StatusCode::INSUFFICIENT_STORAGE,
            Self::NotReady(_) | Self::DatabaseBusy | Self::BlobStore(_) => {
                StatusCode::SERVICE_UNAVAILABLE
            }
            Self::Internal(_) => StatusCode::INTERNAL_SERVER_ERROR,
        }
    }

    /// The problem document this error answers with.
    pub fn problem(self) -> Problem {
        let status = self.status();
        let (tag, title, detail, errors) = match self {
            Self::Validation { detail, issues } => {
                ("validation", "The input is not valid", detail, issues)
            }
            Self::Malformed { detail, issues } => {
                ("malformed", "The request could not be read", detail, issues)
            }
            Self::NotFound { what, id } => (
                "not-found",
                "Not found",
                format!("There is no {what} with id '{id}'."),
                vec![],
            ),
            Self::NoRoute(path) => (
                "no-route",
                "No such route",
                format!(
                    "Nothing is served at '{path}'. The API lives under /api/v1; see /api/v1/openapi.json."
                ),
                vec![],
            ),
            Self::MethodNotAllowed => (
                "method-not-allowed",
                "Method not allowed",
                "This route exists but does not accept this HTTP method; see /api/v1/openapi.json."
                    .to_owned(),
                vec![],
            ),
            Self::Conflict(detail) => ("conflict", "Already exists", detail, vec![]),
            Self::PayloadTooLarge(limit) => (
                "too-large",
                "Request body too large",
                format!(
                    "The body exceeds the server's limit of {limit} bytes. Split the trace, or start the server with a larger --max-upload-bytes."
                ),
                vec![],
            ),
            Self::UnsupportedMediaType(detail) => (
                "unsupported-media-type",
                "Unsupported media type",
                detail,
                vec![],
            ),
            Self::FitRefused(issues) => (
                "fit-refused",
                "The data cannot support this fit",
                "The fit was not made; each error says why, with a reason code, and what would make it possible."
                    .to_owned(),
                issues,
            ),
            Self::Unauthorized(detail) => ("unauthorized", "Authentication required", detail, vec![]),
            Self::Forbidden(detail) => ("forbidden", "Not allowed for this token", detail, vec![]),
            Self::Busy(seconds) => (
                "busy",
                "Server busy",
                format!("Every fit worker is busy; retry in {seconds} s."),
                vec![],
            ),
            Self::TooManyRequests(seconds) => (
                "too-many-requests",
                "Too many failed sign-ins",
                format!(
                    "Too many unknown tokens were sent from this address; retry in {seconds} s \
                     with a valid token."
                ),
                vec![],
            ),
            Self::Timeout(seconds) => (
                "timeout",
                "Request timeout",
                format!(
                    "The request did not finish within {seconds} s and was abandoned; nothing \
                     was stored by it. Send it again (a large upload over a slow link: raise \
                     --request-timeout-s)."
                ),
                vec![],
            ),
            Self::KeyInUse(detail) => (
                "key-in-use",
                "Idempotency-Key in use",
                detail,
                vec![],
            ),
            Self::DatabaseBusy => (
                "database-busy",
                "Database busy",
                "Other writes held the database for longer than the server waits \
                 (--busy-timeout-ms); nothing was stored by this request. Retry after the \
                 Retry-After seconds."
                    .to_owned(),
                vec![],
            ),
            Self::BlobStore(detail) => {
                tracing::error!(%detail, "blob store failed");
                (
                    "blob-store-unavailable",
                    "Blob store unavailable",
                    "The store that holds raw traces did not answer; nothing was stored by this \
                     request. Retry after the Retry-After seconds; the server's log says what failed."
                        .to_owned(),
                    vec![],
                )
            }
            Self::NotReady(detail) => {
                tracing::error!(%detail, "not ready");
                (
                    "not-ready",
                    "Not ready",
                    format!("A dependency does not answer ({detail}); send requests elsewhere."),
                    vec![],
                )
            }
            Self::StorageFull => {
                tracing::error!("storage full: a write was refused");
                (
                    "storage-full",
                    "Storage full",
                    "The server's storage is full (its disk, or the database size limit set by \
                     --max-database-mb); nothing was stored by this request. Send it again once \
                     an operator has freed space or raised the limit."
                        .to_owned(),
                    vec![],
                )
            }
            Self::Internal(err) => {
                tracing::error!(error = ?err, "internal error");
                (
                    "internal",
                    "Internal server error",
                    "The server failed to handle this request; the cause is in its log.".to_owned(),
                    vec![],
                )
            }
        };
        Problem {
            problem_type: format!("urn:rrlab:problem:{tag}"),
            title: title.to_owned(),
            status: status.as_u16(),
            detail,
            errors,
            request_id: REQUEST_ID.try_with(Clone::clone).ok(),
        }
    }
}

impl IntoResponse for ApiError {
    fn into_response(self) -> Response {
        let status = self.status();
        let retry_after = match &self {
            Self::Busy(seconds) | Self::TooManyRequests(seconds) => Some(*seconds),
            Self::DatabaseBusy => Some(2),
            Self::BlobStore(_) => Some(5),
            _ => None,
        };
        let challenge = matches!(self, Self::Unauthorized(_));
        let body = self.problem();
        let mut response = (status, axum::Json(body)).into_response();
        response
            .headers_mut()
            .insert(header::CONTENT_TYPE, HeaderValue::from_static(PROBLEM_JSON));
        if challenge {
            response.headers_mut().insert(
                header::WWW_AUTHENTICATE,
                HeaderValue::from_static("Bearer realm=\"rrlab\""),
            );
        }
        if let Some(seconds) = retry_after {
            response
                .headers_mut()
                .insert(header::RETRY_AFTER, HeaderValue::from(seconds));
        }
        response
    }
}

impl From<DbError> for ApiError {
    fn from(err: DbError) -> Self {
        match err {
            DbError::Duplicate(detail) => Self::Conflict(detail),
            DbError::LeaseLost => Self::KeyInUse(DbError::LeaseLost.to_string()),
            DbError::Full => Self::StorageFull,
            DbError::Busy => Self::DatabaseBusy,
            DbError::Blob(detail) => Self::BlobStore(detail),
            DbError::Other(err) => Self::Internal(err.into()),
        }
    }
}

/// Result type of every handler.
pub type ApiResult<T> = Result<T, ApiError>;
