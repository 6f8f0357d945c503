//! Batches of fits as queued jobs: a client queues many fit requests at once (a list, or every
//! trace of a tyre), is answered 202 with the job's address, and polls it; any instance's
//! workers take the job from the queue in the database and store each fit as it is made.
//!
//! A worker renews its lease while it works. If its instance dies, the lease runs out and
//! another worker (on this instance or another) takes the job over and goes on from the first
//! fit request without an outcome; each outcome commits with its fit, under the lease, so none
//! is made twice.

use std::time::Duration;

use serde::{Deserialize, Serialize};
use utoipa::ToSchema;

use crate::db::idempotency::{Answer, AnswerWith, Lease};
use crate::db::jobs::{Claimed, Job, JobItem, JobLease, JobState, JobStep};
use crate::db::{self, Page, traces::TraceFilter};
use crate::domain::fit::Model;
use crate::error::{ApiError, ApiResult};
use crate::issue::Issue;
use crate::service::fits;
use crate::state::AppState;

/// Most fit requests one job may hold.
pub const MAX_JOB_FITS: usize = 10_000;

/// How often an idle worker looks at the queue for jobs another instance queued (a job queued
/// on this instance wakes its workers at once).
const IDLE_POLL: Duration = Duration::from_secs(1);

/// Claims in a row without progress after which the fit request the job is stuck at is given
/// up (its outcome a problem) instead of being run again.
const MAX_STALLS: i64 = 2;

/// Times a fit request is tried again after a failure of the server's (busy workers, a busy
/// database, a blob store that did not answer) before its problem is recorded as its outcome.
const TRANSIENT_RETRIES: u32 = 5;

/// One fit request of a job, as queued.
#[derive(Debug, Clone, Serialize, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct QueuedFit {
    /// The traces to fit together, all of one tyre on one rig.
    pub trace_ids: Vec<i64>,
    /// The model; the traces' default when absent.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub model: Option<Model>,
    /// The model's options, as for `POST /api/v1/fits`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    #[schema(value_type = Option<Object>)]
    pub options: Option<serde_json::Value>,
    /// The part of each trace to fit, as for `POST /api/v1/fits`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub window_s: Option<crate::domain::fit::WindowSpec>,
}

/// What a job is to fit: a list of fit requests, or every stored trace of one tyre, each on
/// its own.
#[derive(Debug, Clone)]
pub enum JobRequest {
    /// These fit requests, in order.
    Fits(Vec<QueuedFit>),
    /// Every stored trace of the tyre, each fitted on its own with `model` (or its default)
    /// and `options`.
    Tyre {
        /// The tyre.
        tyre_id: String,
        /// The model for every trace; each trace's default when absent.
        model: Option<Model>,
        /// The options for every fit.
        options: Option<serde_json::Value>,
    },
}

/// What is stored as a job's request: fit requests, or (a re-analysis) the fits to fit again.
#[derive(Debug, Default, Serialize, Deserialize)]
struct Stored {
    #[serde(default)]
    fits: Vec<QueuedFit>,
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    reanalyse: Vec<i64>,
}

/// One step of a job.
enum Step {
    /// A fit request.
    Fit(QueuedFit),
    /// Fit the traces of this stored fit again.
    Reanalyse(i64),
}

/// The fits a re-analysis job re-analyses, in its order; `None` for a job of fit requests
/// (or one whose request cannot be read).
pub(crate) fn reanalysed_fits(request: &serde_json::Value) -> Option<Vec<i64>> {
    let stored: Stored = serde_json::from_value(request.clone()).ok()?;
    (!stored.reanalyse.is_empty()).then_some(stored.reanalyse)
}

/// Queues a re-analysis of these fits (each is fitted again and stored as a new fit) and
/// wakes this instance's workers.
pub(crate) async fn enqueue_reanalysis(
    state: &AppState,
    fit_ids: Vec<i64>,
    created_by: &str,
    answer: Option<AnswerWith<'_, Job>>,
) -> ApiResult<Job> {
    let total = fit_ids.len();
    let stored = serde_json::to_value(Stored {
        fits: Vec::new(),
        reanalyse: fit_ids,
    })
    .map_err(|err| anyhow::anyhow!("job request as JSON: {err}"))?;
    let job = db::jobs::enqueue(&state.db, &stored, total, created_by, answer).await?;
    tracing::info!(job_id = job.job_id, fits = total, "re-analysis queued");
    state.jobs_wake.notify_waiters();
    Ok(job)
}

