//! `bridgewatch run`: the long-running daemon.
//!
//! ```text
//!  source thread ──SourceMsg──► weighing thread ──Batch──► writer task ──► store (one transaction
//!  (simulator,    sync_channel  (WimStage, MCAP   tokio     (monitor,        per batch, with the
//!   replay, TCP)  bounded        recorder)        bounded    alarms,          checkpoint)
//!                                                            live status)  ──► alert outbox ──► dispatcher
//!  API (axum) ◄── Live / Metrics / Store;  API ──Command──► writer task (ack, calibration)
//! ```
//!
//! Delivery: every channel is bounded and every send blocks when it is full, so a slow stage
//! holds the source back; nothing is dropped inside the daemon (only a TCP feed can lose blocks
//! upstream, and those are counted). A batch's vehicles, rejected events and the checkpoint
//! (monitor state + stream position) commit in one transaction, so a `kill -9` loses no
//! committed record and a restart continues from the checkpoint. Alarm transitions are written
//! (alarm row + outbox) before the batch that caused them; a crash in between makes the monitor
//! raise the same alarm again on restart, which the store folds into the open alarm.
//! Shutdown (SIGINT/SIGTERM): the source stops, the weighing stage finishes the event in
//! progress, the writer commits the last batch, then the dispatcher and the API stop.

use std::future::Future;
use std::panic::AssertUnwindSafe;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::mpsc::{RecvTimeoutError, sync_channel};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use anyhow::Context;
use tokio::sync::{mpsc, watch};

use crate::alert::{Alerter, Dispatcher};
use crate::api::error::ApiError;
use crate::api::metrics::Metrics;
use crate::api::state::{ApiConfig, AppState, Command, IngestStatus, Live};
use crate::config::Site;
use crate::config::daemon::SourceKind;
use crate::ingest::mcap::RotatingRecorder;
use crate::model::{NS_PER_S, SourceItem};
use crate::monitor::{Monitor, alarms::AlarmState as MonitorAlarmState};
use crate::store::{AlarmState, AlertNotice, CalibrationMeta, Checkpoint, IngestBatch, Store};
use crate::wim::Calibration;

use super::pipeline::{Batch, BatchPolicy, WimStage};
use super::source::{self, SimulatorResume, SourceMsg};

/// What the writer receives from the weighing thread.
enum WriterMsg {
    Batch(Batch),
    /// The source ended (a recording was read to its end, or it failed).
    SourceEnded(String),
}

/// Checkpoint state as stored (`monitor_state.state`).
#[derive(serde::Serialize, serde::Deserialize)]
struct SavedState {
    monitor: crate::monitor::MonitorState,
    /// Start of the first simulator run of this database, s since epoch.
    origin_unix_s: i64,
}

/// How the daemon ended.
#[derive(Debug, Default)]
pub struct RunSummary {
    pub blocks: u64,
    pub vehicles: u64,
    pub source_end: Option<String>,
}

