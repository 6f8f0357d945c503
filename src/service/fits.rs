//! Fits: run a model over stored traces and store what it found.

use crate::db::fits::{Fit, NewFit};
use crate::db::idempotency::{Answer, AnswerWith, Lease};
use crate::db::jobs::JobStep;
use crate::db::traces::TraceSummary;
use crate::db::{self};
use crate::domain::fit::{FitOptions, FitRefusal, Model};
use crate::domain::{Rig, RigCalibration, Tyre};
use crate::error::{ApiError, ApiResult};
use crate::ids::{FitId, TraceId};
use crate::issue::Issue;
use crate::service::analysis::{self, FitInput, FitTrace};
use crate::state::AppState;
use crate::timestamp::Timestamp;
use crate::trace::TraceKind;

/// The model a single trace of this kind on this rig gets by default.
pub fn default_model(kind: TraceKind, rig: &RigCalibration) -> Option<Model> {
    match (kind, rig) {
        (TraceKind::Pendulum, RigCalibration::Pendulum { .. }) => Some(Model::Pendulum),
        (TraceKind::Coastdown, RigCalibration::Drum { .. }) => Some(Model::DrumCoastdown),
        (TraceKind::Coastdown, RigCalibration::Vehicle { .. }) => Some(Model::VehicleCoastdown),
        _ => None,
    }
}

/// Most traces one fit may use.
const MAX_TRACES_PER_FIT: usize = 50;

/// The API error for a fit that was not made.
pub fn refusal_error(refusal: FitRefusal) -> ApiError {
    match refusal {
        FitRefusal::Request(issues) => ApiError::Validation {
            detail: "The fit request cannot be carried out as sent.".into(),
            issues,
        },
        FitRefusal::Data(reasons) => ApiError::FitRefused(
            reasons
                .into_iter()
                .map(|w| Issue::coded(w.code, w.message))
                .collect(),
        ),
    }
}

/// One fit to run: its traces with their rig and tyre, and the model's options.
pub struct FitJob {
    /// The traces, in the order given.
    pub traces: Vec<FitTrace>,
    /// Their rig.
    pub rig: Rig,
    /// Their tyre.
    pub tyre: Tyre,
    /// The model and the options the client chose.
    pub options: FitOptions,
    /// The window of each trace that was cut to one (`window_s`), in trace order; empty when
    /// every trace is used whole. Stored with the fit's options.
    pub windows: Vec<Option<[f64; 2]>>,
    /// For a re-analysis: the earlier fit, and the parasitic calibration it used (which is
    /// used again, not the rig's current one, so that old and new differ by the estimator
    /// alone).
    pub replay: Option<Replay>,
}

/// What a re-analysis keeps of the fit it re-analyses.
pub struct Replay {
    /// The fit re-analysed.
    pub fit_id: i64,
    /// The parasitic calibration it used, if any.
    pub parasitic: Option<crate::estimate::coastdown::ParasiticCalibration>,
}

/// Runs a fit on a fit worker and stores it.
/// With `answer`, the request's idempotent answer is stored in the fit's transaction.
pub async fn fit_and_store(
    state: &AppState,
    job: FitJob,
    created_by: &str,
    answer: Option<AnswerWith<'_, Fit>>,
) -> ApiResult<Fit> {
    let worker = state.fit_worker().await?;
    fit_and_store_on(state, worker, job, created_by, answer, None).await
}

/// [`fit_and_store`] on a worker already held.
async fn fit_and_store_on(
    state: &AppState,
    worker: crate::state::FitWorker,
    job: FitJob,
    created_by: &str,
    answer: Option<AnswerWith<'_, Fit>>,
    step: Option<JobStep<'_>>,
) -> ApiResult<Fit> {
    let fitted = fit_on(state, worker, job).await?;
    store(state, fitted, created_by, answer, step).await
}

