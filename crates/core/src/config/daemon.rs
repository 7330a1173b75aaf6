//! The `[daemon]` section of the site file: where `bridgewatch run` gets its data, where it keeps
//! it and where it serves it.
//!
//! Every field has a default, so that `bridgewatch run` with no arguments does its whole job on a
//! fresh machine: the built-in simulator, accelerated, an SQLite file under `./data`, the API on
//! the loopback interface. Command-line flags override these fields.

use serde::{Deserialize, Serialize};

/// Where the blocks come from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum SourceKind {
    /// The built-in VBI simulator playing the site's `[simulator]` traffic.
    Simulator,
    /// An MCAP recording (`replay_path`).
    Replay,
    /// A live logger speaking the TCP feed (`tcp_address`, docs/tcp-feed.md).
    Tcp,
}

/// The `[daemon]` section.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct DaemonConfig {
    pub source: SourceKind,
    /// Data seconds per wall-clock second for the simulator and replay: 1 = real time, 60 = an
    /// hour of traffic per minute, 0 = as fast as the machine allows. A TCP feed is always real
    /// time.
    pub speed: f64,
    /// Recording to replay when `source = "replay"`.
    pub replay_path: Option<String>,
    /// `host:port` of the logger when `source = "tcp"`.
    pub tcp_address: Option<String>,
    /// SQLite database file (created with its directory if missing).
    pub database: String,
    /// Address the HTTP API listens on. Loopback by default; expose it through a reverse proxy.
    pub listen: String,
    /// Record every block to hourly-rotated MCAP files in this directory (off when absent).
    pub record_dir: Option<String>,
    /// Environment variable holding the API's bearer token (no token: the API is read-only).
    pub token_env: String,
    /// Capacity of each bounded channel between stages (blocks or batches).
    pub queue_capacity: usize,
    /// Simulator seed (traffic, noise, weather).
    pub seed: u64,
    /// On a database with no calibration, the simulator source first calibrates the influence
    /// lines from this many simulated calibration trucks (0: weigh uncalibrated).
    pub calibration_trucks: usize,
    /// Store an indicator snapshot in the history at most this often, in data seconds.
    pub snapshot_interval_s: f64,
    /// The API closes a connection whose request head is not complete this many seconds after
    /// the server started waiting for it (a new connection, or the next request on a kept-alive
    /// one). Default 10.
    pub api_header_timeout_s: f64,
    /// The API closes a connection on which no byte moved for this many seconds. Default 60;
    /// must exceed the 10 s request timeout.
    pub api_idle_timeout_s: f64,
    /// Connections the API serves at once; one more is answered 503 and closed. Default 256
    /// (the systemd unit's `LimitNOFILE=4096` leaves room for the store, the feed and webhooks).
    pub api_max_connections: usize,
    /// On shutdown, open API connections get this many seconds to finish; the rest are dropped.
    /// Default 10 (the unit's `TimeoutStopSec=60` covers it plus the pipeline drain).
    pub api_shutdown_timeout_s: f64,
    /// `/api/v1/ready` and `bridgewatch_ready` turn not-ready when no block has arrived for this
    /// many wall-clock seconds (a dead feed). Default 30.
    pub stale_after_s: f64,
}

impl Default for DaemonConfig {
    fn default() -> Self {
        Self {
            source: SourceKind::Simulator,
            speed: 60.0,
            replay_path: None,
            tcp_address: None,
            database: "data/bridgewatch.db".into(),
            listen: "127.0.0.1:8080".into(),
            record_dir: None,
            token_env: "BRIDGEWATCH_TOKEN".into(),
            queue_capacity: 64,
            seed: 7,
            calibration_trucks: 10,
            snapshot_interval_s: 3600.0,
            api_header_timeout_s: 10.0,
            api_idle_timeout_s: 60.0,
            api_max_connections: 256,
            api_shutdown_timeout_s: 10.0,
            stale_after_s: 30.0,
        }
    }
}

impl DaemonConfig {
    /// Problems, each with its path.
    pub fn validate(&self) -> Vec<String> {
        let mut out = Vec::new();
        if !(self.speed.is_finite() && self.speed >= 0.0) {
            out.push(format!(
                "daemon.speed must be ≥ 0 (0 = as fast as possible), got {}",
                self.speed
            ));
        }
        match self.source {
            SourceKind::Replay if self.replay_path.as_deref().is_none_or(str::is_empty) => {
                out.push("daemon.replay_path is required when daemon.source = \"replay\"".into())
            }
            SourceKind::Tcp if self.tcp_address.as_deref().is_none_or(str::is_empty) => {
                out.push("daemon.tcp_address is required when daemon.source = \"tcp\"".into())
            }
            _ => {}
        }
        if self.listen.parse::<std::net::SocketAddr>().is_err() {
            out.push(format!(
                "daemon.listen must be an address like 127.0.0.1:8080, got '{}'",
                self.listen
            ));
        }
        if self.database.trim().is_empty() {
            out.push("daemon.database must not be empty".into());
        }
        if self.queue_capacity == 0 {
            out.push("daemon.queue_capacity must be at least 1".into());
        }
        if !(self.snapshot_interval_s.is_finite() && self.snapshot_interval_s > 0.0) {
            out.push("daemon.snapshot_interval_s must be positive".into());
        }
        for (name, v) in [
            ("api_header_timeout_s", self.api_header_timeout_s),
            ("api_shutdown_timeout_s", self.api_shutdown_timeout_s),
            ("stale_after_s", self.stale_after_s),
        ] {
            if !(v.is_finite() && v > 0.0 && v < 1e9) {
                out.push(format!(
                    "daemon.{name} must be a positive number of seconds, got {v}"
                ));
            }
        }
        // The idle timeout must leave a slow handler its 10 s request timeout.
        if !(self.api_idle_timeout_s.is_finite()
            && self.api_idle_timeout_s > 10.0
            && self.api_idle_timeout_s < 1e9)
        {
            out.push(format!(
                "daemon.api_idle_timeout_s must exceed the 10 s request timeout, got {}",
                self.api_idle_timeout_s
            ));
        }
        if self.api_max_connections == 0 {
            out.push("daemon.api_max_connections must be at least 1".into());
        }
        out
    }
}
