//! Order statistics and relative errors, written once for the whole core.
//!
//! The engine (calibration's median speed ratio), the analysis (the MAD threshold of seed-003),
//! the monitor (equal-count temperature bins) and the evaluations (relative errors in per cent)
//! all need the same few sample statistics. Each had its own copy; this module is the one.

/// Median of `x` (copied and sorted; the mean of the two middle values for an even count);
/// NaN for an empty slice. NaNs sort last (`total_cmp`), so they bias it rather than panic.
pub fn median(x: &[f64]) -> f64 {
    if x.is_empty() {
        return f64::NAN;
    }
    let mut v = x.to_vec();
    v.sort_by(f64::total_cmp);
    let n = v.len();
    if n % 2 == 1 {
        v[n / 2]
    } else {
        0.5 * (v[n / 2 - 1] + v[n / 2])
    }
}

/// The `q`-quantile (0 ≤ q ≤ 1) of sorted values, linear interpolation between order statistics
/// (Hyndman–Fan type 7, the default of R and NumPy); `None` for an empty slice.
pub fn quantile_sorted(sorted: &[f64], q: f64) -> Option<f64> {
    if sorted.is_empty() {
        return None;
    }
    let h = (sorted.len() - 1) as f64 * q.clamp(0.0, 1.0);
    let lo = h.floor() as usize;
    let hi = (lo + 1).min(sorted.len() - 1);
    Some(sorted[lo] + (h - lo as f64) * (sorted[hi] - sorted[lo]))
}

/// 1.4826·MAD: the standard deviation of Gaussian data, robust to a few outliers; NaN for an
/// empty slice.
pub fn robust_sigma(x: &[f64]) -> f64 {
    if x.is_empty() {
        return f64::NAN;
    }
    let m = median(x);
    let dev: Vec<f64> = x.iter().map(|v| (v - m).abs()).collect();
    1.4826 * median(&dev)
}

/// Relative error of `measured` against `reference`, in per cent.
pub fn rel_pct(measured: f64, reference: f64) -> f64 {
    100.0 * (measured - reference) / reference
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn hand_cases() {
        assert_eq!(median(&[3.0, 1.0, 2.0]), 2.0);
        assert_eq!(median(&[4.0, 1.0, 3.0, 2.0]), 2.5);
        assert!(median(&[]).is_nan());
        // NumPy: np.quantile([1..10], 0.25) = 3.25 (type 7).
        let v: Vec<f64> = (1..=10).map(f64::from).collect();
        assert_eq!(quantile_sorted(&v, 0.25), Some(3.25));
        assert_eq!(quantile_sorted(&v, 0.0), Some(1.0));
        assert_eq!(quantile_sorted(&v, 1.0), Some(10.0));
        assert_eq!(quantile_sorted(&[], 0.5), None);
        // |x − 3| = 2, 1, 0, 1, 97 → MAD 1 → 1.4826.
        assert!((robust_sigma(&[1.0, 2.0, 3.0, 4.0, 100.0]) - 1.4826).abs() < 1e-12);
        assert!(robust_sigma(&[]).is_nan());
        assert_eq!(rel_pct(105.0, 100.0), 5.0);
        assert_eq!(rel_pct(90.0, 100.0), -10.0);
    }
}
