//! Typed configuration: command-line flags, each also settable by an environment variable, with
//! defaults that run on a laptop with no setup at all.

use std::net::SocketAddr;
use std::path::PathBuf;

use clap::{Parser, Subcommand};

/// How log lines are written.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum LogFormat {
    /// Human-readable lines.
    Text,
    /// One JSON object a line.
    Json,
}

/// `key=value` from the command line.
pub fn key_value(text: &str) -> Result<(String, String), String> {
    text.split_once('=')
        .map(|(k, v)| (k.trim().to_owned(), v.trim().to_owned()))
        .filter(|(k, _)| !k.is_empty())
        .ok_or_else(|| format!("'{text}' is not key=value"))
}

/// Command line of the `rrlab` binary.
#[derive(Debug, Clone, Parser)]
#[command(
    name = "rrlab",
    version,
    about = "Rolling-resistance estimation server for tyre test labs"
)]
pub struct Cli {
    /// What to do; without a subcommand the server runs.
    #[command(subcommand)]
    pub command: Option<Command>,
    /// Server settings (used by `serve` and by the default start).
    #[command(flatten)]
    pub config: Config,
}

/// Subcommands besides running the server.
#[derive(Debug, Clone, Subcommand)]
pub enum Command {
    /// Run the HTTP server (the default).
    Serve,
    /// Print the OpenAPI document generated from the code (what `api/openapi.json` holds).
    Openapi,
    /// Write a consistent copy of the database to a new file, also while the server runs.
    Backup {
        /// The file to write (must not exist).
        file: PathBuf,
    },
    /// Copy this SQLite deployment (records, and the blobs its traces refer to, from
    /// `--blob-store`) into an empty PostgreSQL database, then check counts and hashes.
    MigrateTo {
        /// The PostgreSQL database to fill: `postgres://user:password@host:5432/rrlab`.
        url: String,
        /// Where the PostgreSQL deployment keeps its blobs (`database`, a directory, or
        /// `s3://bucket/prefix`); what its servers will be given as `--blob-store`.
        #[arg(long, default_value = "database")]
        to_blob_store: BlobLocation,
    },
    /// Manage access tokens (stored in the database as hashes).
    Token {
        /// What to do.
        #[command(subcommand)]
        action: TokenAction,
    },
    /// Fit trace files on this machine with the server's estimator: the same reading, the
    /// same fit, the same JSON on stdout as the server's fit; nothing is stored and no server
    /// is needed. Several files are fitted together (a drum or vehicle multi-run fit).
    Fit {
        /// Trace files: CSV (metadata from --meta) or JSON uploads (metadata inside).
        #[arg(required = true)]
        files: Vec<PathBuf>,
        /// The rig as registered: the JSON body of POST /api/v1/rigs.
        #[arg(long)]
        rig_json: PathBuf,
        /// The tyre as registered: the JSON body of POST /api/v1/tyres (class `other` without it).
        #[arg(long)]
        tyre_json: Option<PathBuf>,
        /// Metadata of CSV files as key=value, repeated: --meta kind=pendulum --meta contact_patch_m=0.22.
        #[arg(long = "meta", value_parser = key_value)]
        meta: Vec<(String, String)>,
        /// The model; the one the traces' kind and rig call for without it.
        #[arg(long)]
        model: Option<String>,
        /// The model's options as JSON, as in POST /api/v1/fits.
        #[arg(long)]
        options: Option<String>,
    },
    /// Upload a trace file to a server, as a pipeline would, and print the answer. Retried on
    /// connection errors and 5xx with an Idempotency-Key derived from the file and its
    /// metadata, so a retried or repeated command stores one trace.
    Upload {
        /// The trace file: CSV, or a JSON upload (metadata inside).
        file: PathBuf,
        /// The server.
        #[arg(long, env = "RRLAB_URL", default_value = "http://127.0.0.1:8080")]
        server: String,
        /// A file holding the bearer token (else the RRLAB_TOKEN environment variable).
        #[arg(long)]
        token_file: Option<PathBuf>,
        /// Trace kind (`pendulum`, `coastdown`); the rig's kind decides without it.
        #[arg(long)]
        kind: Option<String>,
        /// The tyre (CSV files).
        #[arg(long)]
        tyre: Option<String>,
        /// The rig (CSV files).
        #[arg(long)]
        rig: Option<String>,
        /// Further metadata of a CSV file as key=value, repeated.
        #[arg(long = "meta", value_parser = key_value)]
        meta: Vec<(String, String)>,
        /// Also fit the trace (with --options) when the upload made no default fit.
        #[arg(long)]
        fit: bool,
        /// The fit's options as JSON.
        #[arg(long)]
        options: Option<String>,
        /// Attempts per request.
        #[arg(long, default_value_t = 4)]
        attempts: u32,
    },
    /// Print a simulated pendulum trace as CSV: the reference truck rig of the tests
    /// (M 8000 kg on 2 tyres, e 0.25 m, J_cm 800 kg m², r_e 0.52 m, L_cp 0.22 m,
    /// Cr1 0.005, Cr2 0.004, θ₀ 0.6 rad, 500 Hz, 17-bit encoder).
    SimulatePendulum {
        /// Random seed of the sensor noise.
        #[arg(long, default_value_t = 1)]
        seed: u64,
    },
    /// Write the simulated four-run drum coast-down design (full load, 0.6 × load, a
    /// late full-load run, a skim run) as JSON uploads into a folder.
    SimulateDrumSet {
        /// Folder to write `run-*.json` into (created if missing).
        #[arg(long, default_value = "examples/drum")]
        dir: PathBuf,
        /// Random seed of the first run's sensor noise (the others follow).
        #[arg(long, default_value_t = 1)]
        seed: u64,
    },
}

