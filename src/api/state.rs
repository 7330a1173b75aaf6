//! The state every handler shares, and the channel through which the API asks the daemon to
//! change things it owns.
//!
//! Handlers only *read* on their own: the store (SQLite in WAL mode, so reads never block the
//! ingest writer) and [`Live`], the small in-memory picture the daemon keeps up to date (current
//! indicator snapshot, ingest status). Anything that changes the monitor or the weighing engine —
//! acknowledging an alarm, activating a calibration — is sent to the daemon as a [`Command`]
//! with a one-shot reply channel, because the daemon owns those objects and must apply the change
//! to them and to the store together.

use std::sync::{Arc, RwLock};
use std::time::Duration;

use serde::Serialize;
use tokio::sync::{mpsc, oneshot};

use super::error::ApiError;
use super::metrics::Metrics;
use crate::alert::DispatcherHandle;
use crate::config::Site;
use crate::monitor::IndicatorSnapshot;
use crate::store::{AlarmRow, Store};

/// What the handlers share; cheap to clone (every field is a handle).
#[derive(Clone)]
pub struct AppState {
    pub store: Store,
    pub site: Arc<Site>,
    /// Written by the daemon, read by handlers.
    pub live: Arc<Live>,
    pub config: Arc<ApiConfig>,
    pub metrics: Arc<Metrics>,
    /// Requests for the daemon (it owns the monitor and the engine).
    pub commands: mpsc::Sender<Command>,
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
    /// How long a handler waits for the daemon to answer a [`Command`]: 5 s, or less when the
    /// request timeout is shorter (so the handler answers before the timeout layer does).
    pub fn command_timeout(&self) -> Duration {
        Duration::from_secs(5).min(self.request_timeout.mul_f64(0.8))
    }
}

/// The in-memory picture of a running daemon.
#[derive(Debug, Default)]
pub struct Live {
    /// The monitor's newest indicator snapshot (`None` until the first one).
    pub snapshot: RwLock<Option<IndicatorSnapshot>>,
    pub ingest: RwLock<IngestStatus>,
}

impl Live {
    /// A copy of the ingest status (a poisoned lock still yields the last value written).
    pub fn ingest(&self) -> IngestStatus {
        match self.ingest.read() {
            Ok(g) => g.clone(),
            Err(p) => p.into_inner().clone(),
        }
    }

    /// A copy of the current snapshot.
    pub fn snapshot(&self) -> Option<IndicatorSnapshot> {
        match self.snapshot.read() {
            Ok(g) => g.clone(),
            Err(p) => p.into_inner().clone(),
        }
    }

    /// Replaces the snapshot (for the daemon).
    pub fn set_snapshot(&self, s: Option<IndicatorSnapshot>) {
        match self.snapshot.write() {
            Ok(mut g) => *g = s,
            Err(p) => *p.into_inner() = s,
        }
    }

    /// Edits the ingest status in place (for the daemon).
    pub fn update_ingest(&self, f: impl FnOnce(&mut IngestStatus)) {
        match self.ingest.write() {
            Ok(mut g) => f(&mut g),
            Err(p) => f(&mut p.into_inner()),
        }
    }
}

/// What the source and pipeline are doing, as `/status` shows it.
#[derive(Debug, Serialize, Clone, Default, PartialEq)]
pub struct IngestStatus {
    /// `"simulator"`, `"replay"` or `"tcp"`.
    pub source: String,
    /// `Some(x)` when the source runs x times faster than real time (simulator/replay),
    /// `None` in real time.
    pub speed_factor: Option<f64>,
    /// Wall-clock start of ingest, ns since epoch.
    pub started_ns: i64,
    /// Data time of the last block, ns since epoch.
    pub last_block_ns: Option<i64>,
    /// Wall-clock time the last block arrived, ns since epoch.
    pub last_block_wall_ns: Option<i64>,
    /// Data time of the last weighed vehicle, ns since epoch.
    pub last_vehicle_ns: Option<i64>,
    pub blocks: u64,
    pub vehicles: u64,
    pub rejected: u64,
    pub dropped: u64,
    /// Readiness: the store is open and the source is delivering.
    pub ready: bool,
    /// Human-readable remark, e.g. `"simulator running 60x accelerated"`.
    pub message: Option<String>,
}

/// A change only the daemon can make; it replies on `reply`.
#[derive(Debug)]
pub enum Command {
    /// Acknowledge alarm `alarm_id` (store row id) on behalf of `by`.
    Acknowledge {
        alarm_id: i64,
        by: String,
        reply: oneshot::Sender<Result<AlarmRow, ApiError>>,
    },
    /// Make stored calibration `id` the active one and load it into the engine.
    ActivateCalibration {
        id: i64,
        reply: oneshot::Sender<Result<(), ApiError>>,
    },
}

impl AppState {
    /// Sends a command built around a fresh reply channel and waits for the answer, at most
    /// [`ApiConfig::command_timeout`]. A daemon that is gone or silent gives 503.
    pub(crate) async fn ask<T>(
        &self,
        what: &str,
        make: impl FnOnce(oneshot::Sender<Result<T, ApiError>>) -> Command,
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
            Ok(Ok(result)) => result,
            Ok(Err(_)) => Err(ApiError::Unavailable(format!(
                "the daemon dropped the request ({what})"
            ))),
            Err(_) => Err(late()),
        }
    }
}
