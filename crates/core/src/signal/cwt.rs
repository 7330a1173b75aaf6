//! Continuous wavelet transform (Morlet and Modified Littlewood–Paley) with ridge extraction.
//!
//! seed-004 follows the bridge's fundamental frequency through a vehicle crossing with a CWT of
//! mid-span acceleration using the Modified Littlewood–Paley (MLP) wavelet (Basu & Gupta 1998),
//! normalised by the instantaneous energy, and reads the ridge (frequency against time). This
//! module computes the transform in the frequency domain: one forward FFT of the zero-padded
//! signal, then for every scale `a` one inverse FFT of `X(ω)·ψ̂(aω)`.
//!
//! Both wavelets are used in their analytic form (no negative frequencies), so `|W(a, t)|` is the
//! envelope of the band the scale selects:
//!
//! - Morlet, `ψ̂(ω) ∝ exp(−(ω − ω₀)²/2)` (ω > 0), pseudo-frequency `f(a) = ω₀/(2πa)` (the
//!   scale's peak response; ω₀ = 6 by default).
//! - MLP, `ψ̂(ω) = 1/√(2(σ−1)π)` for `π ≤ ω ≤ σπ` (an ideal band-pass), pseudo-frequency
//!   `f(a) = (σ+1)/(4a)` (the band centre, seed-004 §3.2); σ = 1.25 by default (seed-004's
//!   reference finds σ ≈ 1.2–1.3 best for tracking an instantaneous frequency).
//!
//! Normalisation across scales ([`CwtNormalisation`]): `Amplitude` (default) scales each
//! wavelet's spectrum to a peak of 2 so that a tone of amplitude A gives `|W| = A` at the scales
//! whose band it excites fully — the ridge of a tone is then unbiased; `Energy` is the paper's
//! `a^{−1/2}` (L2) convention, which tilts the map towards large scales.
//!
//! Instantaneous-energy normalisation (seed-004 §3.2): every time column of `|W|²` divided by its
//! sum over scales (unweighted), so each column sums to 1.
//!
//! Ridge: per time, the maximum of the map (optionally along a path with a continuity penalty
//! per scale step, found by dynamic programming), refined as the power-weighted centroid in
//! *scale* over the contiguous region above half that maximum, converted by `f(a)`. For both
//! wavelets the scale response of a tone is symmetric in `a` about the matching scale
//! (Gaussian for Morlet, a flat band for MLP), so the centroid recovers the tone frequency
//! where a plain argmax cannot (the MLP response is flat across the band).

use nalgebra::DMatrix;
use rustfft::{FftPlanner, num_complex::Complex64};

use super::{Result, SignalError, check_finite, check_len, check_rate};

/// Mother wavelet (analytic).
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Wavelet {
    /// Morlet wavelet with centre angular frequency `omega0` (rad per unit scale), > 0.
    Morlet {
        /// Centre frequency ω₀; 6 is the usual choice.
        omega0: f64,
    },
    /// Modified Littlewood–Paley wavelet: ideal band-pass `[π, σπ]/a` rad/s, `sigma > 1`.
    LittlewoodPaley {
        /// Band ratio σ.
        sigma: f64,
    },
}

impl Wavelet {
    /// Morlet with ω₀ = 6.
    pub fn morlet() -> Self {
        Wavelet::Morlet { omega0: 6.0 }
    }

    /// MLP with σ = 1.25.
    pub fn littlewood_paley() -> Self {
        Wavelet::LittlewoodPaley { sigma: 1.25 }
    }

    fn validate(&self) -> Result<()> {
        let ok = match *self {
            Wavelet::Morlet { omega0 } => omega0.is_finite() && omega0 > 0.0,
            Wavelet::LittlewoodPaley { sigma } => sigma.is_finite() && sigma > 1.0,
        };
        if ok {
            Ok(())
        } else {
            Err(SignalError::InvalidParameter {
                name: "wavelet",
                reason: format!("{self:?}: need omega0 > 0 or sigma > 1"),
            })
        }
    }

    /// Pseudo-frequency (Hz) of scale `a` (s).
    pub fn pseudo_frequency(&self, scale_s: f64) -> f64 {
        match *self {
            Wavelet::Morlet { omega0 } => omega0 / (2.0 * std::f64::consts::PI * scale_s),
            Wavelet::LittlewoodPaley { sigma } => (sigma + 1.0) / (4.0 * scale_s),
        }
    }

