//! Application state, the router, and serving with graceful shutdown.

use std::sync::Arc;

use axum::Router;
use axum::extract::DefaultBodyLimit;
use axum::http::Uri;
use axum::routing::get;
use sqlx::SqlitePool;
use tokio::net::TcpListener;
use tower_http::trace::TraceLayer;

use crate::config::Config;
use crate::error::ApiError;
use crate::http;

/// What every handler can reach.
#[derive(Clone)]
pub struct AppState {
    /// The database pool.
    pub db: SqlitePool,
    /// The configuration the server started with.
    pub config: Arc<Config>,
    /// Bounds the fits running at once: a fit is CPU-bound, so more than the cores only queue.
    pub fit_workers: Arc<tokio::sync::Semaphore>,
}

impl AppState {
    /// State over an open database.
    pub fn new(db: SqlitePool, config: Config) -> Self {
        let workers = std::thread::available_parallelism().map_or(2, std::num::NonZeroUsize::get);
        Self {
            db,
            config: Arc::new(config),
            fit_workers: Arc::new(tokio::sync::Semaphore::new(workers)),
        }
    }
}

async fn no_route(uri: Uri) -> ApiError {
    ApiError::NoRoute(uri.path().to_owned())
}

async fn wrong_method() -> ApiError {
    ApiError::MethodNotAllowed
}

/// The whole application: every route, the body limit, tracing, and problem+json fallbacks.
pub fn router(state: AppState) -> Router {
    let api = Router::new()
        .route("/health", get(http::health::health))
        .route("/openapi.json", get(http::health::openapi))
        .route("/tyres", get(http::tyres::list).post(http::tyres::create))
        .route("/tyres/{tyre_id}", get(http::tyres::get))
        .route("/rigs", get(http::rigs::list).post(http::rigs::create))
        .route("/rigs/{rig_id}", get(http::rigs::get))
        .route(
            "/rigs/{rig_id}/parasitic-calibration",
            get(http::rigs::current_calibration).post(http::rigs::calibrate),
        )
        .route(
            "/traces",
            get(http::traces::list).post(http::traces::upload),
        )
        .route("/traces/{trace_id}", get(http::traces::get))
        .route("/traces/{trace_id}/samples", get(http::traces::samples))
        .route("/traces/{trace_id}/raw", get(http::traces::raw))
        .route("/tyres/{tyre_id}/history", get(http::history::history))
        .route("/results", axum::routing::post(http::history::post_result))
        .route("/compare", get(http::history::compare))
        .route("/fits", axum::routing::post(http::fits::create))
        .route("/fits/{fit_id}", get(http::fits::get))
        .route("/fits/{fit_id}/plots/{name}", get(crate::web::fit_plot))
        .route("/traces/{trace_id}/plot.svg", get(crate::web::trace_plot))
        .route(
            "/tyres/{tyre_id}/history.svg",
            get(crate::web::history_plot),
        );
    Router::new()
        .nest("/api/v1", api)
        .merge(crate::web::pages())
        .fallback(no_route)
        .method_not_allowed_fallback(wrong_method)
        .layer(DefaultBodyLimit::max(state.config.max_upload_bytes))
        .layer(TraceLayer::new_for_http())
        .with_state(state)
}

/// Opens the database and serves on an already bound listener until `shutdown` resolves;
/// in-flight requests finish before it returns.
pub async fn serve(
    listener: TcpListener,
    config: Config,
    shutdown: impl std::future::Future<Output = ()> + Send + 'static,
) -> anyhow::Result<()> {
    let db = crate::db::open(&config).await?;
    let demo = config.demo;
    let state = AppState::new(db.clone(), config);
    if demo {
        crate::demo::seed(&state).await?;
    }
    axum::serve(listener, router(state))
        .with_graceful_shutdown(shutdown)
        .await?;
    db.close().await;
    Ok(())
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
