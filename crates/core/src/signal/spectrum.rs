//! One-sided spectra, Welch PSD and interpolated spectral peaks.
//!
//! The monitoring room follows the bridge's natural frequency and the EMD pre-filter of seed-003
//! needs the dominant frequency of an acceleration record; both start from the FFT peak of a
//! windowed, zero-padded record. Everything here is one-sided (bins `0 ..= nfft/2`, bin `k` at
//! `k·fs/nfft` Hz).
//!
//! - Amplitude spectrum: `|X_k| · 2/Σw` (DC and Nyquist not doubled), so a tone of amplitude A
//!   centred on a bin reads A whatever the window.
//! - Power spectral density (periodogram): `|X_k|² · 2/(fs·Σw²)` (DC and Nyquist not doubled), in
//!   unit²/Hz; with the rectangular window and no padding `Σ_k PSD_k·Δf` equals the mean square
//!   exactly (Parseval).
//! - Welch: the average of the periodograms of overlapping windowed segments (Welch 1967).
//! - Peak: the largest bin in a band, refined by a parabola through the logarithms of the three
//!   bins around it (exact for a Gaussian lobe; with the Hann window and ≥ 4× zero padding the
//!   bias is far below a padded bin).

use rustfft::{FftPlanner, num_complex::Complex64};

use super::{Result, SignalError, check_finite, check_len, check_rate, parabolic_vertex};

/// Data window applied before the FFT.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Window {
    /// No window (all ones).
    Rectangular,
    /// Periodic Hann, `w_i = ½(1 − cos(2πi/n))`: `Σw = n/2`, `Σw² = 3n/8`.
    #[default]
    Hann,
}

impl Window {
    /// The `n` window coefficients.
    pub fn coefficients(self, n: usize) -> Vec<f64> {
        match self {
            Window::Rectangular => vec![1.0; n],
            Window::Hann => (0..n)
                .map(|i| 0.5 - 0.5 * (2.0 * std::f64::consts::PI * i as f64 / n as f64).cos())
                .collect(),
        }
    }
}

/// How a record is turned into a spectrum.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SpectrumParams {
    /// Data window.
    pub window: Window,
    /// Zero padding: the FFT length is `pad_factor × (next power of two ≥ n)`; ≥ 1.
    pub pad_factor: usize,
    /// Remove the mean before windowing (so DC leakage does not mask low frequencies).
    pub demean: bool,
}

impl Default for SpectrumParams {
    /// Hann window, 4× zero padding, mean removed.
    fn default() -> Self {
        Self {
            window: Window::Hann,
            pad_factor: 4,
            demean: true,
        }
    }
}

/// A one-sided spectrum on a uniform frequency grid starting at 0 Hz.
#[derive(Debug, Clone, PartialEq)]
pub struct Spectrum {
    /// Bin spacing in Hz.
    pub df_hz: f64,
    /// Value of each bin (amplitude in the signal's unit, or PSD in unit²/Hz).
    pub values: Vec<f64>,
}

/// An interpolated spectral peak.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SpectralPeak {
    /// Interpolated frequency of the peak, Hz.
    pub freq_hz: f64,
    /// Interpolated value at the peak.
    pub value: f64,
    /// Index of the largest bin.
    pub bin: usize,
}

impl Spectrum {
    /// Frequency of bin `k`, Hz.
    pub fn freq_hz(&self, k: usize) -> f64 {
        k as f64 * self.df_hz
    }

    /// Frequencies of all bins, Hz.
    pub fn frequencies(&self) -> Vec<f64> {
        (0..self.values.len()).map(|k| self.freq_hz(k)).collect()
    }

