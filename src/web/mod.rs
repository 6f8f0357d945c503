//! The web interface: HTML pages for technicians and designers, and the SVG figures, each
//! also at its own URL under `/api/v1` so a pipeline or a report can embed it.
//!
//! Handlers here extract, call the same functions the JSON API uses, and render; forms go
//! through exactly the validation of the API.

pub mod figures;
pub mod pages;
pub mod plots;

use axum::Router;
use axum::extract::{Multipart, Path, State};
use axum::http::{StatusCode, header};
use axum::response::{IntoResponse, Redirect, Response};
use axum::routing::get;
use maud::{Markup, html};

use crate::app::AppState;
use crate::auth::{Principal, Role};
use crate::db::traces::UploadFormat;
use crate::db::{self, Page};
use crate::domain::{NewRig, NewTyre, RigCalibration};
use crate::error::ApiError;
use crate::http::ApiQuery;
use crate::http::history::HistoryParams;
use crate::http::traces::{Body, Upload};
use crate::issue::{Issue, Issues};
use crate::trace::meta::RawMeta;

/// The newest entries a history chart draws; older ones stay in the table and the CSV.
const CHART_POINTS: u32 = 10_000;

/// An error on an HTML page: the API error, shown as a page with the same status.
pub struct PageError(ApiError);

impl From<ApiError> for PageError {
    fn from(err: ApiError) -> Self {
        Self(err)
    }
}

impl From<db::DbError> for PageError {
    fn from(err: db::DbError) -> Self {
        Self(err.into())
    }
}

impl IntoResponse for PageError {
    fn into_response(self) -> Response {
        let status = self.0.status();
        let (detail, issues) = match &self.0 {
            ApiError::Validation { detail, issues } | ApiError::Malformed { detail, issues } => {
                (detail.clone(), issues.clone())
            }
            ApiError::NotFound { what, id } => (format!("There is no {what} '{id}'."), vec![]),
            ApiError::Internal(err) => {
                tracing::error!(error = ?err, "internal error on a page");
                (
                    "The server failed; the cause is in its log.".to_owned(),
                    vec![],
                )
            }
            other => (other.to_string(), vec![]),
        };
        let title = status.canonical_reason().unwrap_or("Error");
        (
            status,
            pages::error_page(status.as_u16(), title, &detail, &issues),
        )
            .into_response()
    }
}

type PageResult = Result<Response, PageError>;

/// The page routes (HTML).
pub fn pages() -> Router<AppState> {
    Router::new()
        .route("/", get(home))
        .route("/upload", get(upload_form).post(upload_submit))
        .route("/tyres/new", get(tyre_form).post(tyre_submit))
        .route("/rigs/new", get(rig_form).post(rig_submit))
        .route("/tyres/{tyre_id}", get(tyre_page))
        .route("/traces/{trace_id}", get(trace_page))
        .route("/fits/{fit_id}", get(fit_page))
        .route("/compare", get(compare_page))
        .route("/signin", get(signin_form).post(signin_submit))
        .route("/signout", get(signout_form).post(signout_submit))
}

fn page(markup: Markup) -> Response {
    markup.into_response()
}

async fn home(SignedIn(_): SignedIn, State(state): State<AppState>) -> PageResult {
    let traces = db::traces::list(
        &state.db,
        &Default::default(),
        &Page {
            after: None,
            limit: 20,
        },
    )
    .await?;
    let tyres = db::tyres::list(
        &state.db,
        &Page {
            after: None,
            limit: 200,
        },
    )
    .await?;
    Ok(page(pages::home(&traces, &tyres)))
}

async fn register(
    state: &AppState,
) -> Result<(Vec<crate::domain::Tyre>, Vec<crate::domain::Rig>), PageError> {
    let tyres = db::tyres::list(
        &state.db,
        &Page {
            after: None,
            limit: 500,
        },
    )
    .await?;
    let rigs = db::rigs::list(
        &state.db,
        &Page {
            after: None,
            limit: 500,
        },
    )
    .await?;
    Ok((tyres, rigs))
}