/// A fit made and not yet stored: what [`store`] writes.
pub struct Fitted {
    outcome: crate::domain::fit::FitOutcome,
    model: Model,
    rig: Rig,
    tyre: Tyre,
    trace_ids: Vec<i64>,
    windows: Vec<Option<[f64; 2]>>,
    conditions: [Option<f64>; 3],
    measured_at: Timestamp,
    reanalysis_of: Option<i64>,
}

/// Runs a fit on a worker already held, with its alignment and R117 verdict, without storing it.
async fn fit_on(
    state: &AppState,
    worker: crate::state::FitWorker,
    job: FitJob,
) -> ApiResult<Fitted> {
    let FitJob {
        traces,
        rig,
        tyre,
        options,
        windows,
        replay,
    } = job;
    let model = options.model();
    let trace_ids: Vec<i64> = traces.iter().map(|t| t.summary.trace_id).collect();
    let Some(first) = traces.first().map(|t| &t.summary.meta) else {
        return Err(ApiError::invalid(
            "Nothing to fit.",
            Issue::field("trace_ids", "give at least one trace id"),
        ));
    };
    let conditions = [first.load_n, first.pressure_kpa, first.ambient_c];
    let measured_at = traces
        .iter()
        .map(|t| t.summary.uploaded_at)
        .max()
        .unwrap_or_else(Timestamp::now);
    let reanalysis_of = replay.as_ref().map(|r| r.fit_id);
    let parasitic = match (replay, &rig.calibration) {
        (Some(replay), _) => replay.parasitic,
        (None, RigCalibration::Drum { .. }) => db::rigs::current_parasitic(&state.db, &rig.rig_id)
            .await?
            .map(|p| p.calibration),
        (None, _) => None,
    };
    let started = std::time::Instant::now();
    let (outcome, rig, tyre) = worker
        .run(move || {
            let outcome = analysis::run(&FitInput {
                traces: &traces,
                rig: &rig,
                tyre: &tyre,
                options: &options,
                parasitic: parasitic.as_ref(),
            });
            (outcome, rig, tyre)
        })
        .await?;
    state
        .metrics
        .fit(model.as_str(), started.elapsed().as_secs_f64());
    let mut outcome = outcome.map_err(refusal_error)?;
    // On an aligned machine the value is also reported on the network's scale, with the
    // campaign that applied when the trace was measured.
    if let Some(standards) = outcome.standards.as_mut() {
        standards.aligned = crate::service::alignment::aligned_for(
            state,
            &rig.rig_id,
            tyre.class,
            measured_at,
            standards,
        )
        .await?;
        standards.r117_stage_2 = r117_verdict(tyre.class, standards);
    }
    Ok(Fitted {
        outcome,
        model,
        rig,
        tyre,
        trace_ids,
        windows,
        conditions,
        measured_at,
        reanalysis_of,
    })
}

/// Stores a fit made by [`fit_on`]; with `answer`, the request's idempotent answer, and with
/// `step`, a queued job's record of it, in the same transaction.
async fn store(
    state: &AppState,
    fitted: Fitted,
    created_by: &str,
    answer: Option<AnswerWith<'_, Fit>>,
    step: Option<JobStep<'_>>,
) -> ApiResult<Fit> {
    let fit = db::fits::insert(&state.db, new_fit(&fitted, created_by), answer, step).await?;
    tracing::info!(
        fit_id = fit.fit_id,
        model = fitted.model.as_str(),
        "fit stored"
    );
    Ok(fit)
}

/// The R117 stage 2 verdict of a fit's value: the aligned value where an alignment applies
/// (the network's scale), else the machine's reported value.
fn r117_verdict(
    class: crate::domain::TyreClass,
    standards: &crate::domain::fit::StandardsSummary,
) -> Option<crate::domain::fit::R117Verdict> {
    let limit = crate::estimate::standards::r117_stage_2_limit_n_per_kn(class)?;
    let (value, basis) = match &standards.aligned {
        Some(aligned) => (aligned.reported_n_per_kn, "aligned"),
        None => (standards.reported_n_per_kn, "machine"),
    };
    Some(crate::domain::fit::R117Verdict {
        limit_n_per_kn: limit,
        value_n_per_kn: value,
        basis: basis.to_owned(),
        pass: value <= limit,
    })
}

