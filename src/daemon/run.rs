//! `bridgewatch run`: the long-running daemon.
//!
//! ```text
//!  source thread ──SourceMsg──► weighing thread ──Batch──► writer task ──► store (one transaction
//!  (simulator,    sync_channel  (WimStage, MCAP   tokio     (monitor,        per batch, with the
//!   replay, TCP)  bounded        recorder)        bounded    alarms,          checkpoint)
//!                                                            live status)  ──► alert outbox ──► dispatcher
//!  API (axum) ◄── Live / Metrics / Store;  API ──ControlCommand──► writer task (ack, calibration)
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
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::mpsc::{RecvTimeoutError, SyncSender, sync_channel};
use std::time::{Duration, Instant};

use anyhow::Context;
use tokio::sync::{mpsc, watch};

use crate::alert::{Alerter, Dispatcher};
use crate::api::{ApiConfig, AppState};
use crate::config::daemon::{Source, SourceKind};
use crate::config::{Config, PublishedSite, Site};
use crate::ingest::mcap::RotatingRecorder;
use crate::model::{NS_PER_S, SourceItem};
use crate::monitor::Monitor;
use crate::store::{CalibrationMeta, Store};
use crate::wim::Calibration;
use crate::wim::selfcal::{SelfCalibration, SteerParams};

use super::pipeline::{Batch, BatchPolicy, ResumePoint, WimStage};
use super::source::{self, SimulatorResume, SourceMsg, WeighMsg};
use super::status::{CommandError, ControlCommand, IngestStatus, Live, Metrics};
use super::writer::{SavedState, Writer};

/// What the writer receives from the weighing thread.
enum WriterMsg {
    Batch(Box<Batch>),
    /// The source ended (a recording was read to its end, or it failed).
    SourceEnded(String),
}

/// How the daemon ended (the writer keeps it; defined beside the writer so the two files do
/// not import each other).
pub(crate) use super::writer::RunSummary;

