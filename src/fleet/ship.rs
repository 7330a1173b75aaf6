//! The edge's shipper: a task of `bridgewatch run` that copies the bridge's rows from the local
//! SQLite (written first, the durable buffer) to the fleet's central PostgreSQL.
//!
//! Guarantees (docs/fleet.md): at least once — a row leaves its mark behind only after the
//! central transaction holding it committed; idempotent — every central row is keyed by
//! (site id, natural key), so a re-shipped row is stored once; in order per site — each stream
//! is read in local id order (= SQLite commit order) and shipped in batches that commit one
//! after the other; resumable — the marks are kept in the local `ship_marks` table and in the
//! central `sites` row (committed with the data), and a start resumes from the smaller of the
//! two, so neither a lost local write nor a central database restored from an older backup
//! loses rows. An outage of any length only grows the backlog: the shipper retries with
//! exponential backoff (1 s doubling to `max_backoff`), and when it reconnects drains the
//! backlog in full batches back to back, logging the drain rate.
//!
//! A site id belongs to one edge: every shipment carries the edge's instance id (made once,
//! kept in its SQLite), and the central database refuses a site's shipments from any other
//! instance (`FleetError::SiteConflict`, logged as an error and counted as a failure; the
//! fleet shows the bridge as `conflict`).
//!
//! What is not shipped: event signals (the raw per-event waveforms, 16–25 kB per vehicle),
//! rejected events, simulator truth, the webhook outbox and the monitor's checkpoint state.

use std::collections::BTreeSet;
use std::sync::Arc;
use std::time::{Duration, Instant};

use tokio::sync::watch;
use tokio::task::JoinHandle;

use super::FleetError;
use super::central::{Central, EdgeStatus, Shipment};
use crate::daemon::status::{Live, Metrics};
use crate::model::time::now_ns;
use crate::store::{AlarmFilter, ShipMarks, Store};

/// What the shipper needs from the site file (`[daemon]`) and the environment.
#[derive(Debug, Clone)]
pub struct ShipConfig {
    /// The bridge's id in the fleet (`[daemon] site_id`).
    pub site_id: String,
    /// Its human name (the site file's `name`).
    pub site_name: String,
    /// The central connection string (read from the variable `[daemon] central_url_env`).
    pub url: String,
    /// Rows per stream per shipment.
    pub batch: u32,
    /// Pause between shipments when there is no backlog.
    pub interval: Duration,
    /// Longest wait between attempts while the central database is unreachable.
    pub max_backoff: Duration,
}

impl ShipConfig {
    /// The shipper's settings from the `[daemon]` section, `None` when `central_url_env` is not
    /// set; the connection string is read from that variable now (unset or empty: an error).
    pub fn from_daemon(
        site_name: &str,
        d: &crate::config::daemon::DaemonConfig,
    ) -> Result<Option<ShipConfig>, FleetError> {
        let Some(var) = &d.central_url_env else {
            return Ok(None);
        };
        let url = std::env::var(var).unwrap_or_default();
        if url.trim().is_empty() {
            return Err(FleetError::MissingUrl(var.clone()));
        }
        let site_id = d
            .site_id
            .clone()
            .ok_or_else(|| FleetError::BadUrl("daemon.site_id is required".into()))?;
        Ok(Some(ShipConfig {
            site_id,
            site_name: site_name.to_string(),
            url,
            batch: d.ship_batch.max(1),
            interval: Duration::from_secs_f64(d.ship_interval_s),
            max_backoff: Duration::from_secs_f64(d.ship_max_backoff_s),
        }))
    }
}

/// Starts the shipper; it ends when `stop` turns true, after a last drain attempt of at most
/// a few seconds (what is left ships on the next start).
pub fn spawn(
    store: Store,
    cfg: ShipConfig,
    live: Arc<Live>,
    metrics: Arc<Metrics>,
    stop: watch::Receiver<bool>,
) -> JoinHandle<()> {
    tokio::spawn(async move {
        let mut s = Shipper {
            store,
            cfg,
            live,
            metrics,
            central: None,
            instance: String::new(),
            marks: ShipMarks::default(),
            drain: None,
        };
        s.run(stop).await;
    })
}