/// Checks the traces of a request (they exist, once each, of one tyre on one rig) without
/// reading their samples.
async fn check_traces(
    state: &AppState,
    trace_ids: &[i64],
) -> ApiResult<(Vec<TraceSummary>, Rig, Tyre)> {
    let mut issues = Vec::new();
    if trace_ids.is_empty() {
        issues.push(Issue::field("trace_ids", "give at least one trace id"));
    }
    if trace_ids.len() > MAX_TRACES_PER_FIT {
        // Refused whole, before any lookup: checking each id of a huge list helps nobody.
        return Err(ApiError::invalid(
            "The fit request names too many traces.",
            Issue::field(
                "trace_ids",
                format!(
                    "{} traces: one fit uses at most {MAX_TRACES_PER_FIT}",
                    trace_ids.len()
                ),
            ),
        ));
    }
    let mut seen = std::collections::HashSet::with_capacity(trace_ids.len());
    let mut summaries = Vec::with_capacity(trace_ids.len());
    for (i, &id) in trace_ids.iter().enumerate() {
        if !seen.insert(id) {
            issues.push(Issue::field(
                format!("trace_ids[{i}]"),
                format!("trace {id} is listed twice"),
            ));
            continue;
        }
        match db::traces::get(&state.db, id).await? {
            Some(summary) => summaries.push(summary),
            None => issues.push(Issue::field(
                format!("trace_ids[{i}]"),
                format!("there is no trace {id}"),
            )),
        }
    }
    if let Some(first) = summaries.first() {
        for other in &summaries[1..] {
            if other.meta.tyre_id != first.meta.tyre_id || other.meta.rig_id != first.meta.rig_id {
                issues.push(Issue::field(
                    "trace_ids",
                    format!(
                        "trace {} is tyre '{}' on rig '{}' but trace {} is tyre '{}' on rig '{}': one fit covers one tyre on one rig",
                        first.trace_id, first.meta.tyre_id, first.meta.rig_id, other.trace_id, other.meta.tyre_id, other.meta.rig_id
                    ),
                ));
            }
        }
    }
    let Some(first) = summaries.first().filter(|_| issues.is_empty()) else {
        return Err(ApiError::Validation {
            detail: "The fit request names traces that cannot be fitted together.".into(),
            issues,
        });
    };
    let rig = db::rigs::get(&state.db, &first.meta.rig_id)
        .await?
        .ok_or_else(|| {
            anyhow::anyhow!(
                "rig {} of trace {} vanished",
                first.meta.rig_id,
                first.trace_id
            )
        })?;
    let tyre = db::tyres::get(&state.db, &first.meta.tyre_id)
        .await?
        .ok_or_else(|| {
            anyhow::anyhow!(
                "tyre {} of trace {} vanished",
                first.meta.tyre_id,
                first.trace_id
            )
        })?;
    Ok((summaries, rig, tyre))
}

/// Cuts each trace to its window (a trace without one is used whole).
fn cut_to_windows(traces: &mut [FitTrace], windows: &[Option<[f64; 2]>]) -> ApiResult<()> {
    for (trace, window) in traces.iter_mut().zip(windows) {
        let Some([t0, t1]) = *window else { continue };
        let id = trace.summary.trace_id;
        trace.trace = trace.trace.window(t0, t1).ok_or_else(|| {
            ApiError::invalid(
                "A window is not valid.",
                Issue::field(
                    format!("window_s.{id}"),
                    format!(
                        "[{t0}, {t1}] s keeps fewer than {} samples of trace {id}: widen it",
                        crate::trace::MIN_SAMPLES
                    ),
                ),
            )
        })?;
    }
    Ok(())
}

