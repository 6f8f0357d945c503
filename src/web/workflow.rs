//! The bench's workflow in the browser, beside the upload and registration forms: fit or
//! re-fit traces with options (one trace, or several runs of a tyre together), the fit list,
//! tyre and rig lists, rig pages with the drum's parasitic calibration, and deletion with a
//! confirmation step. Every form is shown only to a role that may send it; a refused or
//! failed submission shows the form again with what was entered and why.

use axum::Router;
use axum::extract::{DefaultBodyLimit, Query, State};
use axum::http::StatusCode;
use axum::response::{IntoResponse, Redirect, Response};
use axum::routing::get;
use maud::{Markup, html};

use super::options_form::{self, FieldKind};
use super::pages::{self, layout, number, with_se};
use super::{PageResult, Session, SignedIn, page};
use crate::auth::Role;
use crate::db::Page;
use crate::db::fits::{FitFilter, FitListItem};
use crate::db::traces::{TraceFilter, TraceSummary};
use crate::domain::fit::Model;
use crate::domain::{Rig, RigCalibration};
use crate::error::ApiError;
use crate::extract::{ApiPath, FORM_LIMIT_BYTES, PageForm};
use crate::ids::{FitId, TraceId};
use crate::issue::Issue;
use crate::service;
use crate::state::AppState;

/// The workflow's page routes.
pub fn routes() -> Router<AppState> {
    let form = || DefaultBodyLimit::max(FORM_LIMIT_BYTES);
    Router::new()
        .route("/fit", get(fit_form).post(fit_submit).layer(form()))
        .route("/fits", get(fit_list))
        .route("/tyres", get(tyre_list))
        .route("/rigs", get(rig_list))
        .route("/rigs/{rig_id}", get(rig_page))
        .route(
            "/rigs/{rig_id}/calibrate",
            axum::routing::post(calibrate_submit).layer(form()),
        )
        .route(
            "/traces/{trace_id}/delete",
            get(trace_delete_form).post(trace_delete).layer(form()),
        )
        .route(
            "/fits/{fit_id}/delete",
            get(fit_delete_form).post(fit_delete).layer(form()),
        )
}

/// Whether the signed-in token has `role`.
fn may(session: &Session, role: Role) -> bool {
    session.principal.role >= role
}

/// The note shown instead of a form to a token without the role.
pub fn needs_role(session: &Session, role: Role, what: &str) -> Markup {
    html! {
        p.warning id="needs-role" {
            (what) " needs a " (role.as_str()) " token; you are signed in as '" (session.principal.name)
            "', a " (session.principal.role.as_str()) ". "
            a href="/signout" { "Sign in with another token" } "."
        }
    }
}

fn all<T>(limit: u32) -> Page<T> {
    Page { after: None, limit }
}

/// Trace ids from a query or form: the field `trace_ids`, repeated or comma-separated, in
/// upload order (the pages list newest first; a fit reads its runs oldest first).
fn trace_ids(values: &[(String, String)]) -> (Vec<i64>, Vec<Issue>) {
    let mut ids = Vec::new();
    let mut issues = Vec::new();
    for (_, text) in values.iter().filter(|(k, _)| k == "trace_ids") {
        for part in text.split(',').map(str::trim).filter(|p| !p.is_empty()) {
            match part.parse() {
                Ok(id) => ids.push(id),
                Err(_) => issues.push(Issue::field(
                    "trace_ids",
                    format!("'{part}' is not a trace id"),
                )),
            }
        }
    }
    ids.sort_unstable();
    (ids, issues)
}

/// What the fit form needs to know of its traces.
struct FitTarget {
    traces: Vec<TraceSummary>,
    rig: Rig,
    model: Option<Model>,
}

