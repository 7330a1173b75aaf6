//! Zero-phase Butterworth band-pass filtering.
//!
//! seed-004 §3.3 band-passes the beam's free vibration around its 2.69 Hz mode (4 Hz total
//! bandwidth) before the Hilbert analysis; the filter type is not stated, so we use the usual
//! choice: a digital Butterworth band-pass run forwards and backwards (`filtfilt`), which squares
//! the magnitude response and cancels the phase.
//!
//! Design: the order-`N` analogue low-pass prototype poles `p_k = exp(iπ(2k+N−1)/(2N))` are
//! mapped to a band-pass by `s → (s² + ω₀²)/(s·B)` with the band edges pre-warped,
//! `ω = 2fs·tan(πf/fs)`, `ω₀² = ω_lo·ω_hi`, `B = ω_hi − ω_lo`, then to the z-plane by the bilinear
//! transform `z = (2fs + s)/(2fs − s)`. The `2N` poles form `N` second-order sections, each with
//! one zero at `z = 1` and one at `z = −1`; the gain is set to 1 at the centre `ω₀`. The
//! magnitude is `|H|² = 1/(1 + Ω^{2N})`, `Ω = (ω_a² − ω₀²)/(ω_a·B)`, `ω_a = 2fs·tan(πf/fs)`
//! (exact for the bilinear design), so each edge is −3 dB once and −6 dB after `filtfilt`.
//!
//! `filtfilt` follows `scipy.signal.sosfiltfilt`: odd reflection of `3·(2N+1)` samples at each
//! end and each section started in its steady state for the first (last) padded sample.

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
}