/// `rrlab token …`.
#[derive(Debug, Clone, Subcommand)]
pub enum TokenAction {
    /// Create a token and print it once.
    Create {
        /// What it may do.
        #[arg(long, value_enum)]
        role: crate::auth::Role,
        /// A name that says whose it is, e.g. "DAQ bench 3".
        #[arg(long)]
        name: String,
    },
    /// List tokens (never their values).
    List,
    /// Revoke a token by id or name.
    Revoke {
        /// The token's id or name.
        token: String,
    },
}

/// Server configuration.
#[derive(Debug, Clone, clap::Args)]
pub struct Config {
    /// Address to listen on.
    #[arg(
        long,
        env = "RRLAB_BIND",
        default_value = "127.0.0.1:8080",
        global = true
    )]
    pub bind: SocketAddr,
    /// The records database: a SQLite file (created, with its schema, if missing), or a
    /// PostgreSQL URL (`postgres://user:password@host:5432/rrlab`) whose schema is brought up
    /// to date at start.
    #[arg(
        long,
        env = "RRLAB_DATABASE",
        default_value = "rrlab.sqlite",
        global = true
    )]
    pub database: PathBuf,
    /// Most connections to the records database this instance opens.
    #[arg(long, env = "RRLAB_DATABASE_POOL", default_value_t = 8, value_parser = clap::value_parser!(u32).range(1..), global = true)]
    pub database_pool: u32,
    /// Where a first start writes the admin token it makes: by default beside the SQLite
    /// file (`rrlab.sqlite.admin-token`); with PostgreSQL, `rrlab.admin-token` in the working
    /// directory.
    #[arg(long, env = "RRLAB_ADMIN_TOKEN_FILE", global = true)]
    pub admin_token_file: Option<PathBuf>,
    /// Largest accepted request body, in bytes (uploads of long traces are big).
    #[arg(long, env = "RRLAB_MAX_UPLOAD_BYTES", default_value_t = 256 * 1024 * 1024, global = true)]
    pub max_upload_bytes: usize,
    /// How long SQLite waits for a lock before giving up, in milliseconds.
    #[arg(
        long,
        env = "RRLAB_BUSY_TIMEOUT_MS",
        default_value_t = 10_000,
        global = true
    )]
    pub busy_timeout_ms: u64,
    /// Longest a request may take before it is answered 408, in seconds.
    #[arg(
        long,
        env = "RRLAB_REQUEST_TIMEOUT_S",
        default_value_t = 300,
        global = true
    )]
    pub request_timeout_s: u64,
    /// How long an Idempotency-Key is remembered, in hours (at least 1).
    #[arg(
        long,
        env = "RRLAB_IDEMPOTENCY_TTL_HOURS",
        default_value_t = 24,
        value_parser = clap::value_parser!(u32).range(1..),
        global = true
    )]
    pub idempotency_ttl_hours: u32,
    /// How long a running request's claim on its Idempotency-Key lasts without renewal, in
    /// seconds (renewed every sixth of it). After a kill, a retry runs or replays within this
    /// time. Keep it well above --busy-timeout-ms, so that a renewal delayed by a busy
    /// database does not let a live request's claim run out.
    #[arg(
        long,
        env = "RRLAB_IDEMPOTENCY_LEASE_S",
        default_value_t = 60,
        value_parser = clap::value_parser!(u32).range(2..),
        global = true
    )]
    pub idempotency_lease_s: u32,
    /// Most connections open at once; a client over the limit waits in the kernel's accept
    /// queue until one closes, so health checks keep answering.
    #[arg(
        long,
        env = "RRLAB_MAX_CONNECTIONS",
        default_value_t = 256,
        global = true
    )]
    pub max_connections: usize,
    /// Longest a client may take to send a request's line and headers, in seconds; a
    /// connection that sends nothing for this long after opening or after an answer is closed.
    #[arg(
        long,
        env = "RRLAB_HEADER_TIMEOUT_S",
        default_value_t = 10,
        global = true
    )]
    pub header_timeout_s: u64,
    /// Largest the database file may grow, in MiB; a write past it is answered 507 and stores
    /// nothing. Unlimited when absent (the disk is then the limit, also answered 507).
    #[arg(long, env = "RRLAB_MAX_DATABASE_MB", global = true)]
    pub max_database_mb: Option<u64>,
    /// Where raw traces and samples are kept: `database` (the default: in the database file),
    /// a directory (`/path` or `file:///path`), or an S3-compatible bucket
    /// (`s3://bucket/prefix`, with credentials, region and endpoint from the `AWS_*`
    /// environment variables).
    #[arg(
        long,
        env = "RRLAB_BLOB_STORE",
        default_value = "database",
        global = true
    )]
    pub blob_store: BlobLocation,
    /// How old a blob that no record refers to must be before the sweeper removes it, in
    /// seconds. It must exceed the request time limit, so that no upload still running can
    /// lose the blob it wrote.
    #[arg(
        long,
        env = "RRLAB_BLOB_GRACE_S",
        default_value_t = 3600,
        global = true
    )]
    pub blob_grace_s: u64,
    /// How often the sweeper looks for blobs no record refers to, in seconds (0: never).
    #[arg(
        long,
        env = "RRLAB_SWEEP_INTERVAL_S",
        default_value_t = 3600,
        global = true
    )]
    pub sweep_interval_s: u64,
    /// Workers on this instance that take queued fit jobs (batches); every instance sharing
    /// the database takes jobs from the same queue. 0: this instance queues jobs but runs none.
    #[arg(long, env = "RRLAB_FIT_WORKERS", default_value_t = default_fit_workers(), global = true)]
    pub fit_workers: usize,
    /// How long a worker's claim on a job lasts without renewal, in seconds: a job whose
    /// instance died is taken over by another worker this long after its last renewal.
    #[arg(long, env = "RRLAB_JOB_LEASE_S", default_value_t = 30,
          value_parser = clap::value_parser!(u32).range(3..), global = true)]
    pub job_lease_s: u32,
    /// Log lines as text (for a terminal) or JSON (one object a line, for a log collector).
    #[arg(long, env = "RRLAB_LOG_FORMAT", value_enum, default_value_t = LogFormat::Text, global = true)]
    pub log_format: LogFormat,
    /// Fill an empty database with simulated tyres, rigs and runs at start.
    #[arg(long, env = "RRLAB_DEMO", global = true)]
    pub demo: bool,
    /// Mark the browser's session cookie `Secure` (sent over HTTPS only): set it when rrlab
    /// is served behind a TLS proxy.
    #[arg(long, env = "RRLAB_SECURE_COOKIES", global = true)]
    pub secure_cookies: bool,
}

