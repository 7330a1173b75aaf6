//! Savitzky–Golay smoothing and differentiation.
//!
//! The B-WIM engine derives an "acceleration" from mid-span strain (seed-000 §2.4). The plain
//! second difference amplifies white noise by `fs²·√6`; a Savitzky–Golay (SG) filter fits a
//! polynomial of degree `order` to a sliding window of `window` samples by least squares and
//! differentiates the fit instead, which is exact on polynomials up to `order` and far quieter.
//!
//! The coefficients are computed, not tabulated: for a window position `p` (0 = first sample)
//! the Vandermonde matrix `A[j,k] = ((j − p)/h)^k` (abscissa scaled by the half-width `h` for
//! conditioning) is solved by QR; row `d` of `A⁺ = R⁻¹Qᵀ`, times `d!/h^d`, gives the weights
//! whose dot product with the window is the `d`-th derivative (per sample^d) at position `p`.
//! Ends: the first and last `h` outputs come from the polynomial fitted on the first and last
//! full window, evaluated at the sample's own position (Savitzky & Golay 1964; Gorry 1990 uses
//! the same idea), so the output has the input's length and stays exact on polynomials.

use nalgebra::DMatrix;

use super::{Result, SignalError, check_finite, check_len, check_rate};

/// Shape of a Savitzky–Golay fit.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct SavGolParams {
    /// Window length in samples; odd, at least `order + 1`.
    pub window: usize,
    /// Degree of the fitted polynomial.
    pub order: usize,
}

impl SavGolParams {
    /// A fit of degree `order` over `window` samples.
    pub fn new(window: usize, order: usize) -> Self {
        Self { window, order }
    }

    fn validate(&self) -> Result<()> {
        if self.window.is_multiple_of(2) {
            return Err(SignalError::InvalidParameter {
                name: "window",
                reason: format!("Savitzky-Golay window must be odd, got {}", self.window),
            });
        }
        if self.order >= self.window {
            return Err(SignalError::InvalidParameter {
                name: "order",
                reason: format!(
                    "polynomial order {} needs a window longer than {}",
                    self.order, self.window
                ),
            });
        }
        Ok(())
    }
}

impl Default for SavGolParams {
    /// 15 samples (29 ms at 512 Hz), degree 6: the second derivative of a 32.9 Hz tone (the
    /// Šentvid culvert's first mode) is within 0.5 % of `−ω²x` (5 % at 50 Hz), while white noise
    /// comes out 9× quieter than with the plain second difference (`Σc² = 0.072` against 6; see
    /// `docs/signal.md`).
    fn default() -> Self {
        Self {
            window: 15,
            order: 6,
        }
    }
}

/// Weights of the SG filter for derivative `deriv` evaluated at window position `pos`
/// (0 ≤ pos < window; the centre is `window/2`), in units of 1/sample^deriv.
pub fn savgol_coefficients(params: SavGolParams, deriv: usize, pos: usize) -> Result<Vec<f64>> {
    params.validate()?;
    if deriv > params.order {
        return Err(SignalError::InvalidParameter {
            name: "deriv",
            reason: format!(
                "derivative {deriv} of a degree-{} polynomial is zero",
                params.order
            ),
        });
    }
    if pos >= params.window {
        return Err(SignalError::InvalidParameter {
            name: "pos",
            reason: format!("position {pos} outside a window of {}", params.window),
        });
    }
    let w = params.window;
    let m = params.order + 1;
    let scale = ((w / 2).max(1)) as f64;
    let a = DMatrix::from_fn(w, m, |j, k| {
        ((j as f64 - pos as f64) / scale).powi(k as i32)
    });
    let qr = a.qr();
    let q = qr.q();
    let r = qr.r();
    let pinv =
        r.solve_upper_triangular(&q.transpose())
            .ok_or_else(|| SignalError::InvalidParameter {
                name: "order",
                reason: "Vandermonde matrix is singular".into(),
            })?;
    let factorial: f64 = (1..=deriv).map(|k| k as f64).product();
    let factor = factorial / scale.powi(deriv as i32);
    Ok((0..w).map(|j| pinv[(deriv, j)] * factor).collect())
}

/// A ready-to-apply SG filter: one derivative order at one sample rate, with the weights of
/// every window position precomputed.
#[derive(Debug, Clone)]
pub struct SavitzkyGolay {
    params: SavGolParams,
    deriv: usize,
    /// `weights[p]` = weights for window position `p`, already scaled by `fs^deriv`.
    weights: Vec<Vec<f64>>,
}

impl SavitzkyGolay {
    /// Filter for derivative `deriv` (0 = smoothing) of a signal sampled at `fs_hz`; the output
    /// is in the input's unit per s^deriv.
    pub fn new(params: SavGolParams, deriv: usize, fs_hz: f64) -> Result<Self> {
        check_rate(fs_hz)?;
        let k = fs_hz.powi(deriv as i32);
        let weights = (0..params.window)
            .map(|p| {
                savgol_coefficients(params, deriv, p)
                    .map(|c| c.into_iter().map(|v| v * k).collect())
            })
            .collect::<Result<Vec<Vec<f64>>>>()?;
        Ok(Self {
            params,
            deriv,
            weights,
        })
    }

