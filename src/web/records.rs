//! The rest of the README's walkthrough in the browser: a result measured elsewhere posted to
//! a tyre's history (technician), and the tokens page (admin: list, create, revoke).

use axum::Router;
use axum::extract::{DefaultBodyLimit, State};
use axum::http::StatusCode;
use axum::response::{IntoResponse, Redirect};
use axum::routing::{get, post};
use maud::{Markup, html};
use serde_json::{Map, Value};

use super::pages::{self, layout};
use super::workflow::needs_role;
use super::{PageResult, Session, SignedIn, page};
use crate::auth::Role;
use crate::domain::ResultMethod;
use crate::error::ApiError;
use crate::extract::{ApiPath, FORM_LIMIT_BYTES, PageForm};
use crate::ids::TokenId;
use crate::issue::Issue;
use crate::service;
use crate::state::AppState;

/// The routes of this module.
pub fn routes() -> Router<AppState> {
    let form = || DefaultBodyLimit::max(FORM_LIMIT_BYTES);
    Router::new()
        .route(
            "/tyres/{tyre_id}/results/new",
            get(result_form).post(result_submit).layer(form()),
        )
        .route("/tokens", get(tokens_page).post(token_create).layer(form()))
        .route(
            "/tokens/{token_id}/revoke",
            post(token_revoke).layer(form()),
        )
}

/// The numeric fields of an external result, with their labels.
const RESULT_NUMBERS: &[(&str, &str)] = &[
    ("cr", "Coefficient Cr (dimensionless, e.g. 0.00531)"),
    ("cr_std_error", "Its standard error"),
    ("load_n", "Load [N]"),
    ("pressure_kpa", "Pressure [kPa]"),
    ("ambient_c", "Ambient [°C]"),
    ("speed_kmh", "Speed [km/h]"),
    ("trace_id", "Trace id it was measured on (optional)"),
];

/// The text fields of an external result.
const RESULT_TEXTS: &[(&str, &str)] = &[
    ("source_system", "Where it was measured (machine, software)"),
    (
        "measured_at",
        "Measured at (2026-12-01 or 2026-12-01T10:30Z; now if empty)",
    ),
    ("notes", "Notes"),
];

const METHODS: [ResultMethod; 4] = [
    ResultMethod::DrumCoastdown,
    ResultMethod::Pendulum,
    ResultMethod::VehicleCoastdown,
    ResultMethod::Other,
];

fn given<'a>(values: &'a [(String, String)], name: &str) -> Option<&'a str> {
    values
        .iter()
        .find(|(k, _)| k == name)
        .map(|(_, v)| v.trim())
        .filter(|v| !v.is_empty())
}

fn result_form_page(
    session: &Session,
    tyre_id: &str,
    values: &[(String, String)],
    issues: &[Issue],
) -> Markup {
    let known: Vec<&str> = RESULT_NUMBERS
        .iter()
        .chain(RESULT_TEXTS)
        .map(|(n, _)| *n)
        .chain(["method"])
        .collect();
    let chosen = given(values, "method").unwrap_or("drum_coastdown");
    layout(
        &format!("Post a result for tyre {tyre_id}"),
        html! {
            p { "A result measured elsewhere joins the tyre's history and comparisons, marked external and never pooled with rrlab's own fits." }
            @if session.principal.role < Role::Technician {
                (needs_role(session, Role::Technician, "Posting a result"))
            } @else {
                (pages::general_errors(issues, &known))
                form.stack id="new-result" method="post" action={ "/tyres/" (tyre_id) "/results/new" } {
                    input type="hidden" name="csrf" value=(session.csrf);
                    label for="method" { "Method" }
                    select id="method" name="method" {
                        @for m in METHODS { option value=(m.as_str()) selected[m.as_str() == chosen] { (m.as_str()) } }
                    }
                    @for (name, label) in RESULT_NUMBERS.iter().chain(RESULT_TEXTS) {
                        label for=(name) { (label) }
                        input id=(name) name=(name) value=(given(values, name).unwrap_or(""));
                        @for i in issues.iter().filter(|i| i.field.as_deref() == Some(*name)) {
                            p.error id={ "error-" (name) } { (i.message) }
                        }
                    }
                    button type="submit" { "Post the result" }
                }
            }
        },
    )
}

async fn result_form(
    SignedIn(session): SignedIn,
    State(state): State<AppState>,
    ApiPath(tyre_id): ApiPath<String>,
) -> PageResult {
    let tyre = service::register::tyre(&state, &tyre_id).await?;
    Ok(page(result_form_page(&session, &tyre.tyre_id, &[], &[])))
}