async fn upload_form(SignedIn(session): SignedIn, State(state): State<AppState>) -> PageResult {
    let (tyres, rigs) = register(&state).await?;
    Ok(page(pages::upload_form(
        &session.csrf,
        &tyres,
        &rigs,
        &[],
        &[],
    )))
}

async fn upload_submit(
    SignedIn(session): SignedIn,
    State(state): State<AppState>,
    mut form: Multipart,
) -> PageResult {
    let mut values: Vec<(String, String)> = Vec::new();
    let mut file: Option<(axum::body::Bytes, Option<String>)> = None;
    let malformed = |err: axum::extract::multipart::MultipartError| {
        if err.status() == StatusCode::PAYLOAD_TOO_LARGE {
            PageError(ApiError::PayloadTooLarge(state.config.max_upload_bytes))
        } else {
            PageError(ApiError::malformed(format!(
                "The form could not be read: {}",
                err.body_text()
            )))
        }
    };
    while let Some(field) = form.next_field().await.map_err(malformed)? {
        let name = field.name().unwrap_or_default().to_owned();
        if name == "file" {
            let file_name = field.file_name().map(str::to_owned);
            file = Some((field.bytes().await.map_err(malformed)?, file_name));
        } else {
            values.push((name, field.text().await.map_err(malformed)?));
        }
    }
    session.check(&values, Role::Technician)?;
    values.retain(|(k, _)| k != "csrf");
    let mut issues = Issues::new();
    let meta = RawMeta::from_pairs(
        values.iter().map(|(k, v)| (k.as_str(), v.as_str())),
        &mut issues,
    );
    let outcome = match file
        .filter(|(bytes, name)| !bytes.is_empty() || name.as_deref().is_some_and(|n| !n.is_empty()))
    {
        None => Err(ApiError::invalid(
            "No file.",
            Issue::field("file", "choose the trace file to upload"),
        )),
        Some((bytes, file_name)) => {
            let upload = Upload {
                meta,
                body: Body::Csv(bytes),
                format: UploadFormat::Multipart,
                file_name: file_name.filter(|n| !n.is_empty()),
            };
            crate::http::traces::ingest(&state, upload, issues, &session.principal).await
        }
    };
    match outcome {
        Ok(stored) => Ok(match stored.fit {
            Some(fit) => Redirect::to(&format!("/fits/{}", fit.fit_id)).into_response(),
            None => Redirect::to(&format!("/traces/{}", stored.trace.trace_id)).into_response(),
        }),
        Err(ApiError::Validation { issues, .. }) => {
            let (tyres, rigs) = register(&state).await?;
            Ok((
                StatusCode::UNPROCESSABLE_ENTITY,
                pages::upload_form(&session.csrf, &tyres, &rigs, &values, &issues),
            )
                .into_response())
        }
        Err(other) => Err(other.into()),
    }
}

async fn tyre_form(SignedIn(session): SignedIn) -> Response {
    page(pages::tyre_form(&session.csrf, &[], &[]))
}

fn value<'a>(values: &'a [(String, String)], name: &str) -> Option<&'a str> {
    values
        .iter()
        .find(|(k, _)| k == name)
        .map(|(_, v)| v.trim())
        .filter(|v| !v.is_empty())
}

/// Reads a number field of a form, recording a problem if it is not one.
fn number<T: std::str::FromStr>(
    values: &[(String, String)],
    name: &str,
    issues: &mut Issues,
) -> Option<T> {
    let text = value(values, name)?;
    let parsed = text.parse().ok();
    if parsed.is_none() {
        issues.push(Issue::field(name, format!("'{text}' is not a number")));
    }
    parsed
}