/// Where blobs are kept, as given by `--blob-store`.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum BlobLocation {
    /// The records database's `blob` table.
    Database,
    /// A directory on this machine (or a shared mount).
    Directory(std::path::PathBuf),
    /// An S3-compatible bucket and a key prefix (possibly empty).
    S3 {
        /// The bucket's name.
        bucket: String,
        /// Keys start with this (no leading or trailing `/`).
        prefix: String,
    },
}

impl std::str::FromStr for BlobLocation {
    type Err = String;

    fn from_str(text: &str) -> Result<Self, Self::Err> {
        if text == "database" || text == "sqlite" {
            return Ok(Self::Database);
        }
        if let Some(rest) = text.strip_prefix("s3://") {
            let (bucket, prefix) = rest.split_once('/').unwrap_or((rest, ""));
            if bucket.is_empty() {
                return Err("an S3 blob store needs a bucket: s3://bucket/prefix".into());
            }
            return Ok(Self::S3 {
                bucket: bucket.to_owned(),
                prefix: prefix.trim_matches('/').to_owned(),
            });
        }
        let path = text.strip_prefix("file://").unwrap_or(text);
        if path.is_empty() || text.contains("://") && !text.starts_with("file://") {
            return Err(format!(
                "unknown blob store {text:?}: give `database`, a directory (`/path` or `file:///path`) or `s3://bucket/prefix`"
            ));
        }
        Ok(Self::Directory(path.into()))
    }
}

