//! The re-analysis pages: the form that queues one (admin), and a re-analysis's progress and
//! report of old against new, refreshed while it runs.

use axum::Router;
use axum::extract::{DefaultBodyLimit, State};
use axum::http::StatusCode;
use axum::response::{IntoResponse, Redirect};
use axum::routing::get;
use maud::{Markup, PreEscaped, html};

use super::pages::{self, layout};
use super::workflow::needs_role;
use super::{PageResult, Session, SignedIn, page};
use crate::auth::Role;
use crate::domain::fit::Model;
use crate::error::ApiError;
use crate::extract::{FORM_LIMIT_BYTES, PageForm};
use crate::ids::JobId;
use crate::issue::Issue;
use crate::service::reanalysis::{self as service, NewReanalysis, Reanalysis, ReanalysisParams};
use crate::state::AppState;

/// The routes of this module.
pub fn routes() -> Router<AppState> {
    Router::new()
        .route(
            "/reanalyses",
            get(form)
                .post(submit)
                .layer(DefaultBodyLimit::max(FORM_LIMIT_BYTES)),
        )
        .route("/reanalyses/{job_id}", get(report))
}

const TEXTS: &[(&str, &str)] = &[
    ("tyre_id", "Tyre (empty: every tyre)"),
    ("rig_id", "Rig (empty: every rig)"),
    ("from", "Measured from (2026-01-01)"),
    ("to", "Measured to (2026-12-31)"),
];

fn given<'a>(values: &'a [(String, String)], name: &str) -> Option<&'a str> {
    values
        .iter()
        .find(|(k, _)| k == name)
        .map(|(_, v)| v.trim())
        .filter(|v| !v.is_empty())
}

fn form_page(session: &Session, values: &[(String, String)], issues: &[Issue]) -> Markup {
    let known = ["tyre_id", "rig_id", "from", "to", "model", "all"];
    let chosen = given(values, "model").unwrap_or("");
    layout(
        "Re-analyse stored runs",
        html! {
            p { "Fits the runs of the selection again with this server's estimators ("
                (service::CURRENT_VERSIONS.join(", "))
                ") and stores the results as new fits beside the old ones, which are never changed. Each run is taken by its newest fit, with the options, windows and rig calibration that fit used; by default only runs fitted by another version are taken." }
            @if session.principal.role < Role::Admin {
                (needs_role(session, Role::Admin, "Re-analysing"))
            } @else {
                (pages::general_errors_under("Nothing was queued. Please fix:", issues, &known))
                form.stack id="reanalyse" method="post" action="/reanalyses" {
                    input type="hidden" name="csrf" value=(session.csrf);
                    @for (name, label) in TEXTS {
                        label for=(name) { (label) }
                        input id=(name) name=(name) value=(given(values, name).unwrap_or(""));
                        @for i in issues.iter().filter(|i| i.field.as_deref() == Some(*name)) {
                            p.error id={ "error-" (name) } { (i.message) }
                        }
                    }
                    label for="model" { "Model" }
                    select id="model" name="model" {
                        option value="" selected[chosen.is_empty()] { "every model" }
                        @for m in [Model::Pendulum, Model::DrumCoastdown, Model::VehicleCoastdown] {
                            option value=(m.as_str()) selected[m.as_str() == chosen] { (m.as_str()) }
                        }
                    }
                    label { input type="checkbox" name="all" value="true" checked[given(values, "all").is_some()]; " Every stored run (when nothing above narrows it)" }
                    @for i in issues.iter().filter(|i| i.field.as_deref() == Some("all")) {
                        p.error id="error-all" { (i.message) }
                    }
                    label { input type="checkbox" name="include_current" value="true" checked[given(values, "include_current").is_some()]; " Also runs already fitted by this version" }
                    button type="submit" { "Queue the re-analysis" }
                }
            }
        },
    )
}

async fn form(SignedIn(session): SignedIn) -> PageResult {
    Ok(page(form_page(&session, &[], &[])))
}

async fn submit(
    SignedIn(session): SignedIn,
    State(state): State<AppState>,
    PageForm(values): PageForm,
) -> PageResult {
    let refuse = |status: StatusCode, issues: &[Issue]| {
        Ok((status, form_page(&session, &values, issues)).into_response())
    };
    if let Err(super::PageError(err)) = session.check(&values, Role::Admin) {
        return refuse(err.status(), &[Issue::general(super::refusal(&err))]);
    }
    let text = |name| given(&values, name).map(str::to_owned);
    let model = match given(&values, "model") {
        None => None,
        Some(name) => match Model::parse(name) {
            Some(model) => Some(model),
            None => {
                return refuse(
                    StatusCode::UNPROCESSABLE_ENTITY,
                    &[Issue::field("model", format!("'{name}' is not a model"))],
                );
            }
        },
    };
    let request = NewReanalysis {
        tyre_id: text("tyre_id"),
        rig_id: text("rig_id"),
        model,
        from: text("from"),
        to: text("to"),
        all: given(&values, "all").is_some(),
        include_current: given(&values, "include_current").is_some(),
    };
    match service::enqueue(&state, request, &session.principal.name, None).await {
        Ok(job) => Ok(Redirect::to(&format!("/reanalyses/{}", job.job_id)).into_response()),
        Err(ApiError::Validation { issues, .. }) => {
            refuse(StatusCode::UNPROCESSABLE_ENTITY, &issues)
        }
        Err(other) => Err(other.into()),
    }
}

