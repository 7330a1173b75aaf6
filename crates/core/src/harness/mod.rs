//! The chain simulate → calibrate → weigh → match-to-truth, written once.
//!
//! The daemon (first-start calibration), the studies, `replay`, `evaluate` and `analyze` all play
//! simulated traffic through the same steps; this room holds them so that each is written, and
//! each tolerance stated, in one place. It is part of the numeric core: synchronous, deterministic
//! for a seed, no I/O, and the clock is passed in (a calibration's `created` stamp is the
//! caller's wall time, never read here).

use crate::config::Site;
use crate::model::{NS_PER_S, SourceItem};
use crate::vbi::VbiError;
use crate::vbi::damage::DamageSchedule;
use crate::vbi::sim::Simulator;
use crate::vbi::traffic::calibration_run;
use crate::wim::calibrate::{CalibrationMethod, calibrate};
use crate::wim::{Calibration, WimError};

/// What can stop a harness run.
#[derive(Debug, thiserror::Error)]
pub enum HarnessError {
    #[error("simulator: {0}")]
    Vbi(#[from] VbiError),
    #[error("weighing: {0}")]
    Wim(#[from] WimError),
}

/// Influence lines from a simulated calibration run of `n` known trucks on a healthy bridge
/// (what `bridgewatch simulate --calibration N` followed by `bridgewatch calibrate` does, in
/// memory). `created_ns` stamps the calibration (the caller's clock).
pub fn simulated_calibration(
    site: &Site,
    n: usize,
    seed: u64,
    created_ns: i64,
) -> Result<Calibration, HarnessError> {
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
    let created = crate::model::rfc3339(created_ns);
    Ok(calibrate(
        site,
        &blocks,
        &truths,
        CalibrationMethod::Matrix,
        &created,
    )?)
}
