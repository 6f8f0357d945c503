//! Tyre histories, external results and tyre-vs-tyre comparisons.

use serde::{Deserialize, Serialize};
use utoipa::{IntoParams, ToSchema};

use crate::db::history::{HistoryEntry, HistoryFilter};
use crate::db::{self};
use crate::domain::{NewResult, Tyre};
use crate::error::{ApiError, ApiResult};
use crate::estimate::summary::{self, Difference, RunSummary};
use crate::issue::{Issue, Issues};
use crate::state::AppState;

/// Filters shared by the history and the comparison.
#[derive(Debug, Clone, Default, Deserialize, IntoParams)]
#[into_params(parameter_in = Query)]
pub struct HistoryParams {
    /// Only this method: `pendulum`, `drum_coastdown`, `vehicle_coastdown` or `other`.
    pub model: Option<String>,
    /// Measured at or after this UTC date or time (`2026-01-01` or `2026-01-01T08:00:00Z`).
    pub from: Option<String>,
    /// Measured at or before this UTC date or time (a date includes the whole day).
    pub to: Option<String>,
    /// Smallest load, N.
    pub load_min_n: Option<f64>,
    /// Largest load, N.
    pub load_max_n: Option<f64>,
    /// Smallest inflation pressure, kPa.
    pub pressure_min_kpa: Option<f64>,
    /// Largest inflation pressure, kPa.
    pub pressure_max_kpa: Option<f64>,
    /// Only fits made on this rig (external results, which have no rig, are left out).
    pub rig_id: Option<String>,
    /// Only fits of this model version (e.g. `pendulum-energy/1`), each set of runs by its
    /// newest fit of that version; external results are left out. Without it, each set of
    /// runs counts by its newest fit, whatever its version.
    pub model_version: Option<String>,
    /// How the summaries weight and bound their runs: `fit` (default) by each fit's own
    /// standard error, `combined` by its combined standard uncertainty (GUM budget: the fit's
    /// error and the rig's calibration uncertainties) where the rig states uncertainties.
    pub uncertainty: Option<String>,
    /// Entries per page, 1–500 (default 50).
    pub limit: Option<u32>,
    /// Entries to skip (the `next_offset` of the previous page).
    pub offset: Option<u64>,
    /// `json`, `csv` or `xlsx` (a workbook of the whole history: every entry, the summaries,
    /// and what it holds); overrides the Accept header.
    pub format: Option<String>,
    /// Comparison only: the tyres to compare, comma-separated.
    pub tyre_ids: Option<String>,
}

impl HistoryParams {
    /// The database filter of these parameters, checked; every bad one is named.
    pub fn filter(&self) -> ApiResult<HistoryFilter> {
        let mut issues = Issues::new();
        const METHODS: [&str; 4] = ["pendulum", "drum_coastdown", "vehicle_coastdown", "other"];
        if let Some(model) = self.model.as_deref().filter(|m| !METHODS.contains(m)) {
            issues.push(Issue::field(
                "model",
                format!("'{model}' is not a method: use pendulum, drum_coastdown, vehicle_coastdown or other"),
            ));
        }
        let combined_uncertainty = match self.uncertainty.as_deref() {
            None | Some("" | "fit") => false,
            Some("combined") => true,
            Some(other) => {
                issues.push(Issue::field(
                    "uncertainty",
                    format!("'{other}' is not a choice: use fit (each fit's own standard error) or combined (its GUM budget where the rig has one)"),
                ));
                false
            }
        };
        let from = super::time_field(&mut issues, "from", self.from.as_deref(), false);
        let to = super::time_field(&mut issues, "to", self.to.as_deref(), true);
        for (field, value) in [
            ("load_min_n", self.load_min_n),
            ("load_max_n", self.load_max_n),
            ("pressure_min_kpa", self.pressure_min_kpa),
            ("pressure_max_kpa", self.pressure_max_kpa),
        ] {
            if value.is_some_and(|v| !v.is_finite()) {
                issues.push(Issue::field(field, "must be a finite number"));
            }
        }
        issues
            .finish(HistoryFilter {
                method: self.model.clone(),
                from,
                to,
                load_n: [self.load_min_n, self.load_max_n],
                pressure_kpa: [self.pressure_min_kpa, self.pressure_max_kpa],
                rig_id: self.rig_id.clone(),
                model_version: self.model_version.clone().filter(|v| !v.is_empty()),
                combined_uncertainty,
            })
            .map_err(|issues| ApiError::Validation {
                detail: "A filter is not valid.".into(),
                issues,
            })
    }

    /// The page size, checked.
    pub fn page_size(&self) -> ApiResult<u32> {
        super::page_size(self.limit)
    }
}

