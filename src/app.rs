//! The router (declared once with its OpenAPI operations), first-start preparation, and
//! serving with graceful shutdown.

use std::sync::Arc;
use std::time::Duration;

use axum::Router;
use axum::extract::{DefaultBodyLimit, State};
use axum::http::Uri;
use axum::http::{HeaderValue, header};

use tokio::net::TcpListener;
use tower_http::request_id::{MakeRequestUuid, PropagateRequestIdLayer, SetRequestIdLayer};
use tower_http::set_header::SetResponseHeaderLayer;
use tower_http::trace::TraceLayer;

use crate::config::Config;
use crate::error::ApiError;
use crate::http;
pub use crate::state::AppState;

async fn no_route(uri: Uri) -> ApiError {
    ApiError::NoRoute(uri.path().to_owned())
}

async fn wrong_method() -> ApiError {
    ApiError::MethodNotAllowed
}

/// Refuses a compressed request body: rrlab stores the bytes as sent and hashes them, so a
/// gzip body would be stored and parsed as if it were the trace. 415 says to send it plain.
async fn identity_bodies_only(
    req: axum::extract::Request,
    next: axum::middleware::Next,
) -> axum::response::Response {
    use axum::response::IntoResponse;
    let encoded = req
        .headers()
        .get_all(header::CONTENT_ENCODING)
        .iter()
        .any(|v| {
            !v.to_str()
                .is_ok_and(|v| v.trim().eq_ignore_ascii_case("identity"))
        });
    if encoded {
        return ApiError::UnsupportedMediaType(
            "Content-Encoding is not supported: send the body uncompressed (the bytes are stored \
             and hashed as sent)."
                .into(),
        )
        .into_response();
    }
    next.run(req).await
}

/// Refuses a request whose declared `Content-Length` exceeds the upload limit before a byte
/// of its body is read: the client learns at once, instead of after sending a gigabyte.
async fn declared_length_within(
    axum::extract::State(limit): axum::extract::State<usize>,
    req: axum::extract::Request,
    next: axum::middleware::Next,
) -> axum::response::Response {
    use axum::response::IntoResponse;
    let declared = req
        .headers()
        .get(header::CONTENT_LENGTH)
        .and_then(|v| v.to_str().ok())
        .and_then(|v| v.trim().parse::<u64>().ok());
    if declared.is_some_and(|n| n > limit as u64) {
        return ApiError::PayloadTooLarge(limit).into_response();
    }
    next.run(req).await
}

/// Abandons a request after the configured seconds with a 408 problem. Dropping the
/// handler's future rolls back its open transaction, so a timed-out upload stores nothing.
async fn time_limit(
    axum::extract::State(seconds): axum::extract::State<u64>,
    req: axum::extract::Request,
    next: axum::middleware::Next,
) -> axum::response::Response {
    use axum::response::IntoResponse;
    match tokio::time::timeout(std::time::Duration::from_secs(seconds), next.run(req)).await {
        Ok(response) => response,
        Err(_) => ApiError::Timeout(seconds).into_response(),
    }
}

