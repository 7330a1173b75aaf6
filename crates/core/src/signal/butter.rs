//! Butterworth filters: the zero-phase band-pass and the causal low-pass of a logger.
//!
//! seed-004 §3.3 band-passes the beam's free vibration around its 2.69 Hz mode (4 Hz total
//! bandwidth) before the Hilbert analysis; the filter type is not stated, so we use the usual
//! choice: a digital Butterworth band-pass run forwards and backwards (`filtfilt`), which squares
//! the magnitude response and cancels the phase.
//!
//! A bridge WIM logger exports its channels through an anti-alias Butterworth low-pass (SiWIM:
//! 35 Hz). The simulator applies it (`vbi::logger`) and the engine undoes it (`super::equalise`):
//! both read the one design here, [`ButterworthLowpass`], with its complex response and its
//! group delay at DC.
//!
//! **Band-pass design**: the order-`N` analogue low-pass prototype poles
//! `p_k = exp(iπ(2k+N−1)/(2N))` are
//! mapped to a band-pass by `s → (s² + ω₀²)/(s·B)` with the band edges pre-warped,
//! `ω = 2fs·tan(πf/fs)`, `ω₀² = ω_lo·ω_hi`, `B = ω_hi − ω_lo`, then to the z-plane by the bilinear
//! transform `z = (2fs + s)/(2fs − s)`. The `2N` poles form `N` second-order sections, each with
//! one zero at `z = 1` and one at `z = −1`; the gain is set to 1 at the centre `ω₀`. The
//! magnitude is `|H|² = 1/(1 + Ω^{2N})`, `Ω = (ω_a² − ω₀²)/(ω_a·B)`, `ω_a = 2fs·tan(πf/fs)`
//! (exact for the bilinear design), so each edge is −3 dB once and −6 dB after `filtfilt`.
//!
//! `filtfilt` follows `scipy.signal.sosfiltfilt`: odd reflection of `3·(2N+1)` samples at each
//! end and each section started in its steady state for the first (last) padded sample.
//!
//! **Low-pass design**: order N with −3 dB at f_c, discretised at f_s by the bilinear transform
//! prewarped at f_c: with K = tan(π·f_c/f_s) each conjugate pole pair k = 0..⌊N/2⌋−1 (damping
//! ζ_k = sin(π(2k+1)/(2N))) becomes the section
//!
//!   H_k(z) = K²(1 + z⁻¹)² / [(1 + 2ζ_kK + K²) + (2K² − 2)z⁻¹ + (1 − 2ζ_kK + K²)z⁻²],
//!
//! and an odd order adds K(1 + z⁻¹)/[(1 + K) + (K − 1)z⁻¹]. The cascade's gain is exactly
//! |H(e^{iω})|² = 1/(1 + (tan(ω/2)/K)^{2N}) (ω = 2πf/f_s): the analogue Butterworth response on
//! the warped frequency axis, 1/√2 at f_c, 1 at DC, 0 at Nyquist. Its group delay at DC is that
//! of the analogue prototype of cut-off Ω_c = 2f_s·K (the bilinear map has unit slope at DC),
//! Σ_k 2ζ_k/Ω_c over the pole pairs (+ 1/Ω_c for an odd order) = 1/(Ω_c·sin(π/(2N))), i.e.
//! 1/(2K·sin(π/(2N))) samples — 5.99 samples (11.7 ms) for order 4 at 35 Hz and 512 Hz.
//! Sections run in transposed direct form II in f64; [`LowpassState`] starts at the steady state
//! of the first sample (no start-up transient).

use rustfft::num_complex::Complex64;

use super::{Result, SignalError, check_finite, check_rate};

/// One second-order section `(b0 + b1 z⁻¹ + b2 z⁻²)/(1 + a1 z⁻¹ + a2 z⁻²)`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Biquad {
    /// Numerator coefficients `b0, b1, b2`.
    pub b: [f64; 3],
    /// Denominator coefficients `a1, a2` (`a0 = 1`).
    pub a: [f64; 2],
}

impl Biquad {
    /// Response at normalised angular frequency `w` (rad/sample).
    fn response(&self, w: f64) -> Complex64 {
        let z1 = Complex64::from_polar(1.0, -w);
        let z2 = z1 * z1;
        (self.b[0] + z1 * self.b[1] + z2 * self.b[2]) / (1.0 + z1 * self.a[0] + z2 * self.a[1])
    }

