//! Natural frequency and damping of a free vibration.
//!
//! The monitoring room tracks the bridge's first natural frequency (and its damping) from the
//! free vibration after a vehicle leaves. Two estimators:
//!
//! 1. [`dominant_frequency`](super::spectrum::dominant_frequency): the interpolated peak of the Hann-windowed, zero-padded
//!    amplitude spectrum (fast, robust, but biased by damping and the window for short records).
//! 2. [`fit_damped_sinusoid`]: a Levenberg–Marquardt least-squares fit of
//!    `y(t) = e^{−σt}·(B cos ω_d t + C sin ω_d t) + c` (equivalently
//!    `A e^{−ζω_n t} cos(ω_d t + φ) + c`), started from the FFT peak for `ω_d` and from the best
//!    of a grid of damping ratios (linear least squares for `B, C, c` at each), so it does not
//!    depend on a lucky start. Then `ω_n = √(ω_d² + σ²)`, `ζ = σ/ω_n`.

use nalgebra::{Matrix3, Matrix5, Vector3, Vector5};

use super::spectrum::dominant_frequency;
use super::{Result, SignalError, check_finite, check_len, check_rate};

/// Settings of the damped-sinusoid fit.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DampedFitParams {
    /// Band searched for the starting frequency (FFT peak), Hz.
    pub band_hz: (f64, f64),
    /// Maximum Levenberg–Marquardt iterations.
    pub max_iterations: usize,
    /// Stop when the relative decrease of the residual sum of squares falls below this.
    pub tolerance: f64,
}

impl DampedFitParams {
    /// Fit a mode whose frequency lies in `[f_lo_hz, f_hi_hz]`.
    pub fn new(f_lo_hz: f64, f_hi_hz: f64) -> Self {
        Self {
            band_hz: (f_lo_hz, f_hi_hz),
            max_iterations: 100,
            tolerance: 1e-12,
        }
    }
}

/// A fitted damped sinusoid `A e^{−ζω_n t} cos(ω_d t + φ) + offset`, `t` from the first sample.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DampedSinusoid {
    /// Damped frequency `ω_d/2π`, Hz.
    pub damped_freq_hz: f64,
    /// Undamped natural frequency `ω_n/2π`, Hz.
    pub natural_freq_hz: f64,
    /// Damping ratio ζ.
    pub damping_ratio: f64,
    /// Amplitude `A` at `t = 0`.
    pub amplitude: f64,
    /// Phase `φ`, rad.
    pub phase_rad: f64,
    /// Constant offset.
    pub offset: f64,
    /// RMS of the residual.
    pub rms_residual: f64,
    /// Levenberg–Marquardt iterations used.
    pub iterations: usize,
}

/// Linear least squares for `(B, C, c)` at fixed `(σ, ω)`, with `cs[i] = (cos ω t_i, sin ω t_i)`
/// precomputed (the start grid keeps ω and varies σ); returns them and the residual SS.
/// `decay` is scratch for `e^{−σ t_i}`.
fn linear_part(
    x: &[f64],
    dt: f64,
    sigma: f64,
    cs: &[(f64, f64)],
    decay: &mut Vec<f64>,
) -> Option<(Vector3<f64>, f64)> {
    let mut ata = Matrix3::zeros();
    let mut atb = Vector3::zeros();
    decay.clear();
    for (i, (&y, &(c, s))) in x.iter().zip(cs).enumerate() {
        let t = i as f64 * dt;
        let e = (-sigma * t).exp();
        decay.push(e);
        let row = Vector3::new(e * c, e * s, 1.0);
        ata += row * row.transpose();
        atb += row * y;
    }
    let coef = ata.cholesky()?.solve(&atb);
    let ss = x
        .iter()
        .zip(cs)
        .zip(decay.iter())
        .map(|((&y, &(c, s)), &e)| {
            let r = y - (e * (coef[0] * c + coef[1] * s) + coef[2]);
            r * r
        })
        .sum();
    Some((coef, ss))
}