    /// The fit shape.
    pub fn params(&self) -> SavGolParams {
        self.params
    }

    /// The derivative order.
    pub fn deriv(&self) -> usize {
        self.deriv
    }

    /// Weights (scaled by `fs^deriv`) for window position `pos`; the centre is `window/2`.
    pub fn weights(&self, pos: usize) -> Option<&[f64]> {
        self.weights.get(pos).map(Vec::as_slice)
    }

    /// Filters `x`: same length, ends from the first/last window's fit. Needs at least `window`
    /// samples.
    pub fn apply(&self, x: &[f64]) -> Result<Vec<f64>> {
        let w = self.params.window;
        check_len("Savitzky-Golay filter", x, w)?;
        check_finite(x)?;
        let n = x.len();
        let h = w / 2;
        let dot = |c: &[f64], start: usize| -> f64 {
            c.iter().zip(&x[start..start + w]).map(|(a, b)| a * b).sum()
        };
        let centre = &self.weights[h];
        let mut y = Vec::with_capacity(n);
        // First h samples from the first window's fit, the interior from the centred window
        // (one per full window of x), the last h from the last window's fit.
        y.extend((0..h).map(|i| dot(&self.weights[i], 0)));
        y.extend(
            x.windows(w)
                .map(|win| centre.iter().zip(win).map(|(a, b)| a * b).sum::<f64>()),
        );
        y.extend((n - h..n).map(|i| dot(&self.weights[i + w - n], n - w)));
        Ok(y)
    }
}

/// SG smoothing of `x` (derivative 0; the sample rate does not matter).
pub fn savgol_smooth(x: &[f64], params: SavGolParams) -> Result<Vec<f64>> {
    SavitzkyGolay::new(params, 0, 1.0)?.apply(x)
}

