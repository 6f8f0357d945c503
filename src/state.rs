//! What every handler and service function can reach: the database, the configuration and
//! the bounded pool of fit workers.

use std::sync::Arc;
use std::time::Duration;

use crate::config::Config;
use crate::error::{ApiError, ApiResult};

/// How long a fit waits for a free worker before the server answers 503.
const FIT_QUEUE_WAIT: Duration = Duration::from_secs(10);

/// What every handler can reach.
#[derive(Clone)]
pub struct AppState {
    /// The database pool.
    pub db: crate::db::Db,
    /// The configuration the server started with.
    pub config: Arc<Config>,
    /// Bounds the fits running at once: a fit is CPU-bound, so more than the cores only queue.
    pub fit_workers: Arc<tokio::sync::Semaphore>,
    /// Failed token checks per client address (the back-off against guessing).
    pub failed_tokens: Arc<crate::auth::FailedTokens>,
    /// What `/metrics` reports.
    pub metrics: Arc<crate::metrics::Metrics>,
    /// Where raw traces and samples are kept (`--blob-store`).
    pub blobs: crate::db::blobs::Blobs,
    /// Wakes this instance's job workers when a job is queued here.
    pub jobs_wake: Arc<tokio::sync::Notify>,
}

impl AppState {
    /// State over an open database, with the blob store the configuration names.
    pub fn new(db: crate::db::Db, config: Config) -> anyhow::Result<Self> {
        let workers = std::thread::available_parallelism().map_or(2, std::num::NonZeroUsize::get);
        anyhow::ensure!(
            config.blob_grace_s > config.request_timeout_s,
            "--blob-grace-s ({} s) must exceed --request-timeout-s ({} s): the sweeper could \
             otherwise remove a blob that a running upload is about to refer to",
            config.blob_grace_s,
            config.request_timeout_s
        );
        let blobs = crate::db::blobs::Blobs::open(
            &config.blob_store,
            db.clone(),
            Duration::from_secs(config.request_timeout_s.max(1)),
        )?;
        Ok(Self {
            blobs,
            jobs_wake: Arc::new(tokio::sync::Notify::new()),
            db,
            config: Arc::new(config),
            fit_workers: Arc::new(tokio::sync::Semaphore::new(workers)),
            failed_tokens: Arc::new(crate::auth::FailedTokens::default()),
            metrics: Arc::new(crate::metrics::Metrics::default()),
        })
    }

    /// A fit worker, waiting [`FIT_QUEUE_WAIT`] for one to be free, then 503. Take it before
    /// loading a fit's samples: a request queued for a worker then holds no samples, so
    /// memory is bounded by the workers, not by the requests waiting.
    pub async fn fit_worker(&self) -> ApiResult<FitWorker> {
        self.metrics.fits_waiting.inc();
        let permit =
            tokio::time::timeout(FIT_QUEUE_WAIT, self.fit_workers.clone().acquire_owned()).await;
        self.metrics.fits_waiting.dec();
        let permit = permit
            .map_err(|_| ApiError::Busy(5))?
            .map_err(|err| anyhow::anyhow!("fit worker pool closed: {err}"))?;
        Ok(FitWorker {
            permit,
            metrics: self.metrics.clone(),
        })
    }

    /// Runs CPU-bound estimation off the async runtime, at most one job per fit worker; waits
    /// [`FIT_QUEUE_WAIT`] for a free worker, then answers 503.
    pub async fn run_blocking<T: Send + 'static>(
        &self,
        job: impl FnOnce() -> T + Send + 'static,
    ) -> ApiResult<T> {
        self.fit_worker().await?.run(job).await
    }
}

/// Caps glibc's malloc arenas at the number of cores (glibc's default is eight per core).
/// Call first thing in `main`, before any thread starts.
///
/// A fit of a long trace allocates several times its samples on whichever blocking thread
/// runs it, and its sample blob is read on a database thread. glibc serves each thread from
/// an arena of its own and keeps what is freed there, so with the default cap the server's
/// memory grew with the number of threads that had ever run a fit, not with the fits running:
/// 24 queued fits of a 1M-sample trace on two workers peaked 373–408 MiB above idle and kept
/// 269 MiB afterwards; with the cap, 131 MiB and 19 MiB (`benches/limits_rss.sh`).
pub fn bound_allocator_arenas() {
    #[cfg(all(target_os = "linux", target_env = "gnu"))]
    {
        let cores = std::thread::available_parallelism().map_or(2, std::num::NonZero::get);
        let arenas = libc::c_int::try_from(cores.max(2)).unwrap_or(libc::c_int::MAX);
        // SAFETY: mallopt only sets an allocator parameter; called before threads exist.
        unsafe {
            libc::mallopt(libc::M_ARENA_MAX, arenas);
        }
    }
}

/// Gives the memory a finished fit freed back to the operating system: `malloc_trim`
/// releases the free pages of every arena, so a fit's working memory does not stay resident
/// once it is done.
fn return_freed_memory() {
    #[cfg(all(target_os = "linux", target_env = "gnu"))]
    // SAFETY: malloc_trim only returns free pages to the kernel; it touches no live allocation.
    unsafe {
        libc::malloc_trim(0);
    }
}

/// One of the bounded fit workers, held until its job is done.
pub struct FitWorker {
    permit: tokio::sync::OwnedSemaphorePermit,
    metrics: Arc<crate::metrics::Metrics>,
}

impl FitWorker {
    /// Runs `job` on a blocking thread; the worker is free again when it returns.
    pub async fn run<T: Send + 'static>(
        self,
        job: impl FnOnce() -> T + Send + 'static,
    ) -> ApiResult<T> {
        let (permit, metrics) = (self.permit, self.metrics);
        metrics.fits_running.inc();
        let running = metrics.clone();
        tokio::task::spawn_blocking(move || {
            let _permit = permit;
            let answer = job();
            running.fits_running.dec();
            return_freed_memory();
            answer
        })
        .await
        .map_err(|err| ApiError::Internal(anyhow::anyhow!("fit task failed: {err}")))
    }
}
