//! Reading requests so that every failure is problem+json: JSON bodies, query strings, forms,
//! record ids in paths. Shared by the JSON API and the pages.

use axum::body::Bytes;
use axum::extract::{FromRequest, FromRequestParts, Multipart, RawPathParams, Request};
use axum::http::request::Parts;
use axum::http::{StatusCode, header};
use serde::de::DeserializeOwned;

use crate::error::ApiError;
use crate::ids::{FitId, JobId, TokenId, TraceId};
use crate::issue::Issue;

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

/// Largest body of a page's form (sign-in, sign-out, tyre and rig forms): a few fields of
/// text. Anything bigger is refused before it is buffered, so an unauthenticated sign-in
/// cannot make the server hold megabytes.
pub const FORM_LIMIT_BYTES: usize = 16 * 1024;

/// A URL-encoded form of `(name, value)` pairs whose rejections are problem+json: 413 over
/// [`FORM_LIMIT_BYTES`] (the route sets the limit), 415 for another media type, 400 for a
/// body that is not a form.
pub struct PageForm(pub Vec<(String, String)>);

impl<S: Send + Sync> FromRequest<S> for PageForm {
    type Rejection = ApiError;

    async fn from_request(req: Request, state: &S) -> Result<Self, Self::Rejection> {
        match axum::Form::<Vec<(String, String)>>::from_request(req, state).await {
            Ok(axum::Form(values)) => Ok(Self(values)),
            Err(rejection) => Err(match rejection.status() {
                StatusCode::PAYLOAD_TOO_LARGE => ApiError::PayloadTooLarge(FORM_LIMIT_BYTES),
                StatusCode::UNSUPPORTED_MEDIA_TYPE => ApiError::UnsupportedMediaType(
                    "Send this form as application/x-www-form-urlencoded.".into(),
                ),
                _ => ApiError::malformed(format!("The form could not be read: {rejection}")),
            }),
        }
    }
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

/// The fields of a multipart form: the text fields in order, and the `file` field's bytes with
/// the file name the browser gave.
#[derive(Debug, Default)]
pub struct FormFields {
    /// Text fields, in the order sent.
    pub values: Vec<(String, String)>,
    /// The `file` field, if the form has one.
    pub file: Option<(Bytes, Option<String>)>,
}

/// Reads a whole multipart form, turning the size limit into a 413 problem.
pub async fn read_multipart(mut form: Multipart, limit: usize) -> Result<FormFields, ApiError> {
    let failed = |err: axum::extract::multipart::MultipartError| {
        if err.status() == StatusCode::PAYLOAD_TOO_LARGE {
            ApiError::PayloadTooLarge(limit)
        } else {
            ApiError::malformed(format!("The form could not be read: {}", err.body_text()))
        }
    };
    let mut fields = FormFields::default();
    while let Some(field) = form.next_field().await.map_err(failed)? {
        let name = field.name().unwrap_or_default().to_owned();
        if name == "file" {
            let file_name = field.file_name().map(str::to_owned);
            fields.file = Some((field.bytes().await.map_err(failed)?, file_name));
        } else {
            fields
                .values
                .push((name, field.text().await.map_err(failed)?));
        }
    }
    Ok(fields)
}

/// Path parameters whose rejections are problem+json: a value that is not UTF-8 or not of the
/// parameter's type is a 400 `malformed` problem instead of axum's plain-text answer.
pub struct ApiPath<T>(pub T);

impl<S, T> FromRequestParts<S> for ApiPath<T>
where
    S: Send + Sync,
    T: DeserializeOwned + Send,
{
    type Rejection = ApiError;

    async fn from_request_parts(parts: &mut Parts, state: &S) -> Result<Self, ApiError> {
        axum::extract::Path::<T>::from_request_parts(parts, state)
            .await
            .map(|axum::extract::Path(value)| Self(value))
            .map_err(|rejection| {
                ApiError::malformed(format!(
                    "The path cannot be read: {}. Ids are UTF-8 text; percent-encode them as UTF-8.",
                    rejection.body_text()
                ))
            })
    }
}

/// Record ids in a path: a value that cannot name a record is a 404 problem, like a record
/// that does not exist.
macro_rules! path_id {
    ($id:ty) => {
        impl<S: Send + Sync> FromRequestParts<S> for $id {
            type Rejection = ApiError;

            async fn from_request_parts(parts: &mut Parts, state: &S) -> Result<Self, ApiError> {
                let params = match RawPathParams::from_request_parts(parts, state).await {
                    Ok(params) => params,
                    // Bytes that are not UTF-8 (`/traces/%FF`) cannot name a record either.
                    Err(
                        axum::extract::rejection::RawPathParamsRejection::InvalidUtf8InPathParam(_),
                    ) => {
                        return Err(ApiError::NotFound {
                            what: <$id>::WHAT,
                            id: "(not UTF-8)".to_owned(),
                        });
                    }
                    Err(err) => {
                        return Err(anyhow::anyhow!("route without path parameters: {err}").into());
                    }
                };
                let text = params
                    .iter()
                    .find(|(name, _)| *name == <$id>::PARAM)
                    .map(|(_, value)| value)
                    .ok_or_else(|| anyhow::anyhow!("route without {{{}}}", <$id>::PARAM))?;
                <$id>::parse(text).ok_or_else(|| ApiError::NotFound {
                    what: <$id>::WHAT,
                    id: text.to_owned(),
                })
            }
        }
    };
}

path_id!(TraceId);
path_id!(FitId);
path_id!(JobId);
path_id!(TokenId);