    /// Scale (s) whose pseudo-frequency is `f_hz`.
    pub fn scale_for(&self, f_hz: f64) -> f64 {
        match *self {
            Wavelet::Morlet { omega0 } => omega0 / (2.0 * std::f64::consts::PI * f_hz),
            Wavelet::LittlewoodPaley { sigma } => (sigma + 1.0) / (4.0 * f_hz),
        }
    }

    /// Wavelet spectrum `ψ̂(u)` at `u = aω` (rad), 0 for `u ≤ 0`, and its peak value.
    fn spectrum(&self, u: f64) -> f64 {
        if u <= 0.0 {
            return 0.0;
        }
        match *self {
            Wavelet::Morlet { omega0 } => {
                std::f64::consts::PI.powf(-0.25) * (-0.5 * (u - omega0) * (u - omega0)).exp()
            }
            Wavelet::LittlewoodPaley { sigma } => {
                let pi = std::f64::consts::PI;
                if (pi..=sigma * pi).contains(&u) {
                    1.0 / (2.0 * (sigma - 1.0) * pi).sqrt()
                } else {
                    0.0
                }
            }
        }
    }

    /// Range of `u = aω` outside which `ψ̂(u)` is zero; the Morlet Gaussian is truncated at
    /// `|u − ω₀| > 9` (relative weight below 3e-18).
    fn support(&self) -> (f64, f64) {
        match *self {
            Wavelet::Morlet { omega0 } => ((omega0 - 9.0).max(0.0), omega0 + 9.0),
            Wavelet::LittlewoodPaley { sigma } => {
                (std::f64::consts::PI, sigma * std::f64::consts::PI)
            }
        }
    }

    fn spectrum_peak(&self) -> f64 {
        match *self {
            Wavelet::Morlet { .. } => std::f64::consts::PI.powf(-0.25),
            Wavelet::LittlewoodPaley { sigma } => {
                1.0 / (2.0 * (sigma - 1.0) * std::f64::consts::PI).sqrt()
            }
        }
    }
}

/// How the transform is scaled across scales.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum CwtNormalisation {
    /// `X(ω)·2ψ̂(aω)/max ψ̂`: a tone of amplitude A reads `|W| = A` at its matching scale.
    #[default]
    Amplitude,
    /// `X(ω)·√a·ψ̂(aω)` (the `a^{−1/2}` L2 convention of seed-004's reference).
    Energy,
}

/// CWT settings.
#[derive(Debug, Clone, PartialEq)]
pub struct CwtParams {
    /// Mother wavelet.
    pub wavelet: Wavelet,
    /// Pseudo-frequencies to evaluate (Hz), in any order; each gives one scale.
    pub freqs_hz: Vec<f64>,
    /// Zeros added before and after the signal, in samples (against edge effects).
    pub pad_samples: usize,
    /// Scaling across scales.
    pub normalisation: CwtNormalisation,
}

impl CwtParams {
    /// `count` pseudo-frequencies spaced evenly in log between `f_lo_hz` and `f_hi_hz`.
    pub fn log_spaced(wavelet: Wavelet, f_lo_hz: f64, f_hi_hz: f64, count: usize) -> Self {
        let freqs_hz = (0..count)
            .map(|k| {
                if count == 1 {
                    f_lo_hz
                } else {
                    f_lo_hz * (f_hi_hz / f_lo_hz).powf(k as f64 / (count - 1) as f64)
                }
            })
            .collect();
        Self {
            wavelet,
            freqs_hz,
            pad_samples: 0,
            normalisation: CwtNormalisation::Amplitude,
        }
    }

    /// The same with `pad_samples` zeros on each side.
    pub fn with_padding(mut self, pad_samples: usize) -> Self {
        self.pad_samples = pad_samples;
        self
    }
}

/// A scalogram: `power[(scale, time)] = |W(a, t)|²`.
#[derive(Debug, Clone, PartialEq)]
pub struct Scalogram {
    /// The wavelet used.
    pub wavelet: Wavelet,
    /// Pseudo-frequency of each row, Hz.
    pub freqs_hz: Vec<f64>,
    /// Scale of each row, s.
    pub scales_s: Vec<f64>,
    /// `|W|²`, one row per scale, one column per input sample.
    pub power: DMatrix<f64>,
    /// Sample rate, Hz.
    pub fs_hz: f64,
}

