//! The weighing stage shared by `bridgewatch run` and `bridgewatch replay`: source items in,
//! storable batches out.
//!
//! It exists so that the daemon and the replay command cannot drift apart: both feed the same
//! [`WimEngine`] the same way and hand the store the same [`Batch`]es — vehicles with their event
//! signals, rejected events with their reasons, the simulator's ground truth, and the position in
//! the stream (`last_seq`, `last_block_ns`) that goes into the checkpoint of the same
//! transaction. The stage is synchronous and owns no clock: when to cut a batch is decided by
//! counts ([`BatchPolicy`]), and a caller that wants a time limit calls [`WimStage::take`].
//!
//! For a restart that loses nothing (issue 15), every batch also carries a [`ResumePoint`]: the
//! block from which a restarted stage must read again and the engine's zero state just before
//! it. For a source that can be read again (a recording), that is the latest *clean cut*: a
//! block boundary where no lane had an event open and no event that later opened reaches back
//! across it with its pre-trigger margin, so an engine restored there is in exactly the state
//! of the uninterrupted one and emits the same records (the store absorbs the repeats by their
//! natural keys). For a live source (simulator, TCP) it is simply after the last block.

use std::collections::VecDeque;

use serde::{Deserialize, Serialize};

use crate::config::Site;
use crate::model::{
    Block, EventSignals, NS_PER_S, RejectedEvent, SourceItem, TemperatureReading, VehicleRecord,
    VehicleTruth,
};
use crate::wim::calibrate::Calibration;
use crate::wim::offset::ZeroState;
use crate::wim::{WimEngine, WimError, WimOutput};

/// Where a restarted weighing stage continues, as saved in the checkpoint.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ResumePoint {
    /// Start time of the first block to process again, ns; earlier blocks are skipped.
    pub from_ns: i64,
    /// Sequence number of that block, what a TCP feed asks its logger to resume from
    /// (`None`: a checkpoint written before the feed could resume, or no block yet).
    #[serde(default)]
    pub from_seq: Option<u64>,
    /// The engine's state just before that block (`None`: a fresh engine).
    pub engine: Option<ZeroState>,
    /// Keys `(lane, time_ns)` of the vehicles already emitted from that block on, committed
    /// with this checkpoint: the restarted engine emits them again, the store ignores them as
    /// duplicates, and the monitor must not count them twice.
    #[serde(default)]
    pub replayed: Vec<(u8, i64)>,
}

/// Truths and temperature readings up to this long before the resume point are sent again (the
/// store deduplicates them), so a vehicle just after the point still finds its truth.
pub const SIDE_ITEMS_BEFORE_NS: i64 = 2 * NS_PER_S;

/// When a batch is cut.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BatchPolicy {
    /// Cut after this many blocks (one block is one second of data by default).
    pub max_blocks: u64,
    /// Cut as soon as this many vehicles and rejected events are waiting.
    pub max_events: usize,
}

impl Default for BatchPolicy {
    fn default() -> Self {
        Self {
            max_blocks: 60,
            max_events: 256,
        }
    }
}

/// What one store transaction writes.
#[derive(Debug, Clone, Default)]
pub struct Batch {
    pub vehicles: Vec<(VehicleRecord, Option<EventSignals>)>,
    pub rejected: Vec<RejectedEvent>,
    pub truths: Vec<VehicleTruth>,
    /// Blocks consumed since the previous batch.
    pub blocks: u64,
    /// Sequence number and start time of the last block consumed (the resume point).
    pub last_seq: Option<u64>,
    pub last_block_ns: Option<i64>,
    /// Temperature readings seen in this batch (latest last).
    pub temperatures: Vec<TemperatureReading>,
    /// Where a restart continues once this batch is committed (`None`: where the previous
    /// batch said; no clean cut was found since).
    pub resume: Option<ResumePoint>,
    /// A new calibration took over before `vehicles[i]` for each `i` here (`i` may be
    /// `vehicles.len()`: after the last): the self-calibration starts again there.
    pub calibration_swaps: Vec<usize>,
}