struct Shipper {
    store: Store,
    cfg: ShipConfig,
    live: Arc<Live>,
    metrics: Arc<Metrics>,
    central: Option<Central>,
    /// The edge's instance id (`Store::edge_instance`), read when connecting.
    instance: String,
    marks: ShipMarks,
    /// While draining a backlog: when it started and how many rows so far.
    drain: Option<(Instant, u64)>,
}

/// How one cycle went.
struct Cycle {
    /// Some stream filled its batch: more is waiting.
    full: bool,
}

impl Shipper {
    async fn run(&mut self, mut stop: watch::Receiver<bool>) {
        let min_backoff = Duration::from_secs(1);
        let mut backoff = min_backoff;
        loop {
            if *stop.borrow() {
                self.final_drain().await;
                break;
            }
            match self.cycle().await {
                Ok(c) => {
                    backoff = min_backoff;
                    if c.full {
                        tokio::task::yield_now().await;
                        continue;
                    }
                    tokio::select! {
                        _ = tokio::time::sleep(self.cfg.interval) => {}
                        _ = stop.changed() => {}
                    }
                }
                Err(e) => {
                    self.metrics.ship_failed();
                    if matches!(e, FleetError::SiteConflict { .. }) {
                        // Not an outage: retrying soon cannot help until someone fixes the
                        // configuration; keep trying slowly so the conflict stays visible.
                        backoff = self.cfg.max_backoff;
                        tracing::error!(error = %e, retry_in_s = backoff.as_secs_f64(),
                            "the central database refused this edge's site id; nothing is shipped, the rows stay in the local database");
                    } else {
                        tracing::warn!(error = %e, retry_in_s = backoff.as_secs_f64(),
                            "shipping to the central database failed; the rows stay in the local database");
                    }
                    if let Some(c) = self.central.take() {
                        c.close().await;
                    }
                    self.drain = None;
                    tokio::select! {
                        _ = tokio::time::sleep(backoff) => {}
                        _ = stop.changed() => {}
                    }
                    backoff = (backoff * 2).min(self.cfg.max_backoff);
                }
            }
        }
        if let Some(c) = self.central.take() {
            c.close().await;
        }
    }

    /// After the stop signal: ship what the writer committed last, for at most 5 s.
    async fn final_drain(&mut self) {
        let deadline = Instant::now() + Duration::from_secs(5);
        while Instant::now() < deadline {
            match tokio::time::timeout(Duration::from_secs(5), self.cycle()).await {
                Ok(Ok(c)) if c.full => continue,
                Ok(Ok(_)) => return,
                Ok(Err(e)) => {
                    tracing::info!(error = %e, "the last shipment before stopping failed; the backlog ships on the next start");
                    return;
                }
                Err(_) => return,
            }
        }
    }