async fn tyre_submit(
    SignedIn(session): SignedIn,
    State(state): State<AppState>,
    axum::Form(values): axum::Form<Vec<(String, String)>>,
) -> PageResult {
    session.check(&values, Role::Technician)?;
    let mut issues = Issues::new();
    let load_index = number::<i64>(&values, "load_index", &mut issues);
    let new = NewTyre {
        tyre_id: value(&values, "tyre_id").unwrap_or_default().to_owned(),
        designation: value(&values, "designation").map(str::to_owned),
        class: value(&values, "class").unwrap_or_default().to_owned(),
        load_index,
        manufacturer: value(&values, "manufacturer").map(str::to_owned),
        model: value(&values, "model").map(str::to_owned),
    };
    let result = match (new.validate(), issues.is_empty()) {
        (Ok(valid), true) => db::tyres::insert(&state.db, &valid, &session.principal.name)
            .await
            .map_err(ApiError::from),
        (Ok(_), false) => Err(ApiError::Validation {
            detail: String::new(),
            issues: issues.into_vec(),
        }),
        (Err(found), _) => Err(ApiError::Validation {
            detail: String::new(),
            issues: [issues.into_vec(), found].concat(),
        }),
    };
    match result {
        Ok(tyre) => Ok(Redirect::to(&format!("/tyres/{}", tyre.tyre_id)).into_response()),
        Err(ApiError::Validation { issues, .. }) => Ok((
            StatusCode::UNPROCESSABLE_ENTITY,
            pages::tyre_form(&session.csrf, &values, &issues),
        )
            .into_response()),
        Err(ApiError::Conflict(detail)) => Ok((
            StatusCode::CONFLICT,
            pages::tyre_form(&session.csrf, &values, &[Issue::field("tyre_id", detail)]),
        )
            .into_response()),
        Err(other) => Err(other.into()),
    }
}

async fn rig_form(SignedIn(session): SignedIn) -> Response {
    page(pages::rig_form(&session.csrf, &[], &[]))
}

async fn rig_submit(
    SignedIn(session): SignedIn,
    State(state): State<AppState>,
    axum::Form(values): axum::Form<Vec<(String, String)>>,
) -> PageResult {
    session.check(&values, Role::Admin)?;
    let mut issues = Issues::new();
    let required = |name: &str, issues: &mut Issues| {
        let v = number::<f64>(&values, name, issues);
        if v.is_none() && value(&values, name).is_none() {
            issues.push(Issue::field(name, "needed for this kind of rig"));
        }
        v.unwrap_or(f64::NAN)
    };
    let calibration = match value(&values, "kind").unwrap_or_default() {
        "pendulum" => Some(RigCalibration::Pendulum {
            mass_kg: required("mass_kg", &mut issues),
            cg_offset_m: required("cg_offset_m", &mut issues),
            inertia_cm_kg_m2: required("inertia_cm_kg_m2", &mut issues),
            rolling_radius_m: required("rolling_radius_m", &mut issues),
            test_tyres: number::<u32>(&values, "test_tyres", &mut issues).unwrap_or(0),
        }),
        "drum" => Some(RigCalibration::Drum {
            drum_radius_m: required("drum_radius_m", &mut issues),
            drum_inertia_kg_m2: required("drum_inertia_kg_m2", &mut issues),
        }),
        "vehicle" => Some(RigCalibration::Vehicle {
            mass_kg: required("mass_kg", &mut issues),
            rotating_mass_kg: number::<f64>(&values, "rotating_mass_kg", &mut issues),
        }),
        other => {
            issues.push(Issue::field("kind", format!("'{other}' is not a rig kind")));
            None
        }
    };
    let result = match calibration {
        Some(calibration) if issues.is_empty() => {
            let new = NewRig {
                rig_id: value(&values, "rig_id").unwrap_or_default().to_owned(),
                name: value(&values, "name").map(str::to_owned),
                calibration,
            };
            match new.validate() {
                Ok(valid) => db::rigs::insert(&state.db, &valid, &session.principal.name)
                    .await
                    .map_err(ApiError::from),
                Err(found) => Err(ApiError::Validation {
                    detail: String::new(),
                    issues: found,
                }),
            }
        }
        _ => Err(ApiError::Validation {
            detail: String::new(),
            issues: issues.into_vec(),
        }),
    };
    match result {
        Ok(_) => Ok(Redirect::to("/upload").into_response()),
        Err(ApiError::Validation { issues, .. }) => Ok((
            StatusCode::UNPROCESSABLE_ENTITY,
            pages::rig_form(&session.csrf, &values, &issues),
        )
            .into_response()),
        Err(ApiError::Conflict(detail)) => Ok((
            StatusCode::CONFLICT,
            pages::rig_form(&session.csrf, &values, &[Issue::field("rig_id", detail)]),
        )
            .into_response()),
        Err(other) => Err(other.into()),
    }
}