/// The whole application: every route, the body limit, tracing, and problem+json fallbacks.
pub fn router(state: AppState) -> Router {
    let (plain, idempotent) = http::routes();
    let idempotent = idempotent.layer(axum::middleware::from_fn_with_state(
        state.clone(),
        http::idempotency::idempotent,
    ));
    let (api, _) = plain
        .merge(idempotent)
        .route_layer(axum::middleware::from_fn_with_state(
            state.clone(),
            http::auth::authorize,
        ))
        .split_for_parts();
    let pages = crate::web::pages()
        .layer(axum::middleware::from_fn_with_state(
            state.clone(),
            crate::web::attach_session,
        ))
        // The pages run no script and load nothing from elsewhere: a policy that says so
        // turns an injection that slipped through the escaping into nothing, and no other
        // site may frame them (clickjacking of the forms).
        .layer(SetResponseHeaderLayer::if_not_present(
            header::CONTENT_SECURITY_POLICY,
            HeaderValue::from_static(
                "default-src 'none'; img-src 'self' data:; style-src 'unsafe-inline'; \
                 form-action 'self'; frame-ancestors 'none'; base-uri 'none'",
            ),
        ))
        .layer(SetResponseHeaderLayer::if_not_present(
            header::X_FRAME_OPTIONS,
            HeaderValue::from_static("DENY"),
        ))
        .layer(SetResponseHeaderLayer::if_not_present(
            header::REFERRER_POLICY,
            HeaderValue::from_static("same-origin"),
        ));
    Router::new()
        .merge(api)
        .merge(pages)
        .fallback(no_route)
        .method_not_allowed_fallback(wrong_method)
        .layer(DefaultBodyLimit::max(state.config.max_upload_bytes))
        .layer(axum::middleware::from_fn(identity_bodies_only))
        .layer(axum::middleware::from_fn_with_state(
            state.config.max_upload_bytes,
            declared_length_within,
        ))
        .layer(axum::middleware::from_fn_with_state(
            state.config.request_timeout_s,
            time_limit,
        ))
        // No response is to be sniffed into another type (an uploaded CSV read as HTML).
        .layer(SetResponseHeaderLayer::if_not_present(
            header::X_CONTENT_TYPE_OPTIONS,
            HeaderValue::from_static("nosniff"),
        ))
        .layer(axum::middleware::from_fn_with_state(
            state.metrics.clone(),
            observe,
        ))
        // The span names the path, never the query: a client that puts a token or other
        // secret in a query string must not find it in the log.
        .layer(
            TraceLayer::new_for_http().make_span_with(|req: &axum::http::Request<_>| {
                let id = req
                    .headers()
                    .get(REQUEST_ID_HEADER)
                    .and_then(|v| v.to_str().ok())
                    .unwrap_or_default();
                tracing::info_span!("request", method = %req.method(), path = %req.uri().path(), request_id = %id)
            }),
        )
        // A load balancer's `x-request-id` is kept (else one is made), carried into the log
        // span and problem answers, and sent back on every answer.
        .layer(PropagateRequestIdLayer::x_request_id())
        .layer(SetRequestIdLayer::x_request_id(MakeRequestUuid))
        .route("/metrics", axum::routing::get(metrics))
        .with_state(state)
}

/// The request-id header.
const REQUEST_ID_HEADER: &str = "x-request-id";

/// Counts and times every answer by route template and status, and makes the request's id
/// known to the problem answers built while it runs.
async fn observe(
    State(metrics): State<Arc<crate::metrics::Metrics>>,
    matched: Option<axum::extract::MatchedPath>,
    req: axum::extract::Request,
    next: axum::middleware::Next,
) -> axum::response::Response {
    let id = req
        .headers()
        .get(REQUEST_ID_HEADER)
        .and_then(|v| v.to_str().ok())
        .unwrap_or_default()
        .to_owned();
    let route = matched.map_or_else(|| "unmatched".to_owned(), |m| m.as_str().to_owned());
    let method = req.method().to_string();
    let started = std::time::Instant::now();
    let response = crate::error::REQUEST_ID.scope(id, next.run(req)).await;
    metrics.request(
        crate::metrics::RequestLabels {
            method,
            route,
            status: response.status().as_u16(),
        },
        started.elapsed().as_secs_f64(),
    );
    response
}

/// `GET /metrics`: the OpenMetrics text Prometheus scrapes. Public, like the health routes:
/// it names routes and counts, no data and no tokens.
async fn metrics(State(state): State<AppState>) -> axum::response::Response {
    use axum::response::IntoResponse;
    let queue = crate::service::jobs::queue_depth(&state).await;
    let text = state
        .metrics
        .render(state.db.size(), state.db.num_idle(), queue);
    (
        [(
            header::CONTENT_TYPE,
            "application/openmetrics-text; version=1.0.0; charset=utf-8",
        )],
        text,
    )
        .into_response()
}

/// The admin token made on a first start, and the owner-only file it was written to.
pub struct Bootstrap {
    /// The token (show it once; it is stored only as a hash).
    pub token: String,
    /// Where it was written.
    pub file: std::path::PathBuf,
}

