//! Processing a recording into the store as fast as the machine allows (`bridgewatch replay`).
//!
//! Three stages on their own threads, joined by bounded channels so that a slow stage holds the
//! others back instead of dropping data: the MCAP reader (decompression and decoding), the
//! weighing stage ([`WimStage`]) and the store writer (one transaction per [`Batch`]). Replaying
//! the same file again inserts nothing twice: vehicles and rejected events have natural keys in
//! the store (`docs/storage.md`). A truncated or partly corrupt file is processed up to the damage;
//! the summary says where and why reading stopped.

use std::path::Path;
use std::sync::mpsc::sync_channel;
use std::time::Instant;

use anyhow::Context;

use crate::config::Site;
use crate::ingest::mcap::{EndOfFile, McapSource};
use crate::ingest::validate::{BlockLimits, BlockValidator};
use crate::model::SourceItem;
use crate::store::{IngestBatch, InsertCounts, Store};
use crate::wim::calibrate::Calibration;
use crate::wim::selfcal::SelfCalibration;

use super::pipeline::{Batch, BatchPolicy, WimStage};

/// What a replay did.
#[derive(Debug, Clone, Default, serde::Serialize)]
pub struct ReplaySummary {
    pub blocks: u64,
    /// Messages that could not be decoded, chunks lost to corruption (each skipped alone).
    pub bad_items: u64,
    pub vehicles: InsertCounts,
    pub rejected: InsertCounts,
    pub truths: InsertCounts,
    /// Data time covered, ns since epoch.
    pub first_block_ns: Option<i64>,
    pub last_block_ns: Option<i64>,
    /// How reading ended: `complete`, or where and why it stopped.
    pub end: String,
    /// True when the file was not read to a proper end (truncated or corrupt).
    pub partial: bool,
    /// Blocks refused at the edge (`ingest::validate`), by reason; not processed.
    pub refused_blocks: std::collections::BTreeMap<&'static str, u64>,
    pub elapsed_s: f64,
}

impl ReplaySummary {
    /// True when anything of the recording was not processed: it was truncated or corrupt, a
    /// chunk or message was bad, or a block was refused (`bridgewatch replay` exits with 3).
    pub fn damaged(&self) -> bool {
        self.partial || self.bad_items > 0 || self.refused_blocks.values().any(|n| *n > 0)
    }

    /// Data seconds processed per wall-clock second.
    pub fn speed_factor(&self) -> Option<f64> {
        let (a, b) = (self.first_block_ns?, self.last_block_ns?);
        let span = (b - a) as f64 / 1e9 + 1.0;
        (self.elapsed_s > 0.0).then(|| span / self.elapsed_s)
    }
}

/// Replays `path` through the weighing stage into `store`. `on_bytes` is called from the reader
/// thread with the bytes read so far (for a progress bar).
pub async fn replay_to_store(
    site: &Site,
    path: &Path,
    calibration: Option<Calibration>,
    store: &Store,
    mut selfcal: Option<SelfCalibration>,
    on_bytes: impl Fn(u64) + Send + 'static,
) -> anyhow::Result<ReplaySummary> {
    let started = Instant::now();
    let validator = BlockValidator::new(site, &BlockLimits::default(), &path.display().to_string());
    let refused = validator.counts();
    let mut source = McapSource::open(path)
        .with_context(|| format!("cannot open recording {}", path.display()))?
        .with_validator(validator);
    if let Some(name) = source
        .site()
        .and_then(|s| s.get("name"))
        .and_then(|n| n.as_str())
        && name != site.name
    {
        tracing::warn!(
            recording_site = name,
            config_site = %site.name,
            "the recording was made for another site than the configuration names"
        );
    }
    let mut stage = WimStage::new(site, calibration, BatchPolicy::default())?;

    let (item_tx, item_rx) = sync_channel::<SourceItem>(256);
    let reader = std::thread::Builder::new()
        .name("replay-reader".into())
        .spawn(move || {
            let mut bad = 0u64;
            let mut n = 0u64;
            while let Some(item) = source.next() {
                match item {
                    Ok(item) => {
                        if item_tx.send(item).is_err() {
                            break;
                        }
                    }
                    Err(e) => {
                        bad += 1;
                        tracing::warn!(error = %e, "skipped a bad item of the recording");
                    }
                }
                n += 1;
                if n.is_multiple_of(64) {
                    on_bytes(source.stats().bytes_read);
                }
            }
            on_bytes(source.stats().bytes_read);
            (bad, source.end().cloned())
        })?;

    let (batch_tx, mut batch_rx) = tokio::sync::mpsc::channel::<Batch>(4);
    let weigher = std::thread::Builder::new()
        .name("replay-wim".into())
        .spawn(move || {
            let mut first = None;
            for item in item_rx {
                if let SourceItem::Block(b) = &item {
                    first.get_or_insert(b.start_ns);
                }
                if let Some(batch) = stage.push(&item)
                    && batch_tx.blocking_send(batch).is_err()
                {
                    return first;
                }
            }
            let _ = batch_tx.blocking_send(stage.finish());
            first
        })?;

    let mut summary = ReplaySummary::default();
    let mut write_error = None;
    while let Some(batch) = batch_rx.recv().await {
        if batch.is_empty() {
            continue;
        }
        summary.blocks += batch.blocks;
        if batch.last_block_ns.is_some() {
            summary.last_block_ns = batch.last_block_ns;
        }
        // With `--selfcal`, each record gets the factor the daemon's writer would give it: the
        // trackers see the records in the order weighed (docs/calibration.md); without it the
        // database holds the recording as the campaign weighed it.
        let factors: Vec<(u8, i64, f64)> = match &mut selfcal {
            Some(sc) => batch
                .vehicles
                .iter()
                .map(|(r, _)| (r.lane, r.time_ns, sc.push(r).factor))
                .collect(),
            None => Vec::new(),
        };
        let counts = store
            .write_batch(IngestBatch {
                vehicles: &batch.vehicles,
                rejected: &batch.rejected,
                truths: &batch.truths,
                checkpoint: None,
                selfcal_factors: &factors,
            })
            .await;
        match counts {
            Ok(c) => {
                add(&mut summary.vehicles, c.vehicles);
                add(&mut summary.rejected, c.rejected);
                add(&mut summary.truths, c.truths);
            }
            Err(e) => {
                // Stop reading: dropping the receiver ends the other stages.
                write_error = Some(e);
                break;
            }
        }
    }
    drop(batch_rx);
    let first = weigher
        .join()
        .map_err(|_| anyhow::anyhow!("the weighing stage panicked"))?;
    let (bad, end) = reader
        .join()
        .map_err(|_| anyhow::anyhow!("the reader panicked"))?;
    if let Some(e) = write_error {
        return Err(anyhow::Error::new(e).context("writing to the database failed"));
    }
    summary.first_block_ns = first;
    summary.bad_items = bad;
    summary.partial = !matches!(end, Some(EndOfFile::Complete));
    summary.refused_blocks = refused.snapshot();
    if refused.total() > 0 {
        tracing::warn!(refused = ?summary.refused_blocks, "blocks refused at the edge");
    }
    summary.end = match end {
        Some(e) => e.to_string(),
        None => "stopped before the end of the file".into(),
    };
    summary.elapsed_s = started.elapsed().as_secs_f64();
    Ok(summary)
}

fn add(total: &mut InsertCounts, c: InsertCounts) {
    total.inserted += c.inserted;
    total.duplicates += c.duplicates;
}