/// The windows a stored fit used, in its trace order (`options.window_s`, by trace id).
pub fn stored_windows(fit: &Fit) -> Vec<Option<[f64; 2]>> {
    windows_by_trace(&fit.options, &fit.trace_ids)
}

/// The window of each of `trace_ids` in stored options (`window_s`, by trace id).
fn windows_by_trace(options: &serde_json::Value, trace_ids: &[i64]) -> Vec<Option<[f64; 2]>> {
    let by_id = options.get("window_s");
    trace_ids
        .iter()
        .map(|id| {
            let pair = by_id?.get(id.to_string())?.as_array()?;
            Some([pair.first()?.as_f64()?, pair.get(1)?.as_f64()?])
        })
        .collect()
}

/// The samples of checked traces.
async fn load_samples(state: &AppState, summaries: Vec<TraceSummary>) -> ApiResult<Vec<FitTrace>> {
    let mut traces = Vec::with_capacity(summaries.len());
    for summary in summaries {
        let trace = db::traces::samples(&state.blobs, &summary)
            .await?
            .ok_or_else(|| anyhow::anyhow!("trace {} has no samples", summary.trace_id))?;
        traces.push(FitTrace { summary, trace });
    }
    Ok(traces)
}

/// Loads the traces of a request with their samples, checking they share a tyre and a rig.
pub async fn load_traces(
    state: &AppState,
    trace_ids: &[i64],
) -> ApiResult<(Vec<FitTrace>, Rig, Tyre)> {
    let (summaries, rig, tyre) = check_traces(state, trace_ids).await?;
    Ok((load_samples(state, summaries).await?, rig, tyre))
}

/// A fit request as the client sent it.
pub struct FitRequest {
    /// The traces to fit, all of one tyre on one rig.
    pub trace_ids: Vec<i64>,
    /// The model; `None` for the one the traces' kind and rig call for.
    pub model: Option<Model>,
    /// The options as sent; read against the model once it is known.
    pub options: Option<serde_json::Value>,
    /// The part of each trace to fit; every trace whole when absent.
    pub window_s: Option<crate::domain::fit::WindowSpec>,
}

/// Fits the traces of a request with the model asked for (or the default one) and stores the
/// fit; under an `Idempotency-Key` (`lease`), together with the request's answer.
pub async fn create(
    state: &AppState,
    request: FitRequest,
    created_by: &str,
    lease: Option<&Lease>,
) -> ApiResult<Fit> {
    create_with(state, request, created_by, lease, None).await
}

/// [`create`] for the fit request at `step` of a queued job: the fit and the job's record of
/// it commit together, and only while the worker holds the job.
pub async fn create_in_job(
    state: &AppState,
    request: FitRequest,
    created_by: &str,
    step: JobStep<'_>,
) -> ApiResult<Fit> {
    create_with(state, request, created_by, None, Some(step)).await
}

