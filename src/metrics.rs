//! What an operator scrapes at `/metrics`: requests and their latency per route and status,
//! fit durations per model, the fit queue, database pool use and upload bytes, in the
//! OpenMetrics text format (which Prometheus reads). One registry per server, so servers in
//! one process (the tests) do not mix their counts.

use prometheus_client::encoding::EncodeLabelSet;
use prometheus_client::metrics::counter::Counter;
use prometheus_client::metrics::family::Family;
use prometheus_client::metrics::gauge::Gauge;
use prometheus_client::metrics::histogram::{Histogram, exponential_buckets};
use prometheus_client::registry::Registry;

/// The labels of a request.
#[derive(Clone, Debug, Hash, PartialEq, Eq, EncodeLabelSet)]
pub struct RequestLabels {
    /// HTTP method.
    pub method: String,
    /// The route template (`/api/v1/traces/{trace_id}`), or `unmatched`: never the raw path,
    /// so ids do not make one series each.
    pub route: String,
    /// HTTP status code.
    pub status: u16,
}

/// The label of a fit.
#[derive(Clone, Debug, Hash, PartialEq, Eq, EncodeLabelSet)]
pub struct ModelLabels {
    /// `pendulum`, `drum_coastdown` or `vehicle_coastdown`.
    pub model: String,
}

type HistogramMaker = fn() -> Histogram;

fn latency_histogram() -> Histogram {
    // 1 ms to about 65 s.
    Histogram::new(exponential_buckets(0.001, 2.0, 17))
}

fn fit_histogram() -> Histogram {
    // 1 ms to about 130 s.
    Histogram::new(exponential_buckets(0.001, 2.0, 18))
}

/// The server's metrics.
pub struct Metrics {
    registry: Registry,
    /// Requests answered, by method, route and status.
    pub requests: Family<RequestLabels, Counter>,
    /// Their latency, seconds.
    pub latency: Family<RequestLabels, Histogram, HistogramMaker>,
    /// Fit durations on a worker, seconds, by model.
    pub fit_seconds: Family<ModelLabels, Histogram, HistogramMaker>,
    /// Fit requests waiting for a worker.
    pub fits_waiting: Gauge,
    /// Fits running on a worker.
    pub fits_running: Gauge,
    /// Bytes of stored uploads.
    pub upload_bytes: Counter,
    /// Open database connections.
    pub db_connections: Gauge,
    /// Of those, idle.
    pub db_idle: Gauge,
    /// Fit jobs waiting for a worker, across every instance sharing the database.
    pub jobs_queued: Gauge,
    /// Fit jobs a worker holds, across every instance.
    pub jobs_running: Gauge,
    /// Seconds since the stalest held job's lease was last renewed; near the lease length
    /// means its worker is stuck or its instance died.
    pub job_lease_age: Gauge<f64, std::sync::atomic::AtomicU64>,
}

impl Default for Metrics {
    fn default() -> Self {
        let mut registry = Registry::with_prefix("rrlab");
        let requests = Family::<RequestLabels, Counter>::default();
        let latency = Family::<RequestLabels, Histogram, HistogramMaker>::new_with_constructor(
            latency_histogram,
        );
        let fit_seconds =
            Family::<ModelLabels, Histogram, HistogramMaker>::new_with_constructor(fit_histogram);
        let (fits_waiting, fits_running) = (Gauge::default(), Gauge::default());
        let upload_bytes = Counter::default();
        let (db_connections, db_idle) = (Gauge::default(), Gauge::default());
        let (jobs_queued, jobs_running) = (Gauge::default(), Gauge::default());
        let job_lease_age = Gauge::<f64, std::sync::atomic::AtomicU64>::default();
        registry.register(
            "jobs_queued",
            "Fit jobs waiting for a worker",
            jobs_queued.clone(),
        );
        registry.register(
            "jobs_running",
            "Fit jobs a worker holds",
            jobs_running.clone(),
        );
        registry.register(
            "job_lease_age_seconds",
            "Seconds since the stalest held job's lease was renewed",
            job_lease_age.clone(),
        );
        registry.register(
            "http_requests",
            "Requests answered, by method, route and status",
            requests.clone(),
        );
        registry.register(
            "http_request_duration_seconds",
            "Time to answer a request",
            latency.clone(),
        );
        registry.register(
            "fit_duration_seconds",
            "Time a fit ran on a worker, by model",
            fit_seconds.clone(),
        );
        registry.register(
            "fits_waiting",
            "Fit requests waiting for a worker",
            fits_waiting.clone(),
        );
        registry.register(
            "fits_running",
            "Fits running on a worker",
            fits_running.clone(),
        );
        registry.register(
            "upload_bytes",
            "Bytes of stored trace uploads",
            upload_bytes.clone(),
        );
        registry.register(
            "db_connections",
            "Open database connections",
            db_connections.clone(),
        );
        registry.register(
            "db_connections_idle",
            "Idle database connections",
            db_idle.clone(),
        );
        Self {
            registry,
            requests,
            latency,
            fit_seconds,
            fits_waiting,
            fits_running,
            upload_bytes,
            db_connections,
            db_idle,
            jobs_queued,
            jobs_running,
            job_lease_age,
        }
    }
}

impl Metrics {
    /// Counts one answered request.
    pub fn request(&self, labels: RequestLabels, seconds: f64) {
        self.latency.get_or_create(&labels).observe(seconds);
        self.requests.get_or_create(&labels).inc();
    }

    /// Records one fit's time on a worker.
    pub fn fit(&self, model: &str, seconds: f64) {
        self.fit_seconds
            .get_or_create(&ModelLabels {
                model: model.to_owned(),
            })
            .observe(seconds);
    }

    /// The text to serve, with the pool's state as of now.
    pub fn render(
        &self,
        pool_size: u32,
        pool_idle: usize,
        queue: crate::db::jobs::QueueDepth,
    ) -> String {
        self.jobs_queued.set(queue.queued);
        self.jobs_running.set(queue.running);
        self.job_lease_age.set(queue.oldest_lease_age_s);
        self.db_connections.set(i64::from(pool_size));
        self.db_idle
            .set(i64::try_from(pool_idle).unwrap_or(i64::MAX));
        let mut out = String::new();
        if prometheus_client::encoding::text::encode(&mut out, &self.registry).is_err() {
            out.clear();
        }
        out
    }
}
