//! SiWIM-like warning flags that judge a weighed event: the last stage of the chain.
//!
//! The earlier stages set the flags of what they saw (dead channels, invalid samples, uncertain
//! axles, speed mismatch, multiple presence); this module holds the ones that judge the strain
//! result — regularised, uncalibrated, missing temperature, poor fit against the lane's running
//! mean of the reduced χ² — and the per-vehicle ones (negative load, overload).

use crate::model::{WarningFlags, WeighResult};

/// A lane's running mean of the reduced χ² of accepted fits, for `POOR_FIT`.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct FitHistory {
    sum: f64,
    n: u64,
}

impl FitHistory {
    /// Whether `reduced_chi2` is a poor fit: above `ratio` × the mean of the fits accepted so
    /// far, once there are 5. A finite value that is not poor joins the mean.
    pub fn is_poor(&mut self, reduced_chi2: f64, ratio: f64) -> bool {
        if !reduced_chi2.is_finite() {
            return false;
        }
        if self.n >= 5 && reduced_chi2 > ratio * self.sum / self.n as f64 {
            return true;
        }
        self.sum += reduced_chi2;
        self.n += 1;
        false
    }

    /// The running sum and count, for a checkpoint.
    pub fn state(&self) -> (f64, u64) {
        (self.sum, self.n)
    }

    /// Continue from a checkpoint's [`Self::state`].
    pub fn from_state((sum, n): (f64, u64)) -> Self {
        FitHistory { sum, n }
    }
}

/// What the strain-result flags read besides the result.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FitContext {
    /// The lane has calibrated lines.
    pub calibrated: bool,
    /// A fresh temperature reading exists.
    pub has_temperature: bool,
    /// `POOR_FIT` threshold relative to the running mean.
    pub poor_fit_ratio: f64,
}

/// `REGULARISED`, `UNCALIBRATED`, `MISSING_TEMPERATURE` and `POOR_FIT` of an event's strain
/// result (updating the lane's `history`).
pub fn strain_flags(r: &WeighResult, ctx: FitContext, history: &mut FitHistory) -> WarningFlags {
    let mut flags = WarningFlags::default();
    if r.regularisation > 0.0 {
        flags.set(WarningFlags::REGULARISED);
    }
    if !ctx.calibrated {
        flags.set(WarningFlags::UNCALIBRATED);
    }
    if !ctx.has_temperature {
        flags.set(WarningFlags::MISSING_TEMPERATURE);
    }
    if history.is_poor(r.reduced_chi2, ctx.poor_fit_ratio) {
        flags.set(WarningFlags::POOR_FIT);
    }
    flags
}

/// `NEGATIVE_LOAD` and `OVERLOAD` of one vehicle's strain result.
pub fn vehicle_flags(
    strain: &WeighResult,
    overload_gvw_n: f64,
    overload_axle_n: f64,
) -> WarningFlags {
    let mut flags = WarningFlags::default();
    if strain.axle_loads_n.iter().any(|w| *w < 0.0) {
        flags.set(WarningFlags::NEGATIVE_LOAD);
    }
    if strain.gvw_n > overload_gvw_n || strain.axle_loads_n.iter().any(|w| *w > overload_axle_n) {
        flags.set(WarningFlags::OVERLOAD);
    }
    flags
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn poor_fit_against_the_mean_of_five_accepted_fits() {
        // Five fits of χ² 1, 1, 1, 2, 5 (mean 2 by hand); with ratio 3: 6.5 is poor (> 6) and
        // stays out of the mean, 5.5 is not and joins it (mean (10 + 5.5)/6 = 2.583…, so 7.9
        // is poor, 7.7 not); a NaN is neither.
        let mut h = FitHistory::default();
        for x in [1.0, 1.0, 1.0, 2.0, 5.0] {
            assert!(!h.is_poor(x, 3.0));
        }
        assert!(h.is_poor(6.5, 3.0));
        assert!(!h.is_poor(5.5, 3.0));
        assert!(h.is_poor(7.9, 3.0));
        assert!(!h.is_poor(7.7, 3.0));
        assert!(!h.is_poor(f64::NAN, 3.0));
        // Before five accepted fits nothing is poor.
        let mut h = FitHistory::default();
        assert!(!h.is_poor(1.0, 3.0));
        assert!(!h.is_poor(100.0, 3.0));
    }
}