async fn fit_target(state: &AppState, ids: &[i64]) -> Result<FitTarget, ApiError> {
    let mut traces = Vec::with_capacity(ids.len());
    for id in ids {
        traces.push(service::traces::summary(state, TraceId(*id)).await?);
    }
    let first = traces.first().ok_or_else(|| {
        ApiError::invalid(
            "No trace chosen.",
            Issue::field("trace_ids", "choose at least one trace"),
        )
    })?;
    let rig = service::register::rig(state, &first.meta.rig_id).await?;
    let model = service::fits::default_model(first.meta.kind, &rig.calibration);
    Ok(FitTarget { traces, rig, model })
}

async fn fit_form(
    SignedIn(session): SignedIn,
    State(state): State<AppState>,
    Query(values): Query<Vec<(String, String)>>,
) -> PageResult {
    let (ids, issues) = trace_ids(&values);
    if !issues.is_empty() {
        return Err(ApiError::Validation {
            detail: "The trace list is not readable.".into(),
            issues,
        }
        .into());
    }
    let target = fit_target(&state, &ids).await?;
    // A pendulum trace's own L_cp is the natural starting value of the option.
    let mut values = values;
    if let Some(l_cp) = target.traces[0].meta.contact_patch_m {
        values.push(("options.contact_patch_m".into(), l_cp.to_string()));
    }
    let submitted = false;
    Ok(page(fit_form_page(
        &session,
        &target,
        &values,
        submitted,
        &[],
        None,
    )))
}

async fn fit_submit(
    SignedIn(session): SignedIn,
    State(state): State<AppState>,
    PageForm(values): PageForm,
) -> PageResult {
    let (ids, mut issues) = trace_ids(&values);
    let target = fit_target(&state, &ids).await?;
    // A refused form keeps what was entered: the CSRF or role check answers with the form.
    if let Err(super::PageError(err)) = session.check(&values, Role::Technician) {
        return Ok((
            err.status(),
            fit_form_page(
                &session,
                &target,
                &values,
                true,
                &[],
                Some(&super::refusal(&err)),
            ),
        )
            .into_response());
    }
    let Some(model) = target.model else {
        return Ok(page(fit_form_page(
            &session,
            &target,
            &values,
            true,
            &[],
            None,
        )));
    };
    let (options, option_issues) = options_form::read(model, &values);
    issues.extend(option_issues);
    if !issues.is_empty() {
        return Ok((
            StatusCode::UNPROCESSABLE_ENTITY,
            fit_form_page(&session, &target, &values, true, &issues, None),
        )
            .into_response());
    }
    let request = service::fits::FitRequest {
        trace_ids: ids,
        model: Some(model),
        options: Some(options),
        // The form fits whole traces; a window is the API's (`window_s`).
        window_s: None,
    };
    match service::fits::create(&state, request, &session.principal.name, None).await {
        Ok(fit) => Ok(Redirect::to(&format!("/fits/{}", fit.fit_id)).into_response()),
        Err(ApiError::Validation { issues, .. } | ApiError::FitRefused(issues)) => Ok((
            StatusCode::UNPROCESSABLE_ENTITY,
            fit_form_page(&session, &target, &values, true, &issues, None),
        )
            .into_response()),
        Err(err @ ApiError::Busy(_)) => Ok((
            err.status(),
            fit_form_page(
                &session,
                &target,
                &values,
                true,
                &[],
                Some("Every fit worker is busy: send the form again in a few seconds."),
            ),
        )
            .into_response()),
        Err(other) => Err(other.into()),
    }
}