    /// DC gain `H(1)`.
    fn dc_gain(&self) -> f64 {
        (self.b[0] + self.b[1] + self.b[2]) / (1.0 + self.a[0] + self.a[1])
    }
}

/// A digital Butterworth band-pass as a cascade of second-order sections.
#[derive(Debug, Clone, PartialEq)]
pub struct ButterworthBandpass {
    sections: Vec<Biquad>,
    fs_hz: f64,
}

impl ButterworthBandpass {
    /// Order-`order` band-pass with −3 dB edges `f_lo_hz`, `f_hi_hz` (single pass) at `fs_hz`.
    /// Requires `1 ≤ order ≤ 12` and `0 < f_lo < f_hi < fs/2`.
    pub fn new(order: usize, f_lo_hz: f64, f_hi_hz: f64, fs_hz: f64) -> Result<Self> {
        check_rate(fs_hz)?;
        if !(1..=12).contains(&order) {
            return Err(SignalError::InvalidParameter {
                name: "order",
                reason: format!("Butterworth order must be in 1..=12, got {order}"),
            });
        }
        if !(f_lo_hz > 0.0 && f_lo_hz < f_hi_hz && f_hi_hz < 0.5 * fs_hz) {
            return Err(SignalError::InvalidParameter {
                name: "f_lo_hz",
                reason: format!(
                    "need 0 < f_lo < f_hi < fs/2, got [{f_lo_hz}, {f_hi_hz}] at {fs_hz} Hz"
                ),
            });
        }
        let warp = |f: f64| 2.0 * fs_hz * (std::f64::consts::PI * f / fs_hz).tan();
        let (wl, wh) = (warp(f_lo_hz), warp(f_hi_hz));
        let w0sq = wl * wh;
        let bw = wh - wl;
        let k2 = 2.0 * fs_hz;
        let mut complex_poles = Vec::new();
        let mut real_poles = Vec::new();
        for k in 1..=order {
            let theta = std::f64::consts::PI * (2 * k + order - 1) as f64 / (2 * order) as f64;
            let p = Complex64::from_polar(1.0, theta);
            // Roots of s² − p·B·s + ω₀² = 0.
            let pb = p * bw;
            let disc = (pb * pb - 4.0 * w0sq).sqrt();
            for s in [(pb + disc) * 0.5, (pb - disc) * 0.5] {
                let z = (k2 + s) / (k2 - s);
                if z.im > 1e-12 {
                    complex_poles.push(z);
                } else if z.im.abs() <= 1e-12 {
                    real_poles.push(z.re);
                }
                // Poles with im < 0 are the conjugates of ones kept above.
            }
        }
        real_poles.sort_by(f64::total_cmp);
        let mut sections: Vec<Biquad> = complex_poles
            .iter()
            .map(|z| Biquad {
                b: [1.0, 0.0, -1.0],
                a: [-2.0 * z.re, z.norm_sqr()],
            })
            .collect();
        for pair in real_poles.chunks(2) {
            let (r1, r2) = (pair[0], *pair.get(1).unwrap_or(&0.0));
            sections.push(Biquad {
                b: [1.0, 0.0, -1.0],
                a: [-(r1 + r2), r1 * r2],
            });
        }
        if sections.len() != order {
            return Err(SignalError::InvalidParameter {
                name: "order",
                reason: format!("pole pairing produced {} sections", sections.len()),
            });
        }
        let mut filter = Self { sections, fs_hz };
        // Unit gain at the digital image of ω₀, spread evenly over the sections.
        let wc = 2.0 * (w0sq.sqrt() / k2).atan();
        let g = filter.response(wc).norm();
        let per = g.powf(-1.0 / order as f64);
        for s in &mut filter.sections {
            s.b.iter_mut().for_each(|b| *b *= per);
        }
        Ok(filter)
    }

    /// The second-order sections.
    pub fn sections(&self) -> &[Biquad] {
        &self.sections
    }

    fn response(&self, w: f64) -> Complex64 {
        self.sections.iter().map(|s| s.response(w)).product()
    }

