//! The OpenAPI document, generated from the handlers' annotations and the types' `///` docs.
//! `api/openapi.json` is this document; `tests/it/openapi.rs` fails when the two drift apart.

use utoipa::OpenApi;
use utoipa_axum::router::OpenApiRouter;

use crate::{db, domain, error, issue, trace};

/// The rrlab HTTP API, version 1.
#[derive(OpenApi)]
#[openapi(
    info(
        title = "rrlab",
        description = "Rolling-resistance estimation server for tyre test labs: pendulum and coast-down traces in, coefficients with honest uncertainty out. Errors are RFC 9457 application/problem+json.",
        license(name = "MIT OR Apache-2.0")
    ),
    security(("bearer" = [])),
    components(schemas(
        error::Problem,
        issue::Issue,
        domain::TyreClass,
        domain::RigKind,
        domain::RigCalibration,
        trace::TraceKind,
        trace::SourceColumns,
        trace::meta::TraceMeta,
        db::traces::UploadFormat,
    )),
    tags(
        (name = "service", description = "Health and the API description"),
        (name = "tyres", description = "The tyre register"),
        (name = "rigs", description = "Test machines and their calibration values"),
        (name = "traces", description = "Uploaded runs, stored verbatim"),
        (name = "fits", description = "Estimations over stored traces"),
        (name = "jobs", description = "Batches of fits, queued and carried out by any instance's workers"),
        (name = "history", description = "Tyre histories, external results and comparisons"),
        (name = "figures", description = "SVG figures of traces, fits and histories"),
        (name = "access", description = "Tokens (admin). Roles: reader reads everything; technician also uploads traces, runs fits, registers tyres and posts results; admin also registers rigs and calibrations, manages tokens and deletes. Every route but health and this document needs `Authorization: Bearer <token>`: 401 without a valid token, 403 without the role."),
    )
)]
pub struct ApiDoc;

/// Declares the bearer-token scheme every protected route uses.
struct BearerScheme;

impl utoipa::Modify for BearerScheme {
    fn modify(&self, openapi: &mut utoipa::openapi::OpenApi) {
        use utoipa::openapi::security::{Http, HttpAuthScheme, SecurityScheme};
        // Each operation says which role it needs, from the one table the server enforces.
        for (path, item) in openapi.paths.paths.iter_mut() {
            let operations = [
                ("GET", item.get.as_mut()),
                ("POST", item.post.as_mut()),
                ("DELETE", item.delete.as_mut()),
                ("PUT", item.put.as_mut()),
            ];
            for (method, operation) in operations {
                let (Some(operation), Ok(method)) =
                    (operation, method.parse::<axum::http::Method>())
                else {
                    continue;
                };
                let note = match super::auth::required_role(&method, path) {
                    None => "Public: no token needed.".to_owned(),
                    Some(role) => format!(
                        "Needs a token with role `{}` or higher (401 without a valid token, 403 without the role).",
                        role.as_str()
                    ),
                };
                add_common_responses(
                    operation,
                    super::auth::required_role(&method, path).is_some(),
                );
                let text = operation.description.take().unwrap_or_default();
                operation.description = Some(if text.is_empty() {
                    note
                } else {
                    format!("{text}\n\n{note}")
                });
            }
        }
        let components = openapi.components.get_or_insert_with(Default::default);
        components.add_security_scheme(
            "bearer",
            SecurityScheme::Http(Http::builder().scheme(HttpAuthScheme::Bearer).description(Some("An rrlab token: `rrlab token create`, or the first-start admin token file beside the database")).build()),
        );
    }
}

/// The answers any operation can give besides its own: every one is a problem+json body. A
/// malformed query or body is 400 or 422 anywhere, a protected route is 401/403 without the
/// right token, any body can exceed the limit (413), any request the time limit (408), and the
/// server can fail (500).
fn add_common_responses(operation: &mut utoipa::openapi::path::Operation, protected: bool) {
    use utoipa::openapi::{ContentBuilder, Ref, ResponseBuilder};
    let mut common = vec![
        (
            "400",
            "The request could not be read (query string or body)",
        ),
        (
            "408",
            "The request took longer than the server's time limit",
        ),
        ("413", "The body is larger than the server's limit"),
        (
            "422",
            "A parameter or the body is not valid; each error names its field, or line and column",
        ),
        ("500", "The server failed; the cause is in its log"),
    ];
    if protected {
        common.push(("401", "No valid token: send Authorization: Bearer <token>"));
        common.push(("403", "The token's role does not allow this"));
    }
    if operation.request_body.is_some() {
        common.push((
            "415",
            "The body's media type is not one this operation reads",
        ));
    }
    for (status, description) in common {
        if operation.responses.responses.contains_key(status) {
            continue;
        }
        let response = ResponseBuilder::new()
            .description(description)
            .content(
                crate::error::PROBLEM_JSON,
                ContentBuilder::new()
                    .schema(Some(Ref::from_schema_name("Problem")))
                    .build(),
            )
            .build();
        operation
            .responses
            .responses
            .insert(status.to_owned(), response.into());
    }
}

/// The API description: the info and schemas of [`ApiDoc`], the operations of the router's
/// own route list ([`super::routes`]), then the role notes and common answers.
pub fn api() -> utoipa::openapi::OpenApi {
    let (plain, idempotent) = super::routes();
    let (_, mut openapi) = OpenApiRouter::with_openapi(ApiDoc::openapi())
        .merge(plain)
        .merge(idempotent)
        .split_for_parts();
    // After the merge, so that it sees every operation.
    utoipa::Modify::modify(&BearerScheme, &mut openapi);
    openapi
}

/// Every documented operation as (method, path), in document order: the same list the
/// router serves.
pub fn operations() -> Vec<(axum::http::Method, String)> {
    let mut out = Vec::new();
    for (path, item) in &api().paths.paths {
        let methods = [
            (axum::http::Method::GET, item.get.is_some()),
            (axum::http::Method::POST, item.post.is_some()),
            (axum::http::Method::PUT, item.put.is_some()),
            (axum::http::Method::DELETE, item.delete.is_some()),
        ];
        for (method, present) in methods {
            if present {
                out.push((method, path.clone()));
            }
        }
    }
    out
}

/// The document as pretty-printed JSON with a trailing newline, exactly as committed.
pub fn document() -> String {
    let mut text = api().to_pretty_json().unwrap_or_default();
    text.push('\n');
    text
}