fn fit_form_page(
    session: &Session,
    target: &FitTarget,
    values: &[(String, String)],
    submitted: bool,
    issues: &[Issue],
    refusal: Option<&str>,
) -> Markup {
    let ids: Vec<String> = target
        .traces
        .iter()
        .map(|t| t.trace_id.to_string())
        .collect();
    let title = if ids.len() == 1 {
        format!("Fit trace {}", ids[0])
    } else {
        format!("Fit traces {}", ids.join(", "))
    };
    let first = &target.traces[0].meta;
    let fields = target.model.map(options_form::fields).unwrap_or_default();
    let known: Vec<String> = fields.iter().map(options_form::OptionField::name).collect();
    let general: Vec<&Issue> = issues
        .iter()
        .filter(|i| i.field.as_ref().is_none_or(|f| !known.contains(f)))
        .collect();
    layout(
        &title,
        html! {
            p {
                "Tyre " a href={ "/tyres/" (first.tyre_id) } { (first.tyre_id) }
                " on rig " a href={ "/rigs/" (target.rig.rig_id) } { (target.rig.rig_id) } ": "
                @for (i, t) in target.traces.iter().enumerate() {
                    @if i > 0 { ", " }
                    a href={ "/traces/" (t.trace_id) } { "trace " (t.trace_id) }
                }
                "."
            }
            @if let Some(text) = refusal { p.error id="form-refused" role="alert" { (text) } }
            @if !general.is_empty() {
                div.errors id="form-errors" role="alert" {
                    p { strong { "The fit was not made:" } }
                    ul { @for i in &general {
                        li { @if let Some(code) = &i.code { code { (code) } ": " } (pages::describe(i)) }
                    } }
                    p.muted { "The reason codes are explained in docs/warnings.md." }
                }
            }
            @match target.model {
                None => {
                    p.error id="no-model" {
                        "No model fits a " (first.kind.as_str()) " trace on a " (target.rig.calibration.kind().as_str()) " rig."
                    }
                }
                Some(model) => {
                    @if !may(session, Role::Technician) {
                        (needs_role(session, Role::Technician, "Fitting"))
                    } @else {
                        form.stack id="fit" method="post" action="/fit" {
                            input type="hidden" name="csrf" value=(session.csrf);
                            input type="hidden" name="trace_ids" value=(ids.join(","));
                            input type="hidden" name=(options_form::MARKER) value="1";
                            p { "Model " strong { code { (model.as_str()) } } " (it follows from the traces' kind and the rig). "
                                "Empty fields keep their default; the ones marked “estimated” are worked out from the data." }
                            @for field in &fields {
                                (option_input(field, values, submitted, issues))
                            }
                            button type="submit" { "Fit" }
                        }
                    }
                }
            }
        },
    )
}

fn option_input(
    field: &options_form::OptionField,
    values: &[(String, String)],
    submitted: bool,
    issues: &[Issue],
) -> Markup {
    let (name, id) = (field.name(), field.id());
    let shown = options_form::shown_value(field, values, submitted);
    let errors: Vec<&Issue> = issues
        .iter()
        .filter(|i| i.field.as_deref() == Some(name.as_str()))
        .collect();
    html! {
        div.option {
        @match field.kind {
            FieldKind::Bool => {
                label for=(id) {
                    input type="checkbox" id=(id) name=(name) value="true" checked[!shown.is_empty()];
                    " " code { (field.path) }
                }
            }
            FieldKind::Number { optional } | FieldKind::Integer { optional } => {
                label for=(id) { code { (field.path) } }
                input id=(id) name=(name) value=(shown) inputmode="decimal"
                    placeholder=(if optional { "estimated" } else { "" });
            }
        }
        span.muted { " " (field.description) }
        @for e in errors { p.error id={ "error-" (id) } { (e.message) } }
        }
    }
}

#[derive(Debug, serde::Deserialize)]
struct FitListQuery {
    tyre_id: Option<String>,
    rig_id: Option<String>,
    model: Option<String>,
    after: Option<i64>,
}

const LIST_PAGE: u32 = 50;