    /// Single-pass magnitude response `|H|` at `f_hz`.
    pub fn gain_at(&self, f_hz: f64) -> f64 {
        self.response(2.0 * std::f64::consts::PI * f_hz / self.fs_hz)
            .norm()
    }

    /// Causal single pass with each section started at rest (`state`: per-section DF2T state).
    fn run(&self, x: &mut [f64], state: &mut [[f64; 2]]) {
        for (s, z) in self.sections.iter().zip(state.iter_mut()) {
            for v in x.iter_mut() {
                let u = *v;
                let y = s.b[0] * u + z[0];
                z[0] = s.b[1] * u - s.a[0] * y + z[1];
                z[1] = s.b[2] * u - s.a[1] * y;
                *v = y;
            }
        }
    }

    /// Steady-state DF2T states of the cascade for a constant input `u`.
    fn steady_state(&self, u: f64) -> Vec<[f64; 2]> {
        let mut input = u;
        self.sections
            .iter()
            .map(|s| {
                let y = s.dc_gain() * input;
                let z2 = s.b[2] * input - s.a[1] * y;
                let z1 = s.b[1] * input - s.a[0] * y + z2;
                input = y;
                [z1, z2]
            })
            .collect()
    }

    /// Causal filtering from rest (introduces the filter's phase delay).
    pub fn filter(&self, x: &[f64]) -> Result<Vec<f64>> {
        check_finite(x)?;
        let mut y = x.to_vec();
        let mut state = vec![[0.0; 2]; self.sections.len()];
        self.run(&mut y, &mut state);
        Ok(y)
    }

    /// Zero-phase forward–backward filtering; the magnitude response is `|H|²`.
    /// Needs at least 2 samples.
    pub fn filtfilt(&self, x: &[f64]) -> Result<Vec<f64>> {
        check_finite(x)?;
        let n = x.len();
        if n < 2 {
            return Err(SignalError::TooShort {
                what: "filtfilt",
                needed: 2,
                got: n,
            });
        }
        let pad = (3 * (2 * self.sections.len() + 1)).min(n - 1);
        let mut ext = Vec::with_capacity(n + 2 * pad);
        ext.extend((1..=pad).rev().map(|i| 2.0 * x[0] - x[i]));
        ext.extend_from_slice(x);
        ext.extend((1..=pad).map(|i| 2.0 * x[n - 1] - x[n - 1 - i]));
        let mut state = self.steady_state(ext[0]);
        self.run(&mut ext, &mut state);
        ext.reverse();
        let mut state = self.steady_state(ext[0]);
        self.run(&mut ext, &mut state);
        ext.reverse();
        Ok(ext[pad..pad + n].to_vec())
    }
}

/// A digital Butterworth low-pass as a cascade of second-order sections (a first-order one,
/// `b2 = a2 = 0`, for an odd order), designed by the bilinear transform prewarped at the cut-off
/// (module docs).
#[derive(Debug, Clone, PartialEq)]
pub struct ButterworthLowpass {
    sections: Vec<Biquad>,
    order: u32,
    /// K = tan(π f_c / f_s).
    k: f64,
    fs_hz: f64,
}

impl ButterworthLowpass {
    /// Highest order designed.
    pub const MAX_ORDER: u32 = 8;

    /// The order-`order` low-pass with −3 dB at `cutoff_hz` for `fs_hz`. Requires
    /// `1 ≤ order ≤ 8` and `0 < cutoff_hz < fs_hz/2`.
    pub fn new(order: u32, cutoff_hz: f64, fs_hz: f64) -> Result<Self> {
        check_rate(fs_hz)?;
        if !(1..=Self::MAX_ORDER).contains(&order) {
            return Err(SignalError::InvalidParameter {
                name: "order",
                reason: format!("Butterworth low-pass order must be in 1..=8, got {order}"),
            });
        }
        if !(cutoff_hz > 0.0 && cutoff_hz < 0.5 * fs_hz) {
            return Err(SignalError::InvalidParameter {
                name: "cutoff_hz",
                reason: format!("need 0 < cut-off < fs/2, got {cutoff_hz} Hz at {fs_hz} Hz"),
            });
        }
        let k = (std::f64::consts::PI * cutoff_hz / fs_hz).tan();
        let mut sections = Vec::new();
        for i in 0..order / 2 {
            let zeta = (std::f64::consts::PI * f64::from(2 * i + 1) / f64::from(2 * order)).sin();
            let a0 = 1.0 + 2.0 * zeta * k + k * k;
            sections.push(Biquad {
                b: [k * k / a0, 2.0 * k * k / a0, k * k / a0],
                a: [
                    (2.0 * k * k - 2.0) / a0,
                    (1.0 - 2.0 * zeta * k + k * k) / a0,
                ],
            });
        }
        if order % 2 == 1 {
            let a0 = 1.0 + k;
            sections.push(Biquad {
                b: [k / a0, k / a0, 0.0],
                a: [(k - 1.0) / a0, 0.0],
            });
        }
        Ok(Self {
            sections,
            order,
            k,
            fs_hz,
        })
    }