async fn create_with(
    state: &AppState,
    request: FitRequest,
    created_by: &str,
    lease: Option<&Lease>,
    step: Option<JobStep<'_>>,
) -> ApiResult<Fit> {
    let (summaries, rig, tyre) = check_traces(state, &request.trace_ids).await?;
    let kind = summaries[0].meta.kind;
    let model = match request.model {
        Some(model) => model,
        None => default_model(kind, &rig.calibration).ok_or_else(|| {
            ApiError::invalid(
                "No model fits these traces.",
                Issue::field(
                    "model",
                    "name the model: pendulum, drum_coastdown or vehicle_coastdown",
                ),
            )
        })?,
    };
    let options = FitOptions::parse(model, request.options.as_ref()).map_err(|issues| {
        ApiError::Validation {
            detail: format!("The options are not {} options.", model.as_str()),
            issues,
        }
    })?;
    // Windows are checked against the traces' time ranges before a worker is taken.
    let windows = match &request.window_s {
        None => Vec::new(),
        Some(spec) => {
            let ranges: Vec<(i64, f64, f64)> = summaries
                .iter()
                .map(|s| (s.trace_id, s.t_start_s, s.t_start_s + s.duration_s))
                .collect();
            spec.resolve(&ranges)
                .map_err(|issues| ApiError::Validation {
                    detail: "A window is not valid.".into(),
                    issues,
                })?
        }
    };
    let (worker, traces) = worker_and_samples(state, summaries, &windows).await?;
    let job = FitJob {
        traces,
        rig,
        tyre,
        options,
        windows,
        replay: None,
    };
    let answer_for = |fit: &Fit| Answer::created(format!("/api/v1/fits/{}", fit.fit_id), fit);
    let answer = lease.map(|lease| AnswerWith {
        lease,
        answer: &answer_for,
        is_final: true,
    });
    fit_and_store_on(state, worker, job, created_by, answer, step).await
}

/// A fit worker, then the traces' samples cut to `windows`: the worker first, so a request
/// waiting for a worker holds no samples.
async fn worker_and_samples(
    state: &AppState,
    summaries: Vec<TraceSummary>,
    windows: &[Option<[f64; 2]>],
) -> ApiResult<(crate::state::FitWorker, Vec<FitTrace>)> {
    let worker = state.fit_worker().await?;
    let mut traces = load_samples(state, summaries).await?;
    cut_to_windows(&mut traces, windows)?;
    Ok((worker, traces))
}

/// Fits the traces of a stored fit again with this server's estimator, as the fit request
/// at `step` of a re-analysis job, and stores the new fit beside the old one (which is never
/// changed). The new fit uses what the old one used: its traces cut to the same windows, its
/// options, the rig calibration it recorded (`rig_snapshot`) and the parasitic calibration it
/// subtracted; so the two differ by the estimator alone.
pub async fn reanalyse_in_job(
    state: &AppState,
    source_fit_id: i64,
    created_by: &str,
    step: JobStep<'_>,
) -> ApiResult<Fit> {
    let fitted = reanalysis_fitted(state, source_fit_id).await?;
    store_in_job(state, fitted, created_by, step).await
}

/// Stores a fit made for the step `step` of a queued job, with the job's record of it.
pub async fn store_in_job(
    state: &AppState,
    fitted: Fitted,
    created_by: &str,
    step: JobStep<'_>,
) -> ApiResult<Fit> {
    store(state, fitted, created_by, None, Some(step)).await
}