/// A number to `digits` significant places, or a dash.
fn num(value: Option<f64>, digits: usize) -> String {
    value.map_or_else(|| "–".to_owned(), |v| format!("{v:.digits$}"))
}

fn report_page(r: &Reanalysis) -> Markup {
    let t = &r.totals;
    let running = service::running(&r.job);
    layout(
        &format!("Re-analysis {}", r.job.job_id),
        html! {
            @if running {
                // The page follows the job while it runs.
                (PreEscaped(r#"<meta http-equiv="refresh" content="3">"#))
            }
            p id="progress" {
                strong { (format!("{:?}", r.job.state).to_lowercase()) } ": "
                (r.job.done) " of " (r.job.total) " fits"
                @if let Some(eta) = r.eta_s { ", about " (format!("{eta:.0}")) " s to go" }
            }
            progress max=(r.job.total.max(1)) value=(r.job.done) {}
            h2 { "In total" }
            table id="totals" {
                tr { th { "Re-fitted" } td { (t.refitted) } }
                tr { th { "Refused (each says why)" } td { (t.refused) } }
                @for v in &t.versions { tr { th { (v.from) " → " (v.to) } td { (v.fits) } } }
                tr { th { "Steady coefficients compared" } td { (t.steady.compared) } }
                tr { th { "Mean difference (new − old)" } td { (num(t.steady.mean_difference, 6)) } }
                tr { th { "Mean |difference| in old SE" } td { (num(t.steady.mean_abs_difference_in_se, 2)) } }
                tr { th { "Largest |difference| in old SE" } td { (num(t.steady.max_abs_difference_in_se, 2))
                    @if let Some(id) = t.steady.max_at_fit_id { " (" a href={ "/fits/" (id) } { "fit " (id) } ")" } } }
                tr { th { "Moved by more than 1 / 2 / 3 SE" } td { (t.steady.beyond_1_se) " / " (t.steady.beyond_2_se) " / " (t.steady.beyond_3_se) } }
                tr { th { "Steady coefficient lost / gained" } td { (t.steady_lost) " / " (t.steady_gained) } }
                tr { th { "Warnings that appeared" } td { @for (code, n) in &t.warnings_appeared { code { (code) } " " (n) " " } } }
                tr { th { "Warnings that vanished" } td { @for (code, n) in &t.warnings_vanished { code { (code) } " " (n) " " } } }
            }
            h2 { "Fits that changed" }
            p { "Moved by more than one old standard error, refused, or with other warnings; "
                a href={ "/api/v1/reanalyses/" (r.job.job_id) } { "every fit as JSON" } "." }
            table id="items" {
                thead { tr { th { "Old fit" } th { "New fit" } th { "Tyre" } th { "Coefficient" } th { "Old" } th { "New" } th { "Δ / old SE" } th { "Warnings" } } }
                tbody {
                    @for item in &r.items {
                        tr {
                            td { a href={ "/fits/" (item.source_fit_id) } { (item.source_fit_id) } }
                            td { @if let Some(id) = item.fit_id { a href={ "/fits/" (id) } { (id) } } @else { "refused" } }
                            td { (item.tyre_id.as_deref().unwrap_or("")) }
                            @if let Some(s) = &item.steady {
                                td { (s.name) } td { (format!("{:.6}", s.old)) } td { (num(s.new, 6)) } td { (num(s.difference_in_se, 2)) }
                            } @else { td {} td {} td {} td {} }
                            td {
                                @for c in &item.warnings_appeared { "+" code { (c) } " " }
                                @for c in &item.warnings_vanished { "−" code { (c) } " " }
                                @if let Some(problem) = &item.problem { (problem.get("detail").and_then(|d| d.as_str()).unwrap_or("refused")) }
                            }
                        }
                    }
                }
            }
            @if r.next_offset.is_some() { p { "More in the JSON report." } }
        },
    )
}

async fn report(
    SignedIn(_): SignedIn,
    State(state): State<AppState>,
    job_id: JobId,
    crate::extract::ApiQuery(mut params): crate::extract::ApiQuery<ReanalysisParams>,
) -> PageResult {
    params.only = Some("changed".into());
    params.limit = Some(params.limit.unwrap_or(200).min(500));
    let reanalysis = service::get(&state, job_id.get(), &params).await?;
    Ok(page(report_page(&reanalysis)))
}
