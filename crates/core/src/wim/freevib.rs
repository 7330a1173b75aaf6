//! The deck's first natural frequency from the free vibration after a vehicle.
//!
//! Once the last axle has left the bridge, the rest of the event's weighing sum is the deck
//! ringing down: a damped sinusoid whose frequency feeds the monitor's frequency family. This
//! stage fits it (`signal::modal`) on a short, decimated stretch; it is its own module because it
//! reads the weighing sum and the axle layout only, not the Moses result.

use crate::signal::modal::{DampedFitParams, fit_damped_sinusoid};

/// Where and how the free vibration is read.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FreeVibrationParams {
    /// Bridge length, m.
    pub bridge_m: f64,
    /// Sample rate, Hz.
    pub fs: f64,
    /// Shortest stretch to fit, s.
    pub min_s: f64,
    /// Band the frequency must lie in, Hz.
    pub band_hz: [f64; 2],
}

/// First natural frequency from the free vibration of the weighing `sum` once the last axle
/// (`last_offset_m` behind the first, whose lane coordinate at each sample is `first_axle_s`) has
/// left the bridge: a damped-sinusoid fit started from the FFT peak in the band. `None` when the
/// record after the vehicle is too short or the fit does not find an oscillation in the band.
pub fn first_frequency(
    sum: &[f64],
    first_axle_s: &[f64],
    last_offset_m: f64,
    p: &FreeVibrationParams,
) -> Option<f64> {
    let l = p.bridge_m;
    let i = first_axle_s
        .iter()
        .position(|s| s - last_offset_m > l + 0.05)?;
    // At most 0.15 s: enough cycles of a short span's first mode, and a bounded cost.
    let x = &sum[i..sum.len().min(i + (0.15 * p.fs) as usize)];
    if (x.len() as f64) < p.min_s * p.fs {
        return None;
    }
    let [lo, hi] = p.band_hz;
    let params = DampedFitParams {
        max_iterations: 12,
        ..DampedFitParams::new(lo, hi)
    };
    // Pairs averaged to fs/2 (gain cos(πf/fs) = 0.98 at 33 Hz): half the cost of the fit.
    let dec: Vec<f64> = x.chunks_exact(2).map(|p| 0.5 * (p[0] + p[1])).collect();
    let fit = fit_damped_sinusoid(&dec, 0.5 * p.fs, params).ok()?;
    let f = fit.natural_freq_hz;
    (f.is_finite()
        && (lo..=hi).contains(&f)
        && fit.amplitude.abs() > 3.0 * fit.rms_residual
        && fit.damping_ratio < 0.3)
        .then_some(f)
}
