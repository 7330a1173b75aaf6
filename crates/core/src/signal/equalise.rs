//! Undoing a logger's anti-alias low-pass: the equaliser of the FAD signals.
//!
//! A logger that exports its channels through a Butterworth low-pass (SiWIM: 4th order, 35 Hz)
//! turns each sharp FAD peak into the filter's impulse-like response, with its overshoot and
//! ring: a positive lobe ~35 ms after every wheel, which the axle detector reads as a ghost axle
//! 0.8–1.0 m behind it (issue 14). Knowing the filter (the site file declares it), this module
//! takes it out again, by frequency-domain inverse filtering (Oppenheim & Schafer,
//! *Discrete-Time Signal Processing*, 3rd ed., §5.2.2 "inverse systems": a Butterworth low-pass
//! has all its zeros at z = −1, so its exact inverse does not exist at Nyquist and must be
//! band-limited):
//!
//!   Y(f) = E(f)·X(f),   E(f) = G(f)·e^{−i2πfτ} / B(f),
//!
//! with B the declared low-pass's complex response ([`super::butter::ButterworthLowpass`]),
//! G(f) = exp(−f²/(2σ_G²)) a Gaussian low-pass and τ the low-pass's group delay at DC. For a
//! signal s filtered by the logger, x = b ∗ s, the output is y = g ∗ s delayed by τ: the original
//! signal smoothed by a Gaussian, whose step response erf(·) rises monotonically (a Gaussian
//! impulse response is positive, so its running integral cannot overshoot — the reason the
//! Gaussian is the low-pass of choice where ringing must not appear: Blinchikoff & Zverev,
//! *Filtering in the Time and Frequency Domains*, 1976), and delayed by what the
//! logger delays the slow part of every channel by, so the equalised FADs stay in time with the
//! unequalised weighing channels (their phase is the low-pass's, ≈ −2πfτ below the cut-off).
//!
//! **σ_G**: the widest Gaussian that never amplifies: G(f) ≤ max(|B(f)|, ε) at every f, with
//! ε = 2⁻²⁴ (below the f32 samples' relative resolution nothing the equaliser does is visible).
//! Wherever |B| ≥ G this is |E| ≤ 1; since G(f) ≤ |B(f)| ⟺ σ_G ≤ f/√(−2 ln|B(f)|),
//!
//!   σ_G = min over 0 < f < f_s/2 of f / √(−2 ln max(|B(f)|, ε)),
//!
//! found once per site on a grid f_s/2¹⁵ apart (2¹⁴ points) refined by golden section, then
//! reduced by 10⁻⁹ relative so that bins between grid points cannot exceed 1. For the
//! Butterworth |B|² = 1/(1 + (tan(πf/f_s)/K)^{2N}), −2 ln|B| = ln(1 + r^{2N}): for order 4 at
//! 35 Hz, 512 Hz, σ_G = 28.040 Hz (minimum at 58.2 Hz), i.e. a Gaussian of 5.68 ms (2.91
//! samples) in time; for order 1 the infimum is the DC limit f_s·K/π (35.548 Hz). Where
//! |B| < G (only where G < ε: the last fraction of a hertz below Nyquist, where B has its zeros)
//! E = 0, so |E| ≤ 1 at every bin.
//!
//! **Per event**: both FAD signals at once as the real and imaginary parts of one complex FFT
//! (E is the spectrum of a real filter, E(−f) = E(f)*, so the two outputs stay apart), each
//! extended at both ends by its end value over the equaliser's impulse-response support (so the
//! circular convolution reads constants there, not the other end), the rest of the power-of-two
//! length filled by a half-cosine blend from the last value back to the first (the periodic
//! extension is continuous: no jump to ring at). E is tabulated once for the longest transform
//! and read with a stride for shorter ones; the transforms are planned once.

use std::sync::Arc;

use rustfft::{Fft, FftPlanner, num_complex::Complex64};

use super::butter::ButterworthLowpass;
use super::{Result, SignalError, check_finite};

/// A planned transform.
type Plan = Arc<dyn Fft<f64>>;

/// The level below which the Gaussian may exceed the low-pass's gain (f32 resolution).
pub const EPSILON: f64 = 1.0 / 16_777_216.0;