/// SG derivative of order `deriv` of `x` sampled at `fs_hz`, in the input's unit per s^deriv.
pub fn savgol_derivative(
    x: &[f64],
    params: SavGolParams,
    deriv: usize,
    fs_hz: f64,
) -> Result<Vec<f64>> {
    SavitzkyGolay::new(params, deriv, fs_hz)?.apply(x)
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{RngExt, SeedableRng, rngs::StdRng};
    use std::f64::consts::PI;

    fn assert_weights(got: &[f64], expect: &[f64], denom: f64) {
        assert_eq!(got.len(), expect.len());
        for (g, e) in got.iter().zip(expect) {
            assert!(
                (g - e / denom).abs() < 1e-13,
                "{got:?} vs {expect:?}/{denom}"
            );
        }
    }

    #[test]
    fn central_weights_match_savitzky_golay_1964_tables() {
        // Savitzky & Golay (1964), Tables I, III, V (quadratic/cubic fits, centre point).
        let p52 = SavGolParams::new(5, 2);
        assert_weights(
            &savgol_coefficients(p52, 0, 2).unwrap(),
            &[-3.0, 12.0, 17.0, 12.0, -3.0],
            35.0,
        );
        assert_weights(
            &savgol_coefficients(SavGolParams::new(7, 3), 0, 3).unwrap(),
            &[-2.0, 3.0, 6.0, 7.0, 6.0, 3.0, -2.0],
            21.0,
        );
        assert_weights(
            &savgol_coefficients(p52, 1, 2).unwrap(),
            &[-2.0, -1.0, 0.0, 1.0, 2.0],
            10.0,
        );
        // Second derivative, quadratic, 5 points: (2, −1, −2, −1, 2)/7.
        assert_weights(
            &savgol_coefficients(p52, 2, 2).unwrap(),
            &[2.0, -1.0, -2.0, -1.0, 2.0],
            7.0,
        );
        // Window 3, order 2, derivative 2 is the plain second difference (1, −2, 1).
        assert_weights(
            &savgol_coefficients(SavGolParams::new(3, 2), 2, 1).unwrap(),
            &[1.0, -2.0, 1.0],
            1.0,
        );
    }

    #[test]
    fn polynomials_up_to_order_are_exact_with_derivatives_and_ends() {
        // x(t) = 1 − 4t + 30t² + 200t³, t = i/fs: derivatives in closed form. A cubic fit
        // reproduces it exactly; the only error is round-off amplified by fs^d.
        let fs = 512.0;
        let x: Vec<f64> = (0..200)
            .map(|i| {
                let t = i as f64 / fs;
                1.0 - 4.0 * t + 30.0 * t * t + 200.0 * t * t * t
            })
            .collect();
        for params in [SavGolParams::new(11, 3), SavGolParams::new(25, 5)] {
            let s = savgol_smooth(&x, params).unwrap();
            let d1 = savgol_derivative(&x, params, 1, fs).unwrap();
            let d2 = savgol_derivative(&x, params, 2, fs).unwrap();
            for i in 0..200 {
                let t = i as f64 / fs;
                assert!((s[i] - x[i]).abs() < 1e-11, "{params:?} s i {i}");
                let e1 = -4.0 + 60.0 * t + 600.0 * t * t;
                assert!(
                    (d1[i] - e1).abs() < 1e-8,
                    "{params:?} d1 i {i}: {} vs {e1}",
                    d1[i]
                );
                let e2 = 60.0 + 1200.0 * t;
                assert!(
                    (d2[i] - e2).abs() < 1e-5,
                    "{params:?} d2 i {i}: {} vs {e2}",
                    d2[i]
                );
            }
        }
    }

    #[test]
    fn second_derivative_of_sine_is_minus_omega_squared_sine() {
        // x = sin(ωt), x'' = −ω² sin(ωt). In the interior an SG filter multiplies a tone by its
        // frequency response, whose relative deviation from −ω² we computed independently
        // (least squares in exact arithmetic, `docs/signal.md` table): (15, 6) at 32.9 Hz,
        // fs = 512: −0.47 %; (21, 4) at 5 Hz: −0.02 %; (21, 4) at 32.9 Hz: −24.7 % (a 21-sample
        // quartic cannot follow 1.3 periods). Tolerances: 1 %, 0.05 %, and 24–26 %.
        let fs = 512.0;
        let tone = |f: f64| -> (f64, Vec<f64>) {
            let w = 2.0 * PI * f;
            (w, (0..1024).map(|i| (w * i as f64 / fs).sin()).collect())
        };
        let worst = |params: SavGolParams, f: f64, ends: bool| -> f64 {
            let (w, x) = tone(f);
            let d2 = savgol_derivative(&x, params, 2, fs).unwrap();
            let h = params.window / 2;
            let range: Vec<usize> = if ends {
                (0..h).chain(1024 - h..1024).collect()
            } else {
                (h..1024 - h).collect()
            };
            range
                .into_iter()
                .map(|i| (d2[i] + w * w * x[i]).abs() / (w * w))
                .fold(0.0, f64::max)
        };
        let e = worst(SavGolParams::default(), 32.9, false);
        assert!(e < 0.01, "(15,6) at 32.9 Hz: {e}");
        let e = worst(SavGolParams::new(21, 4), 5.0, false);
        assert!(e < 5e-4, "(21,4) at 5 Hz: {e}");
        let e = worst(SavGolParams::new(21, 4), 32.9, false);
        assert!((0.24..0.26).contains(&e), "(21,4) at 32.9 Hz: {e}");
        // Ends (off-centre fits) are less accurate; at 5 Hz the default is still within 1 %.
        let e = worst(SavGolParams::default(), 5.0, true);
        assert!(e < 0.01, "(15,6) ends at 5 Hz: {e}");
    }

    #[test]
    fn white_noise_gain_matches_sum_of_squared_weights() {
        // A FIR filter turns white noise of variance σ² into variance σ²·Σc². For the plain
        // second difference Σc² = 6 (fs = 1); the SG(21,4) second derivative's Σc² is far
        // smaller. Sample variance of 20 000 outputs is within ~3 % of the expectation
        // (correlated outputs widen the spread; 10 % tolerance).
        let mut rng = StdRng::seed_from_u64(7);
        let x: Vec<f64> = (0..20_000).map(|_| rng.random::<f64>() - 0.5).collect();
        let sigma2 = 1.0 / 12.0; // variance of U(−½, ½)
        let f = SavitzkyGolay::new(SavGolParams::new(21, 4), 2, 1.0).unwrap();
        let gain: f64 = f.weights(10).unwrap().iter().map(|c| c * c).sum();
        let y = f.apply(&x).unwrap();
        let var = y[10..19_990].iter().map(|v| v * v).sum::<f64>() / 19_980.0;
        assert!((var / (sigma2 * gain) - 1.0).abs() < 0.1, "SG var {var}");
        let d = super::super::filter::second_difference(&x, 1.0).unwrap();
        let var_d = d[1..19_999].iter().map(|v| v * v).sum::<f64>() / 19_998.0;
        assert!(
            (var_d / (sigma2 * 6.0) - 1.0).abs() < 0.1,
            "2nd diff var {var_d}"
        );
        assert!(
            gain < 6.0 / 1000.0,
            "SG noise gain {gain} should be < 1/1000 of 6"
        );
    }

    #[test]
    fn bad_parameters_are_errors() {
        assert!(savgol_coefficients(SavGolParams::new(4, 2), 0, 2).is_err());
        assert!(savgol_coefficients(SavGolParams::new(5, 5), 0, 2).is_err());
        assert!(savgol_coefficients(SavGolParams::new(5, 2), 3, 2).is_err());
        assert!(savgol_coefficients(SavGolParams::new(5, 2), 0, 5).is_err());
        assert!(savgol_smooth(&[1.0, 2.0, 3.0], SavGolParams::new(5, 2)).is_err());
        assert!(SavitzkyGolay::new(SavGolParams::new(5, 2), 1, -1.0).is_err());
    }
}
