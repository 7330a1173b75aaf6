//! Cross-correlation and the lag of its maximum.
//!
//! The B-WIM engine measures vehicle speed from the pair of FAD sensors a known distance apart:
//! the lag `τ` (samples) that best aligns the two strain records gives `v = d·fs/τ`. One sample
//! at 512 Hz over a 4 m FAD spacing is ~1.5 % of speed at 80 km/h, so the lag is refined below a
//! sample by interpolating the correlation peak.
//!
//! Convention: `r[k] = Σ_i a[i]·b[i+k]`; a positive lag means `b` lags (is a delayed copy of) `a`.
//! Short problems are computed directly; long ones by FFT (`r = IFFT(conj(A)·B)` on
//! zero-padded transforms, so no circular wrap-around). Both give the same numbers.
//!
//! Normalisation: the peak is divided by `√(Σa²·Σb²)` (after removing the means when
//! `demean` is set), so it lies in [−1, 1] and is 1 only for `b` an exact shifted copy of `a`.

use std::sync::Arc;

use rustfft::{Fft, FftPlanner, num_complex::Complex64};

use super::{Result, SignalError, check_finite, check_len, parabolic_vertex};

/// Sub-sample refinement of a correlation peak.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum PeakInterpolation {
    /// Parabola through the maximum and its two neighbours. Biased towards the nearest integer
    /// lag: for a Gaussian-shaped peak of standard deviation `s` samples and true fractional
    /// offset `d` the estimate is `d + d(4d² − 1)/(4s²)` to leading order (Taylor expansion,
    /// `docs/signal.md`): zero at `d = 0, ±½`, at most `0.048/s²` samples at `|d| ≈ 0.29`.
    #[default]
    Parabolic,
    /// Parabola through the logarithms of the three values: exact for a Gaussian-shaped peak.
    /// Falls back to [`PeakInterpolation::Parabolic`] when any of the three values is ≤ 0.
    Gaussian,
    /// No refinement: the integer lag of the maximum.
    None,
}

/// What to search for in the cross-correlation.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct XcorrParams {
    /// Smallest lag considered (samples, may be negative).
    pub min_lag: i64,
    /// Largest lag considered (samples); `min_lag ≤ max_lag`.
    pub max_lag: i64,
    /// Remove each signal's mean before correlating.
    pub demean: bool,
    /// Sub-sample refinement.
    pub interpolation: PeakInterpolation,
}

impl XcorrParams {
    /// Search lags in `min_lag ..= max_lag`, means removed, parabolic refinement.
    pub fn new(min_lag: i64, max_lag: i64) -> Self {
        Self {
            min_lag,
            max_lag,
            demean: true,
            interpolation: PeakInterpolation::Parabolic,
        }
    }
}

/// The maximum of a cross-correlation within a lag window.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct XcorrPeak {
    /// Refined lag in samples (positive: `b` lags `a`).
    pub lag_samples: f64,
    /// Integer lag of the largest correlation value.
    pub integer_lag: i64,
    /// Normalised correlation at the refined lag, in [−1, 1] (up to interpolation overshoot).
    pub peak: f64,
    /// The maximum sits on the edge of the lag window (or of the possible lags), so it was not
    /// refined and the true maximum may lie outside: treat the lag as unreliable.
    pub at_window_edge: bool,
}

/// Above this many multiply–adds the FFT path is used.
const DIRECT_LIMIT: usize = 1 << 16;

/// Raw cross-correlation `r[k] = Σ_i a[i]·b[i+k]` for `k = min_lag ..= max_lag`
/// (`out[k − min_lag]`). Lags with no overlap give 0.
pub fn cross_correlation(a: &[f64], b: &[f64], min_lag: i64, max_lag: i64) -> Result<Vec<f64>> {
    check_len("cross_correlation (a)", a, 1)?;
    check_len("cross_correlation (b)", b, 1)?;
    check_finite(a)?;
    check_finite(b)?;
    if min_lag > max_lag {
        return Err(SignalError::InvalidParameter {
            name: "min_lag",
            reason: format!("min_lag {min_lag} > max_lag {max_lag}"),
        });
    }
    let lags = (max_lag - min_lag + 1) as usize;
    if a.len().saturating_mul(lags) <= DIRECT_LIMIT {
        Ok(direct(a, b, min_lag, max_lag))
    } else {
        Ok(via_fft(a, b, min_lag, max_lag))
    }
}

fn direct(a: &[f64], b: &[f64], min_lag: i64, max_lag: i64) -> Vec<f64> {
    let (na, nb) = (a.len() as i64, b.len() as i64);
    (min_lag..=max_lag)
        .map(|k| {
            // i in [max(0, −k), min(na, nb − k))
            let lo = 0.max(-k);
            let hi = na.min(nb - k);
            if lo >= hi {
                return 0.0;
            }
            (lo..hi).map(|i| a[i as usize] * b[(i + k) as usize]).sum()
        })
        .collect()
}

