//! A tyre's history, external results, and tyre-vs-tyre comparison.

use crate::extract::ApiPath;
use axum::Json;
use axum::extract::State;
use axum::http::{HeaderMap, HeaderValue, header};
use axum::response::{IntoResponse, Response};

use super::{ApiJson, ApiQuery, created};
use crate::db::history::{EntrySource, HistoryEntry};
use crate::domain::NewResult;
use crate::error::{ApiResult, Problem};
use crate::estimate::units::Cr;
use crate::service::history::{self as service, Comparison, History, HistoryParams};
use crate::state::AppState;

/// Every fit and external result of a tyre over time, with summaries per method.
///
/// JSON by default; CSV with `Accept: text/csv` or `?format=csv` (one row per entry of the
/// page, units in the header, opens in a spreadsheet); an XLSX workbook with `?format=xlsx`
/// (every entry, the summaries, units and model versions, and a sheet saying what it holds).
#[utoipa::path(get, path = "/api/v1/tyres/{tyre_id}/history", tag = "history",
    params(("tyre_id" = String, Path, description = "The tyre"), HistoryParams),
    responses(
        (status = 200, description = "The history", content(
            (History = "application/json"),
            (String = "text/csv", example = "source,fit_id,result_id,method,measured_at,load_n,…"),
            (Vec<u8> = "application/vnd.openxmlformats-officedocument.spreadsheetml.sheet"))),
        (status = 404, description = "No such tyre", body = Problem, content_type = "application/problem+json"),
        (status = 422, description = "A filter is not valid", body = Problem, content_type = "application/problem+json"),
    ))]
pub async fn history(
    State(state): State<AppState>,
    ApiPath(tyre_id): ApiPath<String>,
    ApiQuery(params): ApiQuery<HistoryParams>,
    headers: HeaderMap,
) -> ApiResult<Response> {
    let format = super::export_format(params.format.as_deref(), &headers)?;
    if format == super::Export::Xlsx {
        let history = service::history_all(&state, &tyre_id, &params).await?;
        let bytes = super::xlsx::history_workbook(&history, &params.described())
            .map_err(|err| anyhow::anyhow!("writing the history workbook: {err}"))?;
        return Ok(super::attachment(
            bytes,
            super::xlsx::CONTENT_TYPE,
            &format!("{}-history.xlsx", history.tyre.tyre_id),
        ));
    }
    let history = service::history(&state, &tyre_id, &params).await?;
    if format == super::Export::Json {
        return Ok(Json(history).into_response());
    }
    let text = history_csv(&history.entries)
        .map_err(|err| anyhow::anyhow!("writing history CSV: {err}"))?;
    let disposition = format!(
        "attachment; filename=\"{}-history.csv\"",
        history.tyre.tyre_id
    );
    Ok((
        [
            (
                header::CONTENT_TYPE,
                HeaderValue::from_static("text/csv; charset=utf-8"),
            ),
            (
                header::CONTENT_DISPOSITION,
                HeaderValue::from_str(&disposition)
                    .unwrap_or(HeaderValue::from_static("attachment")),
            ),
        ],
        text,
    )
        .into_response())
}

/// The CSV columns of a history export; units in brackets.
pub const HISTORY_CSV_HEADER: [&str; 25] = [
    "source",
    "fit_id",
    "result_id",
    "method",
    "measured_at [UTC]",
    "load [N]",
    "pressure [kPa]",
    "ambient [°C]",
    "speed [km/h]",
    "steady_coefficient",
    "cr_steady [1]",
    "cr_steady_se [1]",
    "cr_steady_ci95_lo [1]",
    "cr_steady_ci95_hi [1]",
    "cr_steady [N/kN]",
    "transient_term",
    "transient [1]",
    "transient_se [1]",
    "warnings",
    "source_system",
    "trace_ids",
    "external",
    "rig_id",
    "duplicate_of_fit_id",
    "cr_steady_uc [1]",
];

/// A text cell a spreadsheet will not run as a formula. A cell starting with `=`, `+`, `-`,
/// `@`, a tab or a carriage return is a formula (or starts one) in Excel, LibreOffice and
/// Google Sheets; prefixing it with `'` keeps it text (the OWASP rule for CSV injection).
/// Only free text goes through here: numbers are written by the server and stay numbers.
fn spreadsheet_text(text: &str) -> String {
    if text.starts_with(['=', '+', '-', '@', '\t', '\r']) {
        format!("'{text}")
    } else {
        text.to_owned()
    }
}