async fn fit_list(
    SignedIn(_): SignedIn,
    State(state): State<AppState>,
    crate::extract::ApiQuery(query): crate::extract::ApiQuery<FitListQuery>,
) -> PageResult {
    let blank = |v: Option<String>| v.filter(|s| !s.trim().is_empty());
    let model_text = blank(query.model);
    let model = match model_text.as_deref() {
        None => None,
        Some(text) => Some(Model::parse(text).ok_or_else(|| {
            ApiError::invalid(
                "Unknown model.",
                Issue::field("model", format!("'{text}' is not a model")),
            )
        })?),
    };
    let filter = FitFilter {
        tyre_id: blank(query.tyre_id),
        rig_id: blank(query.rig_id),
        model,
        trace_id: None,
    };
    let items = service::fits::list(
        &state,
        &filter,
        &Page {
            after: query.after,
            limit: LIST_PAGE,
        },
    )
    .await?;
    let next = (items.len() == LIST_PAGE as usize)
        .then(|| items.last().map(|f| f.fit_id))
        .flatten();
    Ok(page(fit_list_page(&filter, &items, next)))
}

fn fit_list_page(filter: &FitFilter, items: &[FitListItem], next: Option<i64>) -> Markup {
    let keep = |name: &str, v: &Option<String>| {
        v.as_ref()
            .map(|v| format!("&{name}={}", super::form_urlencoded_component(v)))
            .unwrap_or_default()
    };
    let model = filter.model.map(|m| m.as_str().to_owned());
    let query = format!(
        "{}{}{}",
        keep("tyre_id", &filter.tyre_id),
        keep("rig_id", &filter.rig_id),
        keep("model", &model)
    );
    layout(
        "Fits",
        html! {
            form id="fit-filter" method="get" action="/fits" {
                label for="tyre_id" { "tyre " } input id="tyre_id" name="tyre_id" value=(filter.tyre_id.as_deref().unwrap_or(""));
                " " label for="rig_id" { "rig " } input id="rig_id" name="rig_id" value=(filter.rig_id.as_deref().unwrap_or(""));
                " " label for="model" { "model " }
                select id="model" name="model" {
                    option value="" { "any" }
                    @for m in Model::ALL { option value=(m.as_str()) selected[filter.model == Some(m)] { (m.as_str()) } }
                }
                " " button type="submit" { "Filter" }
            }
            @if items.is_empty() { p.muted id="no-fits" { "No fits match." } } @else {
                table id="fits" {
                    tr { th { "fit" } th { "tyre" } th { "rig" } th { "model" } th { "traces" } th.num { "Cr [N/kN]" } th { "warnings" } th { "ran" } }
                    @for f in items {
                        tr {
                            td { a href={ "/fits/" (f.fit_id) } { (f.fit_id) } }
                            td { a href={ "/tyres/" (f.tyre_id) } { (f.tyre_id) } }
                            td { a href={ "/rigs/" (f.rig_id) } { (f.rig_id) } }
                            td { (f.model.as_str()) }
                            td { (f.trace_ids.iter().map(i64::to_string).collect::<Vec<_>>().join(", ")) }
                            td.num { @if let (Some(v), Some(se)) = (f.cr_steady, f.cr_steady_se) { (with_se(1000.0 * v, 1000.0 * se)) } }
                            td { (f.warning_codes.join(", ")) }
                            td { (f.created_at) " by " (f.created_by.as_deref().unwrap_or("unknown")) }
                        }
                    }
                }
            }
            @if let Some(after) = next { p { a id="older" href={ "/fits?after=" (after) (query) } { "older fits" } } }
        },
    )
}

async fn tyre_list(SignedIn(session): SignedIn, State(state): State<AppState>) -> PageResult {
    let tyres = service::register::tyres(&state, &all(500)).await?;
    Ok(page(layout(
        "Tyres",
        html! {
            @if may(&session, Role::Technician) { p { a href="/tyres/new" { "Register a tyre" } } }
            @if tyres.is_empty() { p.muted { "No tyres yet." } } @else {
                table id="tyres" {
                    tr { th { "tyre" } th { "class" } th { "designation" } th { "maker and model" } th { "registered" } }
                    @for t in &tyres {
                        tr {
                            td { a href={ "/tyres/" (t.tyre_id) } { (t.tyre_id) } }
                            td { (t.class.as_str()) } td { (t.designation.as_deref().unwrap_or("")) }
                            td { (t.manufacturer.as_deref().unwrap_or("")) " " (t.model.as_deref().unwrap_or("")) }
                            td { (t.created_at) }
                        }
                    }
                }
            }
        },
    )))
}