/// The equaliser of one site's declared logger low-pass (module docs).
#[derive(Clone)]
pub struct Equaliser {
    fs_hz: f64,
    tau_samples: f64,
    sigma_g_hz: f64,
    /// Constant extension at each end, samples (the impulse response's support).
    edge: usize,
    /// E at bins 0..=n_max/2 of an n_max-point transform (shared: an engine clone copies no
    /// table).
    table: Arc<[Complex64]>,
    n_max: usize,
    lowpass: ButterworthLowpass,
    /// Forward and inverse transforms for 2^k points, k = 0..=log2(n_max).
    plans: Vec<(Plan, Plan)>,
}

impl std::fmt::Debug for Equaliser {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Equaliser")
            .field("fs_hz", &self.fs_hz)
            .field("tau_samples", &self.tau_samples)
            .field("sigma_g_hz", &self.sigma_g_hz)
            .field("edge", &self.edge)
            .field("n_max", &self.n_max)
            .finish_non_exhaustive()
    }
}

/// `f / √(−2 ln max(|B(f)|, ε))`: the widest Gaussian allowed by the frequency `f`.
fn width_bound(lp: &ButterworthLowpass, f: f64) -> f64 {
    let l = -2.0 * lp.gain_at(f).max(EPSILON).ln();
    if l > 0.0 { f / l.sqrt() } else { f64::INFINITY }
}

/// σ_G of the module docs: grid minimum refined by golden section, less 10⁻⁹ relative.
fn sigma_g(lp: &ButterworthLowpass) -> f64 {
    let nyq = 0.5 * lp.fs_hz();
    let m = 1usize << 14;
    let df = nyq / m as f64;
    let (mut best, mut at) = (f64::INFINITY, 1usize);
    for i in 1..m {
        let b = width_bound(lp, i as f64 * df);
        if b < best {
            (best, at) = (b, i);
        }
    }
    let (mut a, mut c) = ((at as f64 - 1.0) * df, (at as f64 + 1.0) * df);
    a = a.max(1e-9 * df);
    let phi = 0.5 * (5f64.sqrt() - 1.0);
    for _ in 0..80 {
        let (x1, x2) = (c - phi * (c - a), a + phi * (c - a));
        if width_bound(lp, x1) < width_bound(lp, x2) {
            c = x2;
        } else {
            a = x1;
        }
    }
    best.min(width_bound(lp, 0.5 * (a + c))) * (1.0 - 1e-9)
}

impl Equaliser {
    /// The equaliser of `lowpass` for events of up to `max_len` samples (longer ones are
    /// equalised too, at the cost of planning their transform then).
    pub fn new(lowpass: &ButterworthLowpass, max_len: usize) -> Result<Self> {
        let fs = lowpass.fs_hz();
        let tau = lowpass.dc_group_delay_samples();
        let sigma = sigma_g(lowpass);
        if !(tau.is_finite() && sigma.is_finite() && sigma > 0.0) {
            return Err(SignalError::InvalidParameter {
                name: "lowpass",
                reason: format!("cannot equalise: group delay {tau}, Gaussian width {sigma} Hz"),
            });
        }
        // Support of the impulse response: the delay plus the Gaussian's ±6σ_t, then twice
        // that for the inverse's own tail (checked in the tests: the response beyond it is below
        // 1e-9 of its peak).
        let sigma_t = fs / (std::f64::consts::TAU * sigma);
        let edge = (2.0 * (tau.abs() + 6.0 * sigma_t)).ceil() as usize + 8;
        let n_max = Self::fft_len_for(max_len.max(1), edge);
        let mut eq = Self {
            fs_hz: fs,
            tau_samples: tau,
            sigma_g_hz: sigma,
            edge,
            table: Arc::from(Vec::new()),
            n_max,
            lowpass: lowpass.clone(),
            plans: Vec::new(),
        };
        eq.table = Arc::from(eq.tabulate(n_max));
        let mut planner = FftPlanner::<f64>::new();
        eq.plans = (0..=n_max.trailing_zeros())
            .map(|k| {
                let n = 1usize << k;
                (planner.plan_fft_forward(n), planner.plan_fft_inverse(n))
            })
            .collect();
        Ok(eq)
    }

    /// Transform length for a signal of `len` samples: a power of two holding it, both
    /// constant extensions and at least as much again to blend the ends.
    fn fft_len_for(len: usize, edge: usize) -> usize {
        (len + 3 * edge).next_power_of_two()
    }