/// Runs the daemon until `shutdown` completes. `token` is the API's bearer token.
pub async fn run(
    site: Site,
    token: Option<String>,
    shutdown: impl Future<Output = ()> + Send + 'static,
) -> anyhow::Result<RunSummary> {
    let cfg = site.daemon.clone();
    let started_ns = crate::store::now_ns();
    // Bind first: a busy port fails at once, not after the database and the calibration
    // (the API serves once they are ready; `api::serve` logs "HTTP API listening").
    let listener = tokio::net::TcpListener::bind(&cfg.listen)
        .await
        .with_context(|| format!("cannot listen on {}", cfg.listen))?;
    let store = Store::open(&cfg.database)
        .await
        .with_context(|| format!("opening the database {}", cfg.database))?;
    tracing::info!(database = %cfg.database, "store open");

    // Resume: the monitor and the stream position from the checkpoint.
    let checkpoint = store.load_checkpoint().await?;
    let saved: Option<SavedState> = checkpoint
        .as_ref()
        .and_then(|c| serde_json::from_value(c.state.clone()).ok());
    let origin_unix_s = saved
        .as_ref()
        .map_or(site.simulator.environment.start_unix_s, |s| s.origin_unix_s);
    let mut monitor = match saved {
        Some(s) => match Monitor::from_state(site.monitor.clone(), s.monitor) {
            Ok(m) => {
                tracing::info!("monitor state restored from the checkpoint");
                m
            }
            Err(e) => {
                tracing::warn!(error = %e, "the saved monitor state does not fit the configuration; starting a new baseline (the old history stays in the database)");
                Monitor::new(site.monitor.clone())?
            }
        },
        None => Monitor::new(site.monitor.clone())?,
    };
    let resume_after_ns = checkpoint.as_ref().and_then(|c| c.last_block_ns);
    let block_ns = source::block_ns(&site);
    let resume = SimulatorResume {
        origin_unix_s,
        next_block_unix_s: resume_after_ns.map_or(origin_unix_s, |t| (t + block_ns) / NS_PER_S),
        first_truth_id: store.next_truth_id().await?,
    };
    if let Some(t) = resume_after_ns {
        tracing::info!(after = %crate::model::rfc3339(t), "continuing after the checkpoint");
    }

    // Influence lines: the store's active calibration, or a simulated calibration run.
    let calibration = active_or_simulated_calibration(&site, &store).await?;

    let live = Arc::new(Live::default());
    let speed_factor = match cfg.source {
        SourceKind::Tcp => None,
        _ if cfg.speed == 1.0 => None,
        _ => Some(cfg.speed),
    };
    let message = match (cfg.source, speed_factor) {
        (SourceKind::Tcp, _) => format!(
            "live TCP feed from {}",
            cfg.tcp_address.as_deref().unwrap_or("?")
        ),
        (k, None) => format!("{} in real time", source_name(k)),
        (k, Some(0.0)) => format!("{} as fast as the machine allows", source_name(k)),
        (k, Some(f)) => format!("{} running {f}× accelerated", source_name(k)),
    };
    tracing::info!(source = source_name(cfg.source), "{message}");
    live.update_ingest(|s| {
        *s = IngestStatus {
            source: source_name(cfg.source).into(),
            speed_factor,
            started_ns,
            message: Some(message.clone()),
            ..IngestStatus::default()
        }
    });
    live.set_snapshot(Some(monitor.snapshot()));
    let metrics = Arc::new(Metrics::new());

    // Webhooks.
    let (stop_tx, stop_rx) = watch::channel(false);
    let (dispatcher_handle, dispatcher_task) = if site.alert.receivers.is_empty() {
        (None, None)
    } else {
        let d = Dispatcher::new(store.clone(), site.alert.clone())?;
        let h = d.handle();
        (Some(h), Some(d.spawn(stop_rx.clone())))
    };
    let alerter = Alerter::new(store.clone(), site.alert.clone(), dispatcher_handle.clone());
    let retention_task = super::retention::spawn(store.clone(), &cfg, stop_rx.clone());

    // API.
    let (cmd_tx, cmd_rx) = mpsc::channel::<Command>(16);
    let state = AppState {
        store: store.clone(),
        site: Arc::new(site.clone()),
        live: live.clone(),
        config: Arc::new(ApiConfig {
            token,
            external_url: site.alert.external_url.clone(),
            ..ApiConfig::default()
        }),
        metrics: metrics.clone(),
        commands: cmd_tx,
        dispatcher: dispatcher_handle,
    };
    let mut api_stop = stop_rx.clone();
    let api_task = tokio::spawn(crate::api::serve(listener, state, async move {
        let _ = api_stop.wait_for(|s| *s).await;
    }));

    // Source → weighing → writer.
    let stop = Arc::new(AtomicBool::new(false));
    let (src_tx, src_rx) = sync_channel::<SourceMsg>(cfg.queue_capacity);
    let source_thread = source::spawn(
        cfg.source,
        &site,
        resume,
        src_tx,
        stop.clone(),
        tokio::runtime::Handle::current(),
    )?;
    let (batch_tx, mut batch_rx) = mpsc::channel::<WriterMsg>(cfg.queue_capacity.clamp(1, 16));
    let new_calibration: Arc<Mutex<Option<Option<Calibration>>>> = Arc::new(Mutex::new(None));
    let lost = Arc::new(AtomicU64::new(0));
    let weigh_thread = {
        let site = site.clone();
        let new_calibration = new_calibration.clone();
        let lost = lost.clone();
        let metrics = metrics.clone();
        std::thread::Builder::new()
            .name("weigh".into())
            .spawn(move || {
                weigh_loop(
                    &site,
                    calibration,
                    resume_after_ns,
                    src_rx,
                    batch_tx,
                    new_calibration,
                    lost,
                    metrics,
                )
            })?
    };

    // Shutdown: stop the source; everything downstream drains.
    let (down_tx, mut down_rx) = watch::channel(false);
    {
        let stop = stop.clone();
        tokio::spawn(async move {
            shutdown.await;
            tracing::info!("shutting down: draining the pipeline");
            stop.store(true, Ordering::Relaxed);
            let _ = down_tx.send(true);
        });
    }

    let mut summary = RunSummary::default();
    let mut cmd_rx = cmd_rx;
    let mut last_snapshot_ns: Option<i64> = None;
    let snapshot_every_ns = (cfg.snapshot_interval_s * 1e9) as i64;
    let mut ready = false;
    let mut recent_truths = std::collections::VecDeque::new();
    // Open while the weighing stage runs; after the source ends the API keeps serving (and
    // commands are still answered) until the shutdown signal.
    let mut pipeline_open = true;
    loop {
        tokio::select! {
            msg = batch_rx.recv(), if pipeline_open => {
                let Some(msg) = msg else {
                    pipeline_open = false;
                    if stop.load(Ordering::Relaxed) {
                        break;
                    }
                    continue;
                };
                match msg {
                    WriterMsg::SourceEnded(why) => {
                        tracing::warn!(reason = %why, "the source ended; the API keeps serving");
                        live.update_ingest(|s| {
                            s.ready = false;
                            s.message = Some(format!("source ended: {why}"));
                        });
                        summary.source_end = Some(why);
                    }
                    WriterMsg::Batch(batch) => {
                        metrics.set_queue_depth("batches", batch_rx.len());
                        if !ready {
                            ready = true;
                            live.update_ingest(|s| s.ready = true);
                        }
                        let weighed = !batch.vehicles.is_empty();
                        write_batch(
                            &store, &alerter, &mut monitor, &live, &metrics, &site,
                            origin_unix_s, batch, &lost, &mut summary, &mut recent_truths,
                        ).await;
                        if !weighed {
                            continue;
                        }
                        // One snapshot per batch with vehicles: for the API, and into the
                        // history at most every `snapshot_interval_s` of data time.
                        let snap = monitor.snapshot();
                        if let Some(at) = snap.at_ns
                            && last_snapshot_ns.is_none_or(|t| at - t >= snapshot_every_ns)
                        {
                            match serde_json::to_value(&snap) {
                                Ok(v) => match store.insert_snapshot(at, &v).await {
                                    Ok(_) => last_snapshot_ns = Some(at),
                                    Err(e) => tracing::error!(error = %e, "storing an indicator snapshot failed"),
                                },
                                Err(e) => tracing::error!(error = %e, "encoding an indicator snapshot failed"),
                            }
                        }
                        live.set_snapshot(Some(snap));
                    }
                }
            }
            Some(cmd) = cmd_rx.recv() => {
                handle_command(cmd, &store, &mut monitor, &site, &new_calibration, &live, origin_unix_s).await;
            }
            _ = down_rx.wait_for(|d| *d), if !pipeline_open => break,
        }
    }

    let _ = source_thread.join();
    let _ = weigh_thread.join();
    let _ = stop_tx.send(true);
    if let Some(t) = dispatcher_task {
        let _ = t.await;
    }
    if let Some(t) = retention_task {
        let _ = t.await;
    }
    match api_task.await {
        Ok(Err(e)) => tracing::error!(error = %e, "the API server failed"),
        Err(e) => tracing::error!(error = %e, "the API task panicked"),
        Ok(Ok(())) => {}
    }
    store.close().await;
    tracing::info!(
        blocks = summary.blocks,
        vehicles = summary.vehicles,
        "stopped cleanly"
    );
    Ok(summary)
}