    /// The second-order sections.
    pub fn sections(&self) -> &[Biquad] {
        &self.sections
    }

    /// Filter order N.
    pub fn order(&self) -> u32 {
        self.order
    }

    /// Sample rate the filter was designed for, Hz.
    pub fn fs_hz(&self) -> f64 {
        self.fs_hz
    }

    /// The complex response H(e^{iω}) at `f_hz`, evaluated from the coefficients.
    pub fn response(&self, f_hz: f64) -> Complex64 {
        let w = std::f64::consts::TAU * f_hz / self.fs_hz;
        self.sections.iter().map(|s| s.response(w)).product()
    }

    /// The gain |H(e^{iω})| at `f_hz`, evaluated from the coefficients.
    pub fn gain_at(&self, f_hz: f64) -> f64 {
        self.response(f_hz).norm()
    }

    /// The closed-form gain 1/√(1 + (tan(πf/f_s)/K)^{2N}).
    pub fn closed_form_gain(&self, f_hz: f64) -> f64 {
        let r = (std::f64::consts::PI * f_hz / self.fs_hz).tan() / self.k;
        1.0 / (1.0 + r.powi(2 * self.order as i32)).sqrt()
    }

    /// Group delay at DC, samples, from the coefficients: for each section
    /// B(z)/A(z), τ(0) = Σ n·b_n/Σ b_n − Σ n·a_n/Σ a_n (a₀ = 1), summed over the cascade.
    pub fn dc_group_delay_samples(&self) -> f64 {
        self.sections
            .iter()
            .map(|s| {
                let (b, a) = (s.b, s.a);
                (b[1] + 2.0 * b[2]) / (b[0] + b[1] + b[2])
                    - (a[0] + 2.0 * a[1]) / (1.0 + a[0] + a[1])
            })
            .sum()
    }

    /// The closed-form group delay at DC, 1/(2K·sin(π/(2N))) samples (module docs).
    pub fn closed_form_dc_group_delay_samples(&self) -> f64 {
        1.0 / (2.0 * self.k * (std::f64::consts::PI / (2.0 * f64::from(self.order))).sin())
    }

    /// Filter a whole signal causally, started in the steady state of its first sample.
    pub fn filter(&self, x: &[f64]) -> Result<Vec<f64>> {
        check_finite(x)?;
        let Some(&x0) = x.first() else {
            return Ok(Vec::new());
        };
        let mut st = LowpassState::steady(self, x0);
        Ok(x.iter().map(|v| st.step(self, *v)).collect())
    }
}

/// The running state of a [`ButterworthLowpass`] on one signal (per-section DF2T state), carried
/// across blocks by the caller.
#[derive(Debug, Clone, PartialEq)]
pub struct LowpassState {
    s: Vec<[f64; 2]>,
}

impl LowpassState {
    /// The state of `filter` after a constant input `x0` forever (DC gain 1: the output is `x0`
    /// from the first sample on).
    pub fn steady(filter: &ButterworthLowpass, x0: f64) -> Self {
        Self {
            s: filter
                .sections
                .iter()
                .map(|sec| {
                    let s1 = (sec.b[2] - sec.a[1]) * x0;
                    [(sec.b[1] - sec.a[0]) * x0 + s1, s1]
                })
                .collect(),
        }
    }