fn via_fft(a: &[f64], b: &[f64], min_lag: i64, max_lag: i64) -> Vec<f64> {
    let n = (a.len() + b.len() - 1).next_power_of_two();
    let mut planner = FftPlanner::<f64>::new();
    let fwd: Arc<dyn Fft<f64>> = planner.plan_fft_forward(n);
    let inv: Arc<dyn Fft<f64>> = planner.plan_fft_inverse(n);
    let mut fa: Vec<Complex64> = a.iter().map(|&v| Complex64::new(v, 0.0)).collect();
    fa.resize(n, Complex64::new(0.0, 0.0));
    let mut fb: Vec<Complex64> = b.iter().map(|&v| Complex64::new(v, 0.0)).collect();
    fb.resize(n, Complex64::new(0.0, 0.0));
    fwd.process(&mut fa);
    fwd.process(&mut fb);
    let mut r: Vec<Complex64> = fa.iter().zip(&fb).map(|(x, y)| x.conj() * y).collect();
    inv.process(&mut r);
    let scale = 1.0 / n as f64;
    let (na, nb) = (a.len() as i64, b.len() as i64);
    (min_lag..=max_lag)
        .map(|k| {
            // Lags outside −(na−1) ..= nb−1 have no overlap.
            if k <= -na || k >= nb {
                0.0
            } else {
                r[k.rem_euclid(n as i64) as usize].re * scale
            }
        })
        .collect()
}

fn demeaned(x: &[f64]) -> Vec<f64> {
    let m = x.iter().sum::<f64>() / x.len() as f64;
    x.iter().map(|v| v - m).collect()
}

