//! HTTP handlers, one file per resource. A handler extracts, validates, calls and responds:
//! no SQL (that is `db`) and no maths (that is `estimate`).

pub mod auth;
pub mod fits;
pub mod health;
pub mod history;
pub mod idempotency;
pub mod rigs;
pub mod tokens;
pub mod traces;
pub mod tyres;

use axum::body::Bytes;
use axum::extract::{FromRequest, Request};
use axum::http::{StatusCode, header};
use axum::response::IntoResponse;
use serde::Deserialize;
use serde::de::DeserializeOwned;
use utoipa::IntoParams;

use crate::error::ApiError;
use crate::issue::Issue;

/// Largest page a list returns.
pub const MAX_PAGE: u32 = 500;
/// Page size when the client does not say.
pub const DEFAULT_PAGE: u32 = 50;

/// A JSON request body that fails like every other error: 415 without a JSON media type,
/// 413 past the size limit, 400 for broken JSON and 422 for well-formed JSON of the wrong shape,
/// each as problem+json with the line and column.
pub struct ApiJson<T>(pub T);

/// Whether the request declares one of the given media types (parameters such as charset ignored).
pub fn has_media_type(headers: &axum::http::HeaderMap, wanted: &[&str]) -> bool {
    headers
        .get(header::CONTENT_TYPE)
        .and_then(|v| v.to_str().ok())
        .and_then(|v| v.split(';').next())
        .is_some_and(|essence| {
            wanted
                .iter()
                .any(|w| essence.trim().eq_ignore_ascii_case(w))
        })
}

/// Reads the whole body, turning the size-limit rejection into a 413 problem.
pub async fn read_body<S: Send + Sync>(
    req: Request,
    state: &S,
    limit: usize,
) -> Result<Bytes, ApiError> {
    Bytes::from_request(req, state).await.map_err(|rejection| {
        if rejection.status() == StatusCode::PAYLOAD_TOO_LARGE {
            ApiError::PayloadTooLarge(limit)
        } else {
            ApiError::malformed(format!("The request body could not be read: {rejection}"))
        }
    })
}

/// Decodes JSON text, naming the line and column of a problem: 400 for broken JSON, 422 for
/// JSON that does not have the expected members.
pub fn decode_json<T: DeserializeOwned>(bytes: &[u8], what: &str) -> Result<T, ApiError> {
    serde_json::from_slice(bytes).map_err(|err| json_error(&err, what))
}

/// The problem for a serde_json error.
pub fn json_error(err: &serde_json::Error, what: &str) -> ApiError {
    let issue = Issue::at(
        err.line() as u64,
        Some(err.column() as u64),
        err.to_string(),
    );
    match err.classify() {
        serde_json::error::Category::Data => ApiError::Validation {
            detail: format!("The JSON body does not describe {what}."),
            issues: vec![issue],
        },
        _ => ApiError::Malformed {
            detail: format!("The body is not valid JSON ({what} expected)."),
            issues: vec![issue],
        },
    }
}

impl<S, T> FromRequest<S> for ApiJson<T>
where
    S: Send + Sync,
    T: DeserializeOwned,
{
    type Rejection = ApiError;

    async fn from_request(req: Request, state: &S) -> Result<Self, Self::Rejection> {
        if !has_media_type(req.headers(), &["application/json"]) {
            return Err(ApiError::UnsupportedMediaType(
                "Send this body as JSON with the header Content-Type: application/json.".into(),
            ));
        }
        let bytes = read_body(req, state, usize::MAX).await?;
        decode_json(
            &bytes,
            std::any::type_name::<T>()
                .rsplit("::")
                .next()
                .unwrap_or("the resource"),
        )
        .map(ApiJson)
    }
}

/// Query parameters that fail as problem+json (422 naming the parameter) instead of axum's
/// plain-text 400.
pub struct ApiQuery<T>(pub T);

impl<S, T> axum::extract::FromRequestParts<S> for ApiQuery<T>
where
    S: Send + Sync,
    T: DeserializeOwned,
{
    type Rejection = ApiError;

    async fn from_request_parts(
        parts: &mut axum::http::request::Parts,
        _state: &S,
    ) -> Result<Self, Self::Rejection> {
        axum::extract::Query::<T>::try_from_uri(&parts.uri)
            .map(|q| ApiQuery(q.0))
            .map_err(|err| {
                ApiError::invalid(
                    "A query parameter is not valid.",
                    Issue::general(format!(
                        "{}: check the parameters against /api/v1/openapi.json",
                        err.body_text()
                    )),
                )
            })
    }
}

/// Keyset pagination parameters of the list routes.
#[derive(Debug, Deserialize, IntoParams)]
#[into_params(parameter_in = Query)]
pub struct PageParams {
    /// Rows per page, 1–500 (default 50).
    pub limit: Option<u32>,
    /// The `next_after` value of the previous page.
    pub after: Option<String>,
}

impl PageParams {
    /// The page size, checked.
    pub fn limit(&self) -> Result<u32, ApiError> {
        match self.limit {
            None => Ok(DEFAULT_PAGE),
            Some(n @ 1..=MAX_PAGE) => Ok(n),
            Some(n) => Err(ApiError::invalid(
                "The page size is out of range.",
                Issue::field("limit", format!("{n} is not between 1 and {MAX_PAGE}")),
            )),
        }
    }
}

/// Whether a response should be CSV: `?format=csv|json` decides, else an `Accept` that names
/// `text/csv`.
pub fn wants_csv(format: Option<&str>, headers: &axum::http::HeaderMap) -> Result<bool, ApiError> {
    match format {
        Some("csv") => Ok(true),
        Some("json") => Ok(false),
        Some(other) => Err(ApiError::invalid(
            "Unknown format.",
            Issue::field(
                "format",
                format!("'{other}' is not a format: use csv or json"),
            ),
        )),
        None => Ok(headers
            .get(header::ACCEPT)
            .and_then(|v| v.to_str().ok())
            .is_some_and(|accept| accept.contains("text/csv"))),
    }
}

/// Answer 201 Created with a Location header.
pub fn created(location: String, body: impl serde::Serialize) -> axum::response::Response {
    (
        StatusCode::CREATED,
        [(header::LOCATION, location)],
        axum::Json(body),
    )
        .into_response()
}