/// A job with its outcomes so far and an estimate of when it ends.
#[derive(Debug, Clone, Serialize, ToSchema)]
pub struct JobView {
    /// The job.
    #[serde(flatten)]
    pub job: Job,
    /// Seconds until every fit request has its outcome, at the rate so far; absent before the
    /// first outcome and once the job has ended.
    pub eta_s: Option<f64>,
    /// The outcome of each fit request done so far, in order.
    pub items: Vec<JobItem>,
}

/// The job's address.
pub fn job_location(job: &Job) -> String {
    format!("/api/v1/jobs/{}", job.job_id)
}

/// Queues a job and wakes this instance's workers. Under an `Idempotency-Key` (`lease`) the
/// answer is stored with the job, so a retry gets the same job.
pub async fn enqueue(
    state: &AppState,
    request: JobRequest,
    created_by: &str,
    lease: Option<&Lease>,
) -> ApiResult<Job> {
    let fits = match request {
        JobRequest::Fits(fits) => fits,
        JobRequest::Tyre {
            tyre_id,
            model,
            options,
        } => tyre_fits(state, &tyre_id, model, options).await?,
    };
    check(&fits)?;
    let total = fits.len();
    let stored = serde_json::to_value(Stored {
        fits,
        reanalyse: Vec::new(),
    })
    .map_err(|err| anyhow::anyhow!("job request as JSON: {err}"))?;
    let answer_for = |job: &Job| Answer::accepted(job_location(job), job);
    let answer = lease.map(|lease| AnswerWith {
        lease,
        answer: &answer_for,
        is_final: true,
    });
    let job = db::jobs::enqueue(&state.db, &stored, total, created_by, answer).await?;
    tracing::info!(job_id = job.job_id, fits = total, "job queued");
    state.jobs_wake.notify_waiters();
    Ok(job)
}

/// The fit requests of "every trace of this tyre".
async fn tyre_fits(
    state: &AppState,
    tyre_id: &str,
    model: Option<Model>,
    options: Option<serde_json::Value>,
) -> ApiResult<Vec<QueuedFit>> {
    if db::tyres::get(&state.db, tyre_id).await?.is_none() {
        return Err(ApiError::invalid(
            "The job names a tyre that is not registered.",
            Issue::field("tyre_id", format!("there is no tyre '{tyre_id}'")),
        ));
    }
    let filter = TraceFilter {
        tyre_id: Some(tyre_id.to_owned()),
        ..TraceFilter::default()
    };
    let mut fits = Vec::new();
    let mut after = None;
    loop {
        let page = db::traces::list(&state.db, &filter, &Page { after, limit: 500 }).await?;
        let Some(last) = page.last() else { break };
        after = Some(last.trace_id);
        fits.extend(page.iter().map(|trace| QueuedFit {
            trace_ids: vec![trace.trace_id],
            model,
            options: options.clone(),
            window_s: None,
        }));
        if fits.len() > MAX_JOB_FITS {
            break;
        }
    }
    // Oldest first, as the runs were made.
    fits.reverse();
    Ok(fits)
}

/// What can be checked before the job is queued; each fit request's own checks run when a
/// worker takes it, and their problems become its outcome.
fn check(fits: &[QueuedFit]) -> ApiResult<()> {
    if fits.is_empty() {
        return Err(ApiError::invalid(
            "The job has nothing to fit.",
            Issue::field(
                "fits",
                "give at least one fit request, or a tyre that has traces",
            ),
        ));
    }
    if fits.len() > MAX_JOB_FITS {
        return Err(ApiError::invalid(
            "The job holds too many fit requests.",
            Issue::field(
                "fits",
                format!(
                    "{} fit requests: a job holds at most {MAX_JOB_FITS}; split it",
                    fits.len()
                ),
            ),
        ));
    }
    let issues: Vec<Issue> = fits
        .iter()
        .enumerate()
        .filter(|(_, fit)| fit.trace_ids.is_empty())
        .map(|(i, _)| Issue::field(format!("fits[{i}].trace_ids"), "give at least one trace id"))
        .collect();
    if issues.is_empty() {
        Ok(())
    } else {
        Err(ApiError::Validation {
            detail: "Some fit requests of the job name no traces.".into(),
            issues,
        })
    }
}

