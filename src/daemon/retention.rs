//! The daemon's retention pass: without it the database grew ≈ 20 MB per simulated day (event
//! signals) and `--record` ≈ 2.6 GB per day, with no limit.
//!
//! Every `[daemon] retention_interval_s` (wall clock) one task
//! - drops the event signals of vehicles older than `keep_signals_days` of **data time** before
//!   the newest stored vehicle (data time, so a replay of a 2014 recording keeps its last days
//!   instead of losing everything to the wall clock; the simulator's days are its own), in
//!   small transactions (`Store::prune_signals`); the vehicle records are kept;
//! - deletes recording files in `record_dir` (`*.mcap`) last modified more than
//!   `record_max_age_days` ago (wall clock), then the oldest while the folder holds more than
//!   `record_max_bytes`. The newest file is never deleted: the recorder may be writing it.
//!
//! Each pass that removes something says how much at INFO. It lists the folder itself instead
//! of asking the recorder, so it works on whatever file names the recorder writes.

use std::path::{Path, PathBuf};
use std::time::{Duration, SystemTime};

use tokio::sync::watch;

use crate::config::daemon::DaemonConfig;
use crate::model::NS_PER_S;
use crate::store::Store;

/// Rows per pruning transaction.
pub const PRUNE_BATCH: u32 = 500;

const DAY_S: f64 = 86_400.0;

/// What one pass over the recording folder removed.
#[derive(Debug, Default, Clone, PartialEq, Eq)]
pub struct RecordingPrune {
    pub files: usize,
    pub bytes: u64,
    pub deleted: Vec<PathBuf>,
}

/// Deletes `.mcap` files in `dir` modified before `now − max_age`, then the oldest while the
/// total exceeds `max_bytes`; the newest file is always kept. Files are ordered by modification
/// time, then name. A missing folder is not an error (nothing recorded yet).
pub fn prune_recordings(
    dir: &Path,
    max_age: Option<Duration>,
    max_bytes: Option<u64>,
    now: SystemTime,
) -> std::io::Result<RecordingPrune> {
    let mut files = Vec::new();
    let entries = match std::fs::read_dir(dir) {
        Ok(e) => e,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(RecordingPrune::default()),
        Err(e) => return Err(e),
    };
    for entry in entries {
        let entry = entry?;
        let path = entry.path();
        if path.extension().and_then(|e| e.to_str()) != Some("mcap") {
            continue;
        }
        let meta = entry.metadata()?;
        if !meta.is_file() {
            continue;
        }
        files.push((meta.modified()?, path, meta.len()));
    }
    files.sort();
    // The newest stays whatever the limits say.
    let Some(newest) = files.pop() else {
        return Ok(RecordingPrune::default());
    };
    let mut total: u64 = files.iter().map(|f| f.2).sum::<u64>() + newest.2;
    let mut out = RecordingPrune::default();
    let cutoff = max_age.and_then(|a| now.checked_sub(a));
    for (modified, path, len) in files {
        let too_old = cutoff.is_some_and(|c| modified < c);
        let too_big = max_bytes.is_some_and(|m| total > m);
        if !(too_old || too_big) {
            // Oldest first: every later file is newer, and the total only shrinks.
            break;
        }
        match std::fs::remove_file(&path) {
            Ok(()) => {
                total -= len;
                out.files += 1;
                out.bytes += len;
                out.deleted.push(path);
            }
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => total -= len,
            Err(e) => return Err(e),
        }
    }
    Ok(out)
}

/// One retention pass with the daemon's settings.
pub async fn run_once(store: &Store, cfg: &DaemonConfig) {
    if let Some(days) = cfg.keep_signals_days {
        match store.newest_vehicle_ns().await {
            Ok(Some(newest)) => {
                let before = newest - (days * DAY_S * NS_PER_S as f64) as i64;
                match store.prune_signals(before, PRUNE_BATCH).await {
                    Ok(0) => {}
                    Ok(n) => tracing::info!(
                        signals = n,
                        before = %crate::model::time::rfc3339(before),
                        keep_days = days,
                        "retention: dropped the event signals of older vehicles (records kept)"
                    ),
                    Err(e) => {
                        tracing::warn!(error = %e, "retention: pruning event signals failed; will retry")
                    }
                }
            }
            Ok(None) => {}
            Err(e) => tracing::warn!(error = %e, "retention: reading the newest vehicle failed"),
        }
    }
    if let Some(dir) = cfg.record_dir.clone()
        && (cfg.record_max_age_days.is_some() || cfg.record_max_bytes.is_some())
    {
        let max_age = cfg
            .record_max_age_days
            .map(|d| Duration::from_secs_f64(d * DAY_S));
        let max_bytes = cfg.record_max_bytes;
        let r = tokio::task::spawn_blocking(move || {
            prune_recordings(Path::new(&dir), max_age, max_bytes, SystemTime::now())
        })
        .await;
        match r {
            Ok(Ok(p)) if p.files > 0 => tracing::info!(
                files = p.files,
                bytes = p.bytes,
                "retention: deleted old recording files"
            ),
            Ok(Ok(_)) => {}
            Ok(Err(e)) => tracing::warn!(error = %e, "retention: pruning recordings failed"),
            Err(e) => tracing::warn!(error = %e, "retention: the recording task failed"),
        }
    }
}

/// Spawns the periodic retention task until `stop` turns true; `None` when no limit is set.
pub fn spawn(
    store: Store,
    cfg: &DaemonConfig,
    mut stop: watch::Receiver<bool>,
) -> Option<tokio::task::JoinHandle<()>> {
    let recordings = cfg.record_dir.is_some()
        && (cfg.record_max_age_days.is_some() || cfg.record_max_bytes.is_some());
    if cfg.keep_signals_days.is_none() && !recordings {
        return None;
    }
    let cfg = cfg.clone();
    let every = Duration::from_secs_f64(cfg.retention_interval_s.max(0.01));
    tracing::info!(
        keep_signals_days = ?cfg.keep_signals_days,
        record_max_age_days = ?cfg.record_max_age_days,
        record_max_bytes = ?cfg.record_max_bytes,
        every_s = cfg.retention_interval_s,
        "retention on"
    );
    Some(tokio::spawn(async move {
        loop {
            run_once(&store, &cfg).await;
            tokio::select! {
                _ = tokio::time::sleep(every) => {}
                _ = stop.wait_for(|s| *s) => return,
            }
        }
    }))
}