/// Continuous wavelet transform of `x` sampled at `fs_hz` (see module docs).
pub fn cwt(x: &[f64], fs_hz: f64, params: &CwtParams) -> Result<Scalogram> {
    check_rate(fs_hz)?;
    check_len("cwt", x, 2)?;
    check_finite(x)?;
    params.wavelet.validate()?;
    if params.freqs_hz.is_empty()
        || params
            .freqs_hz
            .iter()
            .any(|f| !(f.is_finite() && *f > 0.0 && *f <= 0.5 * fs_hz))
    {
        return Err(SignalError::InvalidParameter {
            name: "freqs_hz",
            reason: "need at least one frequency, each in (0, fs/2]".into(),
        });
    }
    let n = x.len();
    let pad = params.pad_samples;
    let nfft = (n + 2 * pad).next_power_of_two();
    let mut planner = FftPlanner::<f64>::new();
    let fwd = planner.plan_fft_forward(nfft);
    let inv = planner.plan_fft_inverse(nfft);
    let mut spec = vec![Complex64::new(0.0, 0.0); nfft];
    for (slot, &v) in spec[pad..pad + n].iter_mut().zip(x) {
        *slot = Complex64::new(v, 0.0);
    }
    fwd.process(&mut spec);
    let mut scratch = vec![Complex64::new(0.0, 0.0); inv.get_inplace_scratch_len()];
    let mut buf = vec![Complex64::new(0.0, 0.0); nfft];
    let dw = 2.0 * std::f64::consts::PI * fs_hz / nfft as f64;
    let wavelet = params.wavelet;
    let scales_s: Vec<f64> = params
        .freqs_hz
        .iter()
        .map(|&f| wavelet.scale_for(f))
        .collect();
    let mut power = DMatrix::zeros(scales_s.len(), n);
    let inv_n = 1.0 / nfft as f64;
    for (row, &a) in scales_s.iter().enumerate() {
        let gain = match params.normalisation {
            CwtNormalisation::Amplitude => 2.0 / wavelet.spectrum_peak(),
            CwtNormalisation::Energy => a.sqrt(),
        };
        buf.iter_mut().for_each(|c| *c = Complex64::new(0.0, 0.0));
        // Only the bins inside the wavelet's (truncated) support are non-zero.
        let (u_lo, u_hi) = wavelet.support();
        let k_lo = ((u_lo / (a * dw)).floor().max(1.0)) as usize;
        let k_hi = ((u_hi / (a * dw)).ceil() as usize).min(nfft / 2);
        for k in k_lo..=k_hi {
            let g = wavelet.spectrum(a * dw * k as f64);
            if g != 0.0 {
                buf[k] = spec[k] * (g * gain);
            }
        }
        inv.process_with_scratch(&mut buf, &mut scratch);
        for t in 0..n {
            power[(row, t)] = buf[pad + t].norm_sqr() * inv_n * inv_n;
        }
    }
    Ok(Scalogram {
        wavelet,
        freqs_hz: params.freqs_hz.clone(),
        scales_s,
        power,
        fs_hz,
    })
}

impl Scalogram {
    /// Number of time samples.
    pub fn n_times(&self) -> usize {
        self.power.ncols()
    }

    /// The map normalised by instantaneous energy: each time column divided by its sum over
    /// scales (columns with no energy stay zero).
    pub fn normalised(&self) -> Scalogram {
        let mut out = self.clone();
        for mut col in out.power.column_iter_mut() {
            let s: f64 = col.iter().sum();
            if s > 0.0 {
                col /= s;
            }
        }
        out
    }

    /// Ridge frequency (Hz) at every time sample. `penalty` ≥ 0 is the cost, in units of
    /// natural log of power, of moving one row between successive samples (0: independent
    /// maximum per sample). Rows are taken in the order of `freqs_hz`, so give the frequencies
    /// sorted for the penalty to mean continuity. Columns with no energy give NaN.
    pub fn ridge(&self, penalty: f64) -> Vec<f64> {
        let (rows, cols) = self.power.shape();
        let floor = 1e-300;
        let mut path = vec![0usize; cols];
        if penalty > 0.0 && rows > 1 {
            // Viterbi with a cost linear in |Δrow|: the max-plus "distance transform" in two
            // sweeps makes each step O(rows).
            let mut score: Vec<f64> = (0..rows)
                .map(|r| (self.power[(r, 0)] + floor).ln())
                .collect();
            let mut back = vec![vec![0usize; rows]; cols];
            for (t, slot) in back.iter_mut().enumerate().skip(1) {
                let mut best = score.clone();
                let mut from: Vec<usize> = (0..rows).collect();
                for r in 1..rows {
                    if best[r - 1] - penalty > best[r] {
                        best[r] = best[r - 1] - penalty;
                        from[r] = from[r - 1];
                    }
                }
                for r in (0..rows - 1).rev() {
                    if best[r + 1] - penalty > best[r] {
                        best[r] = best[r + 1] - penalty;
                        from[r] = from[r + 1];
                    }
                }
                for (r, (sc, b)) in score.iter_mut().zip(&best).enumerate() {
                    *sc = b + (self.power[(r, t)] + floor).ln();
                }
                *slot = from;
            }
            let mut r = (0..rows)
                .max_by(|&a, &b| score[a].total_cmp(&score[b]))
                .unwrap_or(0);
            for t in (0..cols).rev() {
                path[t] = r;
                r = back[t][r];
            }
        } else {
            for (t, col) in self.power.column_iter().enumerate() {
                path[t] = col.iamax();
            }
        }
        (0..cols).map(|t| self.refine(t, path[t])).collect()
    }

