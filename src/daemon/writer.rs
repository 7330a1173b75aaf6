//! The daemon's store writer as a type (issue 13 item 4): one [`Writer`] owns everything the
//! writer task needs — the store, the monitor, the alerter, the live status, the checkpoint state
//! — so a batch is written by one method, the checkpoint is built in one place
//! ([`Writer::checkpoint`]), and every store write that must not be dropped goes through one
//! retry helper ([`retry`]).
//!
//! Restart (issue 15): the checkpoint carries the weighing stage's [`ResumePoint`]. After a
//! restart the stage reads the source again from it and emits again the vehicles listed in it;
//! the store ignores them as duplicates and the writer does not feed them to the monitor twice.

use std::collections::{HashSet, VecDeque};
use std::future::Future;
use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};
use std::time::Duration;

use super::status::{Live, Metrics};
use crate::alert::Alerter;
use crate::config::Site;
use crate::monitor::alarms::{AlarmEvent, AlarmState};
use crate::monitor::{Monitor, MonitorState};
use crate::store::{AlarmStatus, AlertNotice, Checkpoint, IngestBatch, Store};
use crate::wim::selfcal::{DriftTransition, SelfCalibration};

use super::status::SelfCalView;

use super::pipeline::{Batch, ResumePoint};

/// How the daemon ended: what the writer committed and why the source stopped.
#[derive(Debug, Default)]
pub struct RunSummary {
    pub blocks: u64,
    pub vehicles: u64,
    pub source_end: Option<String>,
}

/// Checkpoint state as stored (`monitor_state.state`).
#[derive(Debug, serde::Serialize, serde::Deserialize)]
pub struct SavedState {
    pub monitor: MonitorState,
    /// Start of the first simulator run of this database, s since epoch.
    pub origin_unix_s: i64,
    /// Where the weighing stage continues (absent in checkpoints written before issue 15:
    /// then it continues after `last_block_ns` with a fresh engine).
    #[serde(default)]
    pub resume: Option<ResumePoint>,
    /// The steer-axle self-calibration, committed with the records it has seen (absent when
    /// off, and in checkpoints written before it).
    #[serde(default)]
    pub selfcal: Option<SelfCalibration>,
}

/// A monitor alarm event as the outbox notice of its transition. Only transitions an operator
/// is told about have one: `Inactive` and `Pending` are refused (returned as the error).
impl TryFrom<&AlarmEvent> for AlertNotice {
    type Error = AlarmState;

    fn try_from(e: &AlarmEvent) -> Result<Self, Self::Error> {
        let state = match e.state {
            AlarmState::Firing => AlarmStatus::Firing,
            AlarmState::Resolved => AlarmStatus::Resolved,
            AlarmState::Acknowledged => AlarmStatus::Acknowledged,
            other => return Err(other),
        };
        let mut labels = e.labels.clone();
        labels.insert("statistic".into(), e.statistic.name().into());
        Ok(AlertNotice {
            alarm_id: None,
            rule: e.rule.clone(),
            bin: e.bin.map(|b| b as u32),
            state,
            value: e.value,
            threshold: e.threshold,
            labels,
            annotations: e.annotations.clone(),
            at_ns: e.at_ns,
            by: None,
        })
    }
}

/// Runs `op` until it succeeds, waiting 200 ms, doubling up to 30 s, between attempts; every
/// failure is logged with `what`. For writes that hold the pipeline rather than lose data.
pub async fn retry<T, E, F, Fut>(what: &str, mut op: F) -> T
where
    E: std::fmt::Display,
    F: FnMut() -> Fut,
    Fut: Future<Output = Result<T, E>>,
{
    let mut wait = Duration::from_millis(200);
    loop {
        match op().await {
            Ok(v) => return v,
            Err(e) => {
                tracing::error!(error = %e, "{what} failed; retrying (ingest waits)");
                tokio::time::sleep(wait).await;
                wait = (wait * 2).min(Duration::from_secs(30));
            }
        }
    }
}

/// The writer task's state.
pub struct Writer {
    pub store: Store,
    pub alerter: Alerter,
    pub monitor: Monitor,
    pub live: Arc<Live>,
    pub metrics: Arc<Metrics>,
    pub site: Arc<Site>,
    pub origin_unix_s: i64,
    /// Blocks the feed reported lost (shared with the weighing thread).
    pub lost: Arc<AtomicU64>,
    pub summary: RunSummary,
    /// The simulator's truths arrive before their vehicles, possibly in an earlier batch.
    recent_truths: VecDeque<(u64, u8, i64)>,
    /// The stream position of the last committed batch: (`last_seq`, `last_block_ns`).
    position: (Option<u64>, Option<i64>),
    resume: Option<ResumePoint>,
    /// Vehicles the monitor counted before the restart, emitted again by the resumed stage.
    replayed: HashSet<(u8, i64)>,
    /// The steer-axle self-calibration of the reported weights (`None`: off).
    selfcal: Option<SelfCalibration>,
    /// The id of the calibration the weighing thread was last told to use (the trackers take it
    /// at the swap, in stream order).
    next_calibration_id: Option<i64>,
}