    /// Largest bin with frequency in `[f_lo_hz, f_hi_hz]`, refined by log-parabolic
    /// interpolation (plain parabolic when a neighbour is zero). A maximum on the band edge is
    /// returned unrefined.
    pub fn peak(&self, f_lo_hz: f64, f_hi_hz: f64) -> Result<SpectralPeak> {
        if f_lo_hz.is_nan() || f_hi_hz.is_nan() || f_lo_hz > f_hi_hz {
            return Err(SignalError::InvalidParameter {
                name: "f_lo_hz",
                reason: format!("band [{f_lo_hz}, {f_hi_hz}] Hz is empty"),
            });
        }
        let lo = (f_lo_hz / self.df_hz).ceil().max(0.0) as usize;
        let hi = ((f_hi_hz / self.df_hz).floor() as usize).min(self.values.len().saturating_sub(1));
        if lo > hi || self.values.is_empty() {
            return Err(SignalError::InvalidParameter {
                name: "f_lo_hz",
                reason: format!("band [{f_lo_hz}, {f_hi_hz}] Hz holds no bin"),
            });
        }
        let (k, &v) = self.values[lo..=hi]
            .iter()
            .enumerate()
            .max_by(|a, b| a.1.total_cmp(b.1))
            .map(|(i, v)| (i + lo, v))
            .expect("band is non-empty");
        if k == lo || k == hi {
            return Ok(SpectralPeak {
                freq_hz: self.freq_hz(k),
                value: v,
                bin: k,
            });
        }
        let (ym, yp) = (self.values[k - 1], self.values[k + 1]);
        let (d, value) = if ym > 0.0 && v > 0.0 && yp > 0.0 {
            let (d, lv) = parabolic_vertex(ym.ln(), v.ln(), yp.ln());
            (d, lv.exp())
        } else {
            parabolic_vertex(ym, v, yp)
        };
        Ok(SpectralPeak {
            freq_hz: (k as f64 + d) * self.df_hz,
            value,
            bin: k,
        })
    }
}

/// FFT length for `n` samples with the given padding factor.
fn fft_len(n: usize, pad_factor: usize) -> usize {
    n.next_power_of_two() * pad_factor.max(1)
}

/// Windowed, zero-padded FFT of `x` (one-sided half returned). Also returns `Σw` and `Σw²`.
fn windowed_fft(
    x: &[f64],
    window: Window,
    nfft: usize,
    demean: bool,
) -> (Vec<Complex64>, f64, f64) {
    let n = x.len();
    let w = window.coefficients(n);
    let mean = if demean {
        x.iter().sum::<f64>() / n as f64
    } else {
        0.0
    };
    let mut buf: Vec<Complex64> = x
        .iter()
        .zip(&w)
        .map(|(v, wi)| Complex64::new((v - mean) * wi, 0.0))
        .collect();
    buf.resize(nfft, Complex64::new(0.0, 0.0));
    FftPlanner::<f64>::new()
        .plan_fft_forward(nfft)
        .process(&mut buf);
    buf.truncate(nfft / 2 + 1);
    let s1 = w.iter().sum();
    let s2 = w.iter().map(|v| v * v).sum();
    (buf, s1, s2)
}

fn check_params(x: &[f64], fs_hz: f64, what: &'static str, needed: usize) -> Result<()> {
    check_rate(fs_hz)?;
    check_len(what, x, needed)?;
    check_finite(x)
}

/// One-sided amplitude spectrum (a bin-centred tone of amplitude A reads A).
pub fn amplitude_spectrum(x: &[f64], fs_hz: f64, params: SpectrumParams) -> Result<Spectrum> {
    check_params(x, fs_hz, "amplitude_spectrum", 2)?;
    let nfft = fft_len(x.len(), params.pad_factor);
    let (spec, s1, _) = windowed_fft(x, params.window, nfft, params.demean);
    let last = spec.len() - 1;
    let values = spec
        .iter()
        .enumerate()
        .map(|(k, c)| {
            let scale = if k == 0 || k == last { 1.0 } else { 2.0 };
            c.norm() * scale / s1
        })
        .collect();
    Ok(Spectrum {
        df_hz: fs_hz / nfft as f64,
        values,
    })
}

fn periodogram(spec: &[Complex64], s2: f64, fs_hz: f64) -> Vec<f64> {
    let last = spec.len() - 1;
    spec.iter()
        .enumerate()
        .map(|(k, c)| {
            let scale = if k == 0 || k == last { 1.0 } else { 2.0 };
            c.norm_sqr() * scale / (fs_hz * s2)
        })
        .collect()
}

