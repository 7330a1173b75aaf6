//! Alarm notifications: Alertmanager-compatible webhooks through a durable outbox.
//!
//! The room exists so that an alarm raised by the monitor reaches the operator's receivers even
//! when they are down for hours or the daemon is restarted. [`Alerter::notify`] records the alarm
//! transition and writes one outbox row per receiver in the same SQLite transaction; the
//! [`Dispatcher`] drains each receiver's queue oldest first with a per-request timeout,
//! exponential backoff with full jitter, Retry-After on 429/503, a circuit breaker per receiver
//! and an HMAC-SHA256 signature header. Delivery is at-least-once; receivers deduplicate with
//! the alert `fingerprint` plus the `X-Bridgewatch-Delivery` id. See `docs/webhooks.md`.

mod dispatch;
mod payload;
pub mod sign;

pub use crate::config::alert::{AlertConfig, Receiver};
pub use crate::store::{AlarmStatus, AlertNotice};
pub use dispatch::{
    Attempt, BreakerState, CircuitBreaker, Dispatcher, DispatcherHandle, ReceiverMetrics,
    full_jitter, parse_retry_after, retry_delay,
};
pub use payload::{
    Alert, WebhookPayload, ZERO_TIME, alarm_labels, build_payload, fingerprint, fingerprint_u64,
    rfc3339,
};

use crate::store::{AlarmTransition, NewOutbox, Store, StoreError};

/// Errors of the alert room.
#[derive(Debug, thiserror::Error)]
pub enum AlertError {
    #[error("alert configuration: {0}")]
    Config(String),
    #[error(transparent)]
    Store(#[from] StoreError),
}

/// Records alarm transitions and queues their webhooks; wakes the dispatcher.
#[derive(Debug, Clone)]
pub struct Alerter {
    store: Store,
    config: AlertConfig,
    handle: Option<DispatcherHandle>,
}

impl Alerter {
    /// An alerter writing to `store` for the receivers of `config`; `handle` (of the running
    /// dispatcher) is woken after each queued notification.
    pub fn new(store: Store, config: AlertConfig, handle: Option<DispatcherHandle>) -> Self {
        Self {
            store,
            config,
            handle,
        }
    }

    /// Applies `notice` to the alarm table and, for a new firing or a resolution, queues one
    /// Alertmanager payload per receiver in the same transaction.
    pub async fn notify(&self, notice: &AlertNotice) -> Result<AlarmTransition, AlertError> {
        let receivers = &self.config.receivers;
        let external = &self.config.external_url;
        let t = self
            .store
            .apply_alarm_transition(notice, |alarm| {
                receivers
                    .iter()
                    .map(|r| {
                        let p = build_payload(alarm, &r.name, external);
                        NewOutbox {
                            receiver: r.name.clone(),
                            fingerprint: p.alerts[0].fingerprint.clone(),
                            payload: serde_json::to_string(&p).unwrap_or_default(),
                        }
                    })
                    .collect()
            })
            .await?;
        if !t.outbox_ids.is_empty()
            && let Some(h) = &self.handle
        {
            h.wake();
        }
        Ok(t)
    }
}
