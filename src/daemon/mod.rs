//! The wiring: sources, the weighing stage, the store writer, the monitor, the webhook
//! dispatcher and the API, as tasks joined by bounded channels.
//!
//! The daemon does no numeric work of its own; it moves data between the rooms, keeps the
//! ingest checkpoint in the same transaction as the records it covers, and turns signals into a
//! clean shutdown. `replay` is the same weighing stage driven by a file as fast as possible.

pub mod pipeline;
pub(crate) mod reload;
pub mod replay;
pub mod retention;
pub(crate) mod run;
pub(crate) mod source;
pub mod status;
pub(crate) mod writer;

/// The checkpoint's saved state (monitor and self-calibration), which tests compare with a
/// fresh replay of the stored records.
pub use writer::SavedState;

use crate::config::{SimulatorConfig, Site};
use crate::wim::Calibration;

/// Influence lines from a simulated calibration run of `n` known trucks on a healthy bridge,
/// stamped with the wall clock ([`bridgewatch_core::harness::simulated_calibration`]).
pub fn simulated_calibration(
    site: &Site,
    simulator: &SimulatorConfig,
    n: usize,
    seed: u64,
) -> anyhow::Result<Calibration> {
    Ok(bridgewatch_core::harness::simulated_calibration(
        site,
        simulator,
        n,
        seed,
        crate::model::time::now_ns(),
    )?)
}