/// The file that holds the first-start admin token: `--admin-token-file`, or beside the
/// SQLite file, or `rrlab.admin-token` in the working directory for PostgreSQL.
pub fn admin_token_file(config: &Config) -> std::path::PathBuf {
    if let Some(file) = &config.admin_token_file {
        return file.clone();
    }
    if config.postgres_url().is_some() {
        return std::path::PathBuf::from("rrlab.admin-token");
    }
    let mut name = config.database.as_os_str().to_owned();
    name.push(".admin-token");
    std::path::PathBuf::from(name)
}

/// Opens the database; on a first start with no tokens, makes an admin token and writes it
/// to [`admin_token_file`] with owner-only permissions. Refuses to go on when the server would
/// listen beyond loopback without any token.
pub async fn prepare(config: &Config) -> anyhow::Result<(crate::db::Db, Option<Bootstrap>)> {
    check_token_file_permissions(config)?;
    let db = crate::db::open(config).await?;
    if crate::db::tokens::count(&db).await? > 0 {
        return Ok((db, None));
    }
    if !config.bind.ip().is_loopback() {
        anyhow::bail!(
            "refusing to listen on {} without any access token: create one first with \
             `rrlab --database {} token create --role admin --name \"lab admin\"`, or bind to 127.0.0.1",
            config.bind,
            config.database_display()
        );
    }
    let token = crate::auth::new_token();
    crate::db::tokens::create(
        &db,
        "bootstrap admin",
        crate::auth::Role::Admin,
        &token,
        "rrlab first start",
    )
    .await?;
    let file = admin_token_file(config);
    write_owner_only(&file, &token)?;
    tracing::info!(file = %file.display(), "first start: created an admin token and wrote it to this file (owner-only)");
    Ok((db, Some(Bootstrap { token, file })))
}

/// Writes the token to a file that did not exist, owner-only, never through a link: a
/// file or symlink already at the path (left by an earlier install, or planted to redirect
/// the token) is an error to resolve by hand, not something to overwrite or follow.
fn write_owner_only(path: &std::path::Path, text: &str) -> anyhow::Result<()> {
    use std::io::Write;
    let mut options = std::fs::OpenOptions::new();
    options.write(true).create_new(true);
    #[cfg(unix)]
    {
        use std::os::unix::fs::OpenOptionsExt;
        // O_NOFOLLOW beside create_new's O_EXCL (which already fails on a symlink): never
        // write through a link, whatever the platform's open(2) does with O_EXCL.
        options.mode(0o600).custom_flags(libc::O_NOFOLLOW);
    }
    let mut file = options.open(path).map_err(|err| {
        if err.kind() == std::io::ErrorKind::AlreadyExists {
            anyhow::anyhow!(
                "cannot write the admin token: {} already exists (from an earlier database at this \
                 path?). Remove it, or move it away, and start again",
                path.display()
            )
        } else {
            anyhow::anyhow!("cannot write the admin token to {}: {err}", path.display())
        }
    })?;
    writeln!(file, "{text}")?;
    file.sync_all()?;
    Ok(())
}

/// Refuses to start while an existing admin-token file can be read by others: the token in
/// it opens the whole server.
pub fn check_token_file_permissions(config: &Config) -> anyhow::Result<()> {
    #[cfg(unix)]
    {
        use std::os::unix::fs::PermissionsExt;
        let path = admin_token_file(config);
        if let Ok(meta) = std::fs::symlink_metadata(&path) {
            if meta.file_type().is_symlink() {
                anyhow::bail!(
                    "{} is a symbolic link: the admin-token file must be a plain file; remove the link",
                    path.display()
                );
            }
            let mode = meta.permissions().mode() & 0o777;
            if mode & 0o077 != 0 {
                anyhow::bail!(
                    "{} holds an admin token but is readable by others (mode {mode:o}): run \
                     `chmod 600 {}` (or delete the file once the token is stored elsewhere) and start again",
                    path.display(),
                    path.display()
                );
            }
        }
    }
    Ok(())
}