/// Runs the daemon until `shutdown` completes. `token` is the API's bearer token.
pub async fn run(
    config: Config,
    token: Option<String>,
    shutdown: impl Future<Output = ()> + Send + 'static,
) -> anyhow::Result<RunSummary> {
    let site = config.site.clone();
    let cfg = config.daemon.clone();
    let started_ns = crate::model::time::now_ns();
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
        .map_or(config.simulator.environment.start_unix_s, |s| {
            s.origin_unix_s
        });
    let resume_after_ns = checkpoint.as_ref().and_then(|c| c.last_block_ns);
    // Where the weighing stage continues: the saved resume point, or (a checkpoint from before
    // resume points) after the last block processed, with a fresh engine.
    let resume_point = saved.as_ref().and_then(|s| s.resume.clone()).or_else(|| {
        resume_after_ns.map(|t| ResumePoint {
            from_ns: t + 1,
            from_seq: checkpoint.as_ref().and_then(|c| c.last_seq).map(|s| s + 1),
            engine: None,
            replayed: Vec::new(),
        })
    });
    let saved_selfcal = saved.as_ref().and_then(|s| s.selfcal.clone());
    let monitor = match saved {
        Some(s) => match Monitor::from_state(config.monitor.clone(), s.monitor) {
            Ok(m) => {
                tracing::info!("monitor state restored from the checkpoint");
                m
            }
            Err(e) => {
                tracing::warn!(error = %e, "the saved monitor state does not fit the configuration; starting a new baseline (the old history stays in the database)");
                Monitor::new(config.monitor.clone())?
            }
        },
        None => Monitor::new(config.monitor.clone())?,
    };
    let block_ns = source::block_ns(&site);
    let resume = SimulatorResume {
        origin_unix_s,
        next_block_unix_s: resume_after_ns.map_or(origin_unix_s, |t| (t + block_ns) / NS_PER_S),
        first_truth_id: store.next_truth_id().await?,
    };
    if let Some(p) = &resume_point {
        tracing::info!(
            from = %crate::model::time::rfc3339(p.from_ns),
            engine_state = p.engine.is_some(),
            replayed = p.replayed.len(),
            "continuing from the checkpoint"
        );
    }

    // Influence lines: the store's active calibration, or a simulated calibration run.
    let calibration = active_or_simulated_calibration(&config, &store).await?;
    let active_id = store.active_calibration().await?.map(|c| c.id);
    let selfcal = selfcal_state(&config, saved_selfcal, active_id);

    let live = Arc::new(Live::new(Duration::from_secs_f64(cfg.stale_after_s)));
    let kind = cfg.source.kind();
    let speed_factor = match cfg.source {
        Source::Tcp { .. } => None,
        _ if cfg.speed == 1.0 => None,
        _ => Some(cfg.speed),
    };
    let message = match (&cfg.source, speed_factor) {
        (Source::Tcp { address }, _) => format!("live TCP feed from {address}"),
        (_, None) => format!("{} in real time", kind.name()),
        (_, Some(0.0)) => format!("{} as fast as the machine allows", kind.name()),
        (_, Some(f)) => format!("{} running {f}× accelerated", kind.name()),
    };
    tracing::info!(source = kind.name(), "{message}");
    live.update_ingest(|s| {
        *s = IngestStatus {
            source: kind.name().into(),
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
    let (dispatcher_handle, dispatcher_task) = if config.alert.receivers.is_empty() {
        (None, None)
    } else {
        let d = Dispatcher::new(store.clone(), config.alert.clone())?;
        let h = d.handle();
        (Some(h), Some(d.spawn(stop_rx.clone())))
    };
    let alerter = Alerter::new(
        store.clone(),
        config.alert.clone(),
        dispatcher_handle.clone(),
    );
    let retention_task = super::retention::spawn(store.clone(), &cfg, stop_rx.clone());
    // Fleet: ship to the central PostgreSQL when `[daemon] central_url_env` is set.
    let ship_task = crate::fleet::ShipConfig::from_daemon(&site.name, &cfg)?.map(|c| {
        tracing::info!(site_id = %c.site_id, "shipping to the fleet's central database");
        crate::fleet::ship::spawn(
            store.clone(),
            c,
            live.clone(),
            metrics.clone(),
            stop_rx.clone(),
        )
    });

    // API.
    let (cmd_tx, cmd_rx) = mpsc::channel::<ControlCommand>(16);
    let state = AppState {
        store: store.clone(),
        site: Arc::new(site.clone()),
        published_site: Arc::new(config.published_site()),
        live: live.clone(),
        config: Arc::new(ApiConfig {
            token,
            external_url: config.alert.external_url.clone(),
            ..ApiConfig::from_daemon(&cfg)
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
    let (src_tx, src_rx) = sync_channel::<WeighMsg>(cfg.queue_capacity);
    // The edge validation's refusal counts, shared by the source and `/metrics`.
    let refused = Arc::new(crate::ingest::validate::RefusalCounts::default());
    metrics.follow_refusals(Arc::clone(&refused));
    let source_thread = source::spawn(
        cfg.source.clone(),
        &config,
        Arc::clone(&refused),
        resume,
        resume_point.clone(),
        src_tx.clone(),
        stop.clone(),
        tokio::runtime::Handle::current(),
    )?;
    let (batch_tx, mut batch_rx) = mpsc::channel::<WriterMsg>(cfg.queue_capacity.clamp(1, 16));
    let lost = Arc::new(AtomicU64::new(0));
    let weigh_thread = {
        let ctx = WeighContext {
            site: site.clone(),
            recording: cfg
                .record_dir
                .clone()
                .map(|dir| (dir, config.published_site())),
            // A recording, or a logger that sends again from the resume point (its ring).
            rewindable: matches!(kind, SourceKind::Replay | SourceKind::Tcp),
            resume: resume_point.clone(),
            committed_ns: resume_after_ns,
            lost: lost.clone(),
            metrics: metrics.clone(),
        };
        std::thread::Builder::new()
            .name("weigh".into())
            .spawn(move || weigh_loop(ctx, calibration, src_rx, batch_tx))?
    };
    let mut writer = Writer::new(
        store.clone(),
        alerter,
        monitor,
        live.clone(),
        metrics.clone(),
        Arc::new(site.clone()),
        origin_unix_s,
        lost,
        checkpoint.as_ref(),
        resume_point,
    )
    .with_selfcal(selfcal);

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

    let mut cmd_rx = cmd_rx;
    let mut last_snapshot_ns: Option<i64> = None;
    let snapshot_every_ns = (cfg.snapshot_interval_s * 1e9) as i64;
    let mut ready = false;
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
                        writer.summary.source_end = Some(why);
                    }
                    WriterMsg::Batch(batch) => {
                        metrics.set_queue_depth("batches", batch_rx.len());
                        if !ready {
                            ready = true;
                            live.update_ingest(|s| s.ready = true);
                        }
                        let weighed = !batch.vehicles.is_empty();
                        writer.write(*batch).await;
                        if !weighed {
                            continue;
                        }
                        // One snapshot per batch with vehicles: for the API, and into the
                        // history at most every `snapshot_interval_s` of data time.
                        let snap = writer.monitor.snapshot();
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
                handle_command(cmd, &mut writer, &src_tx).await;
            }
            _ = down_rx.wait_for(|d| *d), if !pipeline_open => break,
        }
    }
    // The weighing thread ends on the source's last message; this sender must not keep it.
    drop(src_tx);
    let summary = std::mem::take(&mut writer.summary);

    let _ = source_thread.join();
    let _ = weigh_thread.join();
    let _ = stop_tx.send(true);
    if let Some(t) = dispatcher_task {
        let _ = t.await;
    }
    if let Some(t) = retention_task {
        let _ = t.await;
    }
    if let Some(t) = ship_task {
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

/// Feed gaps larger than this many blocks (a week of 1 s blocks) are not believed: a sequence
/// number that jumps that far is a logger reset or a corrupt counter, not lost data.
const MAX_PLAUSIBLE_GAP_BLOCKS: u64 = 7 * 24 * 3600;

/// Counts `n` blocks the feed reported lost, at once (a jump of 10¹⁵ must not take 10¹⁵ steps);
/// an implausible jump is logged and counted as a sequence jump instead.
fn count_lost(n: u64, lost: &AtomicU64, metrics: &Metrics) {
    if n > MAX_PLAUSIBLE_GAP_BLOCKS {
        tracing::error!(
            blocks = n,
            "implausible jump of the feed's sequence number; not counted as lost blocks"
        );
        metrics.inc_dropped("feed_seq_jump");
    } else {
        lost.fetch_add(n, Ordering::Relaxed);
        metrics.add_dropped("feed", n);
    }
}

/// What the weighing thread needs besides its channels.
struct WeighContext {
    site: Site,
    /// Where to record the stream, and the site the recordings carry (`[daemon] record_dir`).
    recording: Option<(String, PublishedSite)>,
    /// The source can be read again after a restart (a recording).
    rewindable: bool,
    resume: Option<ResumePoint>,
    /// Start of the last block the checkpoint covers.
    committed_ns: Option<i64>,
    lost: Arc<AtomicU64>,
    metrics: Arc<Metrics>,
}

/// The weighing thread: source messages (and calibration swaps, in stream order) in, batches
/// out. A panic inside the engine (a bug, never expected on data) is caught, counted, and the
/// stage restarts with a fresh engine.
fn weigh_loop(
    ctx: WeighContext,
    calibration: Option<Calibration>,
    rx: std::sync::mpsc::Receiver<WeighMsg>,
    tx: mpsc::Sender<WriterMsg>,
) {
    let site = &ctx.site;
    let policy = BatchPolicy {
        max_blocks: 60,
        max_events: 64,
    };
    let make = |cal: Option<Calibration>, resume: Option<&ResumePoint>| {
        WimStage::new(site, cal, policy)
            .map(|s| s.rewindable(ctx.rewindable))
            .and_then(|s| s.resume_from(resume))
    };
    let mut current_cal = calibration;
    let mut stage = match make(current_cal.clone(), ctx.resume.as_ref()) {
        Ok(s) => s,
        Err(e) => {
            let _ = tx.blocking_send(WriterMsg::SourceEnded(format!(
                "the weighing stage cannot start: {e}"
            )));
            return;
        }
    };
    // After a panic: a fresh engine that still skips what was processed before the restart.
    let restart_point = ctx.resume.as_ref().map(|p| ResumePoint {
        from_ns: p.from_ns,
        from_seq: p.from_seq,
        engine: None,
        replayed: Vec::new(),
    });
    let mut recorder = ctx.recording.as_ref().and_then(|(dir, published)| {
        RotatingRecorder::new(dir, published)
            .inspect_err(|e| tracing::error!(error = %e, dir, "cannot record: recording is off"))
            .ok()
    });
    let mut last_send = Instant::now();
    let flush_every = Duration::from_secs(1);
    let send = |b: Batch| tx.blocking_send(WriterMsg::Batch(Box::new(b))).is_ok();
    loop {
        match rx.recv_timeout(Duration::from_millis(200)) {
            Ok(WeighMsg::Calibration(cal)) => {
                let cal = *cal;
                if let Err(e) = stage.set_calibration(site, cal.clone()) {
                    tracing::error!(error = %e, "the new calibration cannot be used; keeping the old one");
                } else {
                    current_cal = cal;
                    tracing::info!("new calibration in use");
                }
            }
            Ok(WeighMsg::Source(SourceMsg::Item(item))) => {
                if let Some(r) = recorder.as_mut()
                    && let Err(e) = r.write(&item)
                {
                    tracing::error!(error = %e, "recording failed: recording is off");
                    recorder = None;
                }
                // Blocks up to the committed position were counted by the run that committed
                // them (a resumed source sends them again).
                if let SourceItem::Block(b) = &item
                    && ctx.committed_ns.is_none_or(|c| b.start_ns > c)
                {
                    ctx.metrics.inc_blocks(1);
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
                        ctx.metrics.inc_dropped("weigh");
                        match make(current_cal.clone(), restart_point.as_ref()) {
                            Ok(s) => stage = s,
                            Err(e) => {
                                tracing::error!(error = %e, "the weighing stage cannot restart");
                                return;
                            }
                        }
                    }
                }
            }
            Ok(WeighMsg::Source(SourceMsg::Lost(n))) => count_lost(n, &ctx.lost, &ctx.metrics),
            Ok(WeighMsg::Source(SourceMsg::Ended { why, complete })) => {
                // A complete end finishes the event in progress; a stop or a truncated
                // recording leaves it to the restart, which reads it again from the resume point.
                let b = if complete {
                    stage.finish()
                } else {
                    stage.take()
                };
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

async fn handle_command(cmd: ControlCommand, writer: &mut Writer, weigh_tx: &SyncSender<WeighMsg>) {
    let store = writer.store.clone();
    match cmd {
        ControlCommand::Acknowledge {
            alarm_id,
            by,
            reply,
        } => {
            let now = crate::model::time::now_ns();
            let r = async {
                let row = store.acknowledge_alarm(alarm_id, &by, now).await?;
                let id = crate::monitor::alarms::alarm_id(&row.rule, row.bin.map(|b| b as usize));
                match writer.monitor.acknowledge(&id, &by, now) {
                    Ok(_) => {
                        writer.save_checkpoint().await?;
                        writer.live.set_snapshot(Some(writer.monitor.snapshot()));
                    }
                    Err(e) => tracing::warn!(error = %e, alarm = alarm_id, "the monitor does not know this alarm as firing; acknowledged in the store only"),
                }
                Ok::<_, CommandError>(row)
            }
            .await;
            let _ = reply.send(r);
        }
        ControlCommand::ActivateCalibration { id, reply } => {
            let site = writer.site.clone();
            let r = async {
                let c = store
                    .calibration(id)
                    .await?
                    .ok_or(crate::store::StoreError::NotFound {
                        what: "calibration",
                        id,
                    })?;
                let cal: Calibration = serde_json::from_value(c.data.clone()).map_err(|e| {
                    CommandError::Unprocessable(format!(
                        "stored calibration {id} is unreadable: {e}"
                    ))
                })?;
                cal.check_site(&site).map_err(|e| {
                    CommandError::Unprocessable(format!(
                        "calibration {id} does not fit the site: {e}"
                    ))
                })?;
                store.activate_calibration(id).await?;
                writer.calibration_sent(id);
                // In stream order on the weighing thread's channel; sent from a blocking task so
                // that a full channel cannot stall the writer the weighing thread waits on.
                let tx = weigh_tx.clone();
                tokio::task::spawn_blocking(move || {
                    let _ = tx.send(WeighMsg::Calibration(Box::new(Some(cal))));
                });
                Ok::<_, CommandError>(())
            }
            .await;
            let _ = reply.send(r);
        }
    }
}

/// The self-calibration to start with: the checkpoint's, if it follows the active calibration
/// with the configured window and bound; otherwise a new one (the references are learnt again:
/// a calibration installed while the daemon was down, or new parameters).
fn selfcal_state(
    config: &Config,
    saved: Option<SelfCalibration>,
    active_id: Option<i64>,
) -> Option<SelfCalibration> {
    let c = config.monitor.selfcal;
    if !c.enabled {
        return None;
    }
    let params = SteerParams {
        window: c.window,
        max_correction: c.max_correction,
    };
    match saved {
        Some(s) if s.params() == params && s.calibration_id() == active_id => {
            tracing::info!("self-calibration restored from the checkpoint");
            Some(s)
        }
        Some(_) => {
            tracing::info!(
                calibration = ?active_id,
                "another calibration or other [monitor.selfcal] parameters since the checkpoint: the self-calibration starts again"
            );
            Some(SelfCalibration::new(params, active_id))
        }
        None => Some(SelfCalibration::new(params, active_id)),
    }
}

/// The active calibration from the store; with the simulator source and none stored, calibrate
/// from a simulated run of known trucks first and store it.
async fn active_or_simulated_calibration(
    config: &Config,
    store: &Store,
) -> anyhow::Result<Option<Calibration>> {
    let site = &config.site;
    if let Some(c) = store.active_calibration().await? {
        let cal: Calibration = serde_json::from_value(c.data.clone())
            .with_context(|| format!("stored calibration {} is unreadable", c.id))?;
        cal.check_site(site)
            .with_context(|| format!("stored calibration {} does not fit the site", c.id))?;
        tracing::info!(id = c.id, label = %c.label, "using the active calibration");
        return Ok(Some(cal));
    }
    let n = config.daemon.calibration_trucks;
    if config.daemon.source != Source::Simulator || n == 0 {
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
    let simulator = config.simulator.clone();
    let seed = config.daemon.seed;
    let cal = tokio::task::spawn_blocking(move || {
        super::simulated_calibration(&site2, &simulator, n, seed)
    })
    .await
    .context("the calibration task failed")??;
    let created = crate::model::time::rfc3339(crate::model::time::now_ns());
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
