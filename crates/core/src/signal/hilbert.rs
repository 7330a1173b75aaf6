//! Analytic signal, instantaneous amplitude and instantaneous frequency.
//!
//! seed-004 §3.3 reads the amplitude dependence of a bridge's frequency from the Hilbert
//! transform of its band-passed free vibration: `A(t) = |z(t)|`, `f(t) = (1/2π)·dφ/dt`. The
//! analytic signal `z = x + i·H[x]` is built in the frequency domain (Marple 1999, the same
//! construction as `scipy.signal.hilbert`): keep DC (and the Nyquist bin for even lengths), double
//! the positive frequencies, zero the negative ones. It treats the record as periodic, so expect
//! end effects over a few periods unless the record starts and ends near zero.

use rustfft::{FftPlanner, num_complex::Complex64};

use super::{Result, check_finite, check_len, check_rate};

/// Discrete analytic signal of `x` (same length; real part equals `x` to round-off).
pub fn analytic_signal(x: &[f64]) -> Result<Vec<Complex64>> {
    check_len("analytic_signal", x, 1)?;
    check_finite(x)?;
    let n = x.len();
    let mut planner = FftPlanner::<f64>::new();
    let mut buf: Vec<Complex64> = x.iter().map(|&v| Complex64::new(v, 0.0)).collect();
    planner.plan_fft_forward(n).process(&mut buf);
    // Bins 1 .. ceil(n/2)−1 are doubled; the Nyquist bin n/2 (even n) is kept as is.
    let half = n.div_ceil(2);
    for (k, c) in buf.iter_mut().enumerate() {
        if k == 0 || (n.is_multiple_of(2) && k == n / 2) {
            continue;
        }
        if k < half {
            *c *= 2.0;
        } else {
            *c = Complex64::new(0.0, 0.0);
        }
    }
    planner.plan_fft_inverse(n).process(&mut buf);
    let scale = 1.0 / n as f64;
    Ok(buf.into_iter().map(|c| c * scale).collect())
}

/// Instantaneous amplitude (envelope) `|z(t)|`.
pub fn instantaneous_amplitude(x: &[f64]) -> Result<Vec<f64>> {
    Ok(analytic_signal(x)?.iter().map(|z| z.norm()).collect())
}

/// Instantaneous frequency in Hz, `(1/2π)·dφ/dt`, with the phase derivative taken as the angle
/// of `z_{i+1}·conj(z_{i−1})` over two samples (no explicit unwrapping needed while the phase
/// advances by less than π per sample); the ends use one-sample differences.
pub fn instantaneous_frequency(x: &[f64], fs_hz: f64) -> Result<Vec<f64>> {
    check_rate(fs_hz)?;
    check_len("instantaneous_frequency", x, 2)?;
    let z = analytic_signal(x)?;
    let n = z.len();
    let k = fs_hz / (2.0 * std::f64::consts::PI);
    let mut f = Vec::with_capacity(n);
    f.push((z[1] * z[0].conj()).arg() * k);
    for i in 1..n - 1 {
        f.push((z[i + 1] * z[i - 1].conj()).arg() * 0.5 * k);
    }
    f.push((z[n - 1] * z[n - 2].conj()).arg() * k);
    Ok(f)
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::f64::consts::PI;

    #[test]
    fn hilbert_of_cosine_is_sine() {
        // H[cos] = sin for a tone on a DFT bin (exact for the discrete transform).
        let n = 500;
        let w = 2.0 * PI * 7.0 / n as f64;
        let x: Vec<f64> = (0..n).map(|i| (w * i as f64).cos()).collect();
        let z = analytic_signal(&x).unwrap();
        for (i, zi) in z.iter().enumerate() {
            assert!((zi.re - x[i]).abs() < 1e-12);
            assert!((zi.im - (w * i as f64).sin()).abs() < 1e-12, "i {i}");
        }
    }

    #[test]
    fn envelope_and_frequency_of_am_tone_are_exact() {
        // x = (1 + 0.5 cos(2π·3t)) cos(2π·40t), fs = 512, 2 s: both tones on DFT bins and the
        // envelope's band (≤ 3 Hz) lies below the carrier, so by Bedrosian's theorem the discrete
        // analytic signal is exactly (1 + 0.5 cos) e^{i 2π 40 t}: envelope and 40 Hz to round-off.
        let fs = 512.0;
        let n = 1024;
        let env = |t: f64| 1.0 + 0.5 * (2.0 * PI * 3.0 * t).cos();
        let x: Vec<f64> = (0..n)
            .map(|i| {
                let t = i as f64 / fs;
                env(t) * (2.0 * PI * 40.0 * t).cos()
            })
            .collect();
        let a = instantaneous_amplitude(&x).unwrap();
        let f = instantaneous_frequency(&x, fs).unwrap();
        for i in 0..n {
            let t = i as f64 / fs;
            assert!((a[i] - env(t)).abs() < 1e-10, "amplitude i {i}");
            assert!((f[i] - 40.0).abs() < 1e-8, "frequency i {i}: {}", f[i]);
        }
    }

    #[test]
    fn odd_length_and_bad_inputs() {
        // Odd length: no Nyquist bin; a bin-centred sine still gives unit envelope.
        let n = 301;
        let x: Vec<f64> = (0..n)
            .map(|i| (2.0 * PI * 10.0 * i as f64 / n as f64).sin())
            .collect();
        let a = instantaneous_amplitude(&x).unwrap();
        assert!(a.iter().all(|v| (v - 1.0).abs() < 1e-12));
        assert!(analytic_signal(&[]).is_err());
        assert!(instantaneous_frequency(&[1.0, 2.0], -1.0).is_err());
    }
}