/// Serves on an already bound listener over a prepared database until `shutdown` resolves;
/// in-flight requests finish before it returns.
pub async fn run(
    listener: TcpListener,
    db: crate::db::Db,
    config: Config,
    shutdown: impl std::future::Future<Output = ()> + Send + 'static,
) -> anyhow::Result<()> {
    let demo = config.demo;
    let state = AppState::new(db.clone(), config)?;
    crate::db::blobs::adopt_legacy(&db, &state.blobs).await?;
    spawn_sweeper(&state);
    crate::service::jobs::spawn_workers(&state);
    if demo {
        crate::demo::seed(&crate::demo::Target {
            state: state.clone(),
            router: router(state.clone()),
        })
        .await?;
    }
    let limits = ConnectionLimits::from_config(&state.config);
    serve_connections(listener, router(state), limits, shutdown).await?;
    db.close().await;
    Ok(())
}

/// Starts the sweeper that removes blobs no record refers to (left by uploads that failed
/// between writing their blobs and committing their record), every `--sweep-interval-s`.
fn spawn_sweeper(state: &AppState) {
    let interval = state.config.sweep_interval_s;
    if interval == 0 {
        return;
    }
    let grace = Duration::from_secs(state.config.blob_grace_s);
    let (db, blobs) = (state.db.clone(), state.blobs.clone());
    tokio::spawn(async move {
        let mut ticks = tokio::time::interval(Duration::from_secs(interval));
        // The first tick is immediate: a sweep at start clears what a crash left.
        loop {
            ticks.tick().await;
            match crate::db::blobs::sweep(&db, &blobs, grace).await {
                Ok(swept) => {
                    tracing::debug!(
                        candidates = swept.candidates,
                        removed = swept.removed,
                        "blob sweep"
                    )
                }
                Err(err) => {
                    tracing::warn!(%err, "blob sweep failed; next try in --sweep-interval-s")
                }
            }
        }
    });
}

/// What bounds the connections: how many at once, and how long a client may take to send a
/// request's headers (which is also how long an idle keep-alive connection stays open).
#[derive(Debug, Clone, Copy)]
struct ConnectionLimits {
    max_connections: usize,
    header_timeout: Duration,
    /// How long shutdown waits for open connections.
    drain: Duration,
}

impl ConnectionLimits {
    fn from_config(config: &Config) -> Self {
        let (max_connections, header_timeout_s) = (config.max_connections, config.header_timeout_s);
        let usable = usable_descriptors();
        let max_connections = match usable {
            Some(usable) if usable < max_connections => {
                tracing::warn!(
                    max_connections,
                    usable,
                    "fewer file descriptors than --max-connections: serving at most {usable} connections"
                );
                usable.max(1)
            }
            _ => max_connections.max(1),
        };
        Self {
            max_connections,
            header_timeout: Duration::from_secs(header_timeout_s.max(1)),
            drain: Duration::from_secs(config.request_timeout_s.max(1)),
        }
    }
}

/// File descriptors left for connections: the soft limit, raised to the hard one first (the
/// usual 1024 is low for a server), less a reserve for the database, the log and the
/// blocking pool.
fn usable_descriptors() -> Option<usize> {
    const RESERVE: u64 = 64;
    #[cfg(unix)]
    {
        let mut limit = libc::rlimit {
            rlim_cur: 0,
            rlim_max: 0,
        };
        // SAFETY: `limit` is a valid, writable rlimit for the duration of each call.
        if unsafe { libc::getrlimit(libc::RLIMIT_NOFILE, &mut limit) } != 0 {
            return None;
        }
        if limit.rlim_cur < limit.rlim_max {
            let raised = libc::rlimit {
                rlim_cur: limit.rlim_max,
                rlim_max: limit.rlim_max,
            };
            // SAFETY: as above; a refusal leaves the limit as it was, which is read again.
            if unsafe { libc::setrlimit(libc::RLIMIT_NOFILE, &raised) } == 0 {
                limit = raised;
            }
        }
        usize::try_from(limit.rlim_cur.saturating_sub(RESERVE)).ok()
    }
    #[cfg(not(unix))]
    {
        None
    }
}

