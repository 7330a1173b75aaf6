//! The weighing stage shared by `bridgewatch run` and `bridgewatch replay`: source items in,
//! storable batches out.
//!
//! It exists so that the daemon and the replay command cannot drift apart: both feed the same
//! [`WimEngine`] the same way and hand the store the same [`Batch`]es — vehicles with their event
//! signals, rejected events with their reasons, the simulator's ground truth, and the position in
//! the stream (`last_seq`, `last_block_ns`) that goes into the checkpoint of the same
//! transaction. The stage is synchronous and owns no clock: when to cut a batch is decided by
//! counts ([`BatchPolicy`]), and a caller that wants a time limit calls [`WimStage::take`].

use crate::config::Site;
use crate::model::{
    Block, EventSignals, RejectedEvent, SourceItem, TemperatureReading, VehicleRecord, VehicleTruth,
};
use crate::wim::calibrate::Calibration;
use crate::wim::{WimEngine, WimError, WimOutput};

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
}

impl Batch {
    /// Nothing to write.
    pub fn is_empty(&self) -> bool {
        self.vehicles.is_empty()
            && self.rejected.is_empty()
            && self.truths.is_empty()
            && self.blocks == 0
            && self.temperatures.is_empty()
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
    /// Blocks at or before this start time are skipped (already processed before a restart).
    resume_after_ns: Option<i64>,
    skipped_blocks: u64,
}

impl WimStage {
    /// A stage for `site` with the given influence lines (`None`: the theoretical lines, and
    /// every record flagged UNCALIBRATED).
    pub fn new(
        site: &Site,
        calibration: Option<Calibration>,
        policy: BatchPolicy,
    ) -> Result<Self, WimError> {
        Ok(Self {
            engine: WimEngine::new(site, calibration)?,
            policy,
            batch: Batch::default(),
            resume_after_ns: None,
            skipped_blocks: 0,
        })
    }

    /// Skip every item up to and including the block that starts at `block_ns` (a recording
    /// that is replayed again after a restart continues after its checkpoint).
    pub fn resume_after(mut self, block_ns: Option<i64>) -> Self {
        self.resume_after_ns = block_ns;
        self
    }

    /// Blocks skipped because they were before the resume point.
    pub fn skipped_blocks(&self) -> u64 {
        self.skipped_blocks
    }

    /// Replace the influence lines (a new calibration was activated). The event in progress is
    /// finished with the old lines.
    pub fn set_calibration(
        &mut self,
        site: &Site,
        calibration: Option<Calibration>,
    ) -> Result<(), WimError> {
        let mut engine = WimEngine::new(site, calibration)?;
        std::mem::swap(&mut engine, &mut self.engine);
        let tail = engine.flush();
        self.absorb(tail);
        Ok(())
    }

    /// Feed one item; returns a batch when the policy says one is full.
    pub fn push(&mut self, item: &SourceItem) -> Option<Batch> {
        match item {
            SourceItem::Block(block) => {
                if self.resume_after_ns.is_some_and(|r| block.start_ns <= r) {
                    self.skipped_blocks += 1;
                    return None;
                }
                self.push_block(block);
            }
            SourceItem::Temperature(t) => {
                if self.resume_after_ns.is_some_and(|r| t.time_ns <= r) {
                    return None;
                }
                self.batch.temperatures.push(*t);
            }
            SourceItem::Truth(t) => {
                if self.resume_after_ns.is_some_and(|r| t.arrival_ns <= r) {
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
        let out = self.engine.push_block(block);
        self.absorb(out);
        self.batch.blocks += 1;
        self.batch.last_seq = Some(block.seq);
        self.batch.last_block_ns = Some(block.start_ns);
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

    /// Whatever is waiting, as a batch (possibly empty).
    pub fn take(&mut self) -> Batch {
        std::mem::take(&mut self.batch)
    }

    /// End of stream: finish the event in progress and return the last batch.
    pub fn finish(&mut self) -> Batch {
        let tail = self.engine.flush();
        self.absorb(tail);
        self.take()
    }
}