    /// The group delay τ kept, samples.
    pub fn delay_samples(&self) -> f64 {
        self.tau_samples
    }

    /// The Gaussian's σ_G, Hz.
    pub fn sigma_g_hz(&self) -> f64 {
        self.sigma_g_hz
    }

    /// The Gaussian G(f).
    pub fn gaussian(&self, f_hz: f64) -> f64 {
        (-0.5 * (f_hz / self.sigma_g_hz).powi(2)).exp()
    }

    /// E(f) (module docs): 0 where |B(f)| < G(f).
    pub fn response(&self, f_hz: f64) -> Complex64 {
        let b = self.lowpass.response(f_hz);
        let g = self.gaussian(f_hz);
        if b.norm() < g || b.norm() == 0.0 {
            return Complex64::new(0.0, 0.0);
        }
        let delay = Complex64::from_polar(
            1.0,
            -std::f64::consts::TAU * f_hz * self.tau_samples / self.fs_hz,
        );
        delay * g / b
    }

    /// E at bins 0..=n/2 of an n-point transform (the Nyquist bin real: 0, B vanishes there).
    fn tabulate(&self, n: usize) -> Vec<Complex64> {
        let mut t: Vec<Complex64> = (0..=n / 2)
            .map(|k| self.response(k as f64 * self.fs_hz / n as f64))
            .collect();
        if let Some(last) = t.last_mut()
            && n >= 2
        {
            *last = Complex64::new(last.re, 0.0);
        }
        t
    }

    /// Equalise two signals of the same length (one event's FAD pair).
    pub fn apply_pair(&self, x1: &[f64], x2: &[f64]) -> Result<[Vec<f64>; 2]> {
        if x1.len() != x2.len() {
            return Err(SignalError::LengthMismatch {
                a: x1.len(),
                b: x2.len(),
            });
        }
        check_finite(x1)?;
        check_finite(x2)?;
        let len = x1.len();
        if len == 0 {
            return Ok([Vec::new(), Vec::new()]);
        }
        let n = Self::fft_len_for(len, self.edge);
        let e = self.edge;
        let (first, last) = (
            Complex64::new(x1[0], x2[0]),
            Complex64::new(x1[len - 1], x2[len - 1]),
        );
        // [first × e | data | last × e | blend last → first]: index 0 is the first extension.
        let mut buf = Vec::with_capacity(n);
        buf.extend(std::iter::repeat_n(first, e));
        buf.extend(x1.iter().zip(x2).map(|(a, b)| Complex64::new(*a, *b)));
        buf.extend(std::iter::repeat_n(last, e));
        let blend = n - buf.len();
        for j in 0..blend {
            let w = 0.5 * (1.0 - (std::f64::consts::PI * (j as f64 + 0.5) / blend as f64).cos());
            buf.push(last * (1.0 - w) + first * w);
        }
        let (fwd, inv, table) = if n <= self.n_max {
            let k = n.trailing_zeros() as usize;
            let (f, i) = &self.plans[k];
            (f.clone(), i.clone(), None)
        } else {
            let mut planner = FftPlanner::<f64>::new();
            (
                planner.plan_fft_forward(n),
                planner.plan_fft_inverse(n),
                Some(self.tabulate(n)),
            )
        };
        fwd.process(&mut buf);
        let (tab, stride) = match &table {
            Some(t) => (t.as_slice(), 1),
            None => (&self.table[..], self.n_max / n),
        };
        for (k, v) in buf.iter_mut().enumerate() {
            let ek = if k <= n / 2 {
                tab[k * stride]
            } else {
                tab[(n - k) * stride].conj()
            };
            *v *= ek;
        }
        inv.process(&mut buf);
        let scale = 1.0 / n as f64;
        let out = &buf[e..e + len];
        Ok([
            out.iter().map(|v| v.re * scale).collect(),
            out.iter().map(|v| v.im * scale).collect(),
        ])
    }

