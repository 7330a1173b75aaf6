//! Vehicle speed from the lane's FAD pair.
//!
//! The two FAD sensors of a lane are a known distance apart; the delay between their signals is
//! found by cross-correlation of the band-passed signals with parabolic sub-sample interpolation
//! (searched within ±15 % of the delay the axle detector saw, so it cannot lock onto the wrong
//! axle), and checked against the mean of the per-axle delays (SPEED_MISMATCH above 2 %).

use super::Reject;
use super::axles::{AxleTimes, xcorr_lag};
use super::fadfit::{self, FadFitParams};
use crate::model::RejectReason;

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

/// What the speed stage reads besides the detector's times.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SpeedParams {
    /// Distance between the lane's FAD sensors, m (geometric or calibrated).
    pub distance_m: f64,
    /// Sample rate, Hz.
    pub fs: f64,
    /// Width of one wheel's local FAD response, m (the joint fit's starting σ).
    pub fad_kernel_width_m: f64,
    /// `SPEED_MISMATCH` above this relative disagreement of cross-correlation and axle timing.
    pub mismatch_ratio: f64,
}

/// The vehicle's speed and its axles' times.
#[derive(Debug, Clone, PartialEq)]
pub struct Speed {
    /// m/s.
    pub v: f64,
    /// FAD1 passage time of each axle, fractional samples of the event.
    pub t_axle: Vec<f64>,
    /// FAD1 → FAD2 delay, samples.
    pub lag: f64,
    /// The cross-correlation speed disagrees with it (`SPEED_MISMATCH`).
    pub mismatch: bool,
}

/// Stage: speed from the detector's axle times `times` on the band-passed FAD pair `f`. The
/// per-axle delays give a first speed; all axles are then timed jointly on both sensors
/// ([`fadfit`] on the vibration-cancelled difference `z`), which also gives the delay the speed
/// is taken from; the cross-correlation delay checks it. Rejects unmatched axles and a speed
/// outside 0.5–80 m/s.
pub fn measure(
    times: &AxleTimes,
    f: [&[f64]; 2],
    z: &[f64],
    p: &SpeedParams,
    fit: &FadFitParams,
) -> Result<Speed, Reject> {
    let (dist, fs) = (p.distance_m, p.fs);
    let d_axle = axle_delay(&times.t1, &times.t2)
        .ok_or_else(|| Reject::new(RejectReason::NoAxles, "unmatched axles"))?;
    let v_axle = from_lag(d_axle, dist, fs)
        .ok_or_else(|| Reject::new(RejectReason::BadSpeed, format!("delay {d_axle}")))?;
    let v_xc = xcorr_delay(f[0], f[1], times.lag).and_then(|l| from_lag(l, dist, fs));
    // Per-axle positions: mean of both sensors' timings, referred to FAD1; then all axles
    // timed jointly on both sensors, which also gives the delay.
    let mut t_axle: Vec<f64> = times
        .t1
        .iter()
        .zip(&times.t2)
        .map(|(a, b)| 0.5 * (a + b) - 0.5 * d_axle)
        .collect();
    let mut lag = d_axle;
    let sigma0 = p.fad_kernel_width_m * fs / v_axle;
    if let Some(f) = fadfit::fit(z, &t_axle, lag, sigma0, fit) {
        t_axle = f.t1;
        lag = f.lag;
    }
    let v = from_lag(lag, dist, fs).unwrap_or(v_axle);
    let mismatch = v_xc.is_some_and(|vx| self::mismatch(vx, v) > p.mismatch_ratio);
    if !(0.5..80.0).contains(&v) {
        return Err(Reject::new(
            RejectReason::BadSpeed,
            format!("speed {v:.2} m/s out of range"),
        ));
    }
    Ok(Speed {
        v,
        t_axle,
        lag,
        mismatch,
    })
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
