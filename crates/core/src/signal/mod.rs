//! Pure digital signal processing for the numeric rooms.
//!
//! The B-WIM engine (`wim`) and the monitoring room (`monitor`) both need the same small set of
//! sampled-signal tools — smoothing, derivatives, cross-correlation, peak picking, spectra,
//! time–frequency analysis — and they need them deterministic, free of I/O and testable against
//! closed forms. This room holds them as functions on `&[f64]` plus small parameter structs.
//! Nothing here knows about bridges, channels or time stamps: sample rates are passed in (Hz) and
//! lags and positions come back in samples.
//!
//! - [`filter`]: centred moving averages, their difference (SiWIM's FAD axle detector), causal
//!   exponential smoothing, plain first and second differences.
//! - [`savgol`]: Savitzky–Golay smoothing and derivatives of any window/order, ends fitted on the
//!   first/last window.
//! - [`xcorr`]: cross-correlation (direct or FFT), lag of the maximum within a lag window with
//!   sub-sample interpolation.
//! - [`peaks`]: SiWIM-style "qualified maxima" with parabolic refinement.
//! - [`spectrum`]: one-sided amplitude spectrum and PSD with a window and zero padding, Welch PSD,
//!   interpolated spectral peaks.
//! - [`modal`]: natural frequency and damping of a free vibration (FFT peak, damped-sinusoid fit).
//! - [`stats`]: median, quantiles, the robust σ (1.4826·MAD), relative errors.
//! - [`hilbert`]: analytic signal, instantaneous amplitude and frequency.
//! - [`butter`]: zero-phase Butterworth band-pass (`filtfilt`), the causal Butterworth low-pass
//!   of a logger (its response and group delay).
//! - [`equalise`]: the inverse of a declared logger low-pass, band-limited by the widest
//!   Gaussian that never amplifies.
//! - [`emd`]: empirical mode decomposition and seed-003's period moving-average pre-filter.
//! - [`cwt`]: continuous wavelet transform (Morlet, Modified Littlewood–Paley), instantaneous
//!   energy normalisation, ridge extraction.
//!
//! The algorithms, their references and the numbers the tests check are in `docs/signal.md`.

pub mod butter;
pub mod cwt;
pub mod emd;
pub mod equalise;
pub mod filter;
pub mod hilbert;
pub(crate) mod modal;
pub(crate) mod peaks;
pub mod savgol;
pub(crate) mod special;
pub mod spectrum;
pub(crate) mod stats;
pub mod xcorr;

use thiserror::Error;

/// Everything that can go wrong in the `signal` room. Bad data never panics; it gets one of these.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum SignalError {
    /// The input has fewer samples than the operation needs.
    #[error("{what} needs at least {needed} samples, got {got}")]
    TooShort {
        /// The operation that was asked for.
        what: &'static str,
        /// Minimum number of samples it needs.
        needed: usize,
        /// Number of samples it got.
        got: usize,
    },
    /// A parameter is out of its valid range.
    #[error("invalid parameter `{name}`: {reason}")]
    InvalidParameter {
        /// Name of the parameter.
        name: &'static str,
        /// What is wrong with it.
        reason: String,
    },
    /// A sample is NaN or infinite.
    #[error("non-finite sample at index {index}")]
    NonFinite {
        /// Index of the first offending sample.
        index: usize,
    },
    /// Two inputs that must have the same length do not.
    #[error("inputs differ in length: {a} vs {b}")]
    LengthMismatch {
        /// Length of the first input.
        a: usize,
        /// Length of the second input.
        b: usize,
    },
}

/// Result type of the `signal` room.
pub type Result<T> = std::result::Result<T, SignalError>;

/// Fails with [`SignalError::NonFinite`] at the first NaN or infinite sample.
pub(crate) fn check_finite(x: &[f64]) -> Result<()> {
    match x.iter().position(|v| !v.is_finite()) {
        Some(index) => Err(SignalError::NonFinite { index }),
        None => Ok(()),
    }
}

/// Fails with [`SignalError::TooShort`] when `x` has fewer than `needed` samples.
pub(crate) fn check_len(what: &'static str, x: &[f64], needed: usize) -> Result<()> {
    if x.len() < needed {
        Err(SignalError::TooShort {
            what,
            needed,
            got: x.len(),
        })
    } else {
        Ok(())
    }
}

/// Fails with [`SignalError::InvalidParameter`] unless `fs_hz` is finite and positive.
pub(crate) fn check_rate(fs_hz: f64) -> Result<()> {
    if fs_hz.is_finite() && fs_hz > 0.0 {
        Ok(())
    } else {
        Err(SignalError::InvalidParameter {
            name: "fs_hz",
            reason: format!("sample rate must be finite and positive, got {fs_hz}"),
        })
    }
}

/// Vertex of the parabola through `(−1, y_m)`, `(0, y_0)`, `(1, y_p)`: returns the offset of the
/// vertex from the middle sample and the parabola's value there. When the three points are
/// collinear (no curvature) the middle sample is returned unchanged (offset 0). The offset is
/// clamped to [−0.5, 0.5]: a vertex further out means the middle sample was not the extremum.
pub fn parabolic_vertex(y_m: f64, y_0: f64, y_p: f64) -> (f64, f64) {
    let curvature = y_m - 2.0 * y_0 + y_p;
    if curvature == 0.0 || !curvature.is_finite() {
        return (0.0, y_0);
    }
    let delta = (0.5 * (y_m - y_p) / curvature).clamp(-0.5, 0.5);
    let value = y_0 - 0.25 * (y_m - y_p) * delta;
    (delta, value)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parabolic_vertex_of_exact_parabola() {
        // y = 3 − 2 (t − 0.3)²: vertex at t = 0.3, value 3 (hand calculation).
        let f = |t: f64| 3.0 - 2.0 * (t - 0.3) * (t - 0.3);
        let (d, v) = parabolic_vertex(f(-1.0), f(0.0), f(1.0));
        assert!((d - 0.3).abs() < 1e-14, "offset {d}");
        assert!((v - 3.0).abs() < 1e-14, "value {v}");
    }

    #[test]
    fn parabolic_vertex_of_flat_points_is_middle() {
        assert_eq!(parabolic_vertex(1.0, 1.0, 1.0), (0.0, 1.0));
    }
}
