//! What the running daemon shows and accepts: the live status ([`Live`], [`IngestStatus`]), the
//! Prometheus metrics registry ([`Metrics`]), and the [`ControlCommand`]s the API sends it with their
//! daemon-side error ([`CommandError`]).
//!
//! These types belong to the daemon (issue 13 item 5, issue 15 item 10): the daemon writes them
//! and answers the commands; the API only reads them and maps [`CommandError`] to HTTP in its
//! one place (`src/api/error.rs`), so the daemon never speaks HTTP errors. Readiness follows the
//! data: a feed that goes silent for `[daemon] stale_after_s` turns `/api/v1/ready` and
//! `bridgewatch_ready` off, and `bridgewatch_seconds_since_last_block` shows how long it has
//! been. Values that live elsewhere — webhook deliveries in the dispatcher, pending outbox rows
//! and open alarms in the store — are read at scrape time by [`Metrics::render`], so they can
//! never drift from their source.

use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, Mutex, RwLock};
use std::time::Duration;

use prometheus_client::encoding::text::encode;
use prometheus_client::metrics::counter::Counter;
use prometheus_client::metrics::family::Family;
use prometheus_client::metrics::gauge::Gauge;
use prometheus_client::registry::Registry;
use serde::Serialize;
use tokio::sync::oneshot;

use crate::alert::{BreakerState, DispatcherHandle};
use crate::config::daemon::DaemonConfig;
use crate::monitor::{IndicatorSnapshot, MonitorError};
use crate::store::{AlarmRow, OutboxStats, StoreError};

/// The in-memory picture of a running daemon.
#[derive(Debug)]
pub struct Live {
    /// The monitor's newest indicator snapshot (`None` until the first one).
    pub snapshot: RwLock<Option<IndicatorSnapshot>>,
    /// As the daemon last wrote it; read it through [`Live::ingest`], which applies staleness.
    pub ingest: RwLock<IngestStatus>,
    /// No block for longer than this: not ready (`[daemon] stale_after_s`).
    stale_after: Duration,
    /// Wall and data time of the first block of a paced source (the pace schedule's origin).
    pace_origin: Mutex<Option<(i64, i64)>>,
    /// The steer-axle self-calibration as last committed (`GET /api/v1/calibration/selfcal`).
    selfcal: RwLock<SelfCalView>,
}

/// The self-calibration as the API shows it: per lane, the correction applied to the reported
/// weights, the trucks in the window, the reference and `drift_exceeded` (docs/api.md).
#[derive(Debug, Serialize, Clone, Default, PartialEq)]
pub struct SelfCalView {
    /// `[monitor.selfcal] enabled`: when false, reported weights are the stored strain weights.
    pub enabled: bool,
    /// Trucks per lane in the running median.
    pub window: usize,
    /// The bound of |correction − 1|.
    pub max_correction: f64,
    /// The stored calibration the references belong to.
    pub calibration_id: Option<i64>,
    pub lanes: Vec<crate::wim::selfcal::LaneStatus>,
}

impl Default for Live {
    /// With the `[daemon]` default staleness threshold (30 s).
    fn default() -> Self {
        Self::new(Duration::from_secs_f64(
            DaemonConfig::default().stale_after_s,
        ))
    }
}

impl Live {
    /// Readiness turns off when no block arrived for `stale_after`.
    pub fn new(stale_after: Duration) -> Self {
        Self {
            snapshot: RwLock::default(),
            ingest: RwLock::default(),
            stale_after,
            pace_origin: Mutex::new(None),
            selfcal: RwLock::default(),
        }
    }

    /// A copy of the self-calibration's state.
    pub(crate) fn selfcal(&self) -> SelfCalView {
        match self.selfcal.read() {
            Ok(g) => g.clone(),
            Err(p) => p.into_inner().clone(),
        }
    }

    /// Replaces it (for the daemon's writer, after a commit).
    pub fn set_selfcal(&self, v: SelfCalView) {
        match self.selfcal.write() {
            Ok(mut g) => *g = v,
            Err(p) => *p.into_inner() = v,
        }
    }

    /// The ingest status now: a copy (a poisoned lock still yields the last value written) with
    /// `seconds_since_last_block` filled in and `ready` turned off when that exceeds the
    /// staleness threshold.
    pub(crate) fn ingest(&self) -> IngestStatus {
        self.ingest_at(crate::model::time::now_ns())
    }