impl Batch {
    /// Nothing to write.
    pub fn is_empty(&self) -> bool {
        self.vehicles.is_empty()
            && self.rejected.is_empty()
            && self.truths.is_empty()
            && self.blocks == 0
            && self.temperatures.is_empty()
            && self.calibration_swaps.is_empty()
    }

    fn events(&self) -> usize {
        self.vehicles.len() + self.rejected.len()
    }
}

/// The weighing stage.
pub struct WimStage {
    engine: WimEngine,
    policy: BatchPolicy,
    batch: Batch,
    /// Blocks starting before this time are skipped (already processed before a restart).
    resume_from_ns: Option<i64>,
    skipped_blocks: u64,
    /// The source can be read again from an earlier block (a recording): resume points are
    /// clean cuts. Otherwise they are "after the last block".
    rewindable: bool,
    /// Boundaries not yet known to be clean (oldest first) and the latest clean cut.
    pending: VecDeque<ResumePoint>,
    cut: Option<ResumePoint>,
    /// How far after a boundary an event can open and still reach back across it, ns.
    reach_ns: i64,
    last_block_ns: Option<i64>,
    last_seq: Option<u64>,
}

impl WimStage {
    /// A stage for `site` with the given influence lines (`None`: the theoretical lines, and
    /// every record flagged UNCALIBRATED).
    pub fn new(
        site: &Site,
        calibration: Option<Calibration>,
        policy: BatchPolicy,
    ) -> Result<Self, WimError> {
        let fs = f64::from(site.sample_rate_hz);
        Ok(Self {
            engine: WimEngine::new(site, calibration)?,
            policy,
            batch: Batch::default(),
            resume_from_ns: None,
            skipped_blocks: 0,
            rewindable: false,
            pending: VecDeque::new(),
            cut: None,
            last_block_ns: None,
            last_seq: None,
            // The pre-trigger margin in whole samples (at least one), plus one sample.
            reach_ns: (((site.wim.pre_margin_s * fs).round().max(1.0) + 1.0) * 1e9 / fs).ceil()
                as i64,
        })
    }

    /// Resume points are clean cuts, for a source that a restart reads again from any block.
    pub fn rewindable(mut self, yes: bool) -> Self {
        self.rewindable = yes;
        self
    }

    /// Continue at a saved resume point: skip the blocks before it and restore the engine's
    /// zero state.
    pub fn resume_from(mut self, point: Option<&ResumePoint>) -> Result<Self, WimError> {
        if let Some(p) = point {
            self.resume_from_ns = Some(p.from_ns);
            if let Some(z) = &p.engine {
                self.engine.restore_zero_state(z)?;
            }
        }
        Ok(self)
    }

    /// Skip every item up to and including the block that starts at `block_ns` (a recording
    /// that is replayed again after a restart continues after its checkpoint).
    pub fn resume_after(mut self, block_ns: Option<i64>) -> Self {
        self.resume_from_ns = block_ns.map(|t| t + 1);
        self
    }

    /// Blocks skipped because they were before the resume point.
    pub fn skipped_blocks(&self) -> u64 {
        self.skipped_blocks
    }

    /// Replace the influence lines (a new calibration was activated). The event in progress is
    /// finished with the old lines; the zero levels carry over.
    pub fn set_calibration(
        &mut self,
        site: &Site,
        calibration: Option<Calibration>,
    ) -> Result<(), WimError> {
        let mut engine = WimEngine::new(site, calibration)?;
        std::mem::swap(&mut engine, &mut self.engine);
        let tail = engine.flush();
        self.absorb(tail);
        self.batch.calibration_swaps.push(self.batch.vehicles.len());
        self.engine.restore_zero_state(&engine.zero_state())?;
        // Records from here on are weighed with other lines: no cut from before stays valid.
        self.pending.clear();
        Ok(())
    }

