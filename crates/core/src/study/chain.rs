//! The product's weighing chain, in-process, for the paper studies: a list of vehicles →
//! `vbi::sim::Simulator` (blocks with sensor noise) → `wim::WimEngine` with given influence lines
//! → records matched to their truths, each step the [`crate::harness`]'s. Shared by `bias` and
//! `stiffness` so both weigh exactly as the daemon does, and by their tests; plus the seed-000
//! setups (isothermal deck, global loss, spaced vehicles) and the small statistics (mean, std,
//! least-squares line) the reports need.

use crate::config::Config;
use crate::config::simulator::{DamageKind, DamageScenario};
use crate::harness::{self, Signals, match_truth};
use crate::model::{NS_PER_S, SourceItem, VehicleRecord, VehicleTruth};
use crate::signal::stats::rel_pct;
use crate::study::{Progress, StudyError};
use crate::vbi::damage::DamageSchedule;
use crate::wim::Calibration;

/// The site as seed-000's simulations see it: the deck's modulus does not depend on temperature
/// (the paper's simulations have no temperature; only the damage changes E).
pub fn isothermal(config: &Config) -> Config {
    let mut s = config.clone();
    s.site.bridge.modulus_temperature_coefficient_per_c = 0.0;
    s
}

/// A uniform loss of E over the whole bridge from the simulation start (seed-000 §2.1).
pub fn global_loss(loss: f64) -> DamageSchedule {
    DamageSchedule::new(&[DamageScenario {
        kind: DamageKind::Global,
        start_s: 0.0,
        ramp_s: 0.0,
        loss,
        x_start_m: 0.0,
        x_end_m: 0.0,
    }])
}

/// `truths` re-timed so each crosses alone: the first arrives once its approach fits after the
/// simulation start, the others `gap_s` apart.
pub fn spaced(config: &Config, mut truths: Vec<VehicleTruth>, gap_s: f64) -> Vec<VehicleTruth> {
    let start_ns = config.simulator.environment.start_unix_s * NS_PER_S;
    let v_min = truths
        .iter()
        .map(|t| t.speed_mps)
        .fold(f64::INFINITY, f64::min)
        .max(1.0);
    let lead_s = config.simulator.road.approach_m / v_min + 1.0;
    for (k, t) in truths.iter_mut().enumerate() {
        t.arrival_ns = start_ns + ((lead_s + k as f64 * gap_s) * NS_PER_S as f64) as i64;
    }
    truths
}

/// Influence lines calibrated from `truths` (known loads) crossing the site's road on the healthy
/// bridge ([`harness::calibrate_vehicles`], matrix method); lanes without a vehicle stay
/// uncalibrated. `harness::simulated_calibration` is this with the product's calibration trucks.
pub fn calibrate_with(
    config: &Config,
    seed: u64,
    truths: Vec<VehicleTruth>,
) -> Result<Calibration, StudyError> {
    if truths.is_empty() {
        return Err(StudyError::Setup("calibration without vehicles".into()));
    }
    Ok(harness::calibrate_vehicles(
        &config.site,
        &config.simulator,
        seed,
        truths,
        tail_ns(config),
        "study",
    )?)
}

/// How long a chain run goes on after its last vehicle's arrival: its crossing and the free
/// vibration, ns.
fn tail_ns(config: &Config) -> i64 {
    let tail_s = 6.0 + config.simulator.integration.free_vibration_s;
    (tail_s * NS_PER_S as f64) as i64
}

/// What the chain made of a list of vehicles.
#[derive(Debug, Clone, Default)]
pub struct ChainRun {
    /// Truths (as the simulator filled them) with the record matched to each.
    pub matched: Vec<(VehicleTruth, VehicleRecord)>,
    /// Truths without a record.
    pub missed: usize,
    /// Records without a truth.
    pub unmatched: usize,
    /// Events the engine rejected.
    pub rejected: usize,
}

impl ChainRun {
    /// Acceleration-B-WIM GVW errors, % of the true GVW, of the matched records that have one.
    pub fn acceleration_errors_pct(&self) -> Vec<f64> {
        self.matched
            .iter()
            .filter_map(|(t, r)| r.acceleration.as_ref().map(|a| rel_pct(a.gvw_n, t.gvw_n)))
            .collect()
    }

    /// Strain-B-WIM GVW errors, % of the true GVW.
    pub fn strain_errors_pct(&self) -> Vec<f64> {
        self.matched
            .iter()
            .map(|(t, r)| rel_pct(r.strain.gvw_n, t.gvw_n))
            .collect()
    }

    /// Inferred acceleration-B-WIM GVWs, N.
    pub fn acceleration_gvw_n(&self) -> Vec<f64> {
        self.matched
            .iter()
            .filter_map(|(_, r)| r.acceleration.as_ref().map(|a| a.gvw_n))
            .collect()
    }

    /// Inferred strain-B-WIM GVWs, N.
    pub fn strain_gvw_n(&self) -> Vec<f64> {
        self.matched.iter().map(|(_, r)| r.strain.gvw_n).collect()
    }

    /// The records' free-vibration first frequencies, Hz.
    pub fn free_vibration_hz(&self) -> Vec<f64> {
        self.matched
            .iter()
            .filter_map(|(_, r)| r.free_vibration_hz)
            .collect()
    }
}