/// The summary of one method's runs of a tyre.
#[derive(Debug, Clone, Serialize, ToSchema)]
pub struct MethodSummary {
    /// Method.
    pub method: String,
    /// Whether these are external results (never pooled with rrlab's own fits).
    pub external: bool,
    /// Which steady-state coefficient is summarised (`cr1`, `cr_at_reference_speed`, …).
    pub coefficient: String,
    /// The summary, in N/kN.
    #[serde(flatten)]
    pub summary: RunSummary,
    /// The rigs whose fits are pooled here (empty for external results). Several rigs
    /// means several calibrations: see `notes`, and filter with `rig_id` to see one.
    pub rig_ids: Vec<String>,
    /// Sets of runs left out because their traces hold the same bytes as a set counted
    /// (the same file uploaded again).
    pub duplicates_excluded: u64,
    /// With `uncertainty=combined`: how many of the runs are weighted by their combined
    /// standard uncertainty (the others, on rigs without stated uncertainties, by their fit's
    /// own standard error).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub combined_uncertainty_runs: Option<u64>,
    /// What a reader must know before using the summary (pooled rigs, duplicates left out,
    /// too few runs for a repeatability verdict).
    pub notes: Vec<String>,
}

impl MethodSummary {
    /// The summary of one method's totals, with its notes; `None` without weight.
    fn of(
        t: db::history::MethodTotals,
        class: crate::estimate::standards::TyreClass,
        combined_uncertainty: bool,
    ) -> Option<Self> {
        let summary = summary::summarise_totals(&t.totals, class)?;
        let mut notes = Vec::new();
        let combined_uncertainty_runs = (combined_uncertainty && !t.external).then_some(t.combined);
        if let Some(with) = combined_uncertainty_runs {
            notes.push(if with == summary.n_runs as u64 {
                "every run is weighted by its combined standard uncertainty (GUM budget)".to_owned()
            } else {
                format!(
                    "{with} of {} runs are weighted by their combined standard uncertainty (GUM \
                     budget); the others, on rigs that state no calibration uncertainties, by \
                     their fit's own standard error",
                    summary.n_runs
                )
            });
        }
        if t.rig_ids.len() > 1 {
            notes.push(format!(
                "pools fits from {} rigs ({}), each with its own calibration: the between-run \
                 spread includes the differences between rigs. Filter with rig_id to see one rig",
                t.rig_ids.len(),
                t.rig_ids.join(", ")
            ));
        }
        if t.duplicates_excluded > 0 {
            notes.push(format!(
                "{} set(s) of runs repeat the bytes (SHA-256) of a set already counted, as when \
                 the same file is uploaded again, and were counted once",
                t.duplicates_excluded
            ));
        }
        if summary.n_runs < summary::MIN_RUNS_FOR_REPEATABILITY
            && summary.repeatability_target_n_per_kn.is_some()
        {
            notes.push(format!(
                "{} run(s): at least {} are needed to judge repeatability",
                summary.n_runs,
                summary::MIN_RUNS_FOR_REPEATABILITY
            ));
        }
        Some(Self {
            method: t.method,
            external: t.external,
            coefficient: t.coefficient,
            summary,
            rig_ids: t.rig_ids,
            duplicates_excluded: t.duplicates_excluded,
            combined_uncertainty_runs,
            notes,
        })
    }
}

/// A tyre's history.
#[derive(Debug, Serialize, ToSchema)]
pub struct History {
    /// The tyre.
    pub tyre: Tyre,
    /// Per method (and separately for external results): weighted mean, SE, between-run σ,
    /// number of runs and the ISO 28580 repeatability check, over every entry that matches the
    /// filters. Each set of runs counts once, with its newest fit.
    pub summaries: Vec<MethodSummary>,
    /// This page of entries, newest first.
    pub entries: Vec<HistoryEntry>,
    /// Matching entries in all pages.
    pub total: u64,
    /// Pass as `offset` for the next page; absent on the last page.
    pub next_offset: Option<u64>,
}

async fn tyre_or_404(state: &AppState, tyre_id: &str) -> ApiResult<Tyre> {
    db::tyres::get(&state.db, tyre_id)
        .await?
        .ok_or(ApiError::NotFound {
            what: "tyre",
            id: tyre_id.to_owned(),
        })
}

/// Most entries an export of a whole history holds.
pub const MAX_EXPORT_ENTRIES: u64 = 100_000;