async fn rig_list(SignedIn(session): SignedIn, State(state): State<AppState>) -> PageResult {
    let rigs = service::register::rigs(&state, &all(500)).await?;
    Ok(page(layout(
        "Rigs",
        html! {
            @if may(&session, Role::Admin) { p { a href="/rigs/new" { "Register a rig" } } }
            @if rigs.is_empty() { p.muted { "No rigs yet." } } @else {
                table id="rigs" {
                    tr { th { "rig" } th { "name" } th { "kind" } th { "registered" } }
                    @for r in &rigs {
                        tr {
                            td { a href={ "/rigs/" (r.rig_id) } { (r.rig_id) } }
                            td { (r.name.as_deref().unwrap_or("")) } td { (r.calibration.kind().as_str()) } td { (r.created_at) }
                        }
                    }
                }
            }
        },
    )))
}

async fn rig_page(
    SignedIn(session): SignedIn,
    State(state): State<AppState>,
    ApiPath(rig_id): ApiPath<String>,
    Query(query): Query<Vec<(String, String)>>,
) -> PageResult {
    let control_tyre = query
        .iter()
        .find(|(k, v)| k == "control_tyre" && !v.trim().is_empty())
        .map(|(_, v)| v.trim().to_owned());
    rig_page_with(&session, &state, &rig_id, &[], &[], control_tyre.as_deref()).await
}