fn history_csv(entries: &[HistoryEntry]) -> Result<String, csv::Error> {
    let mut writer = csv::Writer::from_writer(Vec::new());
    writer.write_record(HISTORY_CSV_HEADER)?;
    let number = |v: Option<f64>| v.map(|v| v.to_string()).unwrap_or_default();
    for e in entries {
        let steady = e.steady.as_ref();
        let transient = e.transient.as_ref();
        writer.write_record([
            match e.source {
                EntrySource::Fit => "fit".to_owned(),
                EntrySource::External => "external".to_owned(),
            },
            e.fit_id.map(|v| v.to_string()).unwrap_or_default(),
            e.result_id.map(|v| v.to_string()).unwrap_or_default(),
            spreadsheet_text(&e.method),
            e.measured_at.to_string(),
            number(e.load_n),
            number(e.pressure_kpa),
            number(e.ambient_c),
            number(e.speed_kmh),
            steady
                .map(|p| spreadsheet_text(&p.name))
                .unwrap_or_default(),
            number(steady.map(|p| p.value)),
            number(steady.map(|p| p.std_error)),
            number(steady.map(|p| p.ci95[0])),
            number(steady.map(|p| p.ci95[1])),
            number(steady.map(|p| Cr(p.value).n_per_kn())),
            transient
                .map(|p| spreadsheet_text(&p.name))
                .unwrap_or_default(),
            number(transient.map(|p| p.value)),
            number(transient.map(|p| p.std_error)),
            e.warnings
                .iter()
                .map(|w| w.code.as_str())
                .collect::<Vec<_>>()
                .join(" "),
            spreadsheet_text(e.source_system.as_deref().unwrap_or_default()),
            e.trace_ids
                .iter()
                .map(i64::to_string)
                .collect::<Vec<_>>()
                .join(" "),
            (e.source == EntrySource::External).to_string(),
            spreadsheet_text(e.rig_id.as_deref().unwrap_or_default()),
            e.duplicate_of_fit_id
                .map(|v| v.to_string())
                .unwrap_or_default(),
            number(e.steady_combined_uncertainty),
        ])?;
    }
    let bytes = writer.into_inner().map_err(|err| err.into_error())?;
    Ok(String::from_utf8_lossy(&bytes).into_owned())
}

/// Post a result measured elsewhere.
///
/// It joins the tyre's history and comparisons, always marked external and never pooled
/// with rrlab's own fits.
#[utoipa::path(post, path = "/api/v1/results", tag = "history", request_body = NewResult,
    responses(
        (status = 201, description = "Stored", body = HistoryEntry),
        (status = 415, description = "Body is not JSON", body = Problem, content_type = "application/problem+json"),
        (status = 422, description = "Invalid fields, unknown tyre, or a trace of another tyre", body = Problem, content_type = "application/problem+json"),
    ))]
pub async fn post_result(
    State(state): State<AppState>,
    ApiJson(new): ApiJson<NewResult>,
) -> ApiResult<Response> {
    let (tyre_id, entry) = service::post_result(&state, new).await?;
    let location = format!("/api/v1/tyres/{tyre_id}/history");
    Ok(created(location, entry))
}

/// Compare tyres.
///
/// For each tyre, the summaries of its history (same filters as the history); for each pair and
/// each method, the difference of the steady-state coefficients with its 95 % interval and a
/// verdict such as "A is lower than B by 0.40 ± 0.10 N/kN" or "no significant difference at
/// 95 %". Results of different methods, or rrlab's fits and external results, are never
/// compared with each other. JSON, or an XLSX workbook with `?format=xlsx` (CSV is not offered:
/// a comparison is two tables).
#[utoipa::path(get, path = "/api/v1/compare", tag = "history", params(HistoryParams),
    responses(
        (status = 200, description = "The comparison", content(
            (Comparison = "application/json"),
            (Vec<u8> = "application/vnd.openxmlformats-officedocument.spreadsheetml.sheet"))),
        (status = 404, description = "A tyre does not exist", body = Problem, content_type = "application/problem+json"),
        (status = 422, description = "Fewer than two tyres, or a filter is not valid", body = Problem, content_type = "application/problem+json"),
    ))]
pub async fn compare(
    State(state): State<AppState>,
    ApiQuery(params): ApiQuery<HistoryParams>,
    headers: HeaderMap,
) -> ApiResult<Response> {
    let format = super::export_format(params.format.as_deref(), &headers)?;
    if format == super::Export::Csv {
        return Err(crate::error::ApiError::invalid(
            "A comparison has no CSV form.",
            crate::issue::Issue::field("format", "use json or xlsx"),
        ));
    }
    let comparison = service::compare(&state, &params).await?;
    if format == super::Export::Json {
        return Ok(Json(comparison).into_response());
    }
    let bytes = super::xlsx::comparison_workbook(&comparison, &params.described())
        .map_err(|err| anyhow::anyhow!("writing the comparison workbook: {err}"))?;
    Ok(super::attachment(
        bytes,
        super::xlsx::CONTENT_TYPE,
        "comparison.xlsx",
    ))
}

#[cfg(test)]
mod tests {
    use super::spreadsheet_text;

    #[test]
    fn formula_starts_are_quoted_and_other_text_is_kept() {
        for formula in ["=1+1", "+1", "-1+1", "@A1", "\tx", "\rx"] {
            assert_eq!(spreadsheet_text(formula), format!("'{formula}"));
        }
        for text in ["drum 2", "pendulum-B", "", "1=1"] {
            assert_eq!(spreadsheet_text(text), text);
        }
    }
}