    /// One sample through the cascade.
    pub fn step(&mut self, filter: &ButterworthLowpass, x: f64) -> f64 {
        let mut v = x;
        for (s, sec) in self.s.iter_mut().zip(&filter.sections) {
            let y = sec.b[0] * v + s[0];
            s[0] = sec.b[1] * v - sec.a[0] * y + s[1];
            s[1] = sec.b[2] * v - sec.a[1] * y;
            v = y;
        }
        v
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::f64::consts::PI;

    /// Closed-form single-pass |H|² of the bilinear Butterworth band-pass (module docs).
    fn closed_form_gain2(order: usize, fl: f64, fh: f64, fs: f64, f: f64) -> f64 {
        let warp = |f: f64| 2.0 * fs * (PI * f / fs).tan();
        let (wl, wh, wa) = (warp(fl), warp(fh), warp(f));
        let omega = (wa * wa - wl * wh) / (wa * (wh - wl));
        1.0 / (1.0 + omega.powi(2 * order as i32))
    }

    #[test]
    fn magnitude_matches_closed_form_including_seed004_band() {
        // seed-004: 2.69 Hz ± 2 Hz → [0.69, 4.69] Hz (here at 100 Hz, the paper's rate, and at
        // 512 Hz). B > 2ω₀ gives a pair of real poles: this exercises that pairing too.
        for (order, fl, fh, fs) in [
            (2, 0.69, 4.69, 100.0),
            (4, 0.69, 4.69, 512.0),
            (3, 20.0, 45.0, 512.0),
            (5, 30.0, 36.0, 512.0),
        ] {
            let bp = ButterworthBandpass::new(order, fl, fh, fs).unwrap();
            assert_eq!(bp.sections().len(), order);
            for f in [0.2, 0.69, 1.0, 2.69, 4.69, 8.0, 25.0, 33.0, 40.0, 60.0] {
                let g2 = bp.gain_at(f).powi(2);
                let e = closed_form_gain2(order, fl, fh, fs, f);
                assert!(
                    (g2 - e).abs() < 1e-9,
                    "order {order} [{fl},{fh}] f {f}: {g2} vs {e}"
                );
            }
            // −3 dB at both edges.
            assert!((bp.gain_at(fl).powi(2) - 0.5).abs() < 1e-9);
            assert!((bp.gain_at(fh).powi(2) - 0.5).abs() < 1e-9);
        }
    }

    #[test]
    fn filtfilt_gain_is_squared_response_with_zero_phase() {
        // A 20 s tone through filtfilt comes out scaled by |H|² and not shifted (zero phase):
        // compare with |H|²·x in the middle 10 s, where the end transients have died out.
        let fs = 100.0;
        let bp = ButterworthBandpass::new(2, 0.69, 4.69, fs).unwrap();
        for f in [1.2, 2.69, 4.0, 8.0] {
            let x: Vec<f64> = (0..2000)
                .map(|i| (2.0 * PI * f * i as f64 / fs + 0.3).sin())
                .collect();
            let y = bp.filtfilt(&x).unwrap();
            let g2 = closed_form_gain2(2, 0.69, 4.69, fs, f);
            for i in 500..1500 {
                assert!(
                    (y[i] - g2 * x[i]).abs() < 2e-3,
                    "f {f} i {i}: {} vs {}",
                    y[i],
                    g2 * x[i]
                );
            }
        }
    }

    #[test]
    fn filtfilt_removes_offset_and_bad_parameters_are_errors() {
        // A band-pass has zero DC gain: a constant comes out as ~0 (steady-state start).
        let bp = ButterworthBandpass::new(3, 20.0, 45.0, 512.0).unwrap();
        let y = bp.filtfilt(&[5.0; 400]).unwrap();
        assert!(y.iter().all(|v| v.abs() < 1e-9), "{:?}", &y[..5]);
        assert!(ButterworthBandpass::new(0, 1.0, 2.0, 100.0).is_err());
        assert!(ButterworthBandpass::new(2, 2.0, 1.0, 100.0).is_err());
        assert!(ButterworthBandpass::new(2, 1.0, 60.0, 100.0).is_err());
        assert!(bp.filtfilt(&[1.0]).is_err());
    }

    /// The designed low-pass's gain equals the closed form 1/√(1 + (tan(πf/f_s)/K)^{2N}) at a
    /// few frequencies (1e-9), −3 dB at the cut-off, and the analogue Butterworth
    /// 1/√(1 + (f/f_c)^{2N}) to within the bilinear warping up to the cut-off (0.01 in gain).
    #[test]
    fn lowpass_gain_matches_closed_form() {
        let fs = 512.0;
        for order in [1, 2, 3, 4, 6, 8] {
            let f = ButterworthLowpass::new(order, 35.0, fs).unwrap();
            for hz in [0.0, 5.0, 20.0, 35.0, 50.0, 100.0, 200.0] {
                let g = f.gain_at(hz);
                let want = f.closed_form_gain(hz);
                assert!(
                    (g - want).abs() < 1e-9,
                    "order {order}, {hz} Hz: {g} vs {want}"
                );
            }
            assert!((f.gain_at(35.0) - std::f64::consts::FRAC_1_SQRT_2).abs() < 1e-9);
            assert!((f.gain_at(0.0) - 1.0).abs() < 1e-12);
            for hz in [10.0, 20.0, 30.0, 35.0] {
                let analogue = 1.0 / (1.0 + (hz / 35.0f64).powi(2 * order as i32)).sqrt();
                assert!(
                    (f.gain_at(hz) - analogue).abs() < 0.01,
                    "order {order} at {hz} Hz"
                );
            }
        }
        // Hand values for order 4: at 70 Hz (one octave up) tan(π·70/512)/tan(π·35/512)
        // = 0.45803/0.21812 = 2.0999, gain 1/√(1 + 2.0999⁸) = 0.05136 (≈ −25.8 dB; the analogue
        // filter's 1/√257 = 0.0624 — the warping steepens the digital roll-off).
        let f = ButterworthLowpass::new(4, 35.0, 512.0).unwrap();
        assert!(
            (f.gain_at(70.0) - 0.05136).abs() < 2e-5,
            "{}",
            f.gain_at(70.0)
        );
        assert!(ButterworthLowpass::new(0, 35.0, 512.0).is_err());
        assert!(ButterworthLowpass::new(9, 35.0, 512.0).is_err());
        assert!(ButterworthLowpass::new(4, 256.0, 512.0).is_err());
        assert!(ButterworthLowpass::new(4, 35.0, 0.0).is_err());
    }

    /// The group delay at DC from the coefficients equals the closed form 1/(2K·sin(π/(2N)))
    /// (1e-9) for every order, and −dφ/dω of the response by a central difference near DC
    /// (1e-5); order 4 at 35 Hz, 512 Hz: K = 0.218120, sin(π/8) = 0.382683 → 5.9901 samples
    /// (by hand).
    #[test]
    fn lowpass_dc_group_delay_matches_closed_form() {
        for order in 1..=8 {
            let f = ButterworthLowpass::new(order, 35.0, 512.0).unwrap();
            let tau = f.dc_group_delay_samples();
            assert!(
                (tau - f.closed_form_dc_group_delay_samples()).abs() < 1e-9,
                "order {order}: {tau}"
            );
            let df = 1e-3;
            let dphi = (f.response(df).arg() - f.response(-df).arg()) / (2.0 * df);
            let numeric = -dphi * 512.0 / std::f64::consts::TAU;
            assert!(
                (tau - numeric).abs() < 1e-5,
                "order {order}: {tau} vs {numeric}"
            );
        }
        let f = ButterworthLowpass::new(4, 35.0, 512.0).unwrap();
        assert!((f.dc_group_delay_samples() - 5.9901).abs() < 1e-4);
    }

    /// The step response of the order-4 low-pass overshoots by the analogue Butterworth's
    /// 10.8 % (a tabulated value: Zverev, Handbook of Filter Synthesis, 1967; the bilinear map
    /// changes it little at f_c/f_s = 0.07) — within 0.5 percentage points — and a constant
    /// passes unchanged from the first sample (steady-state start).
    #[test]
    fn lowpass_step_overshoot_is_the_butterworth_one() {
        let f = ButterworthLowpass::new(4, 35.0, 512.0).unwrap();
        let x: Vec<f64> = (0..400).map(|i| if i < 100 { 0.0 } else { 1.0 }).collect();
        let y = f.filter(&x).unwrap();
        let over = y.iter().copied().fold(f64::MIN, f64::max) - 1.0;
        assert!((over - 0.108).abs() < 0.005, "overshoot {over}");
        let c = f.filter(&[2.5; 50]).unwrap();
        assert!(c.iter().all(|v| (v - 2.5).abs() < 1e-12));
    }
}