fn not_found(what: &'static str, id: &str) -> PageError {
    PageError(ApiError::NotFound {
        what,
        id: id.to_owned(),
    })
}

async fn trace_page(
    SignedIn(_): SignedIn,
    State(state): State<AppState>,
    Path(trace_id): Path<String>,
) -> PageResult {
    let id: i64 = trace_id
        .parse()
        .map_err(|_| not_found("trace", &trace_id))?;
    let summary = db::traces::get(&state.db, id)
        .await?
        .ok_or_else(|| not_found("trace", &trace_id))?;
    let fit_ids = db::fits::ids_for_trace(&state.db, id).await?;
    let trace = db::traces::samples(&state.db, &summary).await?;
    let svg = match trace {
        Some(trace) => render(move || figures::trace_figure(&trace)).await,
        None => Err("no samples".into()),
    };
    let figure = pages::figure(
        &svg,
        &format!("/api/v1/traces/{id}/plot.svg"),
        "the trace as uploaded, in SI",
    );
    Ok(page(pages::trace_page(&summary, &fit_ids, figure)))
}

/// Renders a figure off the async runtime (a million-sample trace takes a few ms).
async fn render(
    job: impl FnOnce() -> Result<String, plots::PlotError> + Send + 'static,
) -> Result<String, String> {
    match tokio::task::spawn_blocking(job).await {
        Ok(result) => result.map_err(|err| err.to_string()),
        Err(err) => Err(format!("drawing failed: {err}")),
    }
}

async fn load_fit(
    state: &AppState,
    fit_id: &str,
) -> Result<(db::fits::Fit, Vec<crate::trace::Trace>), PageError> {
    let id: i64 = fit_id.parse().map_err(|_| not_found("fit", fit_id))?;
    let fit = db::fits::get(&state.db, id)
        .await?
        .ok_or_else(|| not_found("fit", fit_id))?;
    let mut traces = Vec::with_capacity(fit.trace_ids.len());
    for trace_id in &fit.trace_ids {
        let summary = db::traces::get(&state.db, *trace_id).await?;
        let Some(summary) = summary else { continue };
        if let Some(trace) = db::traces::samples(&state.db, &summary).await? {
            traces.push(trace);
        }
    }
    Ok((fit, traces))
}

async fn fit_page(
    SignedIn(_): SignedIn,
    State(state): State<AppState>,
    Path(fit_id): Path<String>,
) -> PageResult {
    let (fit, traces) = load_fit(&state, &fit_id).await?;
    let report = std::sync::Arc::new(fit.report.clone());
    let traces = std::sync::Arc::new(traces);
    let mut figures = Vec::new();
    for name in figures::fit_figure_names(&report) {
        let (report, traces) = (report.clone(), traces.clone());
        let svg = render(move || {
            figures::fit_figure(&report, &traces, name).unwrap_or(Ok(String::new()))
        })
        .await;
        figures.push(pages::figure(
            &svg,
            &format!("/api/v1/fits/{}/plots/{name}.svg", fit.fit_id),
            &name.replace('-', " "),
        ));
    }
    let figures = html! { @for f in figures { (f) } };
    Ok(page(pages::fit_page(&fit, figures)))
}