fn source_name(k: SourceKind) -> &'static str {
    match k {
        SourceKind::Simulator => "simulator",
        SourceKind::Replay => "replay",
        SourceKind::Tcp => "tcp",
    }
}

/// The weighing thread: source messages in, batches out. A panic inside the engine (a bug, never
/// expected on data) is caught, counted, and the stage restarts with a fresh engine.
#[allow(clippy::too_many_arguments)]
fn weigh_loop(
    site: &Site,
    calibration: Option<Calibration>,
    resume_after_ns: Option<i64>,
    rx: std::sync::mpsc::Receiver<SourceMsg>,
    tx: mpsc::Sender<WriterMsg>,
    new_calibration: Arc<Mutex<Option<Option<Calibration>>>>,
    lost: Arc<AtomicU64>,
    metrics: Arc<Metrics>,
) {
    let policy = BatchPolicy {
        max_blocks: 60,
        max_events: 64,
    };
    let make = |cal: Option<Calibration>| {
        WimStage::new(site, cal, policy).map(|s| s.resume_after(resume_after_ns))
    };
    let mut current_cal = calibration;
    let mut stage = match make(current_cal.clone()) {
        Ok(s) => s,
        Err(e) => {
            let _ = tx.blocking_send(WriterMsg::SourceEnded(format!(
                "the weighing stage cannot start: {e}"
            )));
            return;
        }
    };
    let mut recorder = site.daemon.record_dir.as_ref().and_then(|dir| {
        RotatingRecorder::new(dir, site)
            .inspect_err(|e| tracing::error!(error = %e, dir, "cannot record: recording is off"))
            .ok()
    });
    let mut last_send = Instant::now();
    let flush_every = Duration::from_secs(1);
    let send = |b: Batch| tx.blocking_send(WriterMsg::Batch(b)).is_ok();
    loop {
        if let Ok(mut g) = new_calibration.lock()
            && let Some(cal) = g.take()
        {
            if let Err(e) = stage.set_calibration(site, cal.clone()) {
                tracing::error!(error = %e, "the new calibration cannot be used; keeping the old one");
            } else {
                current_cal = cal;
                tracing::info!("new calibration in use");
            }
        }
        match rx.recv_timeout(Duration::from_millis(200)) {
            Ok(SourceMsg::Item(item)) => {
                if let Some(r) = recorder.as_mut()
                    && let Err(e) = r.write(&item)
                {
                    tracing::error!(error = %e, "recording failed: recording is off");
                    recorder = None;
                }
                if let SourceItem::Block(_) = item {
                    metrics.inc_blocks(1);
                }
                let out = std::panic::catch_unwind(AssertUnwindSafe(|| stage.push(&item)));
                match out {
                    Ok(Some(b)) => {
                        if !send(b) {
                            return;
                        }
                        last_send = Instant::now();
                    }
                    Ok(None) => {}
                    Err(_) => {
                        tracing::error!(
                            "the weighing stage failed on a block; restarting it (the event in progress is lost)"
                        );
                        metrics.inc_dropped("weigh");
                        match make(current_cal.clone()) {
                            Ok(s) => stage = s,
                            Err(e) => {
                                tracing::error!(error = %e, "the weighing stage cannot restart");
                                return;
                            }
                        }
                    }
                }
            }
            Ok(SourceMsg::Lost(n)) => {
                lost.fetch_add(n, Ordering::Relaxed);
                for _ in 0..n {
                    metrics.inc_dropped("feed");
                }
            }
            Ok(SourceMsg::Ended(why)) => {
                let b = stage.finish();
                if !b.is_empty() {
                    send(b);
                }
                let _ = tx.blocking_send(WriterMsg::SourceEnded(why));
                break;
            }
            Err(RecvTimeoutError::Timeout) => {}
            Err(RecvTimeoutError::Disconnected) => {
                let b = stage.finish();
                if !b.is_empty() {
                    send(b);
                }
                break;
            }
        }
        if last_send.elapsed() >= flush_every {
            let b = stage.take();
            if !b.is_empty() && !send(b) {
                return;
            }
            last_send = Instant::now();
        }
    }
    if let Some(r) = recorder
        && let Err(e) = r.finish()
    {
        tracing::error!(error = %e, "closing the recording failed");
    }
}

