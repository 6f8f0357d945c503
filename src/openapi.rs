//! The OpenAPI document, generated from the handlers' annotations and the types' `///` docs.
//! `api/openapi.json` is this document; `tests/openapi.rs` fails when the two drift apart.

use utoipa::OpenApi;

use crate::{db, domain, error, http, issue, trace};

/// The rrlab HTTP API, version 1.
#[derive(OpenApi)]
#[openapi(
    info(
        title = "rrlab",
        description = "Rolling-resistance estimation server for tyre test labs: pendulum and coast-down traces in, coefficients with honest uncertainty out. Errors are RFC 9457 application/problem+json.",
        license(name = "MIT OR Apache-2.0")
    ),
    paths(
        http::health::health,
        http::health::openapi,
        http::tyres::create,
        http::tyres::list,
        http::tyres::get,
        http::rigs::create,
        http::rigs::list,
        http::rigs::get,
        http::rigs::calibrate,
        http::rigs::current_calibration,
        http::traces::upload,
        http::traces::list,
        http::traces::get,
        http::traces::samples,
        http::traces::raw,
        http::fits::create,
        http::fits::get,
        http::history::history,
        http::history::post_result,
        http::history::compare,
        crate::web::fit_plot,
        crate::web::trace_plot,
        crate::web::history_plot,
    ),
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
        (name = "history", description = "Tyre histories, external results and comparisons"),
        (name = "figures", description = "SVG figures of traces, fits and histories"),
    )
)]
pub struct ApiDoc;

/// The document as pretty-printed JSON with a trailing newline, exactly as committed.
pub fn document() -> String {
    let mut text = ApiDoc::openapi().to_pretty_json().unwrap_or_default();
    text.push('\n');
    text
}