    /// Feed one item; returns a batch when the policy says one is full.
    pub fn push(&mut self, item: &SourceItem) -> Option<Batch> {
        let side_from = self.resume_from_ns.map(|r| {
            if self.rewindable {
                r - SIDE_ITEMS_BEFORE_NS
            } else {
                r
            }
        });
        match item {
            SourceItem::Block(block) => {
                if self.resume_from_ns.is_some_and(|r| block.start_ns < r) {
                    self.skipped_blocks += 1;
                    return None;
                }
                self.push_block(block);
            }
            SourceItem::Temperature(t) => {
                if side_from.is_some_and(|r| t.time_ns < r) {
                    return None;
                }
                // The engine reads the deck temperature of the following blocks from it.
                self.engine.push_temperature(t);
                self.batch.temperatures.push(*t);
            }
            SourceItem::Truth(t) => {
                if side_from.is_some_and(|r| t.arrival_ns < r) {
                    return None;
                }
                self.batch.truths.push(t.clone());
            }
        }
        (self.batch.blocks >= self.policy.max_blocks
            || self.batch.events() >= self.policy.max_events)
            .then(|| self.take())
    }

    fn push_block(&mut self, block: &Block) {
        let c = block.start_ns;
        if self.rewindable && self.engine.is_idle() {
            self.pending.push_back(ResumePoint {
                from_ns: c,
                from_seq: Some(block.seq),
                engine: Some(self.engine.zero_state()),
                replayed: Vec::new(),
            });
        }
        let out = self.engine.push_block(block);
        if self.rewindable {
            // A boundary is not clean if an event reaches back across it: one closed in this
            // block or one still open.
            let open = self.engine.open_event_start_ns();
            let starts = out
                .iter()
                .map(|o| match o {
                    WimOutput::Vehicle { signals, .. } => signals.start_ns,
                    WimOutput::Rejected(r) => r.start_ns,
                })
                .chain(open);
            for s in starts {
                self.pending.retain(|p| p.from_ns <= s);
            }
            let keys = out.iter().filter_map(|o| match o {
                WimOutput::Vehicle { record, .. } => Some((record.lane, record.time_ns)),
                WimOutput::Rejected(_) => None,
            });
            for k in keys {
                for p in self.pending.iter_mut().chain(self.cut.as_mut()) {
                    p.replayed.push(k);
                }
            }
            // Once the walk is past a boundary by more than an event can reach back, it is clean.
            let walked = c + block.duration_ns();
            while self
                .pending
                .front()
                .is_some_and(|p| p.from_ns + self.reach_ns <= walked)
            {
                self.cut = self.pending.pop_front();
            }
        }
        self.absorb(out);
        self.batch.blocks += 1;
        self.batch.last_seq = Some(block.seq);
        self.batch.last_block_ns = Some(block.start_ns);
        self.last_block_ns = Some(block.start_ns);
        self.last_seq = Some(block.seq);
    }

    fn absorb(&mut self, outputs: Vec<WimOutput>) {
        for o in outputs {
            match o {
                WimOutput::Vehicle { record, signals } => {
                    self.batch.vehicles.push((*record, Some(*signals)));
                }
                WimOutput::Rejected(r) => self.batch.rejected.push(r),
            }
        }
    }

    /// Whatever is waiting, as a batch (possibly empty), with the resume point.
    pub fn take(&mut self) -> Batch {
        let mut b = std::mem::take(&mut self.batch);
        b.resume = if self.rewindable {
            self.cut.clone()
        } else {
            b.last_block_ns.map(|t| ResumePoint {
                from_ns: t + 1,
                from_seq: b.last_seq.map(|s| s.saturating_add(1)),
                engine: Some(self.engine.zero_state()),
                replayed: Vec::new(),
            })
        };
        b
    }

    /// End of stream: finish the event in progress and return the last batch. A restart after
    /// it reads nothing again (the stream is complete).
    pub fn finish(&mut self) -> Batch {
        let tail = self.engine.flush();
        self.absorb(tail);
        self.pending.clear();
        self.cut = self.last_block_ns.map(|t| ResumePoint {
            from_ns: t + 1,
            from_seq: self.last_seq.map(|s| s.saturating_add(1)),
            engine: Some(self.engine.zero_state()),
            replayed: Vec::new(),
        });
        self.take()
    }
}
