//! The `[alert]` section of the site file: webhook receivers and their delivery policy.
//!
//! Plain configuration (the `alert` room's dispatcher reads it); it lives in `config` so that one
//! file describes a whole installation and is validated in one place.

use serde::{Deserialize, Serialize};
use std::time::Duration;

/// The `alert` section of the daemon configuration.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct AlertConfig {
    /// Where notifications go; every alarm transition is queued once per receiver.
    pub receivers: Vec<Receiver>,
    /// Base URL of this daemon's API, used for `externalURL` and `generatorURL`.
    pub external_url: String,
    /// How often an idle dispatcher looks at the outbox even without a wake-up, ms.
    pub poll_interval_ms: u64,
}

impl Default for AlertConfig {
    fn default() -> Self {
        Self {
            receivers: Vec::new(),
            external_url: "http://127.0.0.1:8080".to_string(),
            poll_interval_ms: 1_000,
        }
    }
}

/// One webhook receiver.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Receiver {
    /// Unique name (the payload's `receiver` field and the outbox queue key).
    pub name: String,
    /// `http://` or `https://` URL the JSON is POSTed to.
    pub url: String,
    /// Shared secret for the HMAC-SHA256 signature header; no signature when absent.
    #[serde(default)]
    pub secret: Option<String>,
    /// Per-request timeout (connect + response), ms.
    #[serde(default = "default_timeout_ms")]
    pub timeout_ms: u64,
    /// First retry delay ceiling, ms (full jitter: the delay is uniform in [0, ceiling]).
    #[serde(default = "default_backoff_initial_ms")]
    pub backoff_initial_ms: u64,
    /// Cap of the exponential ceiling, ms.
    #[serde(default = "default_backoff_max_ms")]
    pub backoff_max_ms: u64,
    /// Longest Retry-After the dispatcher will honour, ms (longer values are clipped).
    #[serde(default = "default_max_retry_after_ms")]
    pub max_retry_after_ms: u64,
    /// Consecutive failures that open the circuit breaker.
    #[serde(default = "default_breaker_failures")]
    pub breaker_failures: u32,
    /// Time the breaker stays open before a half-open probe, ms.
    #[serde(default = "default_breaker_cooldown_ms")]
    pub breaker_cooldown_ms: u64,
}

fn default_timeout_ms() -> u64 {
    10_000
}
fn default_backoff_initial_ms() -> u64 {
    1_000
}
fn default_backoff_max_ms() -> u64 {
    300_000
}
fn default_max_retry_after_ms() -> u64 {
    3_600_000
}
fn default_breaker_failures() -> u32 {
    5
}
fn default_breaker_cooldown_ms() -> u64 {
    60_000
}

impl AlertConfig {
    /// Problems with the receivers, each with its path.
    pub fn validate(&self) -> Vec<String> {
        let mut out = Vec::new();
        let mut names = std::collections::BTreeSet::new();
        for (i, r) in self.receivers.iter().enumerate() {
            let path = format!("alert.receivers[{i}]");
            if r.name.trim().is_empty() {
                out.push(format!("{path}.name must not be empty"));
            } else if !names.insert(r.name.clone()) {
                out.push(format!("{path}.name '{}' is used twice", r.name));
            }
            if !(r.url.starts_with("http://") || r.url.starts_with("https://")) {
                out.push(format!(
                    "{path}.url must start with http:// or https://, got '{}'",
                    r.url
                ));
            }
            if r.timeout_ms == 0 {
                out.push(format!("{path}.timeout_ms must be positive"));
            }
        }
        out
    }
}

impl Receiver {
    /// A receiver with the default policy.
    pub fn new(name: impl Into<String>, url: impl Into<String>) -> Self {
        Self {
            name: name.into(),
            url: url.into(),
            secret: None,
            timeout_ms: default_timeout_ms(),
            backoff_initial_ms: default_backoff_initial_ms(),
            backoff_max_ms: default_backoff_max_ms(),
            max_retry_after_ms: default_max_retry_after_ms(),
            breaker_failures: default_breaker_failures(),
            breaker_cooldown_ms: default_breaker_cooldown_ms(),
        }
    }

    pub fn timeout(&self) -> Duration {
        Duration::from_millis(self.timeout_ms)
    }
}
