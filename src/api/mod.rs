//! The HTTP API: what operators, dashboards and Prometheus read, and the few requests that change
//! state (acknowledging an alarm, uploading or activating a calibration).
//!
//! It exists so that everything the daemon knows is reachable over one documented interface
//! (`/openapi.json`) without touching the database. Handlers read the [`Store`](crate::store::Store)
//! and the daemon's [`Live`] picture; changes go to the daemon as [`ControlCommand`]s because the daemon
//! owns the monitor and the engine. The layout follows launchbadge/realworld-axum-sqlx: one
//! shared [`AppState`], one [`ApiError`] mapped to HTTP in one place (`error.rs`), one file per
//! resource under `routes/`. Every error is a JSON body `{"error": {"code", "message"}}`; client
//! mistakes get a 4xx. Binding to loopback is the daemon's choice; this module takes a listener.
//! See `docs/api.md`.

pub(crate) mod dashboard;
pub mod error;
pub(crate) mod extract;
pub mod openapi;
pub(crate) mod routes;
pub(crate) mod server;
pub(crate) mod state;

use std::future::Future;

use axum::Router;
use axum::extract::DefaultBodyLimit;
use axum::http::StatusCode;
use axum::routing::{get, post};
use tower_http::limit::RequestBodyLimitLayer;
use tower_http::timeout::{RequestBodyTimeoutLayer, TimeoutLayer};
use tower_http::trace::TraceLayer;

pub(crate) use error::ApiError;
pub use state::{ApiConfig, AppState, CommandError, ControlCommand, IngestStatus, Live, Metrics};

use routes::{alarms, calibration, charts, indicators, system, vehicles};

/// Prefix of the JSON API.
pub(crate) const PREFIX: &str = "/api/v1";

/// The whole API: `/api/v1/...`, `/metrics`, `/openapi.json` and the dashboard (`/`), with the body limit, a body
/// timeout of half the request timeout (→ 408), the request timeout (→ 503) and JSON error
/// bodies for every failure.
pub fn router(state: AppState) -> Router {
    let api = Router::new()
        .route("/health", get(system::health))
        .route("/ready", get(system::ready))
        .route("/site", get(system::site))
        .route("/status", get(system::status))
        .route("/vehicles", get(vehicles::list))
        .route("/vehicles/counts", get(vehicles::counts))
        .route("/vehicles/histogram", get(charts::histogram))
        .route("/vehicles/frequencies", get(charts::frequencies))
        .route("/vehicles/{id}", get(vehicles::one))
        .route("/vehicles/{id}/analysis", get(vehicles::analysis))
        .route("/rejected", get(vehicles::rejected))
        .route("/indicators", get(indicators::snapshot))
        .route("/indicators/history", get(indicators::history))
        .route("/indicators/series", get(charts::series))
        .route("/bins", get(indicators::bins))
        .route("/baselines", get(indicators::baselines))
        .route("/alarms", get(alarms::list))
        .route("/alarms/{id}", get(alarms::one))
        .route("/alarms/{id}/ack", post(alarms::ack))
        .route("/calibration", get(calibration::active))
        .route("/calibration/selfcal", get(calibration::selfcal))
        .route(
            "/calibrations",
            get(calibration::list).post(calibration::upload),
        )
        .route("/calibrations/{id}", get(calibration::one))
        .route("/calibrations/{id}/activate", post(calibration::activate));
    let limit = state.config.body_limit_bytes;
    let timeout = state.config.request_timeout;
    Router::new()
        .nest(PREFIX, api)
        .route("/metrics", get(system::metrics))
        .route("/openapi.json", get(system::openapi))
        // The operator dashboard (static, compiled in) at `/` and `/dashboard/...`.
        .merge(dashboard::routes())
        .fallback(fallback)
        .with_state(state)
        // tower-http enforces the limit (413 before the body is read when Content-Length says
        // so); axum's own default limit is lifted so there is only one.
        .layer(DefaultBodyLimit::disable())
        .layer(RequestBodyLimitLayer::new(limit))
        // A client that stalls its body gets 408 (its fault) before the request timeout's 503.
        .layer(RequestBodyTimeoutLayer::new(timeout / 2))
        .layer(TimeoutLayer::with_status_code(
            StatusCode::SERVICE_UNAVAILABLE,
            timeout,
        ))
        .layer(TraceLayer::new_for_http())
        // Outermost: every error response, whoever made it, gets the JSON error body.
        .layer(axum::middleware::map_response(error::json_errors))
}

async fn fallback(uri: axum::http::Uri) -> ApiError {
    ApiError::NotFound(format!(
        "no route {}; see /openapi.json for the routes",
        uri.path()
    ))
}

/// Serves [`router`] on `listener` until `shutdown` completes, then lets the requests in flight
/// finish for at most [`ApiConfig::shutdown_timeout`]; with the header and idle timeouts and the
/// connection cap of `state.config` (`server.rs`).
pub async fn serve(
    listener: tokio::net::TcpListener,
    state: AppState,
    shutdown: impl Future<Output = ()> + Send + 'static,
) -> std::io::Result<()> {
    if let Ok(addr) = listener.local_addr() {
        tracing::info!(%addr, "HTTP API listening");
    }
    let config = ApiConfig::clone(&state.config);
    server::serve_with_limits(listener, router(state), &config, shutdown).await
}