/// Residual sum of squares of the full model `p = (σ, ω, B, C, c)`; `terms` receives
/// `(e^{−σ t_i}, cos ω t_i, sin ω t_i)` for the Jacobian at `p`.
fn residual_ss(x: &[f64], dt: f64, p: &Vector5<f64>, terms: &mut Vec<(f64, f64, f64)>) -> f64 {
    terms.clear();
    x.iter()
        .enumerate()
        .map(|(i, &y)| {
            let t = i as f64 * dt;
            let e = (-p[0] * t).exp();
            let (c, s) = ((p[1] * t).cos(), (p[1] * t).sin());
            terms.push((e, c, s));
            let r = y - (e * (p[2] * c + p[3] * s) + p[4]);
            r * r
        })
        .sum()
}

/// Fits a single damped sinusoid plus offset to `x` sampled at `fs_hz` (see module docs).
/// Needs at least 16 samples; errors when the fit degenerates (no oscillation in the band).
pub fn fit_damped_sinusoid(
    x: &[f64],
    fs_hz: f64,
    params: DampedFitParams,
) -> Result<DampedSinusoid> {
    check_rate(fs_hz)?;
    check_len("fit_damped_sinusoid", x, 16)?;
    check_finite(x)?;
    let dt = 1.0 / fs_hz;
    let start = dominant_frequency(x, fs_hz, params.band_hz.0, params.band_hz.1)?;
    let omega0 = 2.0 * std::f64::consts::PI * start.freq_hz;
    let degenerate = || SignalError::InvalidParameter {
        name: "x",
        reason: "damped-sinusoid fit degenerated (no oscillation in the band?)".into(),
    };
    // Start: the best damping ratio on a log grid 1e-4 … 0.5 (and 0).
    let cs: Vec<(f64, f64)> = (0..x.len())
        .map(|i| {
            let t = i as f64 * dt;
            ((omega0 * t).cos(), (omega0 * t).sin())
        })
        .collect();
    let mut decay = Vec::with_capacity(x.len());
    let mut best: Option<(f64, Vector3<f64>, f64)> = None;
    for k in 0..=40 {
        let zeta = if k == 0 {
            0.0
        } else {
            1e-4 * (5000.0f64).powf((k - 1) as f64 / 39.0)
        };
        let sigma = zeta * omega0;
        if let Some((coef, ss)) = linear_part(x, dt, sigma, &cs, &mut decay)
            && best.as_ref().is_none_or(|b| ss < b.2)
        {
            best = Some((sigma, coef, ss));
        }
    }
    let (sigma, coef, mut ss) = best.ok_or_else(degenerate)?;
    let mut p = Vector5::new(sigma, omega0, coef[0], coef[1], coef[2]);
    // (e^{−σt}, cos ωt, sin ωt) at `p`, and at a trial point (swapped in when it is taken).
    let mut terms = Vec::with_capacity(x.len());
    let mut trial_terms = Vec::with_capacity(x.len());
    residual_ss(x, dt, &p, &mut terms);
    let mut lambda = 1e-3;
    let mut iterations = 0;
    for _ in 0..params.max_iterations {
        iterations += 1;
        let mut jtj = Matrix5::zeros();
        let mut jtr = Vector5::zeros();
        for (i, (&y, &(e, c, s))) in x.iter().zip(&terms).enumerate() {
            let t = i as f64 * dt;
            let osc = p[2] * c + p[3] * s;
            let r = y - (e * osc + p[4]);
            let j = Vector5::new(
                -t * e * osc,
                t * e * (-p[2] * s + p[3] * c),
                e * c,
                e * s,
                1.0,
            );
            jtj += j * j.transpose();
            jtr += j * r;
        }
        // Marquardt's scaling: damp each parameter by its own curvature.
        let mut improved = false;
        for _ in 0..20 {
            let mut a = jtj;
            for d in 0..5 {
                a[(d, d)] += lambda * jtj[(d, d)].max(1e-300);
            }
            let Some(chol) = a.cholesky() else {
                lambda *= 10.0;
                continue;
            };
            let step = chol.solve(&jtr);
            let trial = p + step;
            let trial_ss = residual_ss(x, dt, &trial, &mut trial_terms);
            if trial_ss.is_finite() && trial_ss < ss {
                let rel = (ss - trial_ss) / ss.max(1e-300);
                p = trial;
                std::mem::swap(&mut terms, &mut trial_terms);
                ss = trial_ss;
                lambda = (lambda * 0.3).max(1e-12);
                improved = rel > params.tolerance;
                break;
            }
            lambda *= 10.0;
        }
        if !improved {
            break;
        }
    }
    let (sigma, omega_d) = (p[0], p[1].abs());
    if !(omega_d > 0.0 && sigma.is_finite()) {
        return Err(degenerate());
    }
    let omega_n = (omega_d * omega_d + sigma * sigma).sqrt();
    let two_pi = 2.0 * std::f64::consts::PI;
    // B cos + C sin = A cos(ωt + φ) with A cos φ = B, −A sin φ = C.
    let amplitude = (p[2] * p[2] + p[3] * p[3]).sqrt();
    Ok(DampedSinusoid {
        damped_freq_hz: omega_d / two_pi,
        natural_freq_hz: omega_n / two_pi,
        damping_ratio: sigma / omega_n,
        amplitude,
        phase_rad: (-p[3]).atan2(p[2]),
        offset: p[4],
        rms_residual: (ss / x.len() as f64).sqrt(),
        iterations,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{SeedableRng, rngs::StdRng};
    use rand_distr::{Distribution, Normal};
    use std::f64::consts::PI;

    /// A e^{−ζω_n t} cos(ω_d t + φ) + c with ω_d = ω_n√(1−ζ²), 1 s at 512 Hz.
    fn damped(fn_hz: f64, zeta: f64, a: f64, phi: f64, c: f64, n: usize, fs: f64) -> Vec<f64> {
        let wn = 2.0 * PI * fn_hz;
        let wd = wn * (1.0 - zeta * zeta).sqrt();
        (0..n)
            .map(|i| {
                let t = i as f64 / fs;
                a * (-zeta * wn * t).exp() * (wd * t + phi).cos() + c
            })
            .collect()
    }

    #[test]
    fn noiseless_fit_recovers_parameters_to_high_precision() {
        // Exact model data: the fit must return the generating parameters (round-off level).
        let (fs, n) = (512.0, 512);
        let x = damped(32.9, 0.03, 2.0, 0.8, 0.1, n, fs);
        let f = fit_damped_sinusoid(&x, fs, DampedFitParams::new(10.0, 100.0)).unwrap();
        assert!((f.natural_freq_hz - 32.9).abs() < 1e-8, "{f:?}");
        assert!((f.damping_ratio - 0.03).abs() < 1e-9, "{f:?}");
        assert!((f.amplitude - 2.0).abs() < 1e-8, "{f:?}");
        assert!((f.phase_rad - 0.8).abs() < 1e-8, "{f:?}");
        assert!((f.offset - 0.1).abs() < 1e-9, "{f:?}");
    }

    #[test]
    fn noisy_fit_meets_issue_tolerances() {
        // Issue 6 / signal brief: 32.9 Hz, ζ = 3 %, 1 s at 512 Hz, SNR 20 dB (noise power = 1 %
        // of the record's mean signal power) → frequency within 0.1 %, ζ within 10 % of 0.03.
        // Five seeds, each must pass.
        let (fs, n) = (512.0, 512);
        for seed in 0..5u64 {
            let clean = damped(32.9, 0.03, 1.0, 0.3 + seed as f64, 0.0, n, fs);
            let p_sig = clean.iter().map(|v| v * v).sum::<f64>() / n as f64;
            let noise = Normal::new(0.0, (p_sig / 100.0).sqrt()).unwrap();
            let mut rng = StdRng::seed_from_u64(100 + seed);
            let x: Vec<f64> = clean.iter().map(|v| v + noise.sample(&mut rng)).collect();
            let f = fit_damped_sinusoid(&x, fs, DampedFitParams::new(10.0, 100.0)).unwrap();
            assert!(
                (f.natural_freq_hz / 32.9 - 1.0).abs() < 1e-3,
                "seed {seed}: {f:?}"
            );
            assert!(
                (f.damping_ratio / 0.03 - 1.0).abs() < 0.1,
                "seed {seed}: {f:?}"
            );
            // The FFT estimate is within a padded bin (0.25 Hz) too.
            let p = dominant_frequency(&x, fs, 10.0, 100.0).unwrap();
            assert!((p.freq_hz - 32.9).abs() < 0.25, "seed {seed}: {p:?}");
        }
    }

    #[test]
    fn bad_inputs_are_errors() {
        assert!(fit_damped_sinusoid(&[0.0; 8], 512.0, DampedFitParams::new(10.0, 100.0)).is_err());
        assert!(fit_damped_sinusoid(&[0.0; 64], 0.0, DampedFitParams::new(10.0, 100.0)).is_err());
    }
}