/// Stores fits made for consecutive steps of a queued job in one transaction (see
/// [`db::fits::insert_in_job`]), each with the job's record of it; returns the new fits' ids.
pub async fn store_batch_in_job(
    state: &AppState,
    batch: &[(Fitted, JobStep<'_>)],
    created_by: &str,
) -> ApiResult<Vec<i64>> {
    let rows: Vec<(NewFit<'_>, JobStep<'_>)> = batch
        .iter()
        .map(|(fitted, step)| (new_fit(fitted, created_by), *step))
        .collect();
    let ids = db::fits::insert_in_job(&state.db, &rows).await?;
    tracing::info!(fits = ids.len(), "fits stored in one transaction");
    Ok(ids)
}

/// What [`db::fits`] writes of a fit made.
fn new_fit<'a>(fitted: &'a Fitted, created_by: &'a str) -> NewFit<'a> {
    NewFit {
        outcome: &fitted.outcome,
        model: fitted.model,
        tyre_id: &fitted.tyre.tyre_id,
        rig_id: &fitted.rig.rig_id,
        rig_snapshot: &fitted.rig.calibration,
        trace_ids: &fitted.trace_ids,
        windows: &fitted.windows,
        conditions: fitted.conditions,
        measured_at: &fitted.measured_at,
        created_by,
        reanalysis_of: fitted.reanalysis_of,
    }
}

/// The re-analysis of a stored fit, made and not stored (see [`reanalyse_in_job`]): a job runs
/// several at once on the fit workers and stores them in order.
pub async fn reanalysis_fitted(state: &AppState, source_fit_id: i64) -> ApiResult<Fitted> {
    let source = db::fits::replay_source(&state.db, source_fit_id)
        .await?
        .ok_or_else(|| {
            ApiError::invalid(
                "The fit to re-analyse was deleted.",
                Issue::field(
                    "fit_id",
                    format!("fit {source_fit_id} was deleted after the re-analysis was queued"),
                ),
            )
        })?;
    let (summaries, mut rig, tyre) = check_traces(state, &source.trace_ids).await?;
    rig.calibration = source.rig_snapshot.clone();
    let (options, parasitic) =
        FitOptions::replay(source.model, &source.options).map_err(|issues| {
            ApiError::Validation {
                detail: format!(
                    "The options fit {source_fit_id} was made with are not accepted by this version of the {} model.",
                    source.model.as_str()
                ),
                issues,
            }
        })?;
    let mut windows = windows_by_trace(&source.options, &source.trace_ids);
    if windows.iter().all(Option::is_none) {
        windows.clear();
    }
    let (worker, traces) = worker_and_samples(state, summaries, &windows).await?;
    let job = FitJob {
        traces,
        rig,
        tyre,
        options,
        windows,
        replay: Some(Replay {
            fit_id: source_fit_id,
            parasitic,
        }),
    };
    fit_on(state, worker, job).await
}

/// Stored fits, newest first, one page.
pub async fn list(
    state: &AppState,
    filter: &db::fits::FitFilter,
    page: &db::Page<i64>,
) -> ApiResult<Vec<db::fits::FitListItem>> {
    Ok(db::fits::list(&state.db, filter, page).await?)
}

/// A stored fit.
pub async fn get(state: &AppState, fit_id: FitId) -> ApiResult<Fit> {
    db::fits::get(&state.db, fit_id.get())
        .await?
        .ok_or(ApiError::NotFound {
            what: FitId::WHAT,
            id: fit_id.to_string(),
        })
}

/// A stored fit with the traces it was made from (those still stored), for its figures.
pub async fn with_traces(
    state: &AppState,
    fit_id: FitId,
) -> ApiResult<(Fit, Vec<crate::trace::Trace>)> {
    let fit = get(state, fit_id).await?;
    let windows = stored_windows(&fit);
    let mut traces = Vec::with_capacity(fit.trace_ids.len());
    for (trace_id, window) in fit.trace_ids.iter().zip(&windows) {
        let summary = db::traces::get(&state.db, *trace_id).await?;
        let Some(summary) = summary else { continue };
        if let Some(trace) = db::traces::samples(&state.blobs, &summary).await? {
            // The figures show what the fit used: a windowed trace as cut.
            let trace = match window {
                Some([t0, t1]) => trace.window(*t0, *t1).unwrap_or(trace),
                None => trace,
            };
            traces.push(trace);
        }
    }
    Ok((fit, traces))
}

/// The fits made from a trace.
pub async fn ids_for_trace(state: &AppState, trace_id: TraceId) -> ApiResult<Vec<i64>> {
    Ok(db::fits::ids_for_trace(&state.db, trace_id.get()).await?)
}

/// Deletes a fit (soft: it leaves the tyre's history; the record is kept).
pub async fn delete(state: &AppState, fit_id: FitId, by: &str) -> ApiResult<()> {
    if !db::fits::soft_delete(&state.db, fit_id.get(), by).await? {
        return Err(ApiError::NotFound {
            what: FitId::WHAT,
            id: fit_id.to_string(),
        });
    }
    tracing::info!(fit_id = fit_id.get(), by, "fit soft-deleted");
    Ok(())
}
