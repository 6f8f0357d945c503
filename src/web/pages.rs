//! HTML pages, server-rendered with maud: no JavaScript, plain forms with labels, errors shown
//! next to the field they are about (or with the file's line and column).

use maud::{DOCTYPE, Markup, PreEscaped, html};

use crate::db::fits::Fit;
use crate::db::history::{EntrySource, HistoryEntry};
use crate::db::traces::TraceSummary;
use crate::domain::fit::StandardsSummary;
use crate::domain::{Rig, Tyre};
use crate::estimate::report::{ModelDetails, Parameter, Warning};
use crate::estimate::standards::LabelClass;
use crate::estimate::units::Cr;
use crate::issue::Issue;
use crate::service::history::{Comparison, History, MethodSummary};

const STYLE: &str = "
body{font-family:system-ui,sans-serif;margin:0;color:#1b1b1b;background:#fafafa}
header{background:#123;color:#fff;padding:.6rem 1.2rem;display:flex;gap:1.2rem;align-items:baseline;flex-wrap:wrap}
header a{color:#fff;text-decoration:none}header .brand{font-weight:700;font-size:1.2rem}
main{max-width:1100px;margin:0 auto;padding:1rem 1.2rem}
table{border-collapse:collapse;margin:.5rem 0 1rem;display:block;max-width:100%;overflow-x:auto}td,th{border-bottom:1px solid #ddd;padding:.25rem .6rem;text-align:left;font-variant-numeric:tabular-nums}
th{background:#eef}form.stack label{display:block;margin-top:.6rem;font-weight:600}
form.stack input,form.stack select,form.stack textarea{padding:.3rem;min-width:18rem}
.error{color:#a00;font-weight:600;margin:.2rem 0}.errors{border:2px solid #a00;background:#fee;padding:.5rem 1rem}
.warning{background:#fff4d6;border-left:4px solid #e6a100;padding:.4rem .8rem;margin:.4rem 0}
.figure{background:#fff;border:1px solid #ddd;margin:.5rem 0;max-width:760px}
.figure svg{width:100%;height:auto}.muted{color:#666}.num{text-align:right}
button{padding:.4rem 1rem;margin-top:.8rem;font-size:1rem}
form.stack input[type=checkbox]{min-width:0}form.stack label:has(input[type=checkbox]){font-weight:400}
.option{margin-top:.7rem}.option label{margin-top:0}.option .muted{display:block;max-width:48rem}
";

/// The frame of every page.
pub fn layout(title: &str, body: Markup) -> Markup {
    html! {
        (DOCTYPE)
        html lang="en" {
            head {
                meta charset="utf-8";
                meta name="viewport" content="width=device-width, initial-scale=1";
                title { (title) " · rrlab" }
                style { (PreEscaped(STYLE)) }
            }
            body {
                header {
                    a.brand href="/" { "rrlab" }
                    a href="/upload" { "Upload a trace" }
                    a href="/fits" { "Fits" }
                    a href="/tyres" { "Tyres" }
                    a href="/rigs" { "Rigs" }
                    a href="/compare" { "Compare tyres" }
                    a href="/reanalyses" { "Re-analyse" }
                    a href="/tokens" { "Tokens" }
                    a href="/api/v1/openapi.json" { "API" }
                    a href="/signout" { "Sign out" }
                }
                main { h1 { (title) } (body) }
            }
        }
    }
}

/// An error page.
pub fn error_page(status: u16, title: &str, detail: &str, issues: &[Issue]) -> Markup {
    layout(
        title,
        html! {
            p.error { (status) ": " (detail) }
            @if !issues.is_empty() { ul { @for issue in issues { li { (describe(issue)) } } } }
            p { a href="/" { "Back to the start page" } }
        },
    )
}

/// An issue in words, with its place.
pub fn describe(issue: &Issue) -> String {
    match (issue.line, issue.column, &issue.field) {
        (Some(line), Some(column), _) if !issue.message.starts_with("line") => {
            format!("line {line}, column {column}: {}", issue.message)
        }
        (Some(line), None, _) if !issue.message.starts_with("line") => {
            format!("line {line}: {}", issue.message)
        }
        _ => issue.message.clone(),
    }
}

/// A number with five significant digits, in scientific notation when very large or small.
pub fn number(value: f64) -> String {
    if value == 0.0 || !value.is_finite() {
        return format!("{value}");
    }
    let magnitude = value.abs().log10().floor();
    if !(-5.0..6.0).contains(&magnitude) {
        format!("{value:.4e}")
    } else {
        let decimals = (4.0 - magnitude).max(0.0) as usize;
        format!("{value:.decimals$}")
    }
}

/// A value and its standard error, both to the SE's second significant digit
/// (`5.3052 ± 0.0021`): the digits shown are the digits the data support.
pub fn with_se(value: f64, se: f64) -> String {
    if !(se.is_finite() && se > 0.0 && value.is_finite()) {
        return format!("{} ± {}", number(value), number(se));
    }
    let decimals = (1.0 - se.log10().floor()).max(0.0);
    if decimals > 12.0 || value.abs() >= 1e6 {
        return format!("{value:.3e} ± {se:.2e}");
    }
    let decimals = decimals as usize;
    format!("{value:.decimals$} ± {se:.decimals$}")
}

fn parameters_table(parameters: &[Parameter]) -> Markup {
    html! {
        table id="parameters" {
            thead { tr { th { "parameter" } th.num { "value" } th.num { "std. error" } th.num { "95 % interval" } th { "unit" } } }
            tbody {
                @for p in parameters {
                    tr data-parameter=(p.name) {
                        td { (p.name) }
                        td.num.value { (number(p.value)) }
                        td.num { (number(p.std_error)) }
                        td.num { "[" (number(p.ci95[0])) ", " (number(p.ci95[1])) "]" }
                        td { (p.unit) }
                    }
                }
            }
        }
    }
}

fn warnings(list: &[Warning]) -> Markup {
    html! {
        @if list.is_empty() { p.muted { "No warnings." } }
        @for w in list { div.warning { strong { (w.code.as_str().replace('_', " ")) } ": " (w.message) } }
    }
}

fn standards_block(s: &StandardsSummary) -> Markup {
    html! {
        h2 { "Against the standards" }
        table {
            tr { th { "coefficient" } td { (s.parameter) " measured on " (s.surface) } }
            tr { th { "as measured" } td id="cr-n-per-kn" { (with_se(s.cr_n_per_kn, s.cr_n_per_kn_std_error)) " N/kN" } }
            @if let Some(v) = s.drum_2m_n_per_kn { tr { th { "on a 2.0 m drum" } td { (format!("{v:.3}")) " N/kN" } } }
            @if let Some(v) = s.corrected_25c_n_per_kn { tr { th { "corrected to 25 °C" } td { (format!("{v:.3}")) " N/kN" } } }
            tr { th { "reported" } td { strong { (format!("{:.1}", s.reported_n_per_kn)) " N/kN" } } }
            tr { th { "EU label class" } td { @if s.label_class_indicative == LabelClass::NotApplicable { "none applies" } @else { (format!("{:?}", s.label_class_indicative)) " (indicative, not a certification)" } } }
        }
        @for note in &s.notes { p.muted { (note) } }
    }
}

/// One figure inline (so it is part of the page) with a link to its own URL.
pub fn figure(svg: &Result<String, String>, url: &str, caption: &str) -> Markup {
    html! {
        figure.figure {
            @match svg {
                Ok(svg) => (PreEscaped(svg)),
                Err(err) => p.error { "This figure could not be drawn: " (err) },
            }
            figcaption { (caption) " · " a href=(url) { "SVG" } }
        }
    }
}

/// The start page.
pub fn home(traces: &[TraceSummary], tyres: &[Tyre]) -> Markup {
    layout(
        "Rolling-resistance lab",
        html! {
            p { "Upload a pendulum or coast-down trace and get the rolling-resistance coefficients with their uncertainty. "
                a href="/upload" { "Upload a trace" } ", or start by registering a " a href="/tyres/new" { "tyre" } " and a " a href="/rigs/new" { "rig" } "." }
            h2 { "Recent traces" }
            @if traces.is_empty() { p.muted { "No traces yet." } } @else {
                table {
                    tr { th { "trace" } th { "kind" } th { "tyre" } th { "rig" } th.num { "samples" } th { "uploaded" } }
                    @for t in traces {
                        tr {
                            td { a href={ "/traces/" (t.trace_id) } { "#" (t.trace_id) } }
                            td { (t.meta.kind.as_str()) }
                            td { a href={ "/tyres/" (t.meta.tyre_id) } { (t.meta.tyre_id) } }
                            td { (t.meta.rig_id) }
                            td.num { (t.sample_count) }
                            td { (t.uploaded_at) }
                        }
                    }
                }
            }
            h2 { "Tyres" }
            @if tyres.is_empty() { p.muted { "No tyres yet." } } @else {
                ul { @for t in tyres { li { a href={ "/tyres/" (t.tyre_id) } { (t.tyre_id) } " " span.muted { (t.class.as_str()) " " (t.designation.as_deref().unwrap_or("")) } } } }
            }
        },
    )
}

fn field_errors(issues: &[Issue], field: &str) -> Markup {
    html! { @for i in issues.iter().filter(|i| i.field.as_deref() == Some(field)) { p.error id={ "error-" (field) } { (i.message) } } }
}

/// A labelled text input that keeps its value and shows its errors.
fn input(
    name: &str,
    label: &str,
    values: &[(String, String)],
    issues: &[Issue],
    hint: &str,
) -> Markup {
    let value = values
        .iter()
        .find(|(k, _)| k == name)
        .map(|(_, v)| v.as_str())
        .unwrap_or("");
    html! {
        label for=(name) { (label) }
        input id=(name) name=(name) value=(value);
        @if !hint.is_empty() { span.muted { " " (hint) } }
        (field_errors(issues, name))
    }
}

fn select(
    name: &str,
    label: &str,
    options: &[(String, String)],
    values: &[(String, String)],
    issues: &[Issue],
) -> Markup {
    let chosen = values
        .iter()
        .find(|(k, _)| k == name)
        .map(|(_, v)| v.as_str())
        .unwrap_or("");
    html! {
        label for=(name) { (label) }
        select id=(name) name=(name) {
            @for (value, text) in options { option value=(value) selected[value == chosen] { (text) } }
        }
        (field_errors(issues, name))
    }
}

/// The problems of a form that none of its `known_fields` shows beside itself, under the
/// heading that a record was not stored.
pub fn general_errors(issues: &[Issue], known_fields: &[&str]) -> Markup {
    general_errors_under("Nothing was stored. Please fix:", issues, known_fields)
}

/// [`general_errors`] under `heading`.
pub fn general_errors_under(heading: &str, issues: &[Issue], known_fields: &[&str]) -> Markup {
    let general: Vec<&Issue> = issues
        .iter()
        .filter(|i| {
            i.field
                .as_deref()
                .is_none_or(|f| !known_fields.contains(&f))
        })
        .collect();
    error_list(heading, general)
}

/// The problems of a form that no field of it shows, under `heading` (nothing when there are
/// none); each with its reason code where it has one (docs/warnings.md).
pub fn error_list<'a>(heading: &str, issues: impl IntoIterator<Item = &'a Issue>) -> Markup {
    let issues: Vec<&Issue> = issues.into_iter().collect();
    html! {
        @if !issues.is_empty() {
            div.errors id="form-errors" role="alert" {
                p { strong { (heading) } }
                ul { @for i in issues {
                    li { @if let Some(code) = &i.code { code { (code) } ": " } (describe(i)) }
                } }
            }
        }
    }
}

/// The upload form.
pub fn upload_form(
    csrf: &str,
    tyres: &[Tyre],
    rigs: &[Rig],
    values: &[(String, String)],
    issues: &[Issue],
) -> Markup {
    let tyre_options: Vec<(String, String)> = tyres
        .iter()
        .map(|t| {
            (
                t.tyre_id.clone(),
                format!("{} ({})", t.tyre_id, t.class.as_str()),
            )
        })
        .collect();
    let rig_options: Vec<(String, String)> = rigs
        .iter()
        .map(|r| {
            (
                r.rig_id.clone(),
                format!("{} ({})", r.rig_id, r.calibration.kind().as_str()),
            )
        })
        .collect();
    let kinds = [
        (
            String::new(),
            "as the rig: pendulum on a pendulum, coast-down on a drum or vehicle".to_owned(),
        ),
        ("pendulum".to_owned(), "pendulum (time vs angle)".to_owned()),
        (
            "coastdown".to_owned(),
            "coast-down (time vs speed)".to_owned(),
        ),
    ];
    layout(
        "Upload a trace",
        html! {
            @if tyres.is_empty() || rigs.is_empty() {
                p.warning { "Register a " a href="/tyres/new" { "tyre" } " and a " a href="/rigs/new" { "rig" } " first." }
            }
            (general_errors(issues, crate::trace::meta::FIELDS))
            form.stack id="upload" method="post" action="/upload" enctype="multipart/form-data" {
                input type="hidden" name="csrf" value=(csrf);
                label for="file" { "Trace file: CSV with a header naming units (e.g. t_s,angle_rad), or the DAQ's MDF4, TDMS or VBO file as written" }
                input id="file" type="file" name="file" accept=".csv,.txt,.mf4,.mdf,.tdms,.vbo,text/csv,application/octet-stream" required;
                @if !issues.is_empty() { span.muted { " choose the file again after fixing the problems" } }
                (select("kind", "Kind", &kinds, values, issues))
                (select("tyre_id", "Tyre", &tyre_options, values, issues))
                (select("rig_id", "Rig", &rig_options, values, issues))
                (input("contact_patch_m", "Contact-patch length [m]", values, issues, "pendulum: needed to separate Cr1 and Cr2"))
                (input("load_n", "Load [N]", values, issues, "coast-down"))
                (input("pressure_kpa", "Inflation pressure [kPa]", values, issues, ""))
                (input("ambient_c", "Ambient temperature [°C]", values, issues, ""))
                (input("tyre_inertia_kg_m2", "Tyre inertia [kg m²]", values, issues, "drum coast-down"))
                (input("tyre_rolling_radius_m", "Tyre rolling radius [m]", values, issues, ""))
                (input("t_since_warmup_s", "Time since warm-up start [s]", values, issues, "drum coast-down"))
                (input("direction", "Direction", values, issues, "vehicle coast-down"))
                (input("operator", "Operator", values, issues, ""))
                (input("notes", "Notes", values, issues, ""))
                (input("signal_channel", "Signal channel", values, issues, "DAQ files: the angle, speed or mark channel, when the rig's channel map does not say"))
                (input("time_channel", "Time channel", values, issues, "DAQ files: when the signal's own time is not the one"))
                (input("marks_per_rev", "Marks per revolution", values, issues, "a mark log: the drum's speed from the times of its encoder marks"))
                (input("split", "Split", values, issues, "coastdowns: a session recording, stored with each coast-down as a trace of its own"))
                button type="submit" { "Upload and fit" }
            }
        },
    )
}

/// The new-tyre form.
pub fn tyre_form(csrf: &str, values: &[(String, String)], issues: &[Issue]) -> Markup {
    let classes = [
        ("C1", "C1 passenger car"),
        ("C2", "C2 light truck"),
        ("C3", "C3 truck and bus"),
        ("other", "other (bicycle, motorcycle, …; no EU label class)"),
    ]
    .map(|(a, b)| (a.to_owned(), b.to_owned()));
    layout(
        "Register a tyre",
        html! {
            (general_errors(issues, &["tyre_id", "class", "load_index", "designation", "manufacturer", "model"]))
            form.stack id="new-tyre" method="post" action="/tyres/new" {
                input type="hidden" name="csrf" value=(csrf);
                (input("tyre_id", "Tyre id", values, issues, "letters, digits, . _ -"))
                (select("class", "Class", &classes, values, issues))
                (input("designation", "Designation", values, issues, "e.g. 315/80R22.5 156/150L"))
                (input("load_index", "Load index", values, issues, ""))
                (input("manufacturer", "Manufacturer", values, issues, ""))
                (input("model", "Model", values, issues, ""))
                button type="submit" { "Register tyre" }
            }
        },
    )
}

/// The new-rig form.
pub fn rig_form(csrf: &str, values: &[(String, String)], issues: &[Issue]) -> Markup {
    let kinds = [
        ("pendulum", "rolling pendulum"),
        ("drum", "drum"),
        ("vehicle", "vehicle"),
    ]
    .map(|(a, b)| (a.to_owned(), b.to_owned()));
    layout(
        "Register a rig",
        html! {
            (general_errors(issues, &["rig_id", "name", "kind", "mass_kg", "cg_offset_m", "inertia_cm_kg_m2", "rolling_radius_m", "test_tyres", "drum_radius_m", "drum_inertia_kg_m2", "rotating_mass_kg"]))
            form.stack id="new-rig" method="post" action="/rigs/new" {
                input type="hidden" name="csrf" value=(csrf);
                (input("rig_id", "Rig id", values, issues, ""))
                (input("name", "Name", values, issues, ""))
                (select("kind", "Kind", &kinds, values, issues))
                fieldset { legend { "Pendulum" }
                    (input("mass_kg", "Total rolling mass M [kg] (also a vehicle's test mass)", values, issues, ""))
                    (input("cg_offset_m", "C.g. offset below the axle e [m]", values, issues, ""))
                    (input("inertia_cm_kg_m2", "Inertia about the c.g. J_cm [kg m²]", values, issues, ""))
                    (input("rolling_radius_m", "Effective rolling radius r_e [m]", values, issues, ""))
                    (input("test_tyres", "Number of test tyres", values, issues, ""))
                }
                fieldset { legend { "Drum" }
                    (input("drum_radius_m", "Drum radius R [m]", values, issues, ""))
                    (input("drum_inertia_kg_m2", "Drum inertia I_D [kg m²]", values, issues, ""))
                }
                fieldset { legend { "Vehicle" }
                    (input("rotating_mass_kg", "Equivalent rotating mass m_r [kg]", values, issues, "empty: 3 % of M"))
                }
                button type="submit" { "Register rig" }
            }
        },
    )
}

/// A trace page.
pub fn trace_page(
    trace: &TraceSummary,
    fits: &[crate::db::fits::FitListItem],
    no_fit_reason: Option<&str>,
    session: &super::Session,
    figure_markup: Markup,
) -> Markup {
    let m = &trace.meta;
    let technician = session.principal.role >= crate::auth::Role::Technician;
    let admin = session.principal.role >= crate::auth::Role::Admin;
    let numbers = [
        ("load [N]", m.load_n),
        ("pressure [kPa]", m.pressure_kpa),
        ("ambient [°C]", m.ambient_c),
        ("contact patch [m]", m.contact_patch_m),
        ("tyre inertia [kg m²]", m.tyre_inertia_kg_m2),
        ("tyre rolling radius [m]", m.tyre_rolling_radius_m),
        ("time since warm-up [s]", m.t_since_warmup_s),
    ];
    layout(
        &format!("Trace {}", trace.trace_id),
        html! {
            table id="trace-meta" {
                tr { th { "kind" } td { (m.kind.as_str()) } }
                tr { th { "tyre" } td { a href={ "/tyres/" (m.tyre_id) } { (m.tyre_id) } } }
                tr { th { "rig" } td { a href={ "/rigs/" (m.rig_id) } { (m.rig_id) } } }
                tr { th { "samples" } td { (trace.sample_count) " over " (format!("{:.3}", trace.duration_s)) " s at " (format!("{:.1}", trace.sample_rate_hz)) " Hz" } }
                tr { th { "columns as uploaded" } td { (trace.source_columns.time_header) " [" (trace.source_columns.time_unit) "], " (trace.source_columns.signal_header) " [" (trace.source_columns.signal_unit) "]" } }
                @for (name, value) in numbers {
                    @if let Some(v) = value { tr { th { (name) } td { (v) } } }
                }
                @if let Some(d) = &m.direction { tr { th { "direction" } td { (d) } } }
                @if let Some(o) = &m.operator { tr { th { "operator" } td { (o) } } }
                @if let Some(n) = &m.notes { tr { th { "notes" } td { (n) } } }
                tr { th { "SHA-256" } td { code { (trace.raw_sha256) } } }
                tr { th { "uploaded" } td { (trace.uploaded_at) " by " (trace.created_by.as_deref().unwrap_or("unknown")) } }
            }
            p id="downloads" {
                a href={ "/api/v1/traces/" (trace.trace_id) "/raw" } { "raw bytes" } " · "
                a href={ "/api/v1/traces/" (trace.trace_id) "/samples?format=csv" } { "samples (CSV, SI)" } " · "
                a href={ "/api/v1/traces/" (trace.trace_id) } { "JSON" }
            }
            p id="actions" {
                @if technician { a href={ "/fit?trace_ids=" (trace.trace_id) } { "Fit this trace…" } }
                @if technician && admin { " · " }
                @if admin { a href={ "/traces/" (trace.trace_id) "/delete" } { "Delete…" } }
            }
            h2 { "Fits" }
            @if fits.is_empty() {
                div.warning id="no-fit" {
                    p { (no_fit_reason.unwrap_or("No fit yet.")) }
                    @if technician {
                        form method="post" action="/fit" {
                            input type="hidden" name="csrf" value=(session.csrf);
                            input type="hidden" name="trace_ids" value=(trace.trace_id);
                            button type="submit" id="default-fit" { "Make the default fit" }
                            " or " a href={ "/fit?trace_ids=" (trace.trace_id) } { "choose the options first" }
                        }
                    }
                }
            } @else {
                table id="trace-fits" {
                    tr { th { "fit" } th { "model" } th { "traces" } th.num { "Cr [N/kN]" } th { "warnings" } th { "ran" } }
                    @for f in fits {
                        tr {
                            td { a href={ "/fits/" (f.fit_id) } { "fit " (f.fit_id) } }
                            td { (f.model.as_str()) }
                            td { (f.trace_ids.iter().map(i64::to_string).collect::<Vec<_>>().join(", ")) }
                            td.num { @if let (Some(v), Some(se)) = (f.cr_steady, f.cr_steady_se) { (with_se(1000.0 * v, 1000.0 * se)) } }
                            td { (f.warning_codes.join(", ")) }
                            td { (f.created_at) }
                        }
                    }
                }
            }
            (figure_markup)
        },
    )
}

/// A fit page.
pub fn fit_page(fit: &Fit, figures: Markup) -> Markup {
    let report = &fit.report;
    layout(
        &format!("Fit {} · {}", fit.fit_id, fit.model.as_str()),
        html! {
            p {
                "Tyre " a href={ "/tyres/" (fit.tyre_id) } { (fit.tyre_id) } " on rig " a href={ "/rigs/" (fit.rig_id) } { (fit.rig_id) } ", traces "
                @for (i, id) in fit.trace_ids.iter().enumerate() { @if i > 0 { ", " } a href={ "/traces/" (id) } { (id) } }
                ". Model " code { (report.model_version) } ", " (fit.created_at) " by " (fit.created_by.as_deref().unwrap_or("unknown")) "."
                @if let Some(source) = fit.reanalysis_of { " A re-analysis of " a href={ "/fits/" (source) } { "fit " (source) } "." }
                " " a id="test-report" href={ "/fits/" (fit.fit_id) "/report" } { "Test report" }
            }
            @if !fit.deleted_trace_ids.is_empty() {
                p.warning id="traces-deleted" {
                    "Trace(s) " (fit.deleted_trace_ids.iter().map(i64::to_string).collect::<Vec<_>>().join(", "))
                    " of this fit were deleted: the fit is kept for the record but no longer counts in the tyre's history."
                }
            }
            h2 { "Coefficients" }
            (parameters_table(&report.parameters))
            h2 { "Warnings" }
            (warnings(&report.warnings))
            @if let Some(s) = &fit.standards { (standards_block(s)) }
            h2 { "Figures" }
            (figures)
            @match &report.details {
                ModelDetails::Pendulum(d) => {
                    h2 { "Half-swings" }
                    table id="swings" {
                        tr { th { "#" } th.num { "from [rad]" } th.num { "to [rad]" } th.num { "length [m]" } th.num { "ΔE [J]" } th.num { "∫N ds [N m]" } th.num { "apparent Cr" } th.num { "max μ" } th { "flags" } }
                        @for s in &d.swings {
                            tr {
                                td { (s.index) } td.num { (format!("{:.5}", s.start_angle_rad)) } td.num { (format!("{:.5}", s.end_angle_rad)) }
                                td.num { (format!("{:.4}", s.length_m)) } td.num { (format!("{:.3}", s.energy_loss_j)) } td.num { (format!("{:.1}", s.load_integral_n_m)) }
                                td.num { (format!("{:.6}", s.apparent_cr)) } td.num { (format!("{:.3}", s.max_mu_required)) }
                                td { @if s.slip_risk { "slip risk " } @if s.shorter_than_contact_patch { "d < L_cp " } @if s.stick { "stick" } }
                            }
                        }
                    }
                }
                ModelDetails::Coastdown(d) => {
                    h2 { "Runs" }
                    table id="runs" {
                        tr { th { "run" } th.num { "samples" } th.num { "duration [s]" } th.num { "speed [km/h]" } th.num { "load [N]" } th.num { "since warm-up [s]" } th.num { "m_eq [kg]" } th.num { "speed RMSE [km/h]" } }
                        @for r in &d.runs {
                            tr {
                                td { (r.index + 1) } td.num { (r.n_samples) } td.num { (format!("{:.1}", r.duration_s)) }
                                td.num { (format!("{:.1} → {:.1}", 3.6 * r.speed_start_m_s, 3.6 * r.speed_end_m_s)) } td.num { (format!("{:.0}", r.load_n)) }
                                td.num { (r.t_since_warmup_s.map(|t| format!("{t:.0}")).unwrap_or_default()) } td.num { (format!("{:.1}", r.equivalent_mass_kg)) }
                                td.num { (format!("{:.4}", 3.6 * r.rmse_speed_m_s)) }
                            }
                        }
                    }
                }
            }
            h2 { "Diagnostics" }
            table {
                tr { th { "observations / parameters" } td { (report.diagnostics.n_observations) " / " (report.diagnostics.n_parameters) } }
                tr { th { "condition number (scaled)" } td { (number(report.diagnostics.condition_number)) } }
                tr { th { "rank" } td { (report.diagnostics.rank) } }
                tr { th { "lag-1 residual autocorrelation" } td { (format!("{:.3}", report.diagnostics.lag1_autocorrelation)) } }
                tr { th { "termination" } td { (report.diagnostics.termination) } }
            }
            p { a href={ "/api/v1/fits/" (fit.fit_id) } { "this fit as JSON" } }
        },
    )
}

fn summaries_table(summaries: &[MethodSummary]) -> Markup {
    html! {
        table.summaries {
            tr { th { "method" } th { "coefficient" } th.num { "runs" } th.num { "weighted mean [N/kN]" } th.num { "SE" } th.num { "between-run σ" } th { "ISO 28580 repeatability" } }
            @for s in summaries {
                tr {
                    td { (s.method) @if s.external { " (external)" } } td { (s.coefficient) } td.num { (s.summary.n_runs) }
                    td.num { (format!("{:.3}", s.summary.weighted_mean_n_per_kn)) } td.num { (number(s.summary.std_error_n_per_kn)) }
                    td.num { (s.summary.between_run_sd_n_per_kn.map(number).unwrap_or_else(|| "–".into())) }
                    td { @match (s.summary.meets_repeatability_target, s.summary.repeatability_target_n_per_kn) {
                        (Some(true), Some(target)) => { "meets σ ≤ " (target) }
                        (Some(false), Some(target)) => { "misses σ ≤ " (target) }
                        (_, None) => { "no target for this tyre class" }
                        (None, Some(_)) => { "needs three runs" }
                    } }
                }
                @for note in &s.notes {
                    tr.note { td colspan="7" { "Note: " (note) } }
                }
            }
        }
    }
}

fn entry_row(e: &HistoryEntry) -> Markup {
    html! {
        tr {
            td { (e.measured_at) }
            td { @match e.source { EntrySource::Fit => { a href={ "/fits/" (e.fit_id.unwrap_or_default()) } { "fit " (e.fit_id.unwrap_or_default()) } } EntrySource::External => { "external: " (e.source_system.as_deref().unwrap_or("")) } } }
            td { (e.method) }
            td.num { (e.load_n.map(|v| format!("{v:.0}")).unwrap_or_default()) }
            td.num { (e.pressure_kpa.map(|v| format!("{v:.0}")).unwrap_or_default()) }
            td.num { @if let Some(s) = &e.steady { (with_se(Cr(s.value).n_per_kn(), Cr(s.std_error).n_per_kn())) } }
            td { @if let Some(s) = &e.steady { (s.name) } }
            td.num { @if let Some(t) = &e.transient { (t.name) " " (number(t.value)) } }
            td {
                (e.warnings.iter().map(|w| w.code.as_str()).collect::<Vec<_>>().join(", "))
                @if let Some(original) = e.duplicate_of_fit_id { " duplicate of fit " (original) }
            }
        }
    }
}

/// A tyre's page: summary, chart and history table.
pub fn tyre_page(
    history: &History,
    chart: Markup,
    traces: &[TraceSummary],
    session: &super::Session,
) -> Markup {
    let t = &history.tyre;
    let technician = session.principal.role >= crate::auth::Role::Technician;
    layout(
        &format!("Tyre {}", t.tyre_id),
        html! {
            p.muted { "registered " (t.created_at) " by " (t.created_by.as_deref().unwrap_or("unknown")) }
            p { (t.class.as_str()) " · " (t.designation.as_deref().unwrap_or("")) " · " (t.manufacturer.as_deref().unwrap_or("")) " " (t.model.as_deref().unwrap_or("")) }
            p { a href={ "/api/v1/tyres/" (t.tyre_id) "/history?format=csv" } { "history as CSV" } " · " a href={ "/compare?tyre_ids=" (t.tyre_id) "," } { "compare with…" } }
            h2 { "Summary" }
            @if history.summaries.is_empty() { p.muted { "No steady-state results yet." } } @else { (summaries_table(&history.summaries)) }
            (chart)
            h2 { "Runs" }
            @if traces.is_empty() { p.muted { "No traces uploaded for this tyre yet." } } @else {
                form id="runs" method="get" action="/fit" {
                    table id="tyre-traces" {
                        tr { th {} th { "trace" } th { "kind" } th { "rig" } th.num { "load [N]" } th.num { "since warm-up [s]" } th { "uploaded" } }
                        @for tr_ in traces {
                            tr {
                                td { @if technician { input type="checkbox" name="trace_ids" value=(tr_.trace_id) aria-label={ "trace " (tr_.trace_id) }; } }
                                td { a href={ "/traces/" (tr_.trace_id) } { (tr_.trace_id) } }
                                td { (tr_.meta.kind.as_str()) }
                                td { a href={ "/rigs/" (tr_.meta.rig_id) } { (tr_.meta.rig_id) } }
                                td.num { (tr_.meta.load_n.map(|v| format!("{v:.0}")).unwrap_or_default()) }
                                td.num { (tr_.meta.t_since_warmup_s.map(|v| format!("{v:.0}")).unwrap_or_default()) }
                                td { (tr_.uploaded_at) }
                            }
                        }
                    }
                    @if technician { button type="submit" id="fit-selected" { "Fit the ticked runs together…" } }
                }
            }
            p {
                a href={ "/fits?tyre_id=" (t.tyre_id) } { "every fit of this tyre" }
                @if technician { " · " a href={ "/tyres/" (t.tyre_id) "/results/new" } { "post a result measured elsewhere" } }
            }
            h2 { "History" }
            table id="history" {
                tr { th { "measured" } th { "source" } th { "method" } th.num { "load [N]" } th.num { "pressure [kPa]" } th.num { "Cr [N/kN]" } th { "coefficient" } th { "transient" } th { "warnings" } }
                @for e in &history.entries { (entry_row(e)) }
            }
        },
    )
}

/// The comparison page.
pub fn compare_page(tyre_ids: &str, comparison: Option<&Comparison>, issues: &[Issue]) -> Markup {
    layout(
        "Compare tyres",
        html! {
            form.stack method="get" action="/compare" {
                label for="tyre_ids" { "Tyre ids, comma-separated (two or more)" }
                input id="tyre_ids" name="tyre_ids" value=(tyre_ids);
                button type="submit" { "Compare" }
            }
            @for i in issues { p.error { (describe(i)) } }
            @if let Some(c) = comparison {
                h2 { "Verdicts" }
                ul id="verdicts" { @for p in &c.pairs { li { (p.verdict) } } }
                @for t in &c.tyres {
                    h2 { a href={ "/tyres/" (t.tyre.tyre_id) } { (t.tyre.tyre_id) } }
                    (summaries_table(&t.summaries))
                }
            }
        },
    )
}

/// The sign-in page: a token in, a session cookie out.
pub fn signin_form(next: &str, error: Option<&str>) -> Markup {
    layout(
        "Sign in",
        html! {
            p { "Sign in with your rrlab token (ask the lab's administrator; they create tokens with " code { "rrlab token create" } ")." }
            @if let Some(error) = error { p.error id="signin-error" role="alert" { (error) } }
            form.stack id="signin" method="post" action="/signin" {
                input type="hidden" name="next" value=(next);
                label for="token" { "Token" }
                input id="token" name="token" type="password" autocomplete="current-password" required;
                button type="submit" { "Sign in" }
            }
        },
    )
}

/// The sign-out page.
pub fn signout_form(session: &super::Session) -> Markup {
    layout(
        "Sign out",
        html! {
            p { "Signed in as " strong { (session.principal.name) } " (" (session.principal.role.as_str()) ")." }
            form id="signout" method="post" action="/signout" {
                input type="hidden" name="csrf" value=(session.csrf);
                button type="submit" { "Sign out" }
            }
        },
    )
}

#[cfg(test)]
mod tests {
    use super::with_se;

    #[test]
    fn a_value_is_shown_to_its_standard_errors_second_digit() {
        assert_eq!(with_se(5.3097, 0.0054773), "5.3097 ± 0.0055");
        assert_eq!(with_se(5.305_18, 0.000_21), "5.30518 ± 0.00021");
        assert_eq!(with_se(909.64, 16.908), "910 ± 17");
        // No usable SE: the value alone decides the digits.
        assert_eq!(with_se(5.305, 0.0), "5.3050 ± 0");
    }
}
