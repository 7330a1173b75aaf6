//! The daemon's Prometheus metrics, served at `/metrics` in the OpenMetrics text format.
//!
//! The daemon's stages count what they do through the small methods of [`Metrics`]
//! (`inc_blocks`, `inc_vehicle`, …); values that live elsewhere — webhook deliveries in the
//! dispatcher, pending outbox rows in the store, open alarms — are read at scrape time by
//! [`Metrics::render`], so they can never drift from their source.

use std::sync::atomic::{AtomicU64, Ordering};

use prometheus_client::encoding::text::encode;
use prometheus_client::metrics::counter::Counter;
use prometheus_client::metrics::family::Family;
use prometheus_client::metrics::gauge::Gauge;
use prometheus_client::registry::Registry;

use crate::alert::{BreakerState, DispatcherHandle};
use crate::store::OutboxStats;

type Labels = Vec<(String, String)>;

fn label(k: &str, v: impl Into<String>) -> Labels {
    vec![(k.to_string(), v.into())]
}

/// The metric registry and its handles.
pub struct Metrics {
    registry: Registry,
    blocks: Counter,
    events: Counter,
    vehicles: Family<Labels, Counter>,
    rejected: Family<Labels, Counter>,
    dropped: Family<Labels, Counter>,
    queue_depth: Family<Labels, Gauge>,
    ingest_lag: Gauge<f64, AtomicU64>,
    open_alarms: Gauge,
    ready: Gauge,
    webhook_deliveries: Family<Labels, Counter>,
    webhook_pending: Family<Labels, Gauge>,
    webhook_breaker_open: Family<Labels, Gauge>,
}

impl std::fmt::Debug for Metrics {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Metrics").finish_non_exhaustive()
    }
}

impl Default for Metrics {
    fn default() -> Self {
        Self::new()
    }
}

impl Metrics {
    /// A registry with every bridgewatch metric registered (counters at zero).
    pub fn new() -> Self {
        let mut registry = Registry::default();
        let m = Metrics {
            registry: Registry::default(),
            blocks: Counter::default(),
            events: Counter::default(),
            vehicles: Family::default(),
            rejected: Family::default(),
            dropped: Family::default(),
            queue_depth: Family::default(),
            ingest_lag: Gauge::default(),
            open_alarms: Gauge::default(),
            ready: Gauge::default(),
            webhook_deliveries: Family::default(),
            webhook_pending: Family::default(),
            webhook_breaker_open: Family::default(),
        };
        // The text encoder appends `_total` to counters.
        registry.register(
            "bridgewatch_blocks",
            "Sample blocks ingested",
            m.blocks.clone(),
        );
        registry.register(
            "bridgewatch_events",
            "Events cut from the stream (weighed or rejected)",
            m.events.clone(),
        );
        registry.register(
            "bridgewatch_vehicles",
            "Vehicles weighed, per lane",
            m.vehicles.clone(),
        );
        registry.register(
            "bridgewatch_rejected",
            "Events the engine could not weigh, per reason",
            m.rejected.clone(),
        );
        registry.register(
            "bridgewatch_dropped",
            "Items dropped, per pipeline stage (should stay 0: stages apply back-pressure)",
            m.dropped.clone(),
        );
        registry.register(
            "bridgewatch_queue_depth",
            "Items waiting in each bounded channel between stages",
            m.queue_depth.clone(),
        );
        registry.register(
            "bridgewatch_ingest_lag_seconds",
            "Wall-clock delay between a block's data time and its processing",
            m.ingest_lag.clone(),
        );
        registry.register(
            "bridgewatch_open_alarms",
            "Alarms not yet resolved (firing or acknowledged)",
            m.open_alarms.clone(),
        );
        registry.register(
            "bridgewatch_ready",
            "1 when the daemon is ready (store open, source delivering)",
            m.ready.clone(),
        );
        registry.register(
            "bridgewatch_webhook_deliveries",
            "Webhook delivery attempts per receiver and outcome (delivered, failed, throttled)",
            m.webhook_deliveries.clone(),
        );
        registry.register(
            "bridgewatch_webhook_pending",
            "Webhook notifications waiting in the outbox, per receiver",
            m.webhook_pending.clone(),
        );
        registry.register(
            "bridgewatch_webhook_breaker_open",
            "1 while a receiver's circuit breaker is open or half-open",
            m.webhook_breaker_open.clone(),
        );
        Metrics { registry, ..m }
    }

    /// `n` more blocks ingested.
    pub fn inc_blocks(&self, n: u64) {
        self.blocks.inc_by(n);
    }

    /// One more event cut from the stream.
    pub fn inc_events(&self, n: u64) {
        self.events.inc_by(n);
    }

    /// One more vehicle weighed on `lane`.
    pub fn inc_vehicle(&self, lane: u8) {
        self.vehicles
            .get_or_create(&label("lane", lane.to_string()))
            .inc();
    }

    /// One more event rejected for `reason` (the `RejectedEvent::reason` code).
    pub fn inc_rejected(&self, reason: &str) {
        self.rejected.get_or_create(&label("reason", reason)).inc();
    }

    /// One more item dropped at `stage`.
    pub fn inc_dropped(&self, stage: &str) {
        self.dropped.get_or_create(&label("stage", stage)).inc();
    }

    /// `n` more items dropped at `stage`, at once.
    pub fn add_dropped(&self, stage: &str, n: u64) {
        self.dropped.get_or_create(&label("stage", stage)).inc_by(n);
    }

    /// Current depth of the channel `queue`.
    pub fn set_queue_depth(&self, queue: &str, n: usize) {
        self.queue_depth
            .get_or_create(&label("queue", queue))
            .set(i64::try_from(n).unwrap_or(i64::MAX));
    }

    /// Current ingest lag, s.
    pub fn set_ingest_lag_seconds(&self, s: f64) {
        self.ingest_lag.set(s);
    }

    /// Renders the registry after refreshing the scrape-time values.
    pub fn render(
        &self,
        ready: bool,
        open_alarms: Option<i64>,
        dispatcher: Option<&DispatcherHandle>,
        outbox: &[OutboxStats],
    ) -> String {
        self.ready.set(i64::from(ready));
        if let Some(n) = open_alarms {
            self.open_alarms.set(n);
        }
        if let Some(d) = dispatcher {
            for r in d.metrics() {
                for (outcome, v) in [
                    ("delivered", r.delivered),
                    ("failed", r.failed),
                    ("throttled", r.throttled),
                ] {
                    let key = vec![
                        ("receiver".to_string(), r.receiver.clone()),
                        ("outcome".to_string(), outcome.to_string()),
                    ];
                    // The dispatcher owns the count; mirror it (counters only ever grow there).
                    self.webhook_deliveries
                        .get_or_create(&key)
                        .inner()
                        .store(v, Ordering::Relaxed);
                }
                self.webhook_breaker_open
                    .get_or_create(&label("receiver", r.receiver.clone()))
                    .set(i64::from(r.breaker_state != BreakerState::Closed));
            }
        }
        for s in outbox {
            self.webhook_pending
                .get_or_create(&label("receiver", s.receiver.clone()))
                .set(s.pending);
        }
        let mut out = String::new();
        if let Err(e) = encode(&mut out, &self.registry) {
            tracing::error!(error = %e, "cannot encode metrics");
        }
        out
    }
}
