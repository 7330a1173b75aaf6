//! The damage indicators of one (statistic, bin): the current window against the frozen baseline
//! of the same bin (std ratio with its F-test and Layard's kurtosis-robust test, mean shift with
//! Welch's t), and the fit of std
//! against bin temperature over all bins (seed-000 Figs. 10a, 17, 18).

use serde::{Deserialize, Serialize};

use super::stats::{
    LineFit, MeanTest, RobustVarianceTest, Summary, VarianceTest, fit_line, mean_test,
    robust_variance_test, variance_test,
};

/// A histogram for the dashboard: `edges` has one more entry than each count vector.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Histogram {
    pub edges: Vec<f64>,
    pub baseline: Vec<u64>,
    pub current: Vec<u64>,
    /// Values below the first / above the last edge: [baseline, current].
    pub underflow: [u64; 2],
    pub overflow: [u64; 2],
}

/// Edges over mean ± 4 std in `bars` equal bars.
pub fn histogram_edges(base: &Summary, bars: usize) -> Option<Vec<f64>> {
    if !(base.std > 0.0) || bars == 0 {
        return None;
    }
    let lo = base.mean - 4.0 * base.std;
    let w = 8.0 * base.std / bars as f64;
    Some((0..=bars).map(|i| lo + w * i as f64).collect())
}

/// Count `values` into bars with `edges`: (counts, underflow, overflow).
pub fn count_into<'a>(
    edges: &[f64],
    values: impl Iterator<Item = &'a f64>,
) -> (Vec<u64>, u64, u64) {
    let bars = edges.len().saturating_sub(1);
    let mut counts = vec![0u64; bars];
    let (mut under, mut over) = (0, 0);
    if bars == 0 {
        return (counts, 0, 0);
    }
    let (lo, hi) = (edges[0], edges[bars]);
    let w = (hi - lo) / bars as f64;
    for &v in values {
        if v < lo {
            under += 1;
        } else if v > hi {
            over += 1;
        } else {
            let k = (((v - lo) / w) as usize).min(bars - 1);
            counts[k] += 1;
        }
    }
    (counts, under, over)
}

/// The indicators of one bin of one statistic.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct BinIndicators {
    pub bin: usize,
    /// Bin bounds, °C.
    pub lower_c: f64,
    pub upper_c: f64,
    pub current: Summary,
    /// Mean deck temperature of the vehicles in the current window, °C.
    pub current_mean_temperature_c: Option<f64>,
    pub baseline: Summary,
    pub baseline_mean_temperature_c: Option<f64>,
    pub baseline_frozen: bool,
    /// s_cur / s_base.
    pub std_ratio: Option<f64>,
    pub variance_test: Option<VarianceTest>,
    /// Layard's kurtosis-robust test of the same ratio (what the std-ratio alarm rules gate on by
    /// default); absent from snapshots written before it existed.
    #[serde(default)]
    pub robust_variance_test: Option<RobustVarianceTest>,
    /// (m_cur − m_base) / s_base.
    pub mean_shift_sigma: Option<f64>,
    /// (m_cur − m_base) / m_base.
    pub relative_mean_shift: Option<f64>,
    pub mean_test: Option<MeanTest>,
    pub histogram: Option<Histogram>,
}

impl BinIndicators {
    /// Compare a current window with its baseline.
    #[allow(clippy::too_many_arguments)]
    pub fn compute(
        bin: usize,
        bounds: (f64, f64),
        current: Summary,
        current_t: Option<f64>,
        baseline: Summary,
        baseline_t: Option<f64>,
        frozen: bool,
        fourth_moments: (f64, Option<f64>),
        histogram: Option<Histogram>,
        with_ci: bool,
    ) -> Self {
        let comparable = frozen && current.n >= 2 && baseline.n >= 2;
        let std_ratio = (comparable && baseline.std > 0.0).then(|| current.std / baseline.std);
        let mean_shift_sigma = (comparable && baseline.std > 0.0)
            .then(|| (current.mean - baseline.mean) / baseline.std);
        let relative_mean_shift = (comparable && baseline.mean != 0.0)
            .then(|| (current.mean - baseline.mean) / baseline.mean);
        Self {
            bin,
            lower_c: bounds.0,
            upper_c: bounds.1,
            current,
            current_mean_temperature_c: current_t,
            baseline,
            baseline_mean_temperature_c: baseline_t,
            baseline_frozen: frozen,
            std_ratio,
            variance_test: if comparable {
                variance_test(&current, &baseline, with_ci)
            } else {
                None
            },
            robust_variance_test: if comparable {
                robust_variance_test(&current, fourth_moments.0, &baseline, fourth_moments.1)
            } else {
                None
            },
            mean_shift_sigma,
            relative_mean_shift,
            mean_test: if comparable {
                mean_test(&current, &baseline)
            } else {
                None
            },
            histogram,
        }
    }
}

/// Std against bin mean temperature, over the bins with at least `min_n` vehicles (seed-000
/// Fig. 18), for the current windows and for the baselines.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct TemperatureRegression {
    pub fit: LineFit,
    /// slope / mean of the stds: the fractional change of std per °C.
    pub relative_slope_per_c: f64,
}

/// Fit std (y) against mean temperature (x) of `points`; needs three bins.
pub fn std_temperature_regression(points: &[(f64, f64)]) -> Option<TemperatureRegression> {
    if points.len() < 3 {
        return None;
    }
    let fit = fit_line(points)?;
    let mean_std = points.iter().map(|p| p.1).sum::<f64>() / points.len() as f64;
    (mean_std > 0.0).then(|| TemperatureRegression {
        fit,
        relative_slope_per_c: fit.slope / mean_std,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn seed000_fig18_like_regression() {
        // Hand data built as std = 4000 N · (1 + 0.01 (T − 20)) at the bin means of seed-000's
        // six bins (midpoints 14.25, 23.5, 27.5, 31.5, 34, 39.5 °C): slope 40 N/°C exactly,
        // R² = 1, and the relative slope 40 / mean(std) — mean(std) = 4000·(1 + 0.01·(28.375−20))
        // = 4335 N → 0.0092272 /°C (seed-000 reports ≈ 10 % per 10 °C).
        let ts = [14.25, 23.5, 27.5, 31.5, 34.0, 39.5];
        let pts: Vec<(f64, f64)> = ts
            .iter()
            .map(|&t| (t, 4000.0 * (1.0 + 0.01 * (t - 20.0))))
            .collect();
        let r = std_temperature_regression(&pts).unwrap();
        assert!((r.fit.slope - 40.0).abs() < 1e-9);
        assert!((r.fit.r_squared - 1.0).abs() < 1e-12);
        assert!((r.relative_slope_per_c - 40.0 / 4335.0).abs() < 1e-12);
    }

    #[test]
    fn histogram_counts() {
        // mean 0, std 1, 8 bars → edges −4..4 step 1; values: −5 under, 0.5 → bar 4, 3.99 → bar 7,
        // 4 → bar 7 (closed last edge), 9 over.
        let s = Summary {
            n: 10,
            mean: 0.0,
            std: 1.0,
        };
        let e = histogram_edges(&s, 8).unwrap();
        assert_eq!(e.len(), 9);
        let (c, u, o) = count_into(&e, [-5.0, 0.5, 3.99, 4.0, 9.0].iter());
        assert_eq!((u, o), (1, 1));
        assert_eq!(c, vec![0, 0, 0, 0, 1, 0, 0, 2]);
    }
}