async fn rig_page_with(
    session: &Session,
    state: &AppState,
    rig_id: &str,
    values: &[(String, String)],
    issues: &[Issue],
    control_tyre: Option<&str>,
) -> PageResult {
    let rig = service::register::rig(state, rig_id).await?;
    let alignment = match service::alignment::current(state, rig_id, None).await {
        Ok(a) => Some(a),
        Err(ApiError::NotFound { .. }) => None,
        Err(other) => return Err(other.into()),
    };
    // Without a tyre asked for, the machine's designated control tyre is charted.
    let designated = match control_tyre {
        Some(_) => None,
        None => service::alignment::designated_control_tyre(state, rig_id).await?,
    };
    let control_tyre = control_tyre.or(designated.as_deref());
    let control = match control_tyre {
        Some(tyre) => match service::alignment::control_chart(state, rig_id, tyre, None).await {
            Ok(answer) => Some(Ok(answer)),
            Err(ApiError::NotFound { what, id }) => Some(Err(format!("no {what} '{id}'"))),
            Err(other) => return Err(other.into()),
        },
        None => None,
    };
    let calibration = match rig.calibration {
        RigCalibration::Drum { .. } => {
            match service::register::current_calibration(state, rig_id).await {
                Ok(c) => Some(c),
                Err(ApiError::NotFound { .. }) => None,
                Err(other) => return Err(other.into()),
            }
        }
        _ => None,
    };
    let fits = service::fits::list(
        state,
        &FitFilter {
            rig_id: Some(rig_id.to_owned()),
            ..FitFilter::default()
        },
        &all(20),
    )
    .await?;
    let traces = service::traces::list(
        state,
        &TraceFilter {
            rig_id: Some(rig_id.to_owned()),
            ..TraceFilter::default()
        },
        &all(200),
    )
    .await?;
    let chosen = trace_ids(values).0;
    let status = if issues.is_empty() {
        StatusCode::OK
    } else {
        StatusCode::UNPROCESSABLE_ENTITY
    };
    let values_json = serde_json::to_value(&rig.calibration).unwrap_or_default();
    let markup = layout(
        &format!("Rig {}", rig.rig_id),
        html! {
            p.muted { (rig.name.as_deref().unwrap_or("")) " · registered " (rig.created_at) " by " (rig.created_by.as_deref().unwrap_or("unknown")) }
            table id="rig-values" {
                @if let Some(object) = values_json.as_object() {
                    @for (name, value) in object { tr { th { (name) } td { (value.to_string().trim_matches('"')) } } }
                }
            }
            p { a href={ "/api/v1/rigs/" (rig.rig_id) } { "this rig as JSON" } " · " a href={ "/fits?rig_id=" (super::form_urlencoded_component(&rig.rig_id)) } { "all its fits" } }
            @if matches!(rig.calibration, RigCalibration::Drum { .. }) {
                h2 { "Parasitic calibration" }
                @match &calibration {
                    None => { p.muted id="no-calibration" { "None yet: fits on this rig fit their own parasitic terms when they have two loads, or report the total force." } }
                    Some(c) => {
                        table id="calibration" {
                            tr { th { "stored" } td { (c.created_at) " from traces " (c.trace_ids.iter().map(i64::to_string).collect::<Vec<_>>().join(", ")) } }
                            @for p in &c.report.parameters { tr { th { (p.name) } td { (with_se(p.value, p.std_error)) " " (p.unit) } } }
                        }
                        p { a href={ "/api/v1/rigs/" (rig.rig_id) "/parasitic-calibration" } { "calibration as JSON" } }
                    }
                }
                @if may(session, Role::Admin) {
                    form.stack id="calibrate" method="post" action={ "/rigs/" (rig.rig_id) "/calibrate" } {
                        input type="hidden" name="csrf" value=(session.csrf);
                        p { "Calibrate from skim-load runs (coast-downs at the skim load of their tyre's class):" }
                        (pages::error_list("The calibration was not stored:", issues))
                        @for t in traces.iter().filter(|t| t.meta.kind == crate::trace::TraceKind::Coastdown) {
                            label {
                                input type="checkbox" name="trace_ids" value=(t.trace_id) checked[chosen.contains(&t.trace_id)];
                                " trace " (t.trace_id) " · tyre " (t.meta.tyre_id) " · load "
                                (t.meta.load_n.map(|l| format!("{l:.0} N")).unwrap_or_else(|| "not given".into()))
                                " · " (t.uploaded_at)
                            }
                        }
                        button type="submit" { "Calibrate" }
                    }
                } @else {
                    (needs_role(session, Role::Admin, "Calibrating a rig"))
                }
            }
            h2 { "Alignment" }
            @match &alignment {
                None => { p.muted id="no-alignment" { "Not aligned now (no campaign, or it expired, or the machine changed since): fits on this machine report no aligned value. Store a campaign with POST /api/v1/rigs/" (rig.rig_id) "/alignments." } }
                Some(a) => {
                    table id="alignment" {
                        tr { th { "equation" } td { "RRC = " (format!("{:.5}", a.fit.combined_slope)) " · RRC_m " (format!("{:+.4}", a.fit.combined_intercept_n_per_kn)) " N/kN" } }
                        tr { th { "A2, B2" } td { (with_se(a.fit.a2, a.fit.a2_std_error)) ", " (with_se(a.fit.b2, a.fit.b2_std_error)) " N/kN" } }
                        tr { th { "σm" } td { (format!("{:.4}", a.fit.sigma_m_n_per_kn)) " N/kN" @if let Some(l) = a.fit.sigma_m_limit_n_per_kn { " (limit " (l) ", " (if a.fit.sigma_m_ok == Some(true) { "within" } else { "exceeded" }) ")" } } }
                        @if let Some(n) = a.fit.repetitions { tr { th { "repetitions" } td { (n) } } }
                        tr { th { "class" } td { (a.tyre_class) } }
                        tr { th { "measured" } td { (a.measured_at) } }
                        tr { th { "valid until" } td { (a.valid_until) } }
                    }
                    p { a href={ "/api/v1/rigs/" (rig.rig_id) "/alignments" } { "all campaigns as JSON" } }
                }
            }
            h2 { "Control tyre" }
            form id="control-tyre" method="get" action={ "/rigs/" (rig.rig_id) } {
                label for="control_tyre" { "Tyre" }
                input id="control_tyre" name="control_tyre" value=(control_tyre.unwrap_or(""));
                button type="submit" { "Chart" }
            }
            @match &control {
                None => {}
                Some(Err(why)) => { p.warning { (why) } }
                Some(Ok(answer)) => {
                    @match &answer.chart {
                        None => { p.muted id="not-charted" { (answer.not_charted.as_deref().unwrap_or("")) } }
                        Some(chart) => {
                            @if chart.alignment_due {
                                p.warning id="alignment-due" role="alert" { "Alignment due: the control tyre drifted (alarm at run " (chart.first_alarm.unwrap_or(0) + 1) ")." }
                            } @else {
                                p.muted id="in-control" { "In control: no drift alarm." }
                            }
                            p.muted { "centre " (format!("{:.3}", chart.mean_n_per_kn)) " N/kN, σ " (format!("{:.4}", chart.sigma_n_per_kn)) " N/kN from the first " (chart.baseline_points) " runs; 3σ limits " (format!("{:.3}–{:.3}", chart.limits_3_sigma[0], chart.limits_3_sigma[1])) " N/kN" }
                            table id="control-chart" {
                                tr { th.num { "run" } th { "fit" } th { "measured" } th.num { "Cr [N/kN]" } th.num { "EWMA" } th { "signals" } }
                                @for (point, run) in chart.points.iter().zip(&answer.runs) {
                                    tr {
                                        td.num { (point.index + 1) @if point.baseline { " (baseline)" } }
                                        td { a href={ "/fits/" (run.fit_id) } { (run.fit_id) } }
                                        td { (run.measured_at) }
                                        td.num { (format!("{:.3}", point.value)) }
                                        td.num { (format!("{:.3}", point.ewma)) }
                                        td { (point.rules.join(", ")) }
                                    }
                                }
                            }
                        }
                    }
                }
            }
            h2 { "Recent fits" }
            @if fits.is_empty() { p.muted { "No fits on this rig yet." } } @else {
                table id="rig-fits" {
                    tr { th { "fit" } th { "tyre" } th { "model" } th.num { "Cr [N/kN]" } th { "ran" } }
                    @for f in &fits {
                        tr {
                            td { a href={ "/fits/" (f.fit_id) } { (f.fit_id) } }
                            td { a href={ "/tyres/" (f.tyre_id) } { (f.tyre_id) } }
                            td { (f.model.as_str()) }
                            td.num { @if let (Some(v), Some(se)) = (f.cr_steady, f.cr_steady_se) { (with_se(1000.0 * v, 1000.0 * se)) } }
                            td { (f.created_at) }
                        }
                    }
                }
            }
        },
    );
    Ok((status, markup).into_response())
}