/// A job with its outcomes so far.
pub async fn get(state: &AppState, job_id: i64) -> ApiResult<JobView> {
    let job = db::jobs::get(&state.db, job_id)
        .await?
        .ok_or(ApiError::NotFound {
            what: "job",
            id: job_id.to_string(),
        })?;
    let items = db::jobs::items(&state.db, job_id).await?;
    let eta_s = match (job.state, job.started_at) {
        (JobState::Running, Some(started)) if job.done > 0 => {
            let elapsed =
                crate::timestamp::Timestamp::now().unix_seconds() - started.unix_seconds();
            Some(elapsed.max(0.0) / job.done as f64 * (job.total - job.done) as f64)
        }
        _ => None,
    };
    Ok(JobView { job, eta_s, items })
}

/// The job queue's depth for `/metrics`; zeros (and a log line) when the database does not
/// answer, so that a scrape still gets the other series.
pub async fn queue_depth(state: &AppState) -> db::jobs::QueueDepth {
    db::jobs::depth(&state.db, state.config.job_lease_s)
        .await
        .unwrap_or_else(|err| {
            tracing::warn!(%err, "cannot read the job queue for /metrics");
            db::jobs::QueueDepth::default()
        })
}

/// Starts `--fit-workers` workers that take jobs from the queue until the process ends.
pub fn spawn_workers(state: &AppState) {
    if state.config.fit_workers > 0
        && let crate::db::Db::Postgres(pool) = &state.db
    {
        spawn_listener(pool.clone(), state.jobs_wake.clone());
    }
    let instance = format!("{}-{:08x}", std::process::id(), rand::random::<u32>());
    for worker in 0..state.config.fit_workers {
        let state = state.clone();
        let holder = format!("{instance}-w{worker}");
        tokio::spawn(async move { work(state, holder).await });
    }
}

/// Wakes this instance's workers when any instance queues a job (PostgreSQL's
/// `LISTEN`/`NOTIFY`). The poll every second stays as the fallback: a notification sent while
/// the listener reconnects is lost, and the poll finds that job.
fn spawn_listener(pool: sqlx::PgPool, wake: std::sync::Arc<tokio::sync::Notify>) {
    tokio::spawn(async move {
        loop {
            if let Err(err) = relay(&pool, &wake).await {
                tracing::warn!(%err, "job notifications lost; listening again in 1 s (the queue is polled meanwhile)");
            }
            tokio::time::sleep(Duration::from_secs(1)).await;
        }
    });
}

/// Passes every job notification on to the workers, until the connection fails.
async fn relay(pool: &sqlx::PgPool, wake: &tokio::sync::Notify) -> Result<(), sqlx::Error> {
    let mut listener = sqlx::postgres::PgListener::connect_with(pool).await?;
    listener.listen(db::jobs::JOBS_CHANNEL).await?;
    loop {
        listener.recv().await?;
        wake.notify_waiters();
    }
}

async fn work(state: AppState, holder: String) {
    let lease_s = state.config.job_lease_s;
    loop {
        // Registered before the queue is read, so a job queued in between still wakes us.
        let woken = state.jobs_wake.notified();
        match db::jobs::claim(&state.db, &holder, lease_s).await {
            Ok(Some(claimed)) => {
                let job_id = claimed.job.job_id;
                tracing::info!(
                    job_id,
                    holder,
                    attempt = claimed.job.attempts,
                    "job claimed"
                );
                run(&state, claimed).await;
                continue;
            }
            Ok(None) => {}
            Err(err) => tracing::warn!(%err, "cannot read the job queue; trying again"),
        }
        tokio::select! {
            () = woken => {}
            () = tokio::time::sleep(IDLE_POLL) => {}
        }
    }
}

/// Renews a job's lease every third of its length until dropped.
struct Renewer(tokio::task::JoinHandle<()>);

impl Renewer {
    fn start(state: &AppState, lease: &JobLease) -> Self {
        let (db, lease) = (state.db.clone(), lease.clone());
        let every = Duration::from_secs(u64::from(lease.seconds).max(3) / 3);
        Self(tokio::spawn(async move {
            loop {
                tokio::time::sleep(every).await;
                match db::jobs::renew(&db, &lease).await {
                    Ok(true) => {}
                    Ok(false) => break,
                    Err(err) => {
                        tracing::warn!(%err, job_id = lease.job_id, "cannot renew a job's lease")
                    }
                }
            }
        }))
    }
}

impl Drop for Renewer {
    fn drop(&mut self) {
        self.0.abort();
    }
}