async fn tyre_page(
    SignedIn(_): SignedIn,
    State(state): State<AppState>,
    Path(tyre_id): Path<String>,
    ApiQuery(params): ApiQuery<HistoryParams>,
) -> PageResult {
    let history = crate::http::history::load_history(&state, &tyre_id, &params).await?;
    let all = db::history::entries(
        &state.db,
        &tyre_id,
        &Default::default(),
        Some(CHART_POINTS),
        0,
    )
    .await?;
    let svg = render(move || figures::history_figure(&all)).await;
    let chart = pages::figure(
        &svg,
        &format!("/api/v1/tyres/{tyre_id}/history.svg"),
        "steady-state coefficient over time, 95 % intervals",
    );
    Ok(page(pages::tyre_page(&history, chart)))
}

async fn compare_page(
    SignedIn(_): SignedIn,
    State(state): State<AppState>,
    ApiQuery(params): ApiQuery<HistoryParams>,
) -> PageResult {
    let ids = params.tyre_ids.clone().unwrap_or_default();
    if ids.trim().is_empty() {
        return Ok(page(pages::compare_page("", None, &[])));
    }
    match crate::http::history::load_comparison(&state, &params).await {
        Ok(comparison) => Ok(page(pages::compare_page(&ids, Some(&comparison), &[]))),
        Err(ApiError::Validation { issues, .. }) => Ok((
            StatusCode::UNPROCESSABLE_ENTITY,
            pages::compare_page(&ids, None, &issues),
        )
            .into_response()),
        Err(other) => Err(other.into()),
    }
}

fn svg_response(svg: Result<String, String>) -> Response {
    match svg {
        Ok(svg) => ([(header::CONTENT_TYPE, "image/svg+xml")], svg).into_response(),
        Err(err) => ApiError::Internal(anyhow::anyhow!("figure failed: {err}")).into_response(),
    }
}

/// A figure of a fit as SVG.
#[utoipa::path(get, path = "/api/v1/fits/{fit_id}/plots/{name}", tag = "figures",
    params(("fit_id" = i64, Path, description = "Fit identifier"),
           ("name" = String, Path, description = "pendulum: `trace.svg`, `apparent-cr.svg`, `residuals.svg`; coast-down: `speed.svg`, `force.svg`")),
    responses(
        (status = 200, description = "The figure", content_type = "image/svg+xml", body = String),
        (status = 404, description = "No such fit or figure", body = crate::error::Problem, content_type = "application/problem+json"),
    ))]
pub async fn fit_plot(
    State(state): State<AppState>,
    Path((fit_id, name)): Path<(String, String)>,
) -> Response {
    let (fit, traces) = match load_fit(&state, &fit_id).await {
        Ok(found) => found,
        Err(PageError(err)) => return err.into_response(),
    };
    let figure = name.strip_suffix(".svg").unwrap_or(&name).to_owned();
    if !figures::fit_figure_names(&fit.report).contains(&figure.as_str()) {
        return ApiError::NotFound {
            what: "figure",
            id: name,
        }
        .into_response();
    }
    let report = fit.report;
    svg_response(
        render(move || figures::fit_figure(&report, &traces, &figure).unwrap_or(Ok(String::new())))
            .await,
    )
}

/// A trace as uploaded, as SVG.
#[utoipa::path(get, path = "/api/v1/traces/{trace_id}/plot.svg", tag = "figures",
    params(("trace_id" = i64, Path, description = "Trace identifier")),
    responses(
        (status = 200, description = "The figure", content_type = "image/svg+xml", body = String),
        (status = 404, description = "No such trace", body = crate::error::Problem, content_type = "application/problem+json"),
    ))]
