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
    /// Retention: drop the event signals (≈ 16–25 kB per vehicle) of vehicles older than this
    /// many days of data time before the newest stored vehicle; the records stay. Absent: keep.
    pub keep_signals_days: Option<f64>,
    /// Retention: delete recording files (`record_dir`) last written more than this many days
    /// ago (wall clock). Absent: no age limit.
    pub record_max_age_days: Option<f64>,
    /// Retention: delete the oldest recording files while `record_dir` holds more than this many
    /// bytes of `.mcap` files. Absent: no size limit.
    pub record_max_bytes: Option<u64>,
    /// How often the retention pass runs, in wall-clock seconds.
    pub retention_interval_s: f64,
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
            keep_signals_days: None,
            record_max_age_days: None,
            record_max_bytes: None,
            retention_interval_s: 600.0,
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
            ("keep_signals_days", self.keep_signals_days),
            ("record_max_age_days", self.record_max_age_days),
        ] {
            if let Some(v) = v
                && !(v.is_finite() && v > 0.0)
            {
                out.push(format!(
                    "daemon.{name} must be a positive number of days, got {v}"
                ));
            }
        }
        if self.record_max_bytes == Some(0) {
            out.push("daemon.record_max_bytes must be at least 1".into());
        }
        if !(self.retention_interval_s.is_finite() && self.retention_interval_s > 0.0) {
            out.push("daemon.retention_interval_s must be positive".into());
        }
        out
    }
}