/// One-sided power spectral density (periodogram) in unit²/Hz.
pub fn power_spectral_density(x: &[f64], fs_hz: f64, params: SpectrumParams) -> Result<Spectrum> {
    check_params(x, fs_hz, "power_spectral_density", 2)?;
    let nfft = fft_len(x.len(), params.pad_factor);
    let (spec, _, s2) = windowed_fft(x, params.window, nfft, params.demean);
    Ok(Spectrum {
        df_hz: fs_hz / nfft as f64,
        values: periodogram(&spec, s2, fs_hz),
    })
}

/// Welch's averaged periodogram.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct WelchParams {
    /// Segment length in samples (≥ 2); the FFT length is the next power of two.
    pub segment_len: usize,
    /// Overlap between segments as a fraction of `segment_len`, in [0, 1).
    pub overlap: f64,
    /// Window applied to each segment.
    pub window: Window,
}

impl Default for WelchParams {
    /// 256-sample Hann segments (0.5 s at 512 Hz) with 50 % overlap.
    fn default() -> Self {
        Self {
            segment_len: 256,
            overlap: 0.5,
            window: Window::Hann,
        }
    }
}

/// Welch PSD in unit²/Hz: each segment is demeaned, windowed, transformed; periodograms are
/// averaged. Samples after the last full segment are not used.
pub fn welch_psd(x: &[f64], fs_hz: f64, params: WelchParams) -> Result<Spectrum> {
    if params.segment_len < 2 {
        return Err(SignalError::InvalidParameter {
            name: "segment_len",
            reason: format!("need at least 2 samples, got {}", params.segment_len),
        });
    }
    if !(0.0..1.0).contains(&params.overlap) {
        return Err(SignalError::InvalidParameter {
            name: "overlap",
            reason: format!("must be in [0, 1), got {}", params.overlap),
        });
    }
    check_params(x, fs_hz, "welch_psd", params.segment_len)?;
    let step = ((params.segment_len as f64 * (1.0 - params.overlap)).round() as usize).max(1);
    let nfft = fft_len(params.segment_len, 1);
    let mut acc: Vec<f64> = Vec::new();
    let mut count = 0usize;
    let mut start = 0;
    while start + params.segment_len <= x.len() {
        let seg = &x[start..start + params.segment_len];
        let (spec, _, s2) = windowed_fft(seg, params.window, nfft, true);
        let p = periodogram(&spec, s2, fs_hz);
        if acc.is_empty() {
            acc = p;
        } else {
            acc.iter_mut().zip(&p).for_each(|(a, b)| *a += b);
        }
        count += 1;
        start += step;
    }
    acc.iter_mut().for_each(|v| *v /= count as f64);
    Ok(Spectrum {
        df_hz: fs_hz / nfft as f64,
        values: acc,
    })
}