/// Lag of the largest normalised cross-correlation of `a` and `b` within
/// `params.min_lag ..= params.max_lag`, refined below a sample.
///
/// Errors when either signal is empty, non-finite or (after demeaning) all zero.
pub fn xcorr_peak(a: &[f64], b: &[f64], params: XcorrParams) -> Result<XcorrPeak> {
    check_len("xcorr_peak (a)", a, 1)?;
    check_len("xcorr_peak (b)", b, 1)?;
    check_finite(a)?;
    check_finite(b)?;
    let (a, b) = if params.demean {
        (demeaned(a), demeaned(b))
    } else {
        (a.to_vec(), b.to_vec())
    };
    let ea: f64 = a.iter().map(|v| v * v).sum();
    let eb: f64 = b.iter().map(|v| v * v).sum();
    let norm = (ea * eb).sqrt();
    if norm <= 0.0 || !norm.is_finite() {
        return Err(SignalError::InvalidParameter {
            name: "a, b",
            reason: "a signal has no energy to correlate".into(),
        });
    }
    let r = cross_correlation(&a, &b, params.min_lag, params.max_lag)?;
    let (imax, &rmax) = r
        .iter()
        .enumerate()
        .max_by(|x, y| x.1.total_cmp(y.1))
        .expect("lag window is non-empty");
    let integer_lag = params.min_lag + imax as i64;
    // Lags beyond which there is no overlap also count as an edge.
    let possible = (1 - a.len() as i64, b.len() as i64 - 1);
    let at_window_edge =
        imax == 0 || imax == r.len() - 1 || integer_lag <= possible.0 || integer_lag >= possible.1;
    let (offset, value) = if at_window_edge {
        (0.0, rmax)
    } else {
        let (ym, y0, yp) = (r[imax - 1], rmax, r[imax + 1]);
        match params.interpolation {
            PeakInterpolation::None => (0.0, y0),
            PeakInterpolation::Parabolic => parabolic_vertex(ym, y0, yp),
            PeakInterpolation::Gaussian => {
                if ym > 0.0 && y0 > 0.0 && yp > 0.0 {
                    let (d, lv) = parabolic_vertex(ym.ln(), y0.ln(), yp.ln());
                    (d, lv.exp())
                } else {
                    parabolic_vertex(ym, y0, yp)
                }
            }
        }
    };
    Ok(XcorrPeak {
        lag_samples: integer_lag as f64 + offset,
        integer_lag,
        peak: value / norm,
        at_window_edge,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{RngExt, SeedableRng, rngs::StdRng};

    fn gaussian_pulse(n: usize, centre: f64, sigma: f64) -> Vec<f64> {
        (0..n)
            .map(|i| {
                let u = (i as f64 - centre) / sigma;
                (-0.5 * u * u).exp()
            })
            .collect()
    }

    #[test]
    fn shifted_gaussian_pulse_lag_is_recovered() {
        // b is a by 12.3 samples later (closed-form pulses). The correlation of two Gaussians
        // of σ = 6 is a Gaussian of s = σ√2 ≈ 8.5 samples, so the parabolic bias at d = 0.3 is
        // 0.3·(0.36 − 1)/(4s²) ≈ −6.7e-4 and the Gaussian fit is exact up to the truncation of
        // the tails: both well within 0.05.
        let a = gaussian_pulse(512, 200.0, 6.0);
        let b = gaussian_pulse(512, 212.3, 6.0);
        for interpolation in [PeakInterpolation::Parabolic, PeakInterpolation::Gaussian] {
            let p = XcorrParams {
                interpolation,
                demean: false,
                ..XcorrParams::new(-40, 40)
            };
            let peak = xcorr_peak(&a, &b, p).unwrap();
            assert!(
                (peak.lag_samples - 12.3).abs() < 0.05,
                "{interpolation:?}: {peak:?}"
            );
            assert_eq!(peak.integer_lag, 12);
            assert!(!peak.at_window_edge);
            // Identical shapes: normalised peak 1 (interpolated value, within 1e-3).
            assert!((peak.peak - 1.0).abs() < 1e-3, "{peak:?}");
        }
        // Swapping the signals flips the sign of the lag.
        let back = xcorr_peak(&b, &a, XcorrParams::new(-40, 40)).unwrap();
        assert!((back.lag_samples + 12.3).abs() < 0.05, "{back:?}");
    }

    #[test]
    fn long_signals_use_fft_path_and_agree_with_direct() {
        // 4 s at 512 Hz with a ±300 lag window is above DIRECT_LIMIT: compare the FFT path with
        // the direct sum computed here (independent code), to round-off.
        let mut rng = StdRng::seed_from_u64(3);
        let a: Vec<f64> = (0..2048).map(|_| rng.random::<f64>() - 0.5).collect();
        let b: Vec<f64> = (0..2000).map(|_| rng.random::<f64>() - 0.5).collect();
        let r = cross_correlation(&a, &b, -300, 300).unwrap();
        assert!(a.len() * 601 > DIRECT_LIMIT);
        for (idx, k) in (-300i64..=300).enumerate() {
            let mut s = 0.0;
            for i in 0..a.len() as i64 {
                let j = i + k;
                if j >= 0 && j < b.len() as i64 {
                    s += a[i as usize] * b[j as usize];
                }
            }
            assert!((r[idx] - s).abs() < 1e-10, "lag {k}: {} vs {s}", r[idx]);
        }
        // Lags with no overlap are zero.
        let far = cross_correlation(&a[..10], &b[..10], 10, 12).unwrap();
        assert_eq!(far, vec![0.0; 3]);
    }

    #[test]
    fn integer_shift_of_noise_burst_gives_exact_lag_and_unit_peak() {
        // b[i] = a[i − 37] with a a noise burst padded with zeros: r peaks exactly at 37 and
        // Cauchy–Schwarz equality gives normalised peak 1 (no demeaning; zero padding keeps the
        // energy of both signals equal).
        let mut rng = StdRng::seed_from_u64(11);
        let mut a = vec![0.0; 3000];
        for v in a.iter_mut().take(2000).skip(500) {
            *v = rng.random::<f64>() - 0.5;
        }
        let mut b = vec![0.0; 3000];
        b[37..].copy_from_slice(&a[..3000 - 37]);
        let p = XcorrParams {
            demean: false,
            interpolation: PeakInterpolation::None,
            ..XcorrParams::new(0, 200)
        };
        let peak = xcorr_peak(&a, &b, p).unwrap();
        assert_eq!(peak.integer_lag, 37);
        assert!((peak.peak - 1.0).abs() < 1e-12, "{peak:?}");
    }

    #[test]
    fn lag_window_excludes_larger_peak_outside_and_flags_edges() {
        // Two copies of the pulse in b, at +10 (amplitude 0.5) and +60 (amplitude 1):
        // a window of [−20, 30] must find +10, not +60.
        let a = gaussian_pulse(400, 100.0, 4.0);
        let b: Vec<f64> = gaussian_pulse(400, 110.0, 4.0)
            .iter()
            .zip(gaussian_pulse(400, 160.0, 4.0))
            .map(|(x, y)| 0.5 * x + y)
            .collect();
        let p = XcorrParams {
            demean: false,
            ..XcorrParams::new(-20, 30)
        };
        let peak = xcorr_peak(&a, &b, p).unwrap();
        assert!((peak.lag_samples - 10.0).abs() < 1e-6, "{peak:?}");
        // A window that stops short of the peak reports the edge, unrefined.
        let edge = xcorr_peak(
            &a,
            &b,
            XcorrParams {
                demean: false,
                ..XcorrParams::new(-20, 5)
            },
        )
        .unwrap();
        assert!(edge.at_window_edge);
        assert_eq!(edge.lag_samples, 5.0);
    }

    #[test]
    fn bad_inputs_are_errors() {
        assert!(xcorr_peak(&[], &[1.0], XcorrParams::new(0, 1)).is_err());
        assert!(xcorr_peak(&[1.0; 5], &[1.0; 5], XcorrParams::new(0, 1)).is_err()); // no energy after demeaning
        assert!(cross_correlation(&[1.0], &[1.0], 3, 1).is_err());
        assert!(xcorr_peak(&[1.0, f64::INFINITY], &[1.0, 2.0], XcorrParams::new(0, 1)).is_err());
    }
}