    /// Connects (and resumes) if needed, then ships one batch per stream.
    async fn cycle(&mut self) -> Result<Cycle, FleetError> {
        if self.central.is_none() {
            let central = Central::connect(&self.cfg.url, 2).await?;
            self.instance = self.store.edge_instance().await?;
            let local = self.store.ship_marks().await?;
            let remote = central.site_marks(&self.cfg.site_id).await?;
            // A site the central database has never seen gets everything; otherwise resume from
            // whichever side knows less (a lost local write, or a central restore from backup).
            self.marks = remote.map_or(ShipMarks::default(), |r| local.min(r));
            tracing::info!(site_id = %self.cfg.site_id, vehicles_after = self.marks.vehicles,
                snapshots_after = self.marks.snapshots, alarm_events_after = self.marks.alarm_events,
                "connected to the central database; shipping resumes");
            self.central = Some(central);
        }
        let central = self.central.clone().expect("connected above");
        let m = self.marks;
        let batch = self.cfg.batch;
        let calibrations = self.store.calibrations_after_id(m.calibrations).await?;
        let events = self
            .store
            .alarm_events_after_id(m.alarm_events, batch)
            .await?;
        let mut alarm_ids: BTreeSet<i64> = events.iter().map(|e| e.alarm_id).collect();
        for a in self.store.alarms(AlarmFilter::Open, 10_000).await? {
            alarm_ids.insert(a.id);
        }
        let alarm_ids: Vec<i64> = alarm_ids.into_iter().collect();
        let alarms = self.store.alarms_by_ids(&alarm_ids).await?;
        let snapshots = self.store.snapshots_after_id(m.snapshots, batch).await?;
        let vehicles = self.store.vehicles_after_id(m.vehicles, batch).await?;
        let active = self.store.active_calibration_id().await?;
        let new = ShipMarks {
            vehicles: vehicles.last().map_or(m.vehicles, |v| v.id),
            snapshots: snapshots.last().map_or(m.snapshots, |v| v.id),
            alarm_events: events.last().map_or(m.alarm_events, |v| v.id),
            calibrations: calibrations.last().map_or(m.calibrations, |v| v.id),
        };
        let backlog = self.store.ship_backlog(&new).await?;
        let ingest = self.live.ingest();
        let status = EdgeStatus {
            ingest: serde_json::to_value(&ingest)?,
            last_block_ns: ingest.last_block_ns,
            backlog,
        };
        let wall_ns = now_ns();
        let counts = central
            .ship(&Shipment {
                site_id: &self.cfg.site_id,
                edge_instance: &self.instance,
                site_name: &self.cfg.site_name,
                vehicles: &vehicles,
                snapshots: &snapshots,
                alarms: &alarms,
                alarm_events: &events,
                calibrations: &calibrations,
                active_calibration: active,
                marks: new,
                status: &status,
                wall_ns,
            })
            .await?;
        self.marks = new;
        // The central side holds the marks too; a failed local write only means re-shipping.
        if let Err(e) = self.store.save_ship_marks(&new).await {
            tracing::warn!(error = %e, "saving the ship marks locally failed (the rows are shipped; a restart may ship them again)");
        }
        let rows = (vehicles.len() + snapshots.len() + events.len() + calibrations.len()) as u64;
        self.metrics.ship_succeeded(
            counts.vehicles + counts.snapshots + counts.alarm_events,
            wall_ns as f64 / 1e9,
        );
        for (stream, n) in [
            ("vehicles", backlog.vehicles),
            ("snapshots", backlog.snapshots),
            ("alarm_events", backlog.alarm_events),
            ("calibrations", backlog.calibrations),
        ] {
            self.metrics.set_ship_backlog(stream, n);
        }
        let full = [vehicles.len(), snapshots.len(), events.len()]
            .iter()
            .any(|n| *n as u32 >= batch);
        self.note_drain(full, rows, backlog.total());
        Ok(Cycle { full })
    }

    /// Logs the drain rate while a backlog drains and once when it is gone.
    fn note_drain(&mut self, full: bool, rows: u64, left: i64) {
        match (&mut self.drain, full) {
            (None, true) => {
                self.drain = Some((Instant::now(), rows));
                tracing::info!(site_id = %self.cfg.site_id, backlog_rows = left, "draining a backlog to the central database");
            }
            (Some((_, n)), true) => *n += rows,
            (Some((t0, n)), false) => {
                let total = *n + rows;
                let s = t0.elapsed().as_secs_f64().max(1e-3);
                tracing::info!(site_id = %self.cfg.site_id, rows = total, seconds = s,
                    rows_per_s = (total as f64 / s).round(), "backlog drained");
                self.drain = None;
            }
            (None, false) => {}
        }
    }
}