/// Monitor, alarms, then the batch with its checkpoint in one transaction, then the live status
/// and metrics. A store failure is retried with backoff: the batch is never dropped (the
/// pipeline waits behind it).
#[allow(clippy::too_many_arguments)]
async fn write_batch(
    store: &Store,
    alerter: &Alerter,
    monitor: &mut Monitor,
    live: &Live,
    metrics: &Metrics,
    site: &Site,
    origin_unix_s: i64,
    mut batch: Batch,
    lost: &AtomicU64,
    summary: &mut RunSummary,
    recent_truths: &mut std::collections::VecDeque<(u64, u8, i64)>,
) {
    let mut notices = Vec::new();
    // The simulator's truth arrives before its vehicle, possibly in an earlier batch.
    recent_truths.extend(batch.truths.iter().map(|t| (t.id, t.lane, t.arrival_ns)));
    while recent_truths.len() > 256 {
        recent_truths.pop_front();
    }
    for (record, _) in &mut batch.vehicles {
        if let Some((id, _, _)) = recent_truths
            .iter()
            .find(|(_, lane, t)| *lane == record.lane && (t - record.time_ns).abs() < NS_PER_S / 5)
        {
            record.truth_id = Some(*id);
        }
        let outcome = monitor.push(record);
        for e in outcome.alarms {
            let state = match e.state {
                MonitorAlarmState::Firing => AlarmState::Firing,
                MonitorAlarmState::Resolved => AlarmState::Resolved,
                MonitorAlarmState::Acknowledged => AlarmState::Acknowledged,
                _ => continue,
            };
            let mut labels = e.labels.clone();
            labels.insert("site".into(), site.name.clone());
            labels.insert("statistic".into(), e.statistic.name().into());
            notices.push(AlertNotice {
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
            });
        }
    }
    for n in &notices {
        let mut wait = Duration::from_millis(200);
        loop {
            match alerter.notify(n).await {
                Ok(_) => break,
                Err(e) => {
                    tracing::error!(error = %e, rule = %n.rule, "recording an alarm failed; retrying");
                    tokio::time::sleep(wait).await;
                    wait = (wait * 2).min(Duration::from_secs(30));
                }
            }
        }
    }
    let saved = SavedState {
        monitor: monitor.state().clone(),
        origin_unix_s,
    };
    let checkpoint = batch.last_block_ns.map(|t| Checkpoint {
        state: serde_json::to_value(&saved).unwrap_or(serde_json::Value::Null),
        last_seq: batch.last_seq,
        last_block_ns: Some(t),
    });
    let mut wait = Duration::from_millis(200);
    loop {
        let r = store
            .write_batch(IngestBatch {
                vehicles: &batch.vehicles,
                rejected: &batch.rejected,
                truths: &batch.truths,
                checkpoint: checkpoint.as_ref(),
            })
            .await;
        match r {
            Ok(_) => break,
            Err(e) => {
                tracing::error!(error = %e, "writing a batch failed; retrying (ingest waits)");
                tokio::time::sleep(wait).await;
                wait = (wait * 2).min(Duration::from_secs(30));
            }
        }
    }
    summary.blocks += batch.blocks;
    summary.vehicles += batch.vehicles.len() as u64;
    metrics.inc_events((batch.vehicles.len() + batch.rejected.len()) as u64);
    for (r, _) in &batch.vehicles {
        metrics.inc_vehicle(r.lane);
    }
    for r in &batch.rejected {
        metrics.inc_rejected(&r.reason);
    }
    let now = crate::store::now_ns();
    if let Some(t) = batch.last_block_ns {
        metrics.set_ingest_lag_seconds(((now - t) as f64 / 1e9).max(0.0));
    }
    live.update_ingest(|s| {
        s.blocks += batch.blocks;
        s.vehicles += batch.vehicles.len() as u64;
        s.rejected += batch.rejected.len() as u64;
        s.dropped = lost.load(Ordering::Relaxed);
        if batch.last_block_ns.is_some() {
            s.last_block_ns = batch.last_block_ns;
            s.last_block_wall_ns = Some(now);
        }
        if let Some((r, _)) = batch.vehicles.last() {
            s.last_vehicle_ns = Some(r.time_ns);
        }
    });
}