/// The alarm rule of a lane's self-calibration drift (one open alarm per lane).
pub(crate) fn selfcal_rule(lane: u8) -> String {
    format!("selfcal_drift_lane{lane}")
}

impl Writer {
    #[allow(clippy::too_many_arguments)]
    pub fn new(
        store: Store,
        alerter: Alerter,
        monitor: Monitor,
        live: Arc<Live>,
        metrics: Arc<Metrics>,
        site: Arc<Site>,
        origin_unix_s: i64,
        lost: Arc<AtomicU64>,
        checkpoint: Option<&Checkpoint>,
        resume: Option<ResumePoint>,
    ) -> Self {
        let replayed = resume
            .as_ref()
            .map(|r| r.replayed.iter().copied().collect())
            .unwrap_or_default();
        Self {
            store,
            alerter,
            monitor,
            live,
            metrics,
            site,
            origin_unix_s,
            lost,
            summary: RunSummary::default(),
            recent_truths: VecDeque::new(),
            position: checkpoint.map_or((None, None), |c| (c.last_seq, c.last_block_ns)),
            resume,
            replayed,
            selfcal: None,
            next_calibration_id: None,
        }
    }

    /// Turns the self-calibration on with this state (restored from the checkpoint or new).
    pub(crate) fn with_selfcal(mut self, selfcal: Option<SelfCalibration>) -> Self {
        self.next_calibration_id = selfcal.as_ref().and_then(|s| s.calibration_id());
        self.selfcal = selfcal;
        self.publish_selfcal();
        self
    }

    /// The calibration `id` was sent to the weighing thread: the trackers reset to it where the
    /// swap falls in the stream.
    pub(crate) fn calibration_sent(&mut self, id: i64) {
        self.next_calibration_id = Some(id);
    }

    /// The self-calibration's state as the API shows it.
    pub(crate) fn selfcal_view(&self) -> SelfCalView {
        let cfg = self.monitor.config().selfcal;
        match &self.selfcal {
            Some(s) => SelfCalView {
                enabled: true,
                window: s.params().window,
                max_correction: s.params().max_correction,
                calibration_id: s.calibration_id(),
                lanes: s.status(),
            },
            None => SelfCalView {
                enabled: false,
                window: cfg.window,
                max_correction: cfg.max_correction,
                calibration_id: None,
                lanes: Vec::new(),
            },
        }
    }

    fn publish_selfcal(&self) {
        let v = self.selfcal_view();
        self.metrics.set_selfcal(&v.lanes);
        self.live.set_selfcal(v);
    }

    /// A drift transition as the alarm notice of a warning (a thing to look at: a calibration
    /// check, or a stiffness change the monitor's own indicators will judge).
    fn selfcal_notice(&self, t: DriftTransition, at_ns: i64) -> AlertNotice {
        let bound = self
            .selfcal
            .as_ref()
            .map_or(f64::NAN, |s| s.params().max_correction);
        let mut labels = std::collections::BTreeMap::new();
        labels.insert("severity".into(), "warning".into());
        labels.insert("lane".into(), t.lane.to_string());
        labels.insert("statistic".into(), "selfcal_steer_median".into());
        labels.insert("site".into(), self.site.name.clone());
        let mut annotations = std::collections::BTreeMap::new();
        annotations.insert(
            "summary".into(),
            format!(
                "lane {}: the steer-axle median of 5-axle articulated trucks drifted {:+.1} % \
                 from its reference (bound ±{:.1} %)",
                t.lane,
                100.0 * t.drift,
                100.0 * bound
            ),
        );
        annotations.insert(
            "description".into(),
            "Not absorbed: reported weights are corrected by the bound at most, the damage \
             indicators use the campaign's calibration. Check the calibration (a campaign) and \
             the stiffness indicators."
                .into(),
        );
        AlertNotice {
            alarm_id: None,
            rule: selfcal_rule(t.lane),
            bin: None,
            state: if t.exceeded {
                AlarmStatus::Firing
            } else {
                AlarmStatus::Resolved
            },
            value: t.drift,
            threshold: bound,
            labels,
            annotations,
            at_ns,
            by: None,
        }
    }

    /// The checkpoint as it stands: monitor state, resume point and stream position.
    pub fn checkpoint(&self) -> Checkpoint {
        let saved = SavedState {
            monitor: self.monitor.state().clone(),
            origin_unix_s: self.origin_unix_s,
            resume: self.resume.clone(),
            selfcal: self.selfcal.clone(),
        };
        Checkpoint {
            state: serde_json::to_value(&saved).unwrap_or(serde_json::Value::Null),
            last_seq: self.position.0,
            last_block_ns: self.position.1,
        }
    }

    /// Writes the checkpoint alone (after an acknowledgement changed the monitor).
    pub async fn save_checkpoint(&self) -> Result<(), crate::store::StoreError> {
        self.store.save_checkpoint(&self.checkpoint()).await
    }

