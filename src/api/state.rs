//! The state every handler shares, and the channel through which the API asks the daemon to
//! change things it owns.
//!
//! Handlers only *read* on their own: the store (SQLite in WAL mode, so reads never block the
//! ingest writer) and [`Live`], the small in-memory picture the daemon keeps up to date (current
//! indicator snapshot, ingest status). Anything that changes the monitor or the weighing engine —
//! acknowledging an alarm, activating a calibration — is sent to the daemon as a [`ControlCommand`]
//! with a one-shot reply channel, because the daemon owns those objects and must apply the change
//! to them and to the store together. [`Live`], [`Metrics`] and [`ControlCommand`] are the daemon's
//! (`src/daemon/status.rs`); the API reads them and maps the daemon's [`CommandError`] to HTTP.

use std::sync::Arc;
use std::time::Duration;

use tokio::sync::{mpsc, oneshot};

use super::error::ApiError;
use crate::alert::DispatcherHandle;
use crate::config::{PublishedSite, Site};
pub use crate::daemon::status::{CommandError, ControlCommand, IngestStatus, Live, Metrics};
use crate::store::Store;

/// What the handlers share; cheap to clone (every field is a handle).
#[derive(Clone)]
pub struct AppState {
    pub store: Store,
    pub site: Arc<Site>,
    /// The site as `/site` serves it (with the simulator's and monitor's settings; no secrets).
    pub published_site: Arc<PublishedSite>,
    /// Written by the daemon, read by handlers.
    pub live: Arc<Live>,
    pub config: Arc<ApiConfig>,
    pub metrics: Arc<Metrics>,
    /// Requests for the daemon (it owns the monitor and the engine).
    pub commands: mpsc::Sender<ControlCommand>,
    /// Webhook delivery counters, read at scrape time and by `/alarms/{id}`.
    pub dispatcher: Option<DispatcherHandle>,
}

/// Settings of the HTTP API.
#[derive(Debug, Clone, PartialEq)]
pub struct ApiConfig {
    /// Bearer token required by every state-changing request; `None` refuses them all (403).
    pub token: Option<String>,
    /// Largest request body accepted, bytes (larger → 413).
    pub body_limit_bytes: usize,
    /// Longest a request may take before it is answered with 503.
    pub request_timeout: Duration,
    /// Base URL of this API as operators reach it (used in the OpenAPI `servers` entry).
    pub external_url: String,
    /// A request head must be complete within this from the moment the server waits for it
    /// (new connection, or the next request on a kept-alive one); then the connection closes.
    pub header_timeout: Duration,
    /// A connection on which no byte moves for this long is closed.
    pub idle_timeout: Duration,
    /// Connections served at once; one more is answered 503 and closed.
    pub max_connections: usize,
    /// On shutdown, open connections get this long to finish; the rest are dropped.
    pub shutdown_timeout: Duration,
}

impl Default for ApiConfig {
    /// No token (read-only API), 1 MiB bodies, 10 s per request, the default loopback address,
    /// and the `[daemon]` defaults for the connection limits (10 s header, 60 s idle, 256
    /// connections, 10 s shutdown deadline).
    fn default() -> Self {
        Self::from_daemon(&crate::config::daemon::DaemonConfig::default())
    }
}

impl ApiConfig {
    /// The connection limits from the site file's `[daemon]` section; no token, the default
    /// body limit (1 MiB), request timeout (10 s) and external URL.
    pub fn from_daemon(d: &crate::config::daemon::DaemonConfig) -> Self {
        Self {
            token: None,
            body_limit_bytes: 1 << 20,
            request_timeout: Duration::from_secs(10),
            external_url: "http://127.0.0.1:8080".to_string(),
            header_timeout: Duration::from_secs_f64(d.api_header_timeout_s),
            idle_timeout: Duration::from_secs_f64(d.api_idle_timeout_s),
            max_connections: d.api_max_connections,
            shutdown_timeout: Duration::from_secs_f64(d.api_shutdown_timeout_s),
        }
    }
}

impl ApiConfig {
    /// How long a handler waits for the daemon to answer a [`ControlCommand`]: 5 s, or less when the
    /// request timeout is shorter (so the handler answers before the timeout layer does).
    pub(crate) fn command_timeout(&self) -> Duration {
        Duration::from_secs(5).min(self.request_timeout.mul_f64(0.8))
    }
}

impl AppState {
    /// Sends a command built around a fresh reply channel and waits for the answer, at most
    /// [`ApiConfig::command_timeout`]. A daemon that is gone or silent gives 503.
    pub(crate) async fn ask<T>(
        &self,
        what: &str,
        make: impl FnOnce(oneshot::Sender<Result<T, CommandError>>) -> ControlCommand,
    ) -> Result<T, ApiError> {
        let (tx, rx) = oneshot::channel();
        let wait = self.config.command_timeout();
        // One deadline for queueing and answering together.
        let deadline = tokio::time::Instant::now() + wait;
        let late = || {
            ApiError::Unavailable(format!(
                "the daemon did not answer within {} ms ({what})",
                wait.as_millis()
            ))
        };
        tokio::time::timeout_at(deadline, self.commands.send(make(tx)))
            .await
            .map_err(|_| late())?
            .map_err(|_| {
                ApiError::Unavailable(format!("the daemon is not accepting commands ({what})"))
            })?;
        match tokio::time::timeout_at(deadline, rx).await {
            Ok(Ok(result)) => result.map_err(ApiError::from),
            Ok(Err(_)) => Err(ApiError::Unavailable(format!(
                "the daemon dropped the request ({what})"
            ))),
            Err(_) => Err(late()),
        }
    }
}