async fn run(state: &AppState, claimed: Claimed) {
    let Claimed {
        job,
        request,
        lease,
    } = claimed;
    let _renewer = Renewer::start(state, &lease);
    let steps: Vec<Step> = match serde_json::from_value::<Stored>(request) {
        Ok(stored) if stored.reanalyse.is_empty() => {
            stored.fits.into_iter().map(Step::Fit).collect()
        }
        Ok(stored) => stored.reanalyse.into_iter().map(Step::Reanalyse).collect(),
        Err(err) => {
            let problem =
                serde_json::json!({ "detail": format!("the stored job cannot be read: {err}") });
            if let Err(err) = db::jobs::fail(&state.db, &lease, &problem).await {
                tracing::error!(%err, job_id = job.job_id, "cannot mark a job failed");
            }
            return;
        }
    };
    if steps.is_empty() {
        if let Err(err) = db::jobs::finish_empty(&state.db, &lease).await {
            tracing::error!(%err, job_id = job.job_id, "cannot close an empty job");
        }
        return;
    }
    let start = usize::try_from(job.done).unwrap_or(usize::MAX);
    // A re-analysis keeps fits in flight ahead of the step being stored: they run in
    // parallel on the fit workers, and are stored in order, those already made together in
    // one transaction (the queue records step `done` next). Fit requests run one at a time,
    // as each may be heavy.
    let reanalysed: Vec<Option<i64>> = steps
        .iter()
        .map(|step| match step {
            Step::Reanalyse(id) => Some(*id),
            Step::Fit(_) => None,
        })
        .collect();
    let ahead_of_store = state.config.fit_workers.max(1) + STORE_BATCH;
    let limit = Duration::from_secs(state.config.request_timeout_s.max(1));
    let mut ahead = Ahead::default();
    // The step a crashed worker is given up on is never made ahead.
    let mut next_spawn = if job.stalls >= MAX_STALLS {
        start.saturating_add(1)
    } else {
        start
    };
    let mut position = start;
    while position < steps.len() {
        let step = JobStep {
            lease: &lease,
            position: position as i64,
        };
        if position == start && job.stalls >= MAX_STALLS {
            // Its workers died on it every time: given up, so that the job goes on.
            let problem = serde_json::json!({
                "type": "urn:rrlab:problem:fit-abandoned",
                "title": "Fit request abandoned",
                "status": 500,
                "detail": format!(
                    "the worker running this fit request stopped {} times in a row (its instance \
                     crashed or was killed); it was given up so that the rest of the job could run",
                    job.stalls + 1
                ),
            });
            tracing::error!(
                job_id = job.job_id,
                position,
                "fit request abandoned after repeated worker deaths"
            );
            match db::jobs::record_refusal(&state.db, step, &problem).await {
                Ok(()) => {
                    position += 1;
                    continue;
                }
                Err(err) => {
                    tracing::error!(%err, job_id = job.job_id, "cannot record an abandoned fit request");
                    return;
                }
            }
        }
        let still_ours = if let Step::Reanalyse(_) = steps[position] {
            while next_spawn < reanalysed.len() && next_spawn < position + ahead_of_store {
                if let Some(id) = reanalysed[next_spawn] {
                    let state = state.clone();
                    ahead.0.insert(
                        next_spawn,
                        tokio::spawn(async move {
                            tokio::time::timeout(limit, fits::reanalysis_fitted(&state, id))
                                .await
                                .ok()?
                                .ok()
                        }),
                    );
                }
                next_spawn += 1;
            }
            // This step's fit, then the following ones that are made already.
            let mut batch = Vec::new();
            let mut next = position;
            while batch.len() < STORE_BATCH && next < steps.len() {
                let ready = ahead
                    .0
                    .get(&next)
                    .is_some_and(|h| next == position || h.is_finished());
                let Some(handle) = ready.then(|| ahead.0.remove(&next)).flatten() else {
                    break;
                };
                let Some(fitted) = handle.await.ok().flatten() else {
                    break;
                };
                batch.push((
                    fitted,
                    JobStep {
                        lease: &lease,
                        position: next as i64,
                    },
                ));
                next += 1;
            }
            match store_batch(state, &job, batch).await {
                // A fit that was not made ahead (refused, busy, timed out) is run again on its
                // own, which records its problem or retries it.
                BatchStored::Nothing => {
                    let ours = run_one(state, &job, &steps[position], step).await;
                    position += 1;
                    ours
                }
                BatchStored::Upto(end) => {
                    position = end;
                    true
                }
                BatchStored::LeaseLost => false,
            }
        } else {
            let ours = run_one(state, &job, &steps[position], step).await;
            position += 1;
            ours
        };
        if !still_ours {
            tracing::warn!(
                job_id = job.job_id,
                "job taken over by another worker; leaving it"
            );
            return;
        }
    }
    tracing::info!(job_id = job.job_id, total = job.total, "job done");
}