async fn handle_command(
    cmd: Command,
    store: &Store,
    monitor: &mut Monitor,
    site: &Site,
    new_calibration: &Mutex<Option<Option<Calibration>>>,
    live: &Live,
    origin_unix_s: i64,
) {
    match cmd {
        Command::Acknowledge {
            alarm_id,
            by,
            reply,
        } => {
            let now = crate::store::now_ns();
            let r = async {
                let row = store.acknowledge_alarm(alarm_id, &by, now).await?;
                let id = crate::monitor::alarms::alarm_id(&row.rule, row.bin.map(|b| b as usize));
                match monitor.acknowledge(&id, &by, now) {
                    Ok(_) => {
                        let cp = store.load_checkpoint().await?;
                        let saved = SavedState {
                            monitor: monitor.state().clone(),
                            origin_unix_s,
                        };
                        store
                            .save_checkpoint(&Checkpoint {
                                state: serde_json::to_value(&saved)
                                    .unwrap_or(serde_json::Value::Null),
                                last_seq: cp.as_ref().and_then(|c| c.last_seq),
                                last_block_ns: cp.as_ref().and_then(|c| c.last_block_ns),
                            })
                            .await?;
                        live.set_snapshot(Some(monitor.snapshot()));
                    }
                    Err(e) => tracing::warn!(error = %e, alarm = alarm_id, "the monitor does not know this alarm as firing; acknowledged in the store only"),
                }
                Ok::<_, ApiError>(row)
            }
            .await;
            let _ = reply.send(r);
        }
        Command::ActivateCalibration { id, reply } => {
            let r = async {
                let c = store
                    .calibration(id)
                    .await?
                    .ok_or(crate::store::StoreError::NotFound {
                        what: "calibration",
                        id,
                    })?;
                let cal: Calibration = serde_json::from_value(c.data.clone()).map_err(|e| {
                    ApiError::Unprocessable(format!("stored calibration {id} is unreadable: {e}"))
                })?;
                cal.check_site(site).map_err(|e| {
                    ApiError::Unprocessable(format!("calibration {id} does not fit the site: {e}"))
                })?;
                store.activate_calibration(id).await?;
                if let Ok(mut g) = new_calibration.lock() {
                    *g = Some(Some(cal));
                }
                Ok::<_, ApiError>(())
            }
            .await;
            let _ = reply.send(r);
        }
    }
}