async fn result_submit(
    SignedIn(session): SignedIn,
    State(state): State<AppState>,
    ApiPath(tyre_id): ApiPath<String>,
    PageForm(values): PageForm,
) -> PageResult {
    let refuse = |status: StatusCode, issues: &[Issue]| {
        Ok((
            status,
            result_form_page(&session, &tyre_id, &values, issues),
        )
            .into_response())
    };
    if let Err(super::PageError(err)) = session.check(&values, Role::Technician) {
        return refuse(err.status(), &[Issue::general(super::refusal(&err))]);
    }
    // The form's text becomes the API's JSON body, so both are read by the same checks.
    let mut body = Map::new();
    let mut issues = Vec::new();
    body.insert("tyre_id".into(), Value::from(tyre_id.clone()));
    body.insert(
        "method".into(),
        Value::from(given(&values, "method").unwrap_or_default()),
    );
    for (name, _) in RESULT_NUMBERS {
        if let Some(text) = given(&values, name) {
            match text.parse::<f64>() {
                Ok(v) if *name == "trace_id" && v.fract() == 0.0 => {
                    body.insert((*name).into(), Value::from(v as i64));
                }
                Ok(v) if *name != "trace_id" && v.is_finite() => {
                    body.insert((*name).into(), Value::from(v));
                }
                _ => issues.push(Issue::field(*name, format!("'{text}' is not a number"))),
            }
        }
    }
    for (name, _) in RESULT_TEXTS {
        if let Some(text) = given(&values, name) {
            body.insert((*name).into(), Value::from(text));
        }
    }
    if !issues.is_empty() {
        return refuse(StatusCode::UNPROCESSABLE_ENTITY, &issues);
    }
    let new = match serde_json::from_value(Value::Object(body)) {
        Ok(new) => new,
        Err(err) => {
            return refuse(
                StatusCode::UNPROCESSABLE_ENTITY,
                &[Issue::general(err.to_string())],
            );
        }
    };
    match service::history::post_result(&state, new).await {
        Ok((tyre_id, _)) => Ok(Redirect::to(&format!("/tyres/{tyre_id}")).into_response()),
        Err(ApiError::Validation { issues, .. }) => {
            refuse(StatusCode::UNPROCESSABLE_ENTITY, &issues)
        }
        Err(other) => Err(other.into()),
    }
}

fn tokens_markup(
    session: &Session,
    tokens: &[crate::db::tokens::TokenInfo],
    created: Option<(&str, &str)>,
    issues: &[Issue],
) -> Markup {
    layout(
        "Tokens",
        html! {
            @if session.principal.role < Role::Admin {
                (needs_role(session, Role::Admin, "Managing tokens"))
            } @else {
                @if let Some((name, token)) = created {
                    div.warning id="new-token" {
                        p { "Token '" (name) "' created. Copy it now: it is shown only this once." }
                        p { code { (token) } }
                    }
                }
                @for i in issues { p.error { (pages::describe(i)) } }
                form.stack id="new-token-form" method="post" action="/tokens" {
                    input type="hidden" name="csrf" value=(session.csrf);
                    label for="name" { "Name (whose it is, e.g. DAQ bench 3)" }
                    input id="name" name="name";
                    label for="role" { "Role" }
                    select id="role" name="role" {
                        @for r in ["reader", "technician", "admin"] { option value=(r) { (r) } }
                    }
                    button type="submit" { "Create a token" }
                }
                table id="tokens" {
                    tr { th { "id" } th { "name" } th { "role" } th { "created" } th { "last used" } th { "state" } }
                    @for t in tokens {
                        tr {
                            td { (t.token_id) } td { (t.name) } td { (t.role.as_str()) }
                            td { (t.created_at) " by " (t.created_by) }
                            td { (t.last_used_at.map(|at| at.to_string()).unwrap_or_else(|| "never".into())) }
                            td {
                                @match t.revoked_at {
                                    Some(at) => { "revoked " (at) }
                                    None => {
                                        form method="post" action={ "/tokens/" (t.token_id) "/revoke" } {
                                            input type="hidden" name="csrf" value=(session.csrf);
                                            button type="submit" { "Revoke" }
                                        }
                                    }
                                }
                            }
                        }
                    }
                }
            }
        },
    )
}

async fn tokens_page(SignedIn(session): SignedIn, State(state): State<AppState>) -> PageResult {
    let tokens = if session.principal.role >= Role::Admin {
        service::tokens::list(&state).await?
    } else {
        Vec::new()
    };
    Ok(page(tokens_markup(&session, &tokens, None, &[])))
}

async fn token_create(
    SignedIn(session): SignedIn,
    State(state): State<AppState>,
    PageForm(values): PageForm,
) -> PageResult {
    session.check(&values, Role::Admin)?;
    let name = given(&values, "name").unwrap_or_default().to_owned();
    let role: Option<Role> =
        serde_json::from_value(Value::from(given(&values, "role").unwrap_or_default())).ok();
    let outcome = match role {
        Some(role) => service::tokens::create(&state, name, role, &session.principal).await,
        None => Err(ApiError::invalid(
            "Unknown role.",
            Issue::field("role", "choose reader, technician or admin"),
        )),
    };
    let tokens = service::tokens::list(&state).await?;
    match outcome {
        Ok((token, info)) => Ok(page(tokens_markup(
            &session,
            &tokens,
            Some((&info.name, &token)),
            &[],
        ))),
        Err(ApiError::Validation { issues, .. }) => Ok((
            StatusCode::UNPROCESSABLE_ENTITY,
            tokens_markup(&session, &tokens, None, &issues),
        )
            .into_response()),
        Err(other) => Err(other.into()),
    }
}

async fn token_revoke(
    SignedIn(session): SignedIn,
    State(state): State<AppState>,
    token_id: TokenId,
    PageForm(values): PageForm,
) -> PageResult {
    session.check(&values, Role::Admin)?;
    service::tokens::revoke(&state, token_id).await?;
    Ok(Redirect::to("/tokens").into_response())
}