/// Simulate `truths` (arrival order, each in a known lane) with sensor noise seeded by `seed`
/// under `damage`, weigh the blocks with `calibration`, and match records to truths by lane and
/// time (`harness::match_truth`, ±0.2 s). One progress unit per vehicle simulated.
pub fn run_chain(
    config: &Config,
    seed: u64,
    truths: Vec<VehicleTruth>,
    damage: DamageSchedule,
    calibration: &Calibration,
    progress: &dyn Progress,
) -> Result<ChainRun, StudyError> {
    if truths.is_empty() {
        return Ok(ChainRun::default());
    }
    let sim = harness::simulate_vehicles(
        &config.site,
        &config.simulator,
        seed,
        truths,
        damage,
        tail_ns(config),
    )?;
    let counted = sim.inspect(|item| {
        if let SourceItem::Truth(_) = item {
            progress.advance(1);
        }
    });
    let w = harness::play(
        &config.site,
        Some(calibration.clone()),
        counted,
        Signals::Drop,
    )?;
    let pairs = match_truth(&w.records, &w.truths);
    let run = ChainRun {
        missed: w.truths.len() - pairs.len(),
        unmatched: w.records.len() - pairs.len(),
        rejected: w.rejected.len(),
        matched: pairs
            .iter()
            .map(|&(ri, ti)| (w.truths[ti].clone(), w.records[ri].clone()))
            .collect(),
    };
    Ok(run)
}

/// Run `jobs` on `workers` scoped threads (job i on thread i mod workers); results in job order,
/// so they do not depend on the thread count as long as each job seeds itself.
pub fn parallel<T: Send, J: Sync>(
    jobs: &[J],
    workers: usize,
    f: impl Fn(&J) -> Result<T, StudyError> + Sync,
) -> Result<Vec<T>, StudyError> {
    let workers = workers.clamp(1, jobs.len().max(1));
    let mut slots: Vec<Option<Result<T, StudyError>>> = (0..jobs.len()).map(|_| None).collect();
    std::thread::scope(|s| {
        let f = &f;
        let handles: Vec<_> = (0..workers)
            .map(|w| {
                s.spawn(move || {
                    (w..jobs.len())
                        .step_by(workers)
                        .map(|i| (i, f(&jobs[i])))
                        .collect::<Vec<_>>()
                })
            })
            .collect();
        for h in handles {
            match h.join() {
                Ok(done) => {
                    for (i, r) in done {
                        slots[i] = Some(r);
                    }
                }
                Err(_) => {
                    return Err(StudyError::Other("a study worker panicked".into()));
                }
            }
        }
        Ok(())
    })?;
    slots
        .into_iter()
        .map(|s| s.unwrap_or_else(|| Err(StudyError::Other("a study job did not run".into()))))
        .collect()
}

/// Sample mean and standard deviation (n − 1); NaN for fewer than two values.
pub fn mean_std(x: &[f64]) -> (f64, f64) {
    if x.len() < 2 {
        return (x.first().copied().unwrap_or(f64::NAN), f64::NAN);
    }
    let n = x.len() as f64;
    let m = x.iter().sum::<f64>() / n;
    let v = x.iter().map(|v| (v - m).powi(2)).sum::<f64>() / (n - 1.0);
    (m, v.sqrt())
}

pub(crate) use crate::monitor::stats::LineFit;

/// The least-squares line through `(x, y)` ([`crate::monitor::stats::fit_line`]); NaN fields for
/// fewer than two distinct x, so a study reports NaN rather than failing.
pub fn line_fit(points: &[(f64, f64)]) -> LineFit {
    crate::monitor::stats::fit_line(points).unwrap_or(LineFit {
        slope: f64::NAN,
        intercept: f64::NAN,
        r_squared: f64::NAN,
        n: points.len(),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Hand calculation: (0,1), (1,3), (2,5) lie on y = 1 + 2x (R² = 1); adding (3,6) gives
    /// slope 1.7, intercept 1.2 (normal equations: Σx=6, Σy=15, Σxy=31, Σx²=14, n=4).
    #[test]
    fn line_fit_and_moments_match_hand_calculation() {
        let f = line_fit(&[(0.0, 1.0), (1.0, 3.0), (2.0, 5.0)]);
        assert!((f.slope - 2.0).abs() < 1e-12 && (f.intercept - 1.0).abs() < 1e-12);
        assert!((f.r_squared - 1.0).abs() < 1e-12);
        let f = line_fit(&[(0.0, 1.0), (1.0, 3.0), (2.0, 5.0), (3.0, 6.0)]);
        assert!((f.slope - 1.7).abs() < 1e-12 && (f.intercept - 1.2).abs() < 1e-12);
        assert!(f.r_squared < 1.0 && f.r_squared > 0.95);
        // 2, 4, 4, 4, 5, 5, 7, 9: mean 5, sample variance 32/7.
        let (m, s) = mean_std(&[2.0, 4.0, 4.0, 4.0, 5.0, 5.0, 7.0, 9.0]);
        assert!((m - 5.0).abs() < 1e-12 && (s - (32.0f64 / 7.0).sqrt()).abs() < 1e-12);
    }

    /// Job order, not thread order: the same results on 1 and 3 workers.
    #[test]
    fn parallel_keeps_job_order() {
        let jobs: Vec<u64> = (0..7).collect();
        let one = parallel(&jobs, 1, |j| Ok(j * j)).unwrap();
        let three = parallel(&jobs, 3, |j| Ok(j * j)).unwrap();
        assert_eq!(one, vec![0, 1, 4, 9, 16, 25, 36]);
        assert_eq!(one, three);
    }
}