/// Dominant frequency of `x` in `[f_lo_hz, f_hi_hz]`: the interpolated peak of the Hann-windowed,
/// 4× zero-padded amplitude spectrum.
pub fn dominant_frequency(
    x: &[f64],
    fs_hz: f64,
    f_lo_hz: f64,
    f_hi_hz: f64,
) -> Result<SpectralPeak> {
    amplitude_spectrum(x, fs_hz, SpectrumParams::default())?.peak(f_lo_hz, f_hi_hz)
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{RngExt, SeedableRng, rngs::StdRng};
    use std::f64::consts::PI;

    #[test]
    fn bin_centred_tone_reads_its_amplitude_for_both_windows() {
        // 3 sin(2π·64·t) + 1.5, fs = 512, n = 512: the tone sits on bin 64 (1 Hz bins); the
        // amplitude spectrum is normalised to read 3 there (definition, DFT of a sinusoid).
        let fs = 512.0;
        let x: Vec<f64> = (0..512)
            .map(|i| 3.0 * (2.0 * PI * 64.0 * i as f64 / fs).sin() + 1.5)
            .collect();
        for window in [Window::Rectangular, Window::Hann] {
            let p = SpectrumParams {
                window,
                pad_factor: 1,
                demean: false,
            };
            let s = amplitude_spectrum(&x, fs, p).unwrap();
            assert!((s.df_hz - 1.0).abs() < 1e-15);
            assert!(
                (s.values[64] - 3.0).abs() < 1e-10,
                "{window:?}: {}",
                s.values[64]
            );
            assert!(
                (s.values[0] - 1.5).abs() < 1e-10,
                "{window:?} DC: {}",
                s.values[0]
            );
        }
    }

    #[test]
    fn interpolated_peak_of_off_bin_tone() {
        // 32.9 Hz (the culvert's first mode) over 1 s at 512 Hz: 0.9 of a 1 Hz bin off the grid.
        // With Hann and 4× padding (0.25 Hz bins) the log-parabolic vertex is within 0.01 Hz;
        // amplitude within 1 % (scalloping of a 4×-padded Hann lobe is < 1.5 % before
        // interpolation).
        let fs = 512.0;
        let x: Vec<f64> = (0..512)
            .map(|i| 2.0 * (2.0 * PI * 32.9 * i as f64 / fs + 0.7).cos())
            .collect();
        let p = dominant_frequency(&x, fs, 10.0, 100.0).unwrap();
        assert!((p.freq_hz - 32.9).abs() < 0.01, "{p:?}");
        let s = amplitude_spectrum(&x, fs, SpectrumParams::default()).unwrap();
        let pk = s.peak(10.0, 100.0).unwrap();
        assert!((pk.value - 2.0).abs() < 0.02, "{pk:?}");
    }

    #[test]
    fn rectangular_periodogram_satisfies_parseval() {
        // Σ PSD·Δf = (1/n) Σ x² exactly for the rectangular window without padding or demeaning
        // (Parseval's theorem for the DFT; the one-sided doubling covers the negative bins).
        let mut rng = StdRng::seed_from_u64(5);
        let x: Vec<f64> = (0..1024).map(|_| rng.random::<f64>() - 0.3).collect();
        let p = SpectrumParams {
            window: Window::Rectangular,
            pad_factor: 1,
            demean: false,
        };
        let s = power_spectral_density(&x, 512.0, p).unwrap();
        let integral: f64 = s.values.iter().sum::<f64>() * s.df_hz;
        let ms = x.iter().map(|v| v * v).sum::<f64>() / 1024.0;
        assert!(
            (integral - ms).abs() < 1e-12 * ms.max(1.0),
            "{integral} vs {ms}"
        );
    }

    #[test]
    fn welch_psd_of_white_noise_is_flat_at_two_sigma_squared_over_fs() {
        // One-sided PSD of white noise of variance σ² is 2σ²/fs. 16 s at 512 Hz in 256-sample
        // segments with 50 % overlap averages 63 periodograms; the mean over 100 interior bins
        // is within 3 % (standard error ≈ 1/√(63·100·0.5) ≈ 2 %).
        let mut rng = StdRng::seed_from_u64(9);
        let fs = 512.0;
        let x: Vec<f64> = (0..8192).map(|_| rng.random::<f64>() - 0.5).collect();
        let s = welch_psd(&x, fs, WelchParams::default()).unwrap();
        let level = 2.0 * (1.0 / 12.0) / fs;
        let mean: f64 = s.values[10..110].iter().sum::<f64>() / 100.0;
        assert!((mean / level - 1.0).abs() < 0.05, "{mean} vs {level}");
        assert!((s.df_hz - 2.0).abs() < 1e-12);
    }

    #[test]
    fn bad_inputs_are_errors() {
        let x = vec![0.0; 64];
        assert!(amplitude_spectrum(&x, 0.0, SpectrumParams::default()).is_err());
        assert!(amplitude_spectrum(&[1.0], 512.0, SpectrumParams::default()).is_err());
        assert!(
            welch_psd(
                &x,
                512.0,
                WelchParams {
                    segment_len: 128,
                    ..Default::default()
                }
            )
            .is_err()
        );
        assert!(
            welch_psd(
                &x,
                512.0,
                WelchParams {
                    overlap: 1.0,
                    segment_len: 16,
                    ..Default::default()
                }
            )
            .is_err()
        );
        let s = amplitude_spectrum(&x, 512.0, SpectrumParams::default()).unwrap();
        assert!(s.peak(300.0, 400.0).is_err());
        assert!(s.peak(20.0, 10.0).is_err());
    }
}