    /// [`Live::ingest`] at wall time `now_ns`.
    pub(crate) fn ingest_at(&self, now_ns: i64) -> IngestStatus {
        let mut s = match self.ingest.read() {
            Ok(g) => g.clone(),
            Err(p) => p.into_inner().clone(),
        };
        s.stale_after_s = self.stale_after.as_secs_f64();
        if let Some(wall) = s.last_block_wall_ns {
            let age = ((now_ns - wall) as f64 / 1e9).max(0.0);
            s.seconds_since_last_block = Some(age);
            if s.ready && age > s.stale_after_s {
                s.ready = false;
                s.message = Some(format!(
                    "no data: the last block arrived {age:.0} s ago (more than stale_after_s = {} s); {}",
                    s.stale_after_s,
                    s.message.as_deref().unwrap_or("the source is silent")
                ));
            }
        }
        s
    }

    /// How late the block of data time `block_ns`, processed at wall time `now_ns`, is, in
    /// wall-clock seconds: for a live feed against the wall clock; for the simulator and a
    /// replay against the pace schedule their [`Pacer`](super::source::Pacer) keeps
    /// (`wall0 + (t − t0) / speed`, from the first block seen), so an accelerated run of 2014's
    /// data does not report "13 years"; 0 at full speed (there is no schedule to be late for).
    pub fn ingest_lag_seconds(&self, now_ns: i64, block_ns: i64) -> f64 {
        let (source, speed) = {
            let s = self.ingest_at(now_ns);
            (s.source, s.speed_factor)
        };
        let lag_ns = if source == "tcp" {
            now_ns - block_ns
        } else {
            let speed = speed.unwrap_or(1.0);
            if speed <= 0.0 {
                return 0.0;
            }
            let mut g = match self.pace_origin.lock() {
                Ok(g) => g,
                Err(p) => p.into_inner(),
            };
            let (wall0, t0) = *g.get_or_insert((now_ns, block_ns));
            let due = wall0 as f64 + (block_ns - t0) as f64 / speed;
            (now_ns as f64 - due) as i64
        };
        (lag_ns as f64 / 1e9).max(0.0)
    }

