//! Vehicle speed from the lane's FAD pair.
//!
//! The two FAD sensors of a lane are a known distance apart; the delay between their signals is
//! found by cross-correlation of the band-passed signals with parabolic sub-sample interpolation
//! (searched within ±15 % of the delay the axle detector saw, so it cannot lock onto the wrong
//! axle), and checked against the mean of the per-axle delays (SPEED_MISMATCH above 2 %).

use super::axles::xcorr_lag;

/// Speed, m/s, from a delay of `lag` samples over `distance_m` at `fs` Hz.
pub fn from_lag(lag: f64, distance_m: f64, fs: f64) -> Option<f64> {
    (lag > 0.0 && lag.is_finite()).then(|| distance_m * fs / lag)
}

/// Cross-correlation delay of `f2` behind `f1` near `coarse_lag` (±15 %).
pub fn xcorr_delay(f1: &[f64], f2: &[f64], coarse_lag: f64) -> Option<f64> {
    let lo = (coarse_lag * 0.85).floor().max(1.0) as usize;
    let hi = (coarse_lag * 1.15).ceil() as usize;
    xcorr_lag(f1, f2, lo, hi)
}

/// Mean per-axle delay, samples.
pub fn axle_delay(t1: &[f64], t2: &[f64]) -> Option<f64> {
    if t1.is_empty() || t1.len() != t2.len() {
        return None;
    }
    Some(t1.iter().zip(t2).map(|(a, b)| b - a).sum::<f64>() / t1.len() as f64)
}

/// Relative disagreement |a − b|/b.
pub fn mismatch(a: f64, b: f64) -> f64 {
    ((a - b) / b).abs()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn speed_from_a_known_delay() {
        // 3 m between FADs at 512 Hz: 22 m/s gives a delay of 3·512/22 = 69.818 samples.
        let lag = 3.0 * 512.0 / 22.0;
        assert!((from_lag(lag, 3.0, 512.0).unwrap() - 22.0).abs() < 1e-12);
        assert!(from_lag(0.0, 3.0, 512.0).is_none());
        assert_eq!(axle_delay(&[1.0, 5.0], &[71.0, 75.5]), Some(70.25));
        assert!((mismatch(101.0, 100.0) - 0.01).abs() < 1e-12);
    }

    #[test]
    fn xcorr_delay_of_a_two_axle_pattern() {
        // Two Gaussian axle peaks delayed by 69.818 samples; found to 0.05 sample.
        let g = |t: f64, c: f64| (-(t - c).powi(2) / 12.0).exp();
        let lag = 69.818;
        let f1: Vec<f64> = (0..500)
            .map(|i| g(i as f64, 100.0) + g(i as f64, 190.0))
            .collect();
        let f2: Vec<f64> = (0..500)
            .map(|i| g(i as f64, 100.0 + lag) + g(i as f64, 190.0 + lag))
            .collect();
        let d = xcorr_delay(&f1, &f2, 66.0).unwrap();
        assert!((d - lag).abs() < 0.05, "{d}");
    }
}