async fn calibrate_submit(
    SignedIn(session): SignedIn,
    State(state): State<AppState>,
    ApiPath(rig_id): ApiPath<String>,
    PageForm(values): PageForm,
) -> PageResult {
    if let Err(super::PageError(err)) = session.check(&values, Role::Admin) {
        let issue = Issue::general(super::refusal(&err));
        let page = rig_page_with(&session, &state, &rig_id, &values, &[issue], None).await?;
        let (mut parts, body) = page.into_parts();
        parts.status = err.status();
        return Ok(Response::from_parts(parts, body));
    }
    let (ids, issues) = trace_ids(&values);
    if !issues.is_empty() {
        return rig_page_with(&session, &state, &rig_id, &values, &issues, None).await;
    }
    if ids.is_empty() {
        let issue = Issue::field("trace_ids", "tick the skim runs to calibrate from");
        return rig_page_with(&session, &state, &rig_id, &values, &[issue], None).await;
    }
    match service::calibration::calibrate(&state, &rig_id, &ids, None).await {
        Ok(_) => Ok(Redirect::to(&format!("/rigs/{rig_id}")).into_response()),
        Err(ApiError::Validation { issues, .. } | ApiError::FitRefused(issues)) => {
            rig_page_with(&session, &state, &rig_id, &values, &issues, None).await
        }
        Err(other) => Err(other.into()),
    }
}