    /// A copy of the current snapshot.
    pub(crate) fn snapshot(&self) -> Option<IndicatorSnapshot> {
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
    /// Readiness: the store is open, the source is delivering, and its last block arrived at
    /// most `stale_after_s` ago.
    pub ready: bool,
    /// Human-readable remark, e.g. `"simulator running 60x accelerated"`; says so when the feed
    /// is stale.
    pub message: Option<String>,
    /// Wall-clock seconds since the last block arrived (`None` before the first); filled in by
    /// [`Live::ingest`].
    pub seconds_since_last_block: Option<f64>,
    /// The staleness threshold in force, s.
    pub stale_after_s: f64,
}

/// A change only the daemon can make; it replies on `reply`.
#[derive(Debug)]
pub enum ControlCommand {
    /// Acknowledge alarm `alarm_id` (store row id) on behalf of `by`.
    Acknowledge {
        alarm_id: i64,
        by: String,
        reply: oneshot::Sender<Result<AlarmRow, CommandError>>,
    },
    /// Make stored calibration `id` the active one and load it into the engine.
    ActivateCalibration {
        id: i64,
        reply: oneshot::Sender<Result<(), CommandError>>,
    },
}

/// Why the daemon could not carry out a [`ControlCommand`]; the API maps it to HTTP
/// (`From<CommandError> for ApiError`).
#[derive(Debug, thiserror::Error)]
pub enum CommandError {
    /// The store refused or failed (unknown id → 404, a resolved alarm → 409, else 500).
    #[error(transparent)]
    Store(#[from] StoreError),
    /// The monitor refused (unknown alarm, not firing) or failed.
    #[error(transparent)]
    Monitor(#[from] MonitorError),
    /// The request is understood but cannot be applied (a stored calibration that no longer fits
    /// the site).
    #[error("{0}")]
    Unprocessable(String),
}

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
    refused_blocks: Family<Labels, Gauge>,
    /// The edge validation's counts, read at every scrape.
    refusals: std::sync::OnceLock<Arc<crate::ingest::validate::RefusalCounts>>,
    queue_depth: Family<Labels, Gauge>,
    ingest_lag: Gauge<f64, AtomicU64>,
    since_last_block: Gauge<f64, AtomicU64>,
    open_alarms: Gauge,
    ready: Gauge,
    webhook_deliveries: Family<Labels, Counter>,
    webhook_pending: Family<Labels, Gauge>,
    webhook_breaker_open: Family<Labels, Gauge>,
    ship_backlog: Family<Labels, Gauge>,
    ship_rows: Counter,
    ship_failures: Counter,
    ship_last_success: Gauge<f64, AtomicU64>,
    selfcal_correction: Family<Labels, Gauge<f64, AtomicU64>>,
    selfcal_drift: Family<Labels, Gauge<f64, AtomicU64>>,
    selfcal_drift_exceeded: Family<Labels, Gauge>,
    selfcal_trucks: Family<Labels, Gauge>,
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
            refused_blocks: Family::default(),
            refusals: std::sync::OnceLock::new(),
            queue_depth: Family::default(),
            ingest_lag: Gauge::default(),
            since_last_block: Gauge::default(),
            open_alarms: Gauge::default(),
            ready: Gauge::default(),
            webhook_deliveries: Family::default(),
            webhook_pending: Family::default(),
            webhook_breaker_open: Family::default(),
            ship_backlog: Family::default(),
            ship_rows: Counter::default(),
            ship_failures: Counter::default(),
            ship_last_success: Gauge::default(),
            selfcal_correction: Family::default(),
            selfcal_drift: Family::default(),
            selfcal_drift_exceeded: Family::default(),
            selfcal_trucks: Family::default(),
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
            "bridgewatch_refused_blocks",
            "Blocks refused at the edge since the daemon started, per reason (docs/mcap.md, \
             \"Block validation\")",
            m.refused_blocks.clone(),
        );
        registry.register(
            "bridgewatch_queue_depth",
            "Items waiting in each bounded channel between stages",
            m.queue_depth.clone(),
        );
        registry.register(
            "bridgewatch_ingest_lag_seconds",
            "How late the last block was processed, wall-clock seconds: against the wall clock for a live feed, against the pace schedule (data time / speed) for the simulator and replay, 0 at full speed",
            m.ingest_lag.clone(),
        );
        registry.register(
            "bridgewatch_seconds_since_last_block",
            "Wall-clock seconds since the last block arrived (a dead feed grows it; readiness turns off past [daemon] stale_after_s)",
            m.since_last_block.clone(),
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
        registry.register(
            "bridgewatch_ship_backlog_rows",
            "Rows the fleet shipper has not yet committed to the central PostgreSQL, per stream",
            m.ship_backlog.clone(),
        );
        registry.register(
            "bridgewatch_ship_rows",
            "Rows the fleet shipper committed to the central database (new there)",
            m.ship_rows.clone(),
        );
        registry.register(
            "bridgewatch_ship_failures",
            "Failed shipments or connection attempts to the central database",
            m.ship_failures.clone(),
        );
        registry.register(
            "bridgewatch_ship_last_success_timestamp_seconds",
            "Wall clock (Unix s) of the last committed shipment",
            m.ship_last_success.clone(),
        );
        registry.register(
            "bridgewatch_selfcal_correction",
            "Steer-axle self-calibration: the factor reported weights are divided by, per lane \
             (the monitor's statistics never use it)",
            m.selfcal_correction.clone(),
        );
        registry.register(
            "bridgewatch_selfcal_drift",
            "Steer-axle self-calibration: median steer load of the window / reference - 1, per lane",
            m.selfcal_drift.clone(),
        );
        registry.register(
            "bridgewatch_selfcal_drift_exceeded",
            "1 while a lane's steer-axle drift is beyond [monitor.selfcal] max_correction",
            m.selfcal_drift_exceeded.clone(),
        );
        registry.register(
            "bridgewatch_selfcal_window_trucks",
            "Tracked 5-axle articulated trucks in the lane's self-calibration window",
            m.selfcal_trucks.clone(),
        );
        Metrics { registry, ..m }
    }

    /// The self-calibration's lanes after a commit.
    pub fn set_selfcal(&self, lanes: &[crate::wim::selfcal::LaneStatus]) {
        for l in lanes {
            let key = label("lane", l.lane.to_string());
            self.selfcal_correction
                .get_or_create(&key)
                .set(l.correction);
            self.selfcal_drift
                .get_or_create(&key)
                .set(l.drift.unwrap_or(0.0));
            self.selfcal_drift_exceeded
                .get_or_create(&key)
                .set(i64::from(l.drift_exceeded));
            self.selfcal_trucks
                .get_or_create(&key)
                .set(i64::try_from(l.trucks_in_window).unwrap_or(i64::MAX));
        }
    }

    /// The fleet shipper's backlog after a cycle, per stream.
    pub fn set_ship_backlog(&self, stream: &str, rows: i64) {
        self.ship_backlog
            .get_or_create(&label("stream", stream))
            .set(rows);
    }

    /// A committed shipment: `rows` new central rows at wall clock `at_s`.
    pub fn ship_succeeded(&self, rows: u64, at_s: f64) {
        self.ship_rows.inc_by(rows);
        self.ship_last_success.set(at_s);
    }