/// The active calibration from the store; with the simulator source and none stored, calibrate
/// from a simulated run of known trucks first and store it.
async fn active_or_simulated_calibration(
    site: &Site,
    store: &Store,
) -> anyhow::Result<Option<Calibration>> {
    if let Some(c) = store.active_calibration().await? {
        let cal: Calibration = serde_json::from_value(c.data.clone())
            .with_context(|| format!("stored calibration {} is unreadable", c.id))?;
        cal.check_site(site)
            .with_context(|| format!("stored calibration {} does not fit the site", c.id))?;
        tracing::info!(id = c.id, label = %c.label, "using the active calibration");
        return Ok(Some(cal));
    }
    let n = site.daemon.calibration_trucks;
    if site.daemon.source != SourceKind::Simulator || n == 0 {
        tracing::warn!(
            "no calibration in the database: weighing with the theoretical influence lines (records flagged UNCALIBRATED); run `bridgewatch calibrate --db`"
        );
        return Ok(None);
    }
    tracing::info!(
        trucks = n,
        "no calibration in the database: calibrating from a simulated run of known trucks"
    );
    let site2 = site.clone();
    let seed = site.daemon.seed;
    let cal = tokio::task::spawn_blocking(move || super::simulated_calibration(&site2, n, seed))
        .await
        .context("the calibration task failed")??;
    let created = crate::model::rfc3339(crate::store::now_ns());
    let meta = CalibrationMeta {
        label: format!("simulated run of {n} trucks, {created}"),
        metadata: serde_json::json!({
            "site": cal.site,
            "method": cal.method,
            "source": "simulator calibration run",
            "trucks": n,
            "seed": seed,
        }),
    };
    let id = store
        .insert_calibration(&meta, &serde_json::to_value(&cal)?, true)
        .await?;
    tracing::info!(id, "calibration stored and active");
    Ok(Some(cal))
}
