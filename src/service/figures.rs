//! SVG figures of traces, fits and histories, drawn off the async runtime (a million-sample
//! trace takes a few milliseconds) for the pages and their own URLs alike.

use crate::db::fits::Fit;
use crate::db::{self};
use crate::error::{ApiError, ApiResult};
use crate::figures::{self, PlotError};
use crate::ids::{FitId, TraceId};
use crate::service::history::HistoryParams;
use crate::service::{fits, traces};
use crate::state::AppState;
use crate::trace::Trace;

/// The newest entries a history chart draws; older ones stay in the table and the CSV.
const CHART_POINTS: u32 = 10_000;

/// Draws a figure on a blocking thread; the error is the reason in words.
pub async fn render(
    job: impl FnOnce() -> Result<String, PlotError> + Send + 'static,
) -> Result<String, String> {
    match tokio::task::spawn_blocking(job).await {
        Ok(result) => result.map_err(|err| err.to_string()),
        Err(err) => Err(format!("drawing failed: {err}")),
    }
}

fn drawn(svg: Result<String, String>) -> ApiResult<String> {
    svg.map_err(|err| ApiError::Internal(anyhow::anyhow!("figure failed: {err}")))
}

/// A trace as uploaded, in SI.
pub async fn trace(state: &AppState, trace_id: TraceId) -> ApiResult<String> {
    let (_, trace) = traces::with_samples(state, trace_id).await?;
    drawn(render(move || figures::trace_figure(&trace)).await)
}

/// The figures a fit has, by name (`trace`, `apparent-cr`, …).
pub fn names(fit: &Fit) -> &'static [&'static str] {
    figures::fit_figure_names(&fit.report)
}

/// Every figure of a fit, by name, each drawn or with the reason it could not be.
pub async fn all_of_fit(
    fit: Fit,
    traces: Vec<Trace>,
) -> Vec<(&'static str, Result<String, String>)> {
    let report = std::sync::Arc::new(fit.report);
    let traces = std::sync::Arc::new(traces);
    let mut drawn = Vec::new();
    for name in figures::fit_figure_names(&report) {
        let (report, traces) = (report.clone(), traces.clone());
        let svg = render(move || {
            figures::fit_figure(&report, &traces, name).unwrap_or(Ok(String::new()))
        })
        .await;
        drawn.push((*name, svg));
    }
    drawn
}

/// One figure of a fit; `name` may end in `.svg`.
pub async fn of_fit(state: &AppState, fit_id: FitId, name: &str) -> ApiResult<String> {
    let (fit, traces) = fits::with_traces(state, fit_id).await?;
    let figure = name.strip_suffix(".svg").unwrap_or(name).to_owned();
    if !names(&fit).contains(&figure.as_str()) {
        return Err(ApiError::NotFound {
            what: "figure",
            id: name.to_owned(),
        });
    }
    if traces.len() < fit.trace_ids.len() && figures::figure_needs_traces(&fit.report, &figure) {
        // A trace of the fit was deleted: the figure cannot be drawn, and an empty 200 would
        // read as a drawing.
        return Err(ApiError::NotFound {
            what: "live trace for this figure (a trace of the fit was deleted)",
            id: fit
                .trace_ids
                .iter()
                .map(i64::to_string)
                .collect::<Vec<_>>()
                .join(","),
        });
    }
    let report = fit.report;
    drawn(
        render(move || figures::fit_figure(&report, &traces, &figure).unwrap_or(Ok(String::new())))
            .await,
    )
}

/// A tyre's steady-state coefficient over time with 95 % intervals, with the history's
/// filters; the newest [`CHART_POINTS`] entries. 404 for an unknown tyre, 422 for a bad filter.
pub async fn history(state: &AppState, tyre_id: &str, params: &HistoryParams) -> ApiResult<String> {
    crate::service::register::tyre(state, tyre_id).await?;
    let filter = params.filter()?;
    let entries = db::history::entries(&state.db, tyre_id, &filter, Some(CHART_POINTS), 0).await?;
    drawn(render(move || figures::history_figure(&entries)).await)
}