impl std::fmt::Display for BlobLocation {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Self::Database => f.write_str("database"),
            Self::Directory(path) => write!(f, "file://{}", path.display()),
            Self::S3 { bucket, prefix } => write!(f, "s3://{bucket}/{prefix}"),
        }
    }
}

/// One job worker per core: a fit is CPU-bound.
fn default_fit_workers() -> usize {
    std::thread::available_parallelism().map_or(2, std::num::NonZeroUsize::get)
}

impl Config {
    /// The PostgreSQL URL, when `--database` names one rather than a SQLite file.
    pub fn postgres_url(&self) -> Option<&str> {
        let text = self.database.to_str()?;
        (text.starts_with("postgres://") || text.starts_with("postgresql://")).then_some(text)
    }

    /// The database as logs and messages show it: a PostgreSQL URL without its password.
    pub fn database_display(&self) -> String {
        match self.postgres_url() {
            Some(url) => match url::Url::parse(url) {
                Ok(mut parsed) => {
                    if parsed.password().is_some() {
                        let _ = parsed.set_password(Some("***"));
                    }
                    parsed.to_string()
                }
                Err(_) => "postgres://…".to_owned(),
            },
            None => self.database.display().to_string(),
        }
    }

    /// A configuration for a database file with every other value at its default; used by tests
    /// and tools that embed the server.
    pub fn for_database(database: impl Into<PathBuf>) -> Self {
        Self {
            bind: SocketAddr::from(([127, 0, 0, 1], 0)),
            database: database.into(),
            database_pool: 8,
            admin_token_file: None,
            max_upload_bytes: 256 * 1024 * 1024,
            busy_timeout_ms: 10_000,
            request_timeout_s: 300,
            idempotency_ttl_hours: 24,
            idempotency_lease_s: 60,
            max_connections: 256,
            header_timeout_s: 10,
            max_database_mb: None,
            blob_store: BlobLocation::Database,
            blob_grace_s: 3600,
            sweep_interval_s: 3600,
            fit_workers: default_fit_workers(),
            job_lease_s: 30,
            log_format: LogFormat::Text,
            demo: false,
            secure_cookies: false,
        }
    }
}

#[cfg(test)]
mod tests {
    use clap::Parser;

    use super::Cli;

    #[test]
    fn settings_that_would_defeat_retries_are_refused() {
        // A TTL of 0 h would purge every claim on every keyed request.
        assert!(Cli::try_parse_from(["rrlab", "--idempotency-ttl-hours", "0"]).is_err());
        assert!(Cli::try_parse_from(["rrlab", "--idempotency-lease-s", "1"]).is_err());
        let cli = Cli::try_parse_from(["rrlab"]).expect("defaults");
        assert_eq!(cli.config.idempotency_lease_s, 60);
    }
}