fn delete_form(session: &Session, what: &str, action: &str, back: &str, detail: Markup) -> Markup {
    layout(
        &format!("Delete {what}?"),
        html! {
            (detail)
            @if may(session, Role::Admin) {
                form id="delete" method="post" action=(action) {
                    input type="hidden" name="csrf" value=(session.csrf);
                    p { "The record is kept (soft delete) but leaves every list, history and summary. This cannot be undone from the pages." }
                    button type="submit" { "Delete " (what) }
                    " " a href=(back) { "Cancel" }
                }
            } @else {
                (needs_role(session, Role::Admin, "Deleting"))
            }
        },
    )
}

async fn trace_delete_form(
    SignedIn(session): SignedIn,
    State(state): State<AppState>,
    trace_id: TraceId,
) -> PageResult {
    let trace = service::traces::summary(&state, trace_id).await?;
    let fits = service::fits::list(
        &state,
        &FitFilter {
            trace_id: Some(trace_id.get()),
            ..FitFilter::default()
        },
        &all(100),
    )
    .await?;
    let detail = html! {
        p { "Trace " a href={ "/traces/" (trace_id) } { (trace_id) } " of tyre " (trace.meta.tyre_id) ", uploaded " (trace.uploaded_at) "." }
        @if !fits.is_empty() { p.warning { (fits.len()) " fit(s) used it; they stay readable but leave the tyre's history." } }
    };
    Ok(page(delete_form(
        &session,
        &format!("trace {trace_id}"),
        &format!("/traces/{trace_id}/delete"),
        &format!("/traces/{trace_id}"),
        detail,
    )))
}

async fn trace_delete(
    SignedIn(session): SignedIn,
    State(state): State<AppState>,
    trace_id: TraceId,
    PageForm(values): PageForm,
) -> PageResult {
    session.check(&values, Role::Admin)?;
    let trace = service::traces::summary(&state, trace_id).await?;
    service::traces::delete(&state, trace_id, &session.principal.name).await?;
    Ok(Redirect::to(&format!("/tyres/{}", trace.meta.tyre_id)).into_response())
}

async fn fit_delete_form(
    SignedIn(session): SignedIn,
    State(state): State<AppState>,
    fit_id: FitId,
) -> PageResult {
    let fit = service::fits::get(&state, fit_id).await?;
    let detail = html! {
        p { "Fit " a href={ "/fits/" (fit_id) } { (fit_id) } " (" (fit.model.as_str()) ") of tyre " (fit.tyre_id) ", run " (fit.created_at) "." }
        @if let Some(p) = fit.report.parameters.first() { p { (p.name) " = " (number(p.value)) } }
    };
    Ok(page(delete_form(
        &session,
        &format!("fit {fit_id}"),
        &format!("/fits/{fit_id}/delete"),
        &format!("/fits/{fit_id}"),
        detail,
    )))
}

async fn fit_delete(
    SignedIn(session): SignedIn,
    State(state): State<AppState>,
    fit_id: FitId,
    PageForm(values): PageForm,
) -> PageResult {
    session.check(&values, Role::Admin)?;
    let fit = service::fits::get(&state, fit_id).await?;
    service::fits::delete(&state, fit_id, &session.principal.name).await?;
    Ok(Redirect::to(&format!("/tyres/{}", fit.tyre_id)).into_response())
}