    /// A failed shipment or connection attempt.
    pub fn ship_failed(&self) {
        self.ship_failures.inc();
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

    /// Report the edge validation's refusal counts (`bridgewatch_refused_blocks{reason}`), read
    /// at every scrape; the first set given is kept.
    pub fn follow_refusals(&self, counts: Arc<crate::ingest::validate::RefusalCounts>) {
        let _ = self.refusals.set(counts);
    }

    fn set_refused_blocks(&self, counts: &std::collections::BTreeMap<&'static str, u64>) {
        for (reason, n) in counts {
            self.refused_blocks
                .get_or_create(&label("reason", *reason))
                .set(i64::try_from(*n).unwrap_or(i64::MAX));
        }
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

    /// Renders the registry after refreshing the scrape-time values (`ingest` as
    /// [`Live::ingest`] reports it, staleness applied).
    pub fn render(
        &self,
        ingest: &IngestStatus,
        open_alarms: Option<i64>,
        dispatcher: Option<&DispatcherHandle>,
        outbox: &[OutboxStats],
    ) -> String {
        self.ready.set(i64::from(ingest.ready));
        if let Some(s) = ingest.seconds_since_last_block {
            self.since_last_block.set(s);
        }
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
        if let Some(c) = self.refusals.get() {
            self.set_refused_blocks(&c.snapshot());
        }
        let mut out = String::new();
        if let Err(e) = encode(&mut out, &self.registry) {
            tracing::error!(error = %e, "cannot encode metrics");
        }
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const S: i64 = 1_000_000_000;

    fn live(source: &str, speed: Option<f64>, wall: Option<i64>) -> Live {
        let l = Live::new(Duration::from_secs(30));
        l.update_ingest(|s| {
            s.source = source.into();
            s.speed_factor = speed;
            s.ready = true;
            s.message = Some("running".into());
            s.last_block_wall_ns = wall;
        });
        l
    }

    #[test]
    fn readiness_follows_the_age_of_the_last_block() {
        let now = 1_796_083_200 * S;
        // 29 s: ready; 31 s: not, and the message says why.
        let l = live("tcp", None, Some(now - 29 * S));
        let s = l.ingest_at(now);
        assert!(s.ready);
        assert_eq!(s.seconds_since_last_block, Some(29.0));
        let s = l.ingest_at(now + 2 * S);
        assert!(!s.ready);
        assert_eq!(s.seconds_since_last_block, Some(31.0));
        assert!(s.message.unwrap().contains("31 s ago"));
        assert_eq!(s.stale_after_s, 30.0);
        // Before the first block there is no age, and readiness is the daemon's word.
        let l = live("tcp", None, None);
        assert!(l.ingest_at(now).ready);
        assert_eq!(l.ingest_at(now).seconds_since_last_block, None);
        // A source that ended stays not ready, fresh or not.
        l.update_ingest(|s| s.ready = false);
        assert!(!l.ingest_at(now).ready);
    }

    #[test]
    fn lag_is_against_the_pace_for_paced_sources() {
        let wall = 1_796_083_200 * S;
        let data = 1_388_534_400 * S; // 2014-01-01, as the simulator's default clock
        // 60× accelerated: 60 data seconds are due 1 wall second after the first block.
        let l = live("simulator", Some(60.0), None);
        assert_eq!(l.ingest_lag_seconds(wall, data), 0.0);
        assert!((l.ingest_lag_seconds(wall + S, data + 60 * S) - 0.0).abs() < 1e-9);
        // Processed 2.5 s after it was due: 2.5 s late (not 13 years).
        let lag = l.ingest_lag_seconds(wall + 3 * S + S / 2, data + 60 * S);
        assert!((lag - 2.5).abs() < 1e-6, "{lag}");
        // Ahead of the schedule is no lag.
        assert_eq!(l.ingest_lag_seconds(wall + 2 * S, data + 600 * S), 0.0);
        // Real time (speed_factor null): the same schedule at speed 1.
        let l = live("replay", None, None);
        l.ingest_lag_seconds(wall, data);
        let lag = l.ingest_lag_seconds(wall + 12 * S, data + 10 * S);
        assert!((lag - 2.0).abs() < 1e-6, "{lag}");
        // As fast as possible: no schedule, no lag.
        let l = live("replay", Some(0.0), None);
        assert_eq!(l.ingest_lag_seconds(wall + 99 * S, data), 0.0);
        // A live feed: against the wall clock.
        let l = live("tcp", None, None);
        let lag = l.ingest_lag_seconds(wall, wall - 1_500_000_000);
        assert!((lag - 1.5).abs() < 1e-9, "{lag}");
    }
}
