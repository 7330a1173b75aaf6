//! The wiring: sources, the weighing stage, the store writer, the monitor, the webhook
//! dispatcher and the API, as tasks joined by bounded channels.
//!
//! The daemon does no numeric work of its own; it moves data between the rooms, keeps the
//! ingest checkpoint in the same transaction as the records it covers, and turns signals into a
//! clean shutdown. `replay` is the same weighing stage driven by a file as fast as possible.

pub mod pipeline;
pub mod replay;
pub mod run;
pub mod source;

use crate::config::Site;
use crate::model::{NS_PER_S, SourceItem};
use crate::vbi::damage::DamageSchedule;
use crate::vbi::sim::Simulator;
use crate::vbi::traffic::calibration_run;
use crate::wim::Calibration;
use crate::wim::calibrate::{CalibrationMethod, calibrate};

/// Influence lines from a simulated calibration run of `n` known trucks on a healthy bridge
/// (what `bridgewatch simulate --calibration N` followed by `bridgewatch calibrate` does, in
/// memory).
pub fn simulated_calibration(site: &Site, n: usize, seed: u64) -> anyhow::Result<Calibration> {
    let start_ns = site.simulator.environment.start_unix_s * NS_PER_S;
    let trucks = calibration_run(site, n, seed);
    let last = trucks.last().map_or(start_ns, |t| t.arrival_ns);
    let sim = Simulator::new(site, seed, trucks.into_iter(), DamageSchedule::new(&[]))?
        .until_ns(last + 10 * NS_PER_S);
    let (mut blocks, mut truths) = (Vec::new(), Vec::new());
    for item in sim {
        match item {
            SourceItem::Block(b) => blocks.push(b),
            SourceItem::Truth(t) => truths.push(t),
            SourceItem::Temperature(_) => {}
        }
    }
    let created = crate::model::rfc3339(crate::store::now_ns());
    Ok(calibrate(
        site,
        &blocks,
        &truths,
        CalibrationMethod::Matrix,
        &created,
    )?)
}
