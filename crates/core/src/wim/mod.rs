//! The B-WIM engine: from 512 Hz blocks to weighed vehicles.
//!
//! SiWIM's module chain, one module per stage: [`offset`] (zero level while the bridge is empty)
//! → [`split`] (events by trigger levels with hysteresis, cut into an [`Event`] by [`event`],
//! which also checks its channels) → [`speed`] (FAD delay, joint axle timing by [`fadfit`]) →
//! [`axles`] (FAD axle detection, spacings, groups, class) → [`weigh`] (Moses least squares on the
//! strain influence line, ghost axles dropped), [`freevib`] (the deck's first frequency after the
//! vehicle) and [`accel`] (seed-000's acceleration-based B-WIM on derived acceleration) →
//! [`flags`] (the flags that judge the result). Each stage is a function of plain values;
//! [`engine`] holds the state between blocks and calls them in that order. [`calibrate`] builds
//! influence lines from trucks of known weight (the file format, [`calibration`], is apart so the
//! engine does not depend on the procedure), [`cost323`] scores the result against ground truth,
//! and [`evaluate`] matches records to truths and reports detection statistics and COST 323
//! classes. The room is pure: synchronous, deterministic, no I/O. See docs/wim.md.

pub mod accel;
pub(crate) mod axles;
pub mod calibrate;
pub(crate) mod calibration;
pub mod campaign;
pub mod cost323;
pub(crate) mod engine;
pub mod evaluate;
pub(crate) mod event;
pub(crate) mod fadfit;
pub(crate) mod flags;
pub(crate) mod freevib;
pub(crate) mod il;
pub mod offset;
pub mod reference;
pub mod selfcal;
pub(crate) mod speed;
pub(crate) mod split;
/// Synthetic events with known answers, for tests and benchmarks (feature `testkit`).
#[cfg(any(test, feature = "testkit"))]
pub mod testkit;
pub(crate) mod transverse;
pub(crate) mod weigh;

#[cfg(test)]
mod tests;

pub use calibration::Calibration;
pub use engine::{WimEngine, WimOutput};
pub use event::Event;
pub use il::InfluenceLine;

/// Why an event is not weighed: the stored reason and the detail for the operator.
#[derive(Debug, Clone, PartialEq)]
pub struct Reject {
    pub reason: crate::model::RejectReason,
    pub detail: String,
}

impl Reject {
    pub fn new(reason: crate::model::RejectReason, detail: impl Into<String>) -> Self {
        Self {
            reason,
            detail: detail.into(),
        }
    }
}

/// Errors of the wim room.
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum WimError {
    #[error("lane {0} is not in the site")]
    UnknownLane(u8),
    #[error("channel {0} is not in the site")]
    UnknownChannel(u16),
    #[error("block has {got} channels, the site has {expected}")]
    ChannelCount { expected: usize, got: usize },
    #[error("block sample rate {got} Hz differs from the site's {expected} Hz")]
    SampleRate { expected: u32, got: u32 },
    #[error("Moses solve needs at least {needed} samples, got {got}")]
    TooFewSamples { needed: usize, got: usize },
    #[error("no axles to weigh")]
    NoAxles,
    #[error("numerical failure: {0}")]
    Numerical(String),
    #[error("calibration: {0}")]
    Calibration(String),
    #[error("campaign: {0}")]
    Campaign(String),
    #[error("reference trucks: {0}")]
    Reference(String),
    #[error("calibration file: {0}")]
    CalibrationFile(String),
    #[error("COST 323: {0}")]
    Cost323(String),
    #[error("saved engine state does not fit the site: {0}")]
    ResumeState(String),
    #[error("wim.logger_lowpass: {0}")]
    LoggerLowpass(String),
}