impl HistoryParams {
    /// The filters given, as `(name, value)` pairs, for an export to say what it holds.
    pub fn described(&self) -> Vec<(String, String)> {
        let mut out = Vec::new();
        let mut put = |name: &str, value: Option<String>| {
            if let Some(value) = value.filter(|v| !v.is_empty()) {
                out.push((format!("filter {name}"), value));
            }
        };
        put("model", self.model.clone());
        put("from", self.from.clone());
        put("to", self.to.clone());
        put("load_min_n", self.load_min_n.map(|v| v.to_string()));
        put("load_max_n", self.load_max_n.map(|v| v.to_string()));
        put(
            "pressure_min_kpa",
            self.pressure_min_kpa.map(|v| v.to_string()),
        );
        put(
            "pressure_max_kpa",
            self.pressure_max_kpa.map(|v| v.to_string()),
        );
        put("rig_id", self.rig_id.clone());
        put("model_version", self.model_version.clone());
        put("uncertainty", self.uncertainty.clone());
        put("tyre_ids", self.tyre_ids.clone());
        out
    }
}

/// A tyre's whole history (every entry, not a page), for an export; refused beyond
/// [`MAX_EXPORT_ENTRIES`] with the advice to narrow it.
pub async fn history_all(
    state: &AppState,
    tyre_id: &str,
    params: &HistoryParams,
) -> ApiResult<History> {
    let mut history = history(
        state,
        tyre_id,
        &HistoryParams {
            limit: Some(1),
            offset: None,
            ..params.clone()
        },
    )
    .await?;
    if history.total > MAX_EXPORT_ENTRIES {
        return Err(ApiError::invalid(
            "The history is too long for one export.",
            Issue::field(
                "from",
                format!(
                    "{} entries: an export holds at most {MAX_EXPORT_ENTRIES}; narrow it with from and to",
                    history.total
                ),
            ),
        ));
    }
    let filter = params.filter()?;
    history.entries = db::history::entries(&state.db, tyre_id, &filter, None, 0).await?;
    history.next_offset = None;
    Ok(history)
}

/// The history of a tyre with its summary, for the web pages and the API alike.
pub async fn history(
    state: &AppState,
    tyre_id: &str,
    params: &HistoryParams,
) -> ApiResult<History> {
    let tyre = tyre_or_404(state, tyre_id).await?;
    let filter = params.filter()?;
    if let Some(rig_id) = filter.rig_id.as_deref()
        && db::rigs::get(&state.db, rig_id).await?.is_none()
    {
        let mut issues = Issues::new();
        issues.push(Issue::field(
            "rig_id",
            format!(
                "there is no rig '{rig_id}': use the id of a registered rig (GET /api/v1/rigs)"
            ),
        ));
        return Err(ApiError::Validation {
            detail: "A filter is not valid.".into(),
            issues: issues.into_vec(),
        });
    }
    let limit = params.page_size()?;
    let offset = params.offset.unwrap_or(0);
    let entries = db::history::entries(&state.db, tyre_id, &filter, Some(limit), offset).await?;
    let total = db::history::count(&state.db, tyre_id, &filter).await?;
    let summaries = db::history::totals(&state.db, tyre_id, &filter)
        .await?
        .into_iter()
        .filter_map(|totals| MethodSummary::of(totals, tyre.class, filter.combined_uncertainty))
        .collect();
    let end = offset + entries.len() as u64;
    Ok(History {
        tyre,
        summaries,
        entries,
        total,
        next_offset: (end < total).then_some(end),
    })
}

/// Stores a result measured elsewhere; it joins the tyre's history, marked external. Answers
/// the tyre's id (as checked) and the new history entry.
pub async fn post_result(state: &AppState, new: NewResult) -> ApiResult<(String, HistoryEntry)> {
    let valid = new.validate().map_err(|issues| ApiError::Validation {
        detail: "The result cannot be stored as sent.".into(),
        issues,
    })?;
    let mut issues = Vec::new();
    if db::tyres::get(&state.db, &valid.result.tyre_id)
        .await?
        .is_none()
    {
        issues.push(Issue::field(
            "tyre_id",
            format!(
                "no tyre '{}' is registered: register it with POST /api/v1/tyres first",
                valid.result.tyre_id
            ),
        ));
    }
    if let Some(trace_id) = valid.result.trace_id {
        match db::traces::get(&state.db, trace_id).await? {
            None => issues.push(Issue::field(
                "trace_id",
                format!("there is no trace {trace_id}"),
            )),
            Some(trace) if trace.meta.tyre_id != valid.result.tyre_id => issues.push(Issue::field(
                "trace_id",
                format!(
                    "trace {trace_id} is of tyre '{}', not '{}'",
                    trace.meta.tyre_id, valid.result.tyre_id
                ),
            )),
            Some(_) => {}
        }
    }
    if !issues.is_empty() {
        return Err(ApiError::Validation {
            detail: "The result names things that do not exist or do not match.".into(),
            issues,
        });
    }
    let entry = db::history::insert_result(&state.db, &valid).await?;
    Ok((valid.result.tyre_id.clone(), entry))
}

/// One tyre in a comparison.
#[derive(Debug, Serialize, ToSchema)]
pub struct ComparedTyre {
    /// The tyre.
    pub tyre: Tyre,
    /// Its summaries per method, as in its history.
    pub summaries: Vec<MethodSummary>,
}