    /// Monitor, alarms, then the batch with its checkpoint in one transaction, then the live
    /// status and metrics. A store failure is retried with backoff: the batch is never dropped
    /// (the pipeline waits behind it).
    pub async fn write(&mut self, mut batch: Batch) {
        let mut notices = Vec::new();
        // A resumed feed sends some truths again: keep one entry per truth.
        for t in &batch.truths {
            if !self.recent_truths.iter().any(|&(id, ..)| id == t.id) {
                self.recent_truths.push_back((t.id, t.lane, t.arrival_ns));
            }
        }
        while self.recent_truths.len() > 256 {
            self.recent_truths.pop_front();
        }
        // The simulator's truth arrives before its vehicle, possibly in an earlier batch; the
        // house's one matching rule (nearest first, one to one, ±MATCH_TOLERANCE_NS).
        let keys: Vec<(u8, i64)> = batch
            .vehicles
            .iter()
            .map(|(r, _)| (r.lane, r.time_ns))
            .collect();
        let known: Vec<(u8, i64)> = self.recent_truths.iter().map(|&(_, l, t)| (l, t)).collect();
        for (ri, ti) in crate::harness::match_keys(&keys, &known) {
            batch.vehicles[ri].0.truth_id = Some(self.recent_truths[ti].0);
        }
        // The self-calibration sees what the monitor sees, in the same order, and only gives
        // each record the factor its *reported* weights are divided by: the monitor keeps the
        // campaign's weights (docs/calibration.md, "Between campaigns").
        let mut factors = Vec::new();
        let mut drifts: Vec<(DriftTransition, i64)> = Vec::new();
        let n_vehicles = batch.vehicles.len();
        for i in 0..=n_vehicles {
            if batch.calibration_swaps.contains(&i) {
                let at = batch
                    .vehicles
                    .get(i)
                    .or(batch.vehicles.last())
                    .map_or(batch.last_block_ns.unwrap_or(0), |(r, _)| r.time_ns);
                let id = self.next_calibration_id;
                if let Some(sc) = &mut self.selfcal {
                    let resolved = sc.reset(id, 0.0);
                    tracing::info!(
                        calibration = ?id,
                        "new calibration: the self-calibration learns its references again"
                    );
                    drifts.extend(resolved.into_iter().map(|t| (t, at)));
                }
            }
            let Some((record, _)) = batch.vehicles.get(i) else {
                break;
            };
            if self.replayed.remove(&(record.lane, record.time_ns)) {
                continue;
            }
            let outcome = self.monitor.push(record);
            for e in &outcome.alarms {
                if let Ok(mut n) = AlertNotice::try_from(e) {
                    n.labels.insert("site".into(), self.site.name.clone());
                    notices.push(n);
                }
            }
            if let Some(sc) = &mut self.selfcal {
                let a = sc.push(record);
                factors.push((record.lane, record.time_ns, a.factor));
                if let Some(t) = a.transition {
                    if t.exceeded {
                        tracing::warn!(
                            lane = t.lane,
                            drift = t.drift,
                            "self-calibration drift beyond its bound: reported, not absorbed"
                        );
                    }
                    drifts.push((t, record.time_ns));
                }
            }
        }
        for (t, at) in drifts {
            notices.push(self.selfcal_notice(t, at));
        }
        for n in &notices {
            retry("recording an alarm", || self.alerter.notify(n)).await;
        }
        if batch.last_block_ns.is_some() {
            self.position = (batch.last_seq, batch.last_block_ns);
        }
        if batch.resume.is_some() {
            self.resume = batch.resume.take();
        }
        let checkpoint = self.checkpoint();
        let checkpoint = batch.last_block_ns.map(|_| &checkpoint);
        let counts = retry("writing a batch", || {
            self.store.write_batch(IngestBatch {
                vehicles: &batch.vehicles,
                rejected: &batch.rejected,
                truths: &batch.truths,
                checkpoint,
                selfcal_factors: &factors,
            })
        })
        .await;
        let inserted = counts.vehicles.inserted;
        if self.selfcal.is_some() {
            self.publish_selfcal();
        }
        self.summary.blocks += batch.blocks;
        self.summary.vehicles += inserted;
        // Only what this batch stored for the first time: the records a resumed stage weighs
        // again are duplicates in the store and were counted by the run that committed them.
        let metrics = &self.metrics;
        metrics.inc_events(inserted + counts.rejected.inserted);
        for lane in &counts.inserted_lanes {
            metrics.inc_vehicle(*lane);
        }
        for reason in &counts.inserted_reasons {
            metrics.inc_rejected(reason);
        }
        let now = crate::model::time::now_ns();
        if let Some(t) = batch.last_block_ns {
            metrics.set_ingest_lag_seconds(self.live.ingest_lag_seconds(now, t));
        }
        let dropped = self.lost.load(Ordering::Relaxed);
        self.live.update_ingest(|s| {
            s.blocks += batch.blocks;
            s.vehicles += inserted;
            s.rejected += batch.rejected.len() as u64;
            s.dropped = dropped;
            if batch.last_block_ns.is_some() {
                s.last_block_ns = batch.last_block_ns;
                s.last_block_wall_ns = Some(now);
            }
            if let Some((r, _)) = batch.vehicles.last() {
                s.last_vehicle_ns = Some(r.time_ns);
            }
        });
    }
}
