//! The web interface: HTML pages for technicians and designers.
//!
//! Handlers here extract, call the same service functions the JSON API uses, and render; forms
//! go through exactly the validation of the API.

pub mod options_form;
pub mod pages;
mod reanalysis;
mod records;
mod report;
mod workflow;

use axum::Router;
use axum::extract::DefaultBodyLimit;
use axum::extract::{Multipart, State};
use axum::http::{StatusCode, header};
use axum::response::{IntoResponse, Redirect, Response};
use axum::routing::get;
use maud::{Markup, html};

use crate::auth::{Principal, Role};
use crate::db::Page;
use crate::db::traces::UploadFormat;
use crate::domain::{NewRig, NewTyre, RigCalibration};
use crate::error::ApiError;
use crate::extract::{ApiQuery, read_multipart};
use crate::ids::{FitId, TraceId};
use crate::issue::{Issue, Issues};
use crate::service::history::HistoryParams;
use crate::service::traces::{Body, Upload};
use crate::service::{self, tokens::SESSION_HOURS};
use crate::state::AppState;
use crate::trace::meta::RawMeta;

/// An error on an HTML page: the API error, shown as a page with the same status.
pub struct PageError(ApiError);

impl From<ApiError> for PageError {
    fn from(err: ApiError) -> Self {
        Self(err)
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

/// What a refused form shows: the refusal's own words (a `Forbidden`'s detail names the role
/// needed), not its one-word summary.
fn refusal(err: &ApiError) -> String {
    match err {
        ApiError::Forbidden(detail) | ApiError::Unauthorized(detail) => detail.clone(),
        other => other.to_string(),
    }
}

/// The page routes (HTML).
pub fn pages() -> Router<AppState> {
    Router::new()
        .route("/", get(home))
        .route("/upload", get(upload_form).post(upload_submit))
        .route(
            "/tyres/new",
            get(tyre_form)
                .post(tyre_submit)
                .layer(DefaultBodyLimit::max(crate::extract::FORM_LIMIT_BYTES)),
        )
        .route(
            "/rigs/new",
            get(rig_form)
                .post(rig_submit)
                .layer(DefaultBodyLimit::max(crate::extract::FORM_LIMIT_BYTES)),
        )
        .route("/tyres/{tyre_id}", get(tyre_page))
        .route("/traces/{trace_id}", get(trace_page))
        .route("/fits/{fit_id}", get(fit_page))
        .route("/compare", get(compare_page))
        .merge(workflow::routes())
        .merge(records::routes())
        .merge(reanalysis::routes())
        .merge(report::routes())
        .route(
            "/signin",
            get(signin_form)
                .post(signin_submit)
                .layer(DefaultBodyLimit::max(crate::extract::FORM_LIMIT_BYTES)),
        )
        .route(
            "/signout",
            get(signout_form)
                .post(signout_submit)
                .layer(DefaultBodyLimit::max(crate::extract::FORM_LIMIT_BYTES)),
        )
}

fn page(markup: Markup) -> Response {
    markup.into_response()
}

async fn home(SignedIn(_): SignedIn, State(state): State<AppState>) -> PageResult {
    let traces = service::traces::list(
        &state,
        &Default::default(),
        &Page {
            after: None,
            limit: 20,
        },
    )
    .await?;
    let tyres = service::register::tyres(
        &state,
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
    let tyres = service::register::tyres(
        state,
        &Page {
            after: None,
            limit: 500,
        },
    )
    .await?;
    let rigs = service::register::rigs(
        state,
        &Page {
            after: None,
            limit: 500,
        },
    )
    .await?;
    Ok((tyres, rigs))
}

/// The page a token without `role` gets instead of a form: what it would need. A page (200),
/// since the link to it is in every page's header; sending the form would be the 403.
fn form_needs_role(session: &Session, role: Role, title: &str, what: &str) -> Option<Response> {
    (session.principal.role < role).then(|| {
        page(pages::layout(
            title,
            workflow::needs_role(session, role, what),
        ))
    })
}

async fn upload_form(SignedIn(session): SignedIn, State(state): State<AppState>) -> PageResult {
    if let Some(refused) =
        form_needs_role(&session, Role::Technician, "Upload a trace", "Uploading")
    {
        return Ok(refused);
    }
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
    form: Multipart,
) -> PageResult {
    let form = read_multipart(form, state.config.max_upload_bytes).await?;
    let (mut values, file) = (form.values, form.file);
    // A refused form (stale page, or a token whose role changed) comes back with its entries.
    if let Err(PageError(err)) = session.check(&values, Role::Technician) {
        let (tyres, rigs) = register(&state).await?;
        let issue = Issue::general(refusal(&err));
        return Ok((
            err.status(),
            pages::upload_form(&session.csrf, &tyres, &rigs, &values, &[issue]),
        )
            .into_response());
    }
    values.retain(|(k, _)| k != "csrf");
    // "As the rig": the kind follows from the rig's, so the two cannot clash.
    if value(&values, "kind").is_none() {
        values.retain(|(k, _)| k != "kind");
        let rig_id = value(&values, "rig_id").map(str::to_owned);
        if let Some(rig_id) = rig_id
            && let Ok(rig) = service::register::rig(&state, &rig_id).await
        {
            let kind = match rig.calibration {
                RigCalibration::Pendulum { .. } => "pendulum",
                RigCalibration::Drum { .. } | RigCalibration::Vehicle { .. } => "coastdown",
            };
            values.push(("kind".to_owned(), kind.to_owned()));
        }
    }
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
                body: Body::file(bytes),
                format: UploadFormat::Multipart,
                file_name: file_name.filter(|n| !n.is_empty()),
            };
            service::traces::ingest(&state, upload, issues, &session.principal, None).await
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
    form_needs_role(&session, Role::Technician, "New tyre", "Registering a tyre")
        .unwrap_or_else(|| page(pages::tyre_form(&session.csrf, &[], &[])))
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
    crate::extract::PageForm(values): crate::extract::PageForm,
) -> PageResult {
    if let Err(PageError(err)) = session.check(&values, Role::Technician) {
        let issue = Issue::general(refusal(&err));
        return Ok((
            err.status(),
            pages::tyre_form(&session.csrf, &values, &[issue]),
        )
            .into_response());
    }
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
    let result =
        service::register::register_tyre(&state, new, issues, &session.principal.name).await;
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
    form_needs_role(&session, Role::Admin, "New rig", "Registering a rig")
        .unwrap_or_else(|| page(pages::rig_form(&session.csrf, &[], &[])))
}

async fn rig_submit(
    SignedIn(session): SignedIn,
    State(state): State<AppState>,
    crate::extract::PageForm(values): crate::extract::PageForm,
) -> PageResult {
    if let Err(PageError(err)) = session.check(&values, Role::Admin) {
        let issue = Issue::general(refusal(&err));
        return Ok((
            err.status(),
            pages::rig_form(&session.csrf, &values, &[issue]),
        )
            .into_response());
    }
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
            uncertainties: None,
        }),
        "drum" => Some(RigCalibration::Drum {
            drum_radius_m: required("drum_radius_m", &mut issues),
            drum_inertia_kg_m2: required("drum_inertia_kg_m2", &mut issues),
            uncertainties: None,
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
            service::register::register_rig(&state, new, &session.principal.name).await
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

async fn trace_page(
    SignedIn(session): SignedIn,
    State(state): State<AppState>,
    trace_id: TraceId,
) -> PageResult {
    let (summary, trace) = service::traces::with_samples(&state, trace_id).await?;
    let fits = service::fits::list(
        &state,
        &crate::db::fits::FitFilter {
            trace_id: Some(trace_id.get()),
            ..Default::default()
        },
        &Page {
            after: None,
            limit: 100,
        },
    )
    .await?;
    let reason = service::traces::why_no_default_fit(&summary.meta);
    let svg = service::figures::render(move || crate::figures::trace_figure(&trace)).await;
    let figure = pages::figure(
        &svg,
        &format!("/api/v1/traces/{trace_id}/plot.svg"),
        "the trace as uploaded, in SI",
    );
    Ok(page(pages::trace_page(
        &summary,
        &fits,
        Some(&reason),
        &session,
        figure,
    )))
}

async fn fit_page(
    SignedIn(_): SignedIn,
    State(state): State<AppState>,
    fit_id: FitId,
) -> PageResult {
    let (fit, traces) = service::fits::with_traces(&state, fit_id).await?;
    let drawn = service::figures::all_of_fit(fit.clone(), traces).await;
    let figures = html! {
        @for (name, svg) in &drawn {
            (pages::figure(
                svg,
                &format!("/api/v1/fits/{}/plots/{name}.svg", fit.fit_id),
                &name.replace('-', " "),
            ))
        }
    };
    Ok(page(pages::fit_page(&fit, figures)))
}

async fn tyre_page(
    SignedIn(session): SignedIn,
    State(state): State<AppState>,
    crate::extract::ApiPath(tyre_id): crate::extract::ApiPath<String>,
    ApiQuery(params): ApiQuery<HistoryParams>,
) -> PageResult {
    let history = service::history::history(&state, &tyre_id, &params).await?;
    // The chart shows every entry (newest first up to its limit), whatever the table's filters.
    let svg = service::figures::history(&state, &tyre_id, &HistoryParams::default())
        .await
        .map_err(|err| err.to_string());
    let chart = pages::figure(
        &svg,
        &format!("/api/v1/tyres/{tyre_id}/history.svg"),
        "steady-state coefficient over time, 95 % intervals",
    );
    let traces = service::traces::list(
        &state,
        &crate::db::traces::TraceFilter {
            tyre_id: Some(tyre_id.clone()),
            ..Default::default()
        },
        &Page {
            after: None,
            limit: 200,
        },
    )
    .await?;
    Ok(page(pages::tyre_page(&history, chart, &traces, &session)))
}

async fn compare_page(
    SignedIn(_): SignedIn,
    State(state): State<AppState>,
    ApiQuery(params): ApiQuery<HistoryParams>,
) -> PageResult {
    let ids = params.tyre_ids.clone().unwrap_or_default();
    // One tyre (the tyre page's "compare with…" link) is a form to complete, not an error.
    if ids.split(',').filter(|id| !id.trim().is_empty()).count() < 2 {
        return Ok(page(pages::compare_page(&ids, None, &[])));
    }
    match service::history::compare(&state, &params).await {
        Ok(comparison) => Ok(page(pages::compare_page(&ids, Some(&comparison), &[]))),
        Err(ApiError::Validation { issues, .. }) => Ok((
            StatusCode::UNPROCESSABLE_ENTITY,
            pages::compare_page(&ids, None, &issues),
        )
            .into_response()),
        Err(other) => Err(other.into()),
    }
}

pub use crate::auth::SESSION_COOKIE;
use crate::auth::session_id;

/// A signed-in browser: who, and the CSRF value its forms must echo.
#[derive(Debug, Clone)]
pub struct Session {
    /// The token the browser signed in with.
    pub principal: Principal,
    /// The per-session value every form post carries in its `csrf` field.
    pub csrf: String,
}

/// Attaches the [`Session`] of a signed-in browser to page requests.
pub async fn attach_session(
    State(state): State<AppState>,
    mut req: axum::extract::Request,
    next: axum::middleware::Next,
) -> Response {
    if let Some(id) = session_id(req.headers()) {
        match service::tokens::session(&state, &id).await {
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

/// Only a same-origin absolute path is followed after sign-in: `/` then a character that is
/// neither `/` nor `\\` (browsers read `//host` and `/\\host` as another host), and nothing
/// but printable ASCII (a tab or newline is dropped by URL parsers, turning `/<TAB>/host` into
/// `//host`; a non-ASCII byte cannot go into a `Location` header). Anything else goes to `/`.
fn safe_next(next: Option<&str>) -> String {
    match next {
        Some(path)
            if path.starts_with('/')
                && !path[1..].starts_with(['/', '\\'])
                && !path.contains('\\')
                && path.bytes().all(|b| b.is_ascii_graphic()) =>
        {
            path.to_owned()
        }
        _ => "/".to_owned(),
    }
}

async fn signin_form(axum::extract::Query(params): axum::extract::Query<NextParam>) -> Response {
    page(pages::signin_form(&safe_next(params.next.as_deref()), None))
}

async fn signin_submit(
    State(state): State<AppState>,
    extensions: axum::http::Extensions,
    crate::extract::PageForm(values): crate::extract::PageForm,
) -> PageResult {
    let next = safe_next(value(&values, "next"));
    let token = value(&values, "token").unwrap_or_default();
    // The same back-off as the API's: sign-in is where a guesser would try.
    let address = extensions
        .get::<axum::extract::ConnectInfo<std::net::SocketAddr>>()
        .map(|info| info.0.ip());
    if let Some(wait) = address.and_then(|a| state.failed_tokens.blocked(a)) {
        return Err(crate::error::ApiError::TooManyRequests(wait).into());
    }
    let signed_in = service::tokens::sign_in(&state, token).await?;
    if let Some(a) = address {
        if signed_in.is_some() {
            state.failed_tokens.succeeded(a);
        } else {
            state.failed_tokens.failed(a);
        }
    }
    let Some(session) = signed_in else {
        return Ok((
            StatusCode::UNAUTHORIZED,
            page(pages::signin_form(
                &next,
                Some("This token is unknown or has been revoked."),
            )),
        )
            .into_response());
    };
    let id = session.id;
    let cookie = format!(
        "{SESSION_COOKIE}={id}; HttpOnly; SameSite=Strict; Path=/; Max-Age={}{}",
        SESSION_HOURS * 3600,
        if state.config.secure_cookies {
            "; Secure"
        } else {
            ""
        }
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
    crate::extract::PageForm(values): crate::extract::PageForm,
) -> PageResult {
    session.check(&values, Role::Reader)?;
    if let Some(id) = session_id(&headers) {
        service::tokens::sign_out(&state, &id).await?;
    }
    let cookie = format!("{SESSION_COOKIE}=; HttpOnly; SameSite=Strict; Path=/; Max-Age=0");
    Ok(([(header::SET_COOKIE, cookie)], Redirect::to("/signin")).into_response())
}

#[cfg(test)]
mod tests {
    use super::safe_next;

    #[test]
    fn only_same_origin_paths_are_followed_after_sign_in() {
        for good in ["/", "/tyres/T-1", "/fits/3?x=1#top", "/a%2F%2Fb"] {
            assert_eq!(safe_next(Some(good)), good);
        }
        for bad in [
            "//evil.example",
            "/\\evil.example",
            "/\tevil",
            "/\t/evil.example",
            "/\n/evil.example",
            "/x\r\nSet-Cookie: a=b",
            "/ü",
            "/a b",
            "https://evil.example",
            "evil.example",
            "",
            "/a\\b",
        ] {
            assert_eq!(safe_next(Some(bad)), "/", "{bad:?}");
        }
        assert_eq!(safe_next(None), "/");
    }
}