    /// Equalise one signal.
    pub fn apply(&self, x: &[f64]) -> Result<Vec<f64>> {
        let [y, _] = self.apply_pair(x, &vec![0.0; x.len()])?;
        Ok(y)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn lp4() -> ButterworthLowpass {
        ButterworthLowpass::new(4, 35.0, 512.0).unwrap()
    }

    /// σ_G against an independent calculation (Python, the closed-form gain on a 4·10⁵-point
    /// grid refined by golden section): 28.040150 Hz for order 4 at 35 Hz, 512 Hz; orders 2, 3,
    /// 6, 8: 38.386730, 32.220329, 22.926781, 19.857168 Hz; order 1 the DC limit f_s·K/π =
    /// 35.548190 Hz (the grid reaches it to 10⁻⁸ relative). Tolerance 10⁻⁶ relative.
    #[test]
    fn gaussian_width_matches_an_independent_calculation() {
        for (order, want) in [
            (
                1,
                512.0 * (std::f64::consts::PI * 35.0 / 512.0).tan() / std::f64::consts::PI,
            ),
            (2, 38.386730),
            (3, 32.220329),
            (4, 28.040150),
            (6, 22.926781),
            (8, 19.857168),
        ] {
            let lp = ButterworthLowpass::new(order, 35.0, 512.0).unwrap();
            let eq = Equaliser::new(&lp, 1024).unwrap();
            assert!(
                (eq.sigma_g_hz() / want - 1.0).abs() < 1e-6,
                "order {order}: {} vs {want}",
                eq.sigma_g_hz()
            );
        }
    }

    /// |E| ≤ 1 at every bin of transforms of 2⁶…2¹⁵ points and on a grid of 10⁵ frequencies
    /// (10⁻¹²), for orders 1–8; E = 0 only where G < ε; and σ_G is the widest: a Gaussian 1 %
    /// wider exceeds max(|B|, ε) somewhere.
    #[test]
    fn the_equaliser_never_amplifies() {
        for order in 1..=8 {
            let lp = ButterworthLowpass::new(order, 35.0, 512.0).unwrap();
            let eq = Equaliser::new(&lp, 4096).unwrap();
            for k in 6..=15 {
                let n = 1usize << k;
                for (i, e) in eq.tabulate(n).iter().enumerate() {
                    let f = i as f64 * 512.0 / n as f64;
                    assert!(e.norm() <= 1.0 + 1e-12, "order {order} n {n} bin {i}: {e}");
                    if e.norm() == 0.0 && i < n / 2 {
                        assert!(eq.gaussian(f) < EPSILON, "order {order}: zeroed at {f} Hz");
                    }
                }
            }
            for i in 0..100_000 {
                let f = 256.0 * i as f64 / 100_000.0;
                assert!(eq.response(f).norm() <= 1.0 + 1e-12, "order {order} at {f}");
            }
            let wider = 1.01 * eq.sigma_g_hz();
            let exceeds = (1..100_000).any(|i| {
                let f = 256.0 * i as f64 / 100_000.0;
                (-0.5 * (f / wider).powi(2)).exp() > lp.gain_at(f).max(EPSILON)
            });
            assert!(exceeds, "order {order}: σ_G is not the widest");
        }
    }

    /// The step response of the order-4 low-pass overshoots by ≈ 10.8 % (analogue Butterworth,
    /// tabulated: Williams & Taylor, *Electronic Filter Design Handbook*, table of Butterworth
    /// step responses) within 0.5 points; equalised, it has no overshoot (≤ 10⁻⁶ of the step,
    /// against FFT round-off) and equals the Gaussian's step response delayed by the group delay
    /// τ to 10⁻⁶ (away from the record's ends).
    #[test]
    fn the_equalised_step_does_not_overshoot() {
        let lp = lp4();
        let eq = Equaliser::new(&lp, 2048).unwrap();
        let i0 = 300usize;
        let x: Vec<f64> = (0..800).map(|i| if i < i0 { 0.0 } else { 1.0 }).collect();
        let raw = lp.filter(&x).unwrap();
        let over_raw = raw.iter().copied().fold(f64::MIN, f64::max) - 1.0;
        assert!((over_raw - 0.108).abs() < 0.005, "raw overshoot {over_raw}");
        let y = eq.apply(&raw).unwrap();
        let over = y.iter().copied().fold(f64::MIN, f64::max) - 1.0;
        let under = y.iter().copied().fold(f64::MAX, f64::min);
        assert!(
            over < 1e-6 && under > -1e-6,
            "overshoot {over}, undershoot {under}"
        );
        // Reference, independent of the transform: the sampled Gaussian impulse response
        // h[m] = exp(−(m − τ)²/(2σ_t²))/(σ_t√(2π)) (σ_t = f_s/(2πσ_G) samples; the DTFT of it is
        // G(f)·e^{−i2πfτ} up to aliases of G(f_s/2) < 10⁻¹⁷) summed over the step directly.
        let sigma_t = 512.0 / (std::f64::consts::TAU * eq.sigma_g_hz());
        let tau = eq.delay_samples();
        let h = |m: f64| {
            (-(m - tau).powi(2) / (2.0 * sigma_t * sigma_t)).exp()
                / (sigma_t * (std::f64::consts::TAU).sqrt())
        };
        for (i, yi) in y.iter().enumerate().skip(50).take(700) {
            let want: f64 = (i0..i0 + 1000).map(|j| h(i as f64 - j as f64)).sum();
            assert!((yi - want).abs() < 1e-6, "i {i}: {yi} vs {want}");
        }
    }

    /// An isolated FAD-like pulse (a Gaussian bump of 4 samples σ, a wheel at 24 m/s) through
    /// the logger's low-pass rings: a negative lobe then a positive one; equalised, what is left
    /// beyond the pulse is below 10⁻⁶ of its peak on both sides and it peaks τ later, where the
    /// weighing channels' slow response is delayed by the same τ.
    #[test]
    fn an_isolated_pulse_leaves_no_ghost() {
        let lp = lp4();
        let eq = Equaliser::new(&lp, 2048).unwrap();
        let c = 200.0;
        let s: Vec<f64> = (0..600)
            .map(|i| (-(i as f64 - c).powi(2) / (2.0 * 16.0)).exp())
            .collect();
        let x = lp.filter(&s).unwrap();
        let y = eq.apply(&x).unwrap();
        let peak_at = |v: &[f64]| (0..v.len()).max_by(|a, b| v[*a].total_cmp(&v[*b])).unwrap();
        // Raw: the ring after the peak has a clear negative lobe (below −1 % of the peak).
        let p = peak_at(&x);
        let dip = x[p..p + 60].iter().copied().fold(f64::MAX, f64::min);
        assert!(dip < -0.01, "raw ring {dip}");
        // Equalised: the Gaussian bump of σ² = 16 + σ_t² at c + τ, nothing else.
        let sigma_t = 512.0 / (std::f64::consts::TAU * eq.sigma_g_hz());
        let var = 16.0 + sigma_t * sigma_t;
        let tau = eq.delay_samples();
        for (i, yi) in y.iter().enumerate() {
            let want = (16.0 / var).sqrt() * (-(i as f64 - c - tau).powi(2) / (2.0 * var)).exp();
            assert!((yi - want).abs() < 1e-6, "i {i}: {yi} vs {want}");
        }
    }

    /// The pair transform keeps the two signals apart and equals one-at-a-time equalisation;
    /// bad inputs are errors; a transform longer than the tabulated one still works.
    #[test]
    fn pairs_lengths_and_bad_inputs() {
        let eq = Equaliser::new(&lp4(), 256).unwrap();
        let a: Vec<f64> = (0..900).map(|i| (i as f64 * 0.05).sin()).collect();
        let b: Vec<f64> = (0..900).map(|i| (i as f64 * 0.013).cos() + 2.0).collect();
        let [ya, yb] = eq.apply_pair(&a, &b).unwrap();
        let (ya1, yb1) = (eq.apply(&a).unwrap(), eq.apply(&b).unwrap());
        for i in 0..900 {
            assert!((ya[i] - ya1[i]).abs() < 1e-12 && (yb[i] - yb1[i]).abs() < 1e-12);
        }
        // A slow signal (≪ σ_G) through the low-pass and the equaliser comes out delayed by
        // τ: b at 0.013 rad/sample (1.06 Hz; the Gaussian's gain there is 1 − 7·10⁻⁴).
        let lp = lp4();
        let yb = eq.apply(&lp.filter(&b).unwrap()).unwrap();
        let tau = eq.delay_samples();
        let g = eq.gaussian(0.013 * 512.0 / std::f64::consts::TAU);
        for (i, y) in yb.iter().enumerate().take(800).skip(100) {
            let want = g * ((i as f64 - tau) * 0.013).cos() + 2.0;
            assert!((y - want).abs() < 1e-6, "i {i}: {y} vs {want}");
        }
        assert!(eq.apply_pair(&a, &b[..10]).is_err());
        assert!(eq.apply(&[1.0, f64::NAN]).is_err());
        assert_eq!(eq.apply(&[]).unwrap(), Vec::<f64>::new());
    }
}