/// Most fits of a re-analysis stored in one transaction.
const STORE_BATCH: usize = 32;

/// What [`store_batch`] stored.
enum BatchStored {
    /// Nothing: the batch was empty (the step's fit was not made ahead).
    Nothing,
    /// The steps before this position are done (the one at it, if any of the batch, was not
    /// stored and is run again on its own).
    Upto(usize),
    /// The job is no longer this worker's.
    LeaseLost,
}

/// Stores a batch of fits made ahead for consecutive steps in one transaction; when that
/// fails for another reason than a lost lease, stores them one at a time, up to the first that
/// fails: the job's loop then runs that step (and the rest) again on its own, which retries
/// it or records its problem.
async fn store_batch(
    state: &AppState,
    job: &Job,
    batch: Vec<(fits::Fitted, JobStep<'_>)>,
) -> BatchStored {
    let Some(first) = batch.first().map(|(_, step)| step.position) else {
        return BatchStored::Nothing;
    };
    let end = usize::try_from(first).unwrap_or(usize::MAX) + batch.len();
    match fits::store_batch_in_job(state, &batch, &job.created_by).await {
        Ok(_) => return BatchStored::Upto(end),
        Err(ApiError::KeyInUse(_)) => return BatchStored::LeaseLost,
        Err(err) => {
            tracing::warn!(%err, job_id = job.job_id, fits = batch.len(), "a batch of fits could not be stored; storing them one at a time");
        }
    }
    for (fitted, step) in batch {
        match fits::store_in_job(state, fitted, &job.created_by, step).await {
            Ok(_) => {}
            Err(ApiError::KeyInUse(_)) => return BatchStored::LeaseLost,
            Err(_) => {
                return BatchStored::Upto(usize::try_from(step.position).unwrap_or(usize::MAX));
            }
        }
    }
    BatchStored::Upto(end)
}

/// Fits made ahead of the step being stored, by position; aborted when the job is left.
#[derive(Default)]
struct Ahead(std::collections::HashMap<usize, tokio::task::JoinHandle<Option<fits::Fitted>>>);

impl Drop for Ahead {
    fn drop(&mut self) {
        for handle in self.0.values() {
            handle.abort();
        }
    }
}

/// Runs one fit request of a held job and records its outcome; false when the job is no
/// longer this worker's.
async fn run_one(state: &AppState, job: &Job, fit: &Step, step: JobStep<'_>) -> bool {
    let mut tries = 0;
    loop {
        // A fit that never ends would hold the job (its lease renewed) for ever.
        let limit = Duration::from_secs(state.config.request_timeout_s.max(1));
        let outcome = match fit {
            Step::Fit(fit) => {
                let request = fits::FitRequest {
                    trace_ids: fit.trace_ids.clone(),
                    model: fit.model,
                    options: fit.options.clone(),
                    window_s: fit.window_s.clone(),
                };
                tokio::time::timeout(
                    limit,
                    fits::create_in_job(state, request, &job.created_by, step),
                )
                .await
            }
            Step::Reanalyse(fit_id) => {
                tokio::time::timeout(
                    limit,
                    fits::reanalyse_in_job(state, *fit_id, &job.created_by, step),
                )
                .await
            }
        };
        let err = match outcome {
            Ok(Ok(_)) => return true,
            Ok(Err(ApiError::KeyInUse(_))) => return false,
            Ok(Err(err)) => err,
            Err(_) => ApiError::Timeout(limit.as_secs()),
        };
        let transient = matches!(
            err,
            ApiError::Busy(_) | ApiError::DatabaseBusy | ApiError::BlobStore(_)
        );
        if transient && tries < TRANSIENT_RETRIES {
            tries += 1;
            tokio::time::sleep(Duration::from_secs(1 << tries.min(4))).await;
            continue;
        }
        let problem = serde_json::to_value(err.problem())
            .unwrap_or_else(|err| serde_json::json!({ "detail": err.to_string() }));
        return match db::jobs::record_refusal(&state.db, step, &problem).await {
            Ok(()) => true,
            Err(db::DbError::LeaseLost) => false,
            Err(err) => {
                // The outcome could not be stored; the lease will run out and another worker
                // will try this fit request again.
                tracing::error!(%err, job_id = job.job_id, "cannot record a fit request's outcome");
                false
            }
        };
    }
}