/// The comparison of two tyres by one method.
#[derive(Debug, Serialize, ToSchema)]
pub struct PairVerdict {
    /// First tyre.
    pub a: String,
    /// Second tyre.
    pub b: String,
    /// The method both were measured with (external results compared separately).
    pub method: String,
    /// Whether these are external results.
    pub external: bool,
    /// `a − b` with its 95 % interval, when both have runs of this method.
    pub difference: Option<Difference>,
    /// The verdict in plain words.
    pub verdict: String,
}

/// A comparison of tyres.
#[derive(Debug, Serialize, ToSchema)]
pub struct Comparison {
    /// Each tyre's summaries.
    pub tyres: Vec<ComparedTyre>,
    /// Verdicts for every pair and every method.
    pub pairs: Vec<PairVerdict>,
}

fn verdict(a: &str, b: &str, method: &str, difference: &Difference) -> String {
    let d = difference.difference_n_per_kn;
    let half = (difference.ci95_n_per_kn[1] - difference.ci95_n_per_kn[0]) / 2.0;
    // Two decimals (0.1 N/kN is the reporting step), more when the interval is narrower, so
    // the uncertainty never reads as "± 0.00".
    let decimals = if half > 0.0 {
        (1.0 - half.log10().floor()).clamp(2.0, 6.0) as usize
    } else {
        2
    };
    if !difference.significant {
        return format!(
            "{a} and {b} ({method}): no significant difference at 95 % ({d:+.decimals$} ± {half:.decimals$} N/kN)"
        );
    }
    let (word, size) = if d < 0.0 {
        ("lower", -d)
    } else {
        ("higher", d)
    };
    format!("{a} is {word} than {b} by {size:.decimals$} ± {half:.decimals$} N/kN ({method}, 95 %)")
}

/// Compares tyres: per tyre its summaries, per pair the difference of their steady-state
/// coefficients by each method with a 95 % interval and a verdict in plain words.
pub async fn compare(state: &AppState, params: &HistoryParams) -> ApiResult<Comparison> {
    let ids: Vec<String> = params
        .tyre_ids
        .as_deref()
        .unwrap_or_default()
        .split(',')
        .map(|s| s.trim().to_owned())
        .filter(|s| !s.is_empty())
        .collect();
    if ids.len() < 2 || ids.len() > 20 {
        return Err(ApiError::invalid(
            "Name the tyres to compare.",
            Issue::field(
                "tyre_ids",
                "give 2 to 20 tyre ids, comma-separated: ?tyre_ids=A,B",
            ),
        ));
    }
    let mut tyres = Vec::with_capacity(ids.len());
    for id in &ids {
        let history = history(state, id, params).await?;
        tyres.push(ComparedTyre {
            tyre: history.tyre,
            summaries: history.summaries,
        });
    }
    let mut pairs = Vec::new();
    for (i, a) in tyres.iter().enumerate() {
        for b in &tyres[i + 1..] {
            let (a_id, b_id) = (&a.tyre.tyre_id, &b.tyre.tyre_id);
            let keys: std::collections::BTreeSet<(String, bool)> = a
                .summaries
                .iter()
                .chain(&b.summaries)
                .map(|s| (s.method.clone(), s.external))
                .collect();
            for (method, external) in keys {
                fn find<'t>(
                    t: &'t ComparedTyre,
                    method: &str,
                    external: bool,
                ) -> Option<&'t MethodSummary> {
                    t.summaries
                        .iter()
                        .find(|s| s.method == method && s.external == external)
                }
                let label = if external {
                    format!("{method}, external")
                } else {
                    method.clone()
                };
                let (difference, text) = match (
                    find(a, &method, external),
                    find(b, &method, external),
                ) {
                    (Some(sa), Some(sb)) if sa.coefficient == sb.coefficient => {
                        let d = summary::difference(&sa.summary, &sb.summary);
                        let text = verdict(a_id, b_id, &label, &d);
                        (Some(d), text)
                    }
                    (Some(sa), Some(sb)) => (
                        None,
                        format!(
                            "not compared ({label}): {a_id} reports {}, {b_id} {}",
                            sa.coefficient, sb.coefficient
                        ),
                    ),
                    (Some(_), None) => (
                        None,
                        format!(
                            "not compared ({label}): {b_id} has no {label} runs; results of different methods are not compared"
                        ),
                    ),
                    (None, _) => (
                        None,
                        format!(
                            "not compared ({label}): {a_id} has no {label} runs; results of different methods are not compared"
                        ),
                    ),
                };
                pairs.push(PairVerdict {
                    a: a_id.clone(),
                    b: b_id.clone(),
                    method,
                    external,
                    difference,
                    verdict: text,
                });
            }
        }
    }
    Ok(Comparison { tyres, pairs })
}