pub async fn trace_plot(State(state): State<AppState>, Path(trace_id): Path<String>) -> Response {
    let found = async {
        let id: i64 = trace_id.parse().map_err(|_| ApiError::NotFound {
            what: "trace",
            id: trace_id.clone(),
        })?;
        let summary = db::traces::get(&state.db, id)
            .await?
            .ok_or(ApiError::NotFound {
                what: "trace",
                id: trace_id.clone(),
            })?;
        db::traces::samples(&state.db, &summary)
            .await?
            .ok_or(ApiError::NotFound {
                what: "trace samples",
                id: trace_id.clone(),
            })
    };
    match found.await {
        Ok(trace) => svg_response(render(move || figures::trace_figure(&trace)).await),
        Err(err) => err.into_response(),
    }
}

/// A tyre's history chart as SVG (same filters as the history).
#[utoipa::path(get, path = "/api/v1/tyres/{tyre_id}/history.svg", tag = "figures",
    params(("tyre_id" = String, Path, description = "The tyre"), HistoryParams),
    responses(
        (status = 200, description = "The figure", content_type = "image/svg+xml", body = String),
        (status = 404, description = "No such tyre", body = crate::error::Problem, content_type = "application/problem+json"),
    ))]
pub async fn history_plot(
    State(state): State<AppState>,
    Path(tyre_id): Path<String>,
    ApiQuery(params): ApiQuery<HistoryParams>,
) -> Response {
    let history = HistoryParams {
        limit: Some(crate::http::MAX_PAGE),
        ..params
    };
    let loaded = async {
        crate::http::history::load_history(&state, &tyre_id, &history).await?;
        let filter = crate::http::history::filter_of(&history)?;
        Ok::<_, ApiError>(
            db::history::entries(&state.db, &tyre_id, &filter, Some(CHART_POINTS), 0).await?,
        )
    };
    match loaded.await {
        Ok(entries) => svg_response(render(move || figures::history_figure(&entries)).await),
        Err(err) => err.into_response(),
    }
}

/// The cookie that carries a browser session id.
pub const SESSION_COOKIE: &str = "rrlab_session";

/// How long a browser session lasts.
const SESSION_HOURS: u32 = 12;

/// A signed-in browser: who, and the CSRF value its forms must echo.
#[derive(Debug, Clone)]
pub struct Session {
    /// The token the browser signed in with.
    pub principal: Principal,
    /// The per-session value every form post carries in its `csrf` field.
    pub csrf: String,
}

fn session_id(headers: &axum::http::HeaderMap) -> Option<String> {
    headers
        .get_all(header::COOKIE)
        .iter()
        .filter_map(|v| v.to_str().ok())
        .flat_map(|v| v.split(';'))
        .filter_map(|pair| pair.trim().split_once('='))
        .find(|(name, _)| *name == SESSION_COOKIE)
        .map(|(_, value)| value.to_owned())
}

/// Attaches the [`Session`] of a signed-in browser to page requests.
pub async fn attach_session(
    State(state): State<AppState>,
    mut req: axum::extract::Request,
    next: axum::middleware::Next,
) -> Response {
    if let Some(id) = session_id(req.headers()) {
        match db::tokens::session(&state.db, &id).await {
            Ok(Some((principal, csrf))) => {
                req.extensions_mut().insert(Session { principal, csrf });
            }
            Ok(None) => {}
            Err(err) => return PageError::from(err).into_response(),
        }
    }
    next.run(req).await
}

/// A page that needs a signed-in browser; otherwise the browser is sent to sign in.
pub struct SignedIn(pub Session);

impl<S: Send + Sync> axum::extract::FromRequestParts<S> for SignedIn {
    type Rejection = Response;