/// Serves `app` over HTTP/1.1 on `listener` until `shutdown` resolves, then lets every request
/// in flight finish. Written out (rather than `axum::serve`) for the limits axum's server does
/// not set:
/// - at most `max_connections` connections: the next client waits in the kernel's accept
///   queue until one closes, so a flood of idle sockets cannot exhaust file descriptors;
/// - a header-read timeout from hyper, which closes a connection whose request line and
///   headers do not arrive in time, and an idle keep-alive connection after the same time.
///
/// A slow body is bounded by the request timeout layer instead.
async fn serve_connections(
    listener: TcpListener,
    app: Router,
    limits: ConnectionLimits,
    shutdown: impl std::future::Future<Output = ()> + Send + 'static,
) -> anyhow::Result<()> {
    use hyper_util::rt::{TokioIo, TokioTimer};
    use tower::ServiceExt;

    let permits = Arc::new(tokio::sync::Semaphore::new(limits.max_connections));
    let graceful = hyper_util::server::graceful::GracefulShutdown::new();
    let mut http = hyper::server::conn::http1::Builder::new();
    http.timer(TokioTimer::new())
        .header_read_timeout(limits.header_timeout);
    tokio::pin!(shutdown);
    loop {
        let permit = tokio::select! {
            biased;
            () = &mut shutdown => break,
            permit = permits.clone().acquire_owned() => permit?,
        };
        let (stream, remote) = tokio::select! {
            biased;
            () = &mut shutdown => break,
            accepted = listener.accept() => match accepted {
                Ok(accepted) => accepted,
                Err(err) => {
                    accept_failed(&err).await;
                    continue;
                }
            },
        };
        if let Err(err) = stream.set_nodelay(true) {
            tracing::debug!(%err, "TCP_NODELAY not set");
        }
        let app = app.clone();
        let service = hyper::service::service_fn(move |mut req: hyper::Request<_>| {
            req.extensions_mut()
                .insert(axum::extract::ConnectInfo(remote));
            app.clone().oneshot(req.map(axum::body::Body::new))
        });
        let connection = graceful.watch(http.serve_connection(TokioIo::new(stream), service));
        tokio::spawn(async move {
            if let Err(err) = connection.await {
                tracing::debug!(%err, %remote, "connection closed with an error");
            }
            drop(permit);
        });
    }
    drop(listener);
    // In-flight requests finish; a client that stops reading its answer does not hold the
    // exit for longer than the request time limit.
    if tokio::time::timeout(limits.drain, graceful.shutdown())
        .await
        .is_err()
    {
        tracing::warn!(
            "connections still open after {:?} of shutdown: closing them",
            limits.drain
        );
    }
    Ok(())
}

/// An accept error: one connection's (it reset before it was accepted) goes unremarked;
/// anything else, out of descriptors above all, is logged and waited out for a second, so
/// that the loop does not spin.
async fn accept_failed(err: &std::io::Error) {
    use std::io::ErrorKind;
    if matches!(
        err.kind(),
        ErrorKind::ConnectionRefused | ErrorKind::ConnectionAborted | ErrorKind::ConnectionReset
    ) {
        return;
    }
    tracing::error!(%err, "accepting a connection failed; retrying in 1 s");
    tokio::time::sleep(Duration::from_secs(1)).await;
}

/// [`prepare`] then [`run`]: what tests and embedders call. A first-start token goes to its
/// file only, never to the output.
pub async fn serve(
    listener: TcpListener,
    config: Config,
    shutdown: impl std::future::Future<Output = ()> + Send + 'static,
) -> anyhow::Result<()> {
    let (db, _) = prepare(&config).await?;
    run(listener, db, config, shutdown).await
}

/// Resolves on Ctrl-C or SIGTERM.
pub async fn shutdown_signal() {
    let ctrl_c = async {
        if let Err(err) = tokio::signal::ctrl_c().await {
            tracing::warn!(%err, "cannot listen for Ctrl-C");
            std::future::pending::<()>().await;
        }
    };
    #[cfg(unix)]
    let terminate = async {
        match tokio::signal::unix::signal(tokio::signal::unix::SignalKind::terminate()) {
            Ok(mut signal) => {
                signal.recv().await;
            }
            Err(err) => {
                tracing::warn!(%err, "cannot listen for SIGTERM");
                std::future::pending::<()>().await;
            }
        }
    };
    #[cfg(not(unix))]
    let terminate = std::future::pending::<()>();
    tokio::select! {
        () = ctrl_c => {},
        () = terminate => {},
    }
    tracing::info!("shutting down: finishing requests in flight");
}