    /// Centroid in scale over the contiguous half-maximum region around `row` at time `t`.
    fn refine(&self, t: usize, row: usize) -> f64 {
        let rows = self.power.nrows();
        let p = |r: usize| self.power[(r, t)];
        let peak = p(row);
        if peak.is_nan() || peak <= 0.0 {
            return f64::NAN;
        }
        let half = 0.5 * peak;
        let (mut lo, mut hi) = (row, row);
        while lo > 0 && p(lo - 1) >= half {
            lo -= 1;
        }
        while hi + 1 < rows && p(hi + 1) >= half {
            hi += 1;
        }
        // Treat |W|² as piecewise linear in scale between rows, clip it to where it is above
        // half the maximum (the crossings interpolated between the edge rows and their outer
        // neighbours), and take the centroid ∫a·P da / ∫P da exactly on each linear piece.
        let a = &self.scales_s;
        let mut pts: Vec<(f64, f64)> = Vec::with_capacity(hi - lo + 3);
        if lo > 0 {
            let (a0, p0, a1, p1) = (a[lo - 1], p(lo - 1), a[lo], p(lo));
            let u = if p1 > p0 {
                (half - p0) / (p1 - p0)
            } else {
                1.0
            };
            pts.push((a0 + u * (a1 - a0), half));
        }
        pts.extend((lo..=hi).map(|r| (a[r], p(r))));
        if hi + 1 < rows {
            let (a0, p0, a1, p1) = (a[hi], p(hi), a[hi + 1], p(hi + 1));
            let u = if p0 > p1 {
                (p0 - half) / (p0 - p1)
            } else {
                0.0
            };
            pts.push((a0 + u * (a1 - a0), half));
        }
        let (mut num, mut den) = (0.0, 0.0);
        for w in pts.windows(2) {
            let ((a0, p0), (a1, p1)) = (w[0], w[1]);
            let d = a1 - a0;
            den += 0.5 * (p0 + p1) * d;
            num += d / 6.0 * (a0 * (2.0 * p0 + p1) + a1 * (p0 + 2.0 * p1));
        }
        if den == 0.0 {
            return self.wavelet.pseudo_frequency(a[row]);
        }
        self.wavelet.pseudo_frequency(num / den)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::f64::consts::PI;

    #[test]
    fn pseudo_frequency_round_trips() {
        // MLP: f(a) = (σ+1)/(4a) (seed-004 §3.2); Morlet: f = ω₀/(2πa).
        let mlp = Wavelet::LittlewoodPaley { sigma: 1.25 };
        assert!((mlp.pseudo_frequency(0.5625) - 1.0).abs() < 1e-15);
        for w in [mlp, Wavelet::morlet()] {
            for f in [0.5, 2.69, 33.0] {
                assert!((w.pseudo_frequency(w.scale_for(f)) - f).abs() < 1e-12);
            }
        }
    }

    #[test]
    fn pure_tone_peaks_at_its_frequency_for_both_wavelets() {
        // 12 Hz tone of amplitude 1.5, 4 s at 512 Hz, 1 s padding; 96 scales over 6–24 Hz
        // (1.5 % steps). The centroid in scale is exact for a symmetric scale response, so away
        // from the ends the ridge is within 0.1 % of 12 Hz for Morlet (measured 2e-5) and within
        // 1 % for MLP (measured 0.44 %: the flat band's sharp edges are resolved only by the
        // linear interpolation between rows). The amplitude normalisation gives
        // |W|² = A² = 2.25 within 2 % at the matching scale for Morlet.
        let fs = 512.0;
        let x: Vec<f64> = (0..2048)
            .map(|i| 1.5 * (2.0 * PI * 12.0 * i as f64 / fs).sin())
            .collect();
        for wavelet in [Wavelet::morlet(), Wavelet::littlewood_paley()] {
            let p = CwtParams::log_spaced(wavelet, 6.0, 24.0, 96).with_padding(512);
            let s = cwt(&x, fs, &p).unwrap();
            let ridge = s.ridge(0.0);
            let tol = match wavelet {
                Wavelet::Morlet { .. } => 1e-3,
                Wavelet::LittlewoodPaley { .. } => 1e-2,
            };
            for (t, f) in ridge.iter().enumerate().take(1792).skip(256) {
                assert!((f / 12.0 - 1.0).abs() < tol, "{wavelet:?} t {t}: {f}");
            }
            if let Wavelet::Morlet { .. } = wavelet {
                let row = s
                    .freqs_hz
                    .iter()
                    .enumerate()
                    .min_by(|a, b| (a.1 - 12.0).abs().total_cmp(&(b.1 - 12.0).abs()))
                    .unwrap()
                    .0;
                let v = s.power[(row, 1024)];
                assert!((v / 2.25 - 1.0).abs() < 0.02, "power {v}");
            }
        }
    }

    #[test]
    fn normalised_columns_sum_to_one() {
        let fs = 512.0;
        let x: Vec<f64> = (0..1024)
            .map(|i| {
                (2.0 * PI * 20.0 * i as f64 / fs).sin()
                    + 0.3 * (2.0 * PI * 50.0 * i as f64 / fs).sin()
            })
            .collect();
        let s = cwt(
            &x,
            fs,
            &CwtParams::log_spaced(Wavelet::morlet(), 5.0, 100.0, 40),
        )
        .unwrap();
        let n = s.normalised();
        for col in n.power.column_iter() {
            assert!((col.iter().sum::<f64>() - 1.0).abs() < 1e-12);
        }
    }

    #[test]
    fn chirp_ridge_follows_instantaneous_frequency() {
        // Linear chirp f(t) = 10 + 5t Hz over 4 s at 512 Hz (10 → 30 Hz), 1 s padding, 64
        // scales over 6–45 Hz. A symmetric (zero-phase) wavelet averages a linear frequency
        // change out to first order, so away from the first and last 0.5 s the Morlet ridge is
        // within 0.5 % of f(t) (measured 2e-4). The MLP's ideal band edges ring (Fresnel
        // ripples of ±17 % in amplitude as the chirp sweeps through a band), which moves its
        // half-maximum region: within 6 % (measured 4.9 %, typically < 1 %). With a continuity
        // penalty of 2 per row the ridge meets the same tolerances.
        let fs = 512.0;
        let n = 2048;
        let x: Vec<f64> = (0..n)
            .map(|i| {
                let t = i as f64 / fs;
                (2.0 * PI * (10.0 * t + 2.5 * t * t)).sin()
            })
            .collect();
        for wavelet in [Wavelet::morlet(), Wavelet::littlewood_paley()] {
            let p = CwtParams::log_spaced(wavelet, 6.0, 45.0, 64).with_padding(512);
            let s = cwt(&x, fs, &p).unwrap().normalised();
            for penalty in [0.0, 2.0] {
                let ridge = s.ridge(penalty);
                let tol = match wavelet {
                    Wavelet::Morlet { .. } => 5e-3,
                    Wavelet::LittlewoodPaley { .. } => 0.06,
                };
                for (i, f) in ridge.iter().enumerate().take(n - 256).skip(256) {
                    let t = i as f64 / fs;
                    let expect = 10.0 + 5.0 * t;
                    assert!(
                        (f / expect - 1.0).abs() < tol,
                        "{wavelet:?} penalty {penalty} t {t}: {f} vs {expect}"
                    );
                }
            }
        }
    }

    #[test]
    fn bad_parameters_are_errors() {
        let x = vec![0.0; 64];
        let mut p = CwtParams::log_spaced(Wavelet::morlet(), 1.0, 10.0, 8);
        assert!(cwt(&x, 0.0, &p).is_err());
        p.freqs_hz.push(400.0);
        assert!(cwt(&x, 512.0, &p).is_err());
        let p = CwtParams::log_spaced(Wavelet::LittlewoodPaley { sigma: 1.0 }, 1.0, 10.0, 8);
        assert!(cwt(&x, 512.0, &p).is_err());
        // All-zero signal: empty columns give NaN ridge, not a panic.
        let p = CwtParams::log_spaced(Wavelet::morlet(), 1.0, 10.0, 8);
        let s = cwt(&x, 512.0, &p).unwrap();
        assert!(s.normalised().ridge(0.0).iter().all(|f| f.is_nan()));
    }
}