    async fn from_request_parts(
        parts: &mut axum::http::request::Parts,
        _state: &S,
    ) -> Result<Self, Self::Rejection> {
        match parts.extensions.get::<Session>() {
            Some(session) => Ok(Self(session.clone())),
            None => {
                let next = parts.uri.path_and_query().map_or("/", |p| p.as_str());
                let target: String = form_urlencoded_component(next);
                Err(Redirect::to(&format!("/signin?next={target}")).into_response())
            }
        }
    }
}

fn form_urlencoded_component(text: &str) -> String {
    text.bytes()
        .map(|b| match b {
            b'A'..=b'Z' | b'a'..=b'z' | b'0'..=b'9' | b'-' | b'_' | b'.' | b'~' | b'/' => {
                (b as char).to_string()
            }
            _ => format!("%{b:02X}"),
        })
        .collect()
}

impl Session {
    /// Checks a form post: its `csrf` field must be this session's, and the token's role must
    /// suffice.
    pub fn check(&self, values: &[(String, String)], required: Role) -> Result<(), PageError> {
        let sent = values
            .iter()
            .find(|(k, _)| k == "csrf")
            .map(|(_, v)| v.as_str());
        if sent != Some(self.csrf.as_str()) {
            return Err(PageError(ApiError::Forbidden(
                "This form did not come from this server's page (CSRF check failed): reload the page and send it again.".into(),
            )));
        }
        if self.principal.role < required {
            return Err(PageError(ApiError::Forbidden(format!(
                "This needs the {} role; you are signed in as '{}', a {}.",
                required.as_str(),
                self.principal.name,
                self.principal.role.as_str()
            ))));
        }
        Ok(())
    }
}

#[derive(serde::Deserialize)]
struct NextParam {
    next: Option<String>,
}

/// Only same-site paths are followed after sign-in.
fn safe_next(next: Option<&str>) -> String {
    match next {
        Some(path) if path.starts_with('/') && !path.starts_with("//") => path.to_owned(),
        _ => "/".to_owned(),
    }
}

async fn signin_form(axum::extract::Query(params): axum::extract::Query<NextParam>) -> Response {
    page(pages::signin_form(&safe_next(params.next.as_deref()), None))
}

async fn signin_submit(
    State(state): State<AppState>,
    axum::Form(values): axum::Form<Vec<(String, String)>>,
) -> PageResult {
    let next = safe_next(value(&values, "next"));
    let token = value(&values, "token").unwrap_or_default();
    let Some((principal, _)) = db::tokens::authenticate(&state.db, token).await? else {
        return Ok((
            StatusCode::UNAUTHORIZED,
            page(pages::signin_form(
                &next,
                Some("This token is unknown or has been revoked."),
            )),
        )
            .into_response());
    };
    let id = crate::auth::new_secret("rrlab_s_");
    let csrf = crate::auth::new_secret("");
    db::tokens::open_session(&state.db, &id, principal.token_id, &csrf, SESSION_HOURS).await?;
    tracing::info!(token = %principal.name, "browser signed in");
    let cookie = format!(
        "{SESSION_COOKIE}={id}; HttpOnly; SameSite=Strict; Path=/; Max-Age={}",
        SESSION_HOURS * 3600
    );
    Ok(([(header::SET_COOKIE, cookie)], Redirect::to(&next)).into_response())
}

async fn signout_form(SignedIn(session): SignedIn) -> Response {
    page(pages::signout_form(&session))
}

async fn signout_submit(
    State(state): State<AppState>,
    SignedIn(session): SignedIn,
    headers: axum::http::HeaderMap,
    axum::Form(values): axum::Form<Vec<(String, String)>>,
) -> PageResult {
    session.check(&values, Role::Reader)?;
    if let Some(id) = session_id(&headers) {
        db::tokens::close_session(&state.db, &id).await?;
    }
    let cookie = format!("{SESSION_COOKIE}=; HttpOnly; SameSite=Strict; Path=/; Max-Age=0");
    Ok(([(header::SET_COOKIE, cookie)], Redirect::to("/signin")).into_response())
}
