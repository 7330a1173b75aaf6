//! The statistics under the indicators: a numerically stable rolling mean/variance, a growing
//! (baseline) accumulator, the distribution functions the significance tests need (regularised
//! incomplete beta → F and Student t; the normal), and least-squares line fitting.
//!
//! Written from the textbook definitions (Welford 1962; the Lentz continued fraction for the
//! incomplete beta as in Numerical Recipes §6.4) so the crate needs no statistics dependency.

use std::collections::VecDeque;

use serde::{Deserialize, Serialize};

/// Mean, sample standard deviation and count of a set of values.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Summary {
    pub n: usize,
    pub mean: f64,
    /// Sample (n − 1) standard deviation; 0 when n < 2.
    pub std: f64,
}

/// Welford's running mean and sum of squared deviations; exact merge-free add.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct Welford {
    pub n: usize,
    pub mean: f64,
    /// Σ (x − mean)².
    pub m2: f64,
}

impl Welford {
    pub fn add(&mut self, x: f64) {
        self.n += 1;
        let d = x - self.mean;
        self.mean += d / self.n as f64;
        self.m2 += d * (x - self.mean);
    }

    /// The inverse update: remove a value that was added before.
    pub fn remove(&mut self, x: f64) {
        if self.n <= 1 {
            *self = Self::default();
            return;
        }
        let n = self.n as f64;
        let mean_old = (n * self.mean - x) / (n - 1.0);
        self.m2 -= (x - self.mean) * (x - mean_old);
        self.m2 = self.m2.max(0.0);
        self.mean = mean_old;
        self.n -= 1;
    }

    pub fn variance(&self) -> f64 {
        if self.n < 2 {
            0.0
        } else {
            self.m2 / (self.n - 1) as f64
        }
    }

    pub fn summary(&self) -> Summary {
        Summary {
            n: self.n,
            mean: self.mean,
            std: self.variance().sqrt(),
        }
    }

    /// Two-pass mean and M2 of `values` (the exact recompute).
    pub fn from_values<'a>(values: impl Iterator<Item = &'a f64> + Clone) -> Self {
        let mut n = 0usize;
        let mut sum = 0.0;
        for v in values.clone() {
            n += 1;
            sum += v;
        }
        if n == 0 {
            return Self::default();
        }
        let mean = sum / n as f64;
        // Second pass with the compensation term of Chan–Golub–LeVeque.
        let (mut ss, mut s) = (0.0, 0.0);
        for v in values {
            let d = v - mean;
            ss += d * d;
            s += d;
        }
        Self {
            n,
            mean: mean + s / n as f64,
            m2: (ss - s * s / n as f64).max(0.0),
        }
    }
}

/// The last `capacity` values with their running mean and variance.
///
/// Adds and removes with Welford's updates (O(1)), and recomputes exactly (two-pass) once per
/// `capacity` updates so rounding cannot accumulate over a year of vehicles.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RollingWindow {
    capacity: usize,
    values: VecDeque<f64>,
    /// Temperature of each value, °C (for the bin's mean temperature).
    temps: VecDeque<f64>,
    acc: Welford,
    temp_sum: f64,
    since_recompute: usize,
}

impl RollingWindow {
    pub fn new(capacity: usize) -> Self {
        let capacity = capacity.max(1);
        Self {
            capacity,
            values: VecDeque::with_capacity(capacity),
            temps: VecDeque::with_capacity(capacity),
            acc: Welford::default(),
            temp_sum: 0.0,
            since_recompute: 0,
        }
    }

    pub fn push(&mut self, x: f64, temp_c: f64) {
        if self.values.len() == self.capacity
            && let (Some(old), Some(old_t)) = (self.values.pop_front(), self.temps.pop_front())
        {
            self.acc.remove(old);
            self.temp_sum -= old_t;
        }
        self.values.push_back(x);
        self.temps.push_back(temp_c);
        self.acc.add(x);
        self.temp_sum += temp_c;
        self.since_recompute += 1;
        if self.since_recompute >= self.capacity {
            self.acc = Welford::from_values(self.values.iter());
            self.temp_sum = self.temps.iter().sum();
            self.since_recompute = 0;
        }
    }

    pub fn len(&self) -> usize {
        self.values.len()
    }

    pub fn is_empty(&self) -> bool {
        self.values.is_empty()
    }

    pub fn summary(&self) -> Summary {
        self.acc.summary()
    }

    /// Mean temperature of the values in the window, °C.
    pub fn mean_temperature_c(&self) -> Option<f64> {
        (!self.temps.is_empty()).then(|| self.temp_sum / self.temps.len() as f64)
    }

    pub fn values(&self) -> impl Iterator<Item = &f64> + Clone {
        self.values.iter()
    }
}

pub use crate::signal::special::{f_cdf, f_quantile, f_sf, inc_beta, ln_gamma, t_two_sided_p};

/// Result of the F-test of a current variance against a baseline variance.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct VarianceTest {
    /// s_cur² / s_base².
    pub f_statistic: f64,
    /// One-sided p-value of an increase: P(F ≥ f | equal variances).
    pub p_increase: f64,
    /// Two-sided p-value: 2·min(P(F ≤ f), P(F ≥ f)).
    pub p_two_sided: f64,
    /// 95 % confidence interval of the std ratio σ_cur/σ_base (None when not computed).
    pub std_ratio_ci95: Option<[f64; 2]>,
}

/// F-test of `cur` against `base` (both need n ≥ 2 and a positive baseline variance); the
/// confidence interval (two quantile searches) only when `with_ci`.
pub fn variance_test(cur: &Summary, base: &Summary, with_ci: bool) -> Option<VarianceTest> {
    if cur.n < 2 || base.n < 2 || !(base.std > 0.0) {
        return None;
    }
    let (d1, d2) = ((cur.n - 1) as f64, (base.n - 1) as f64);
    let f = (cur.std / base.std).powi(2);
    let upper = f_sf(f, d1, d2);
    let lower = f_cdf(f, d1, d2);
    // Var ratio CI: [f / F_{0.975}(d1,d2), f / F_{0.025}(d1,d2)].
    let (q_hi, q_lo) = if with_ci {
        (f_quantile(0.975, d1, d2), f_quantile(0.025, d1, d2))
    } else {
        (f64::NAN, f64::NAN)
    };
    Some(VarianceTest {
        f_statistic: f,
        p_increase: upper,
        p_two_sided: (2.0 * upper.min(lower)).min(1.0),
        std_ratio_ci95: with_ci.then(|| [(f / q_hi).sqrt(), (f / q_lo).sqrt()]),
    })
}

/// Σ (x − mean)⁴ over `values`: the fourth-moment sum the kurtosis-robust variance test pools.
pub fn central_m4<'a>(values: impl Iterator<Item = &'a f64>, mean: f64) -> f64 {
    values.map(|x| (x - mean).powi(4)).sum()
}

/// A kurtosis-robust test of an increase of variance: the F-test with its degrees of freedom
/// scaled down by the pooled kurtosis (Box & Andersen 1955, "Permutation theory in the
/// derivation of robust criteria and the study of departures from assumption", JRSS B 17:1–34),
/// with the kurtosis pooled as in Layard's test (Layard 1973, "Robust large-sample tests for
/// homogeneity of variances", JASA 68:195–198).
///
/// The F-test assumes normal data: its p-value comes from Var(ln s²) ≈ 2/(n − 1), but for a
/// distribution with excess kurtosis γ₂ the variance is ≈ (2 + γ₂)/(n − 1) (Box 1953), so on
/// heavy-tailed data — one gross outlier in a 200-vehicle window is enough — the F-test's
/// p-values are far too small. Here γ̂ = N Σ₄ / (Σ₂)² − 3 is pooled over both samples, each
/// about its own mean (N = n_cur + n_base; Σ₂, Σ₄ the summed 2nd and 4th central-moment sums),
/// τ̂² = max(2, 2 + (1 − 2/N) γ̂), and the p-value is the F distribution's upper tail at
/// F = s²_cur/s²_base with both degrees of freedom multiplied by k = 2/τ̂² ≤ 1. For light or
/// normal tails k = 1 and the test *is* the F-test (a light-tailed estimate never makes it less
/// conservative: a window's kurtosis is too noisy to trust in that direction); for heavy tails
/// the test widens as Var(ln s²) does. `z` is Layard's large-sample statistic
/// ln F / √(τ̂² (1/(n_cur − 1) + 1/(n_base − 1))), reported for reference.
///
/// `cur_m4` / `base_m4` are the samples' Σ (x − mean)⁴ ([`central_m4`]); a baseline without
/// one (a state saved before the fourth moment was kept) pools the current window alone.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct RobustVarianceTest {
    /// Pooled excess kurtosis γ̂.
    pub pooled_excess_kurtosis: f64,
    /// The degrees-of-freedom factor k = 2/τ̂² (1 for normal or light tails).
    pub dof_factor: f64,
    /// Layard's z statistic.
    pub z: f64,
    /// One-sided p-value of an increase.
    pub p_increase: f64,
}

/// The kurtosis-robust test of `cur` against `base` (see [`RobustVarianceTest`]); needs n ≥ 2
/// on both sides and positive variances.
pub fn robust_variance_test(
    cur: &Summary,
    cur_m4: f64,
    base: &Summary,
    base_m4: Option<f64>,
) -> Option<RobustVarianceTest> {
    if cur.n < 2 || base.n < 2 || !(base.std > 0.0) || !(cur.std > 0.0) || !cur_m4.is_finite() {
        return None;
    }
    let (nc, nb) = (cur.n as f64, base.n as f64);
    let m2c = cur.std * cur.std * (nc - 1.0);
    let m2b = base.std * base.std * (nb - 1.0);
    let (n, s2, s4) = match base_m4.filter(|m| m.is_finite()) {
        Some(m4b) => (nc + nb, m2c + m2b, cur_m4 + m4b),
        None => (nc, m2c, cur_m4),
    };
    let gamma = n * s4 / (s2 * s2) - 3.0;
    let tau2 = (2.0 + (1.0 - 2.0 / n) * gamma).max(2.0);
    let k = 2.0 / tau2;
    let f = (cur.std / base.std).powi(2);
    let (d1, d2) = (nc - 1.0, nb - 1.0);
    Some(RobustVarianceTest {
        pooled_excess_kurtosis: gamma,
        dof_factor: k,
        z: f.ln() / (tau2 * (1.0 / d1 + 1.0 / d2)).sqrt(),
        p_increase: f_sf(f, k * d1, k * d2),
    })
}

/// Welch's t-test of the difference of two means.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct MeanTest {
    pub t_statistic: f64,
    /// Welch–Satterthwaite degrees of freedom.
    pub dof: f64,
    /// Two-sided p-value.
    pub p_two_sided: f64,
}

/// Welch's t-test of `cur.mean` against `base.mean`.
pub fn mean_test(cur: &Summary, base: &Summary) -> Option<MeanTest> {
    if cur.n < 2 || base.n < 2 {
        return None;
    }
    let vc = cur.std * cur.std / cur.n as f64;
    let vb = base.std * base.std / base.n as f64;
    let se2 = vc + vb;
    if !(se2 > 0.0) {
        return None;
    }
    let t = (cur.mean - base.mean) / se2.sqrt();
    let dof = se2 * se2
        / (vc * vc / (cur.n - 1) as f64 + vb * vb / (base.n - 1) as f64).max(f64::MIN_POSITIVE);
    Some(MeanTest {
        t_statistic: t,
        dof,
        p_two_sided: t_two_sided_p(t, dof),
    })
}

/// An ordinary least-squares line y = intercept + slope·x.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct LineFit {
    pub slope: f64,
    pub intercept: f64,
    /// Coefficient of determination (1 − SS_res/SS_tot); 1 when every y is equal.
    pub r_squared: f64,
    /// Points used.
    pub n: usize,
}

/// Least-squares line through `points` (x, y); needs two distinct x.
pub fn fit_line(points: &[(f64, f64)]) -> Option<LineFit> {
    let n = points.len();
    if n < 2 {
        return None;
    }
    let nf = n as f64;
    let mx = points.iter().map(|p| p.0).sum::<f64>() / nf;
    let my = points.iter().map(|p| p.1).sum::<f64>() / nf;
    let sxx: f64 = points.iter().map(|p| (p.0 - mx).powi(2)).sum();
    let sxy: f64 = points.iter().map(|p| (p.0 - mx) * (p.1 - my)).sum();
    let syy: f64 = points.iter().map(|p| (p.1 - my).powi(2)).sum();
    if !(sxx > 0.0) {
        return None;
    }
    let slope = sxy / sxx;
    let intercept = my - slope * mx;
    let r_squared = if syy > 0.0 {
        sxy * sxy / (sxx * syy)
    } else {
        1.0
    };
    Some(LineFit {
        slope,
        intercept,
        r_squared,
        n,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{RngExt, SeedableRng, rngs::StdRng};

    #[test]
    fn rolling_matches_two_pass_on_the_same_window() {
        // Reference: the textbook two-pass mean and (n − 1) variance of the last 50 values.
        let mut rng = StdRng::seed_from_u64(7);
        let mut w = RollingWindow::new(50);
        let mut all = Vec::new();
        for i in 0..537 {
            let x: f64 = 1000.0 + 30.0 * rng.random::<f64>() + (i as f64 * 0.1).sin();
            w.push(x, 20.0);
            all.push(x);
            let tail = &all[all.len().saturating_sub(50)..];
            let m = tail.iter().sum::<f64>() / tail.len() as f64;
            let s = w.summary();
            assert_eq!(s.n, tail.len());
            assert!((s.mean - m).abs() < 1e-9, "mean at {i}");
            if tail.len() > 1 {
                let v = tail.iter().map(|x| (x - m).powi(2)).sum::<f64>() / (tail.len() - 1) as f64;
                assert!((s.std - v.sqrt()).abs() < 1e-9 * v.sqrt(), "std at {i}");
            }
        }
    }

    #[test]
    fn welford_is_stable_near_1e5_with_small_spread() {
        // Values 1e5 + {0.001·k}: exact std of 0..n−1 scaled by 1e-3 is
        // 1e-3·sqrt(n(n+1)/12) for n = 200 → 1e-3·sqrt(3350) = 0.057879184...
        // The naive Σx² − n·x̄² formula loses every digit here (1e10 · 2^-52 ≈ 2e-6 ≫ the
        // needed relative 1e-9); the rolling Welford keeps 1e-7 relative over 10 000 updates.
        let mut w = RollingWindow::new(200);
        for _rep in 0..50 {
            for k in 0..200 {
                w.push(1e5 + 1e-3 * k as f64, 20.0);
            }
        }
        let expected = 1e-3 * (200.0_f64 * 201.0 / 12.0).sqrt();
        let s = w.summary();
        assert!(
            (s.std - expected).abs() < 1e-7 * expected,
            "{} vs {expected}",
            s.std
        );
        // Mid-cycle (no recompute just happened): the window is still a permutation of the
        // same 200 values, so the std must not move.
        for k in 0..37 {
            w.push(1e5 + 1e-3 * k as f64, 20.0);
        }
        let s = w.summary();
        assert!(
            (s.std - expected).abs() < 1e-7 * expected,
            "{} vs {expected}",
            s.std
        );
    }

    #[test]
    fn incomplete_beta_known_values() {
        // I_0.5(a, a) = 0.5 by symmetry.
        for a in [0.5, 1.0, 2.5, 10.0, 150.0] {
            assert!((inc_beta(a, a, 0.5) - 0.5).abs() < 1e-12, "a = {a}");
        }
        // I_x(1, 1) = x; I_x(a, 1) = x^a; I_x(1, b) = 1 − (1 − x)^b.
        assert!((inc_beta(1.0, 1.0, 0.3) - 0.3).abs() < 1e-14);
        assert!((inc_beta(3.0, 1.0, 0.4) - 0.064).abs() < 1e-14);
        assert!((inc_beta(1.0, 4.0, 0.2) - (1.0 - 0.8f64.powi(4))).abs() < 1e-14);
        // I_x(2, 2) = 3x² − 2x³ → at 0.3: 0.27 − 0.054 = 0.216.
        assert!((inc_beta(2.0, 2.0, 0.3) - 0.216).abs() < 1e-14);
    }

    #[test]
    fn f_distribution_matches_tables() {
        // Tabulated upper 5 % critical values (e.g. NIST/SEMATECH e-Handbook table 1.3.6.7.2):
        // F_0.95(10, 10) = 2.978, F_0.95(5, 20) = 2.711, F_0.95(1, 30) = 4.171; upper 1 %:
        // F_0.99(10, 10) = 4.849.
        for (p, d1, d2, tab) in [
            (0.95, 10.0, 10.0, 2.978),
            (0.95, 5.0, 20.0, 2.711),
            (0.95, 1.0, 30.0, 4.171),
            (0.99, 10.0, 10.0, 4.849),
        ] {
            let q = f_quantile(p, d1, d2);
            assert!(
                (q - tab).abs() < 6e-4,
                "F_{p}({d1},{d2}) = {q}, table {tab}"
            );
            assert!((f_cdf(tab, d1, d2) - p).abs() < 2e-4);
        }
        // F(2, d2) has a closed-form CDF: 1 − (1 + 2f/d2)^(−d2/2).
        let (f, d2) = (1.7_f64, 9.0_f64);
        let exact = 1.0 - (1.0 + 2.0 * f / d2).powf(-d2 / 2.0);
        assert!((f_cdf(f, 2.0, d2) - exact).abs() < 1e-13);
        assert!((f_sf(f, 2.0, d2) - (1.0 - exact)).abs() < 1e-13);
    }

    #[test]
    fn student_t_matches_tables() {
        // t_0.975(10) = 2.228 (two-sided p = 0.05); t_0.995(30) = 2.750 (p = 0.01). With one
        // dof t is Cauchy: P(|T| ≥ 1) = 0.5 exactly.
        assert!((t_two_sided_p(2.228, 10.0) - 0.05).abs() < 1e-4);
        assert!((t_two_sided_p(2.750, 30.0) - 0.01).abs() < 1e-4);
        assert!((t_two_sided_p(1.0, 1.0) - 0.5).abs() < 1e-12);
    }

    #[test]
    fn variance_test_interval_brackets_the_ratio() {
        // n = 11 each (dof 10, 10): the ratio sqrt(2.978) ≈ 1.7257 is exactly at the one-sided
        // 5 % level, so p_increase ≈ 0.05; the 95 % CI of the std ratio is
        // ratio · [1/sqrt(F_0.975), sqrt(F_0.975)] with F_0.975(10,10) = 3.717 (table).
        let base = Summary {
            n: 11,
            mean: 0.0,
            std: 1.0,
        };
        let cur = Summary {
            n: 11,
            mean: 0.0,
            std: 2.978f64.sqrt(),
        };
        let t = variance_test(&cur, &base, true).unwrap();
        assert!((t.p_increase - 0.05).abs() < 2e-4);
        let r = 2.978f64.sqrt();
        let ci = t.std_ratio_ci95.unwrap();
        assert!((ci[0] - r / 3.717f64.sqrt()).abs() < 1e-3);
        assert!((ci[1] - r * 3.717f64.sqrt()).abs() < 1e-3);
    }

    #[test]
    fn robust_variance_test_by_hand() {
        // cur = {−3, 0, 0, 0, 3}: mean 0, Σ₂ = 18, Σ₄ = 162, s² = 4.5; base = {−1, 0, 1}: Σ₂ = 2,
        // Σ₄ = 2, s² = 1. Pooled over N = 8: γ̂ = 8·164/20² − 3 = 0.28; τ̂² = 2 + (1 − 2/8)·0.28 =
        // 2.21, k = 2/2.21; z = ln 4.5 / √(2.21·(1/4 + 1/2)) = 1.504077/1.287439 = 1.168271;
        // p = P(F(4k, 2k) ≥ 4.5) = 0.2078163 (mpmath betainc, 30 digits; the plain F-test's
        // P(F(4, 2) ≥ 4.5) is 0.19).
        let cur = Summary {
            n: 5,
            mean: 0.0,
            std: 4.5f64.sqrt(),
        };
        let base = Summary {
            n: 3,
            mean: 0.0,
            std: 1.0,
        };
        let m4c = central_m4([-3.0, 0.0, 0.0, 0.0, 3.0].iter(), 0.0);
        assert_eq!(m4c, 162.0);
        let t = robust_variance_test(&cur, m4c, &base, Some(2.0)).unwrap();
        assert!((t.pooled_excess_kurtosis - 0.28).abs() < 1e-12);
        assert!((t.dof_factor - 2.0 / 2.21).abs() < 1e-12);
        assert!((t.z - 1.168271).abs() < 1e-6, "{}", t.z);
        assert!((t.p_increase - 0.2078163).abs() < 1e-6, "{}", t.p_increase);
        // Light tails leave the F-test as it is: cur = {−2, 0, 2} against the same base pools
        // γ̂ = 6·34/10² − 3 = −0.96, k = 1, and P(F(2, 2) ≥ 4) = 1/(1 + 4) = 0.2 exactly.
        let cur = Summary {
            n: 3,
            mean: 0.0,
            std: 2.0,
        };
        let m4c = central_m4([-2.0, 0.0, 2.0].iter(), 0.0);
        let t = robust_variance_test(&cur, m4c, &base, Some(2.0)).unwrap();
        assert!((t.pooled_excess_kurtosis + 0.96).abs() < 1e-12);
        assert_eq!(t.dof_factor, 1.0);
        assert!((t.p_increase - 0.2).abs() < 1e-12, "{}", t.p_increase);
        // Without a baseline fourth moment the window alone: N = 5, γ̂ = 5·162/18² − 3 = −0.5.
        let cur = Summary {
            n: 5,
            mean: 0.0,
            std: 4.5f64.sqrt(),
        };
        let t = robust_variance_test(&cur, 162.0, &base, None).unwrap();
        assert!((t.pooled_excess_kurtosis + 0.5).abs() < 1e-12);
        assert_eq!(t.dof_factor, 1.0);
    }

    /// Fraction of `reps` pairs (n_cur, n_base) of equal-variance samples drawn by `draw` that
    /// each test calls an increase at level `alpha`: (F-test, robust test).
    fn false_positive_rates(
        draw: &mut dyn FnMut() -> f64,
        reps: usize,
        (nc, nb): (usize, usize),
        alpha: f64,
    ) -> (f64, f64) {
        let (mut f_hits, mut r_hits) = (0, 0);
        for _ in 0..reps {
            let c: Vec<f64> = (0..nc).map(|_| draw()).collect();
            let b: Vec<f64> = (0..nb).map(|_| draw()).collect();
            let (wc, wb) = (
                Welford::from_values(c.iter()),
                Welford::from_values(b.iter()),
            );
            let (sc, sb) = (wc.summary(), wb.summary());
            if variance_test(&sc, &sb, false).unwrap().p_increase <= alpha {
                f_hits += 1;
            }
            let r = robust_variance_test(
                &sc,
                central_m4(c.iter(), sc.mean),
                &sb,
                Some(central_m4(b.iter(), sb.mean)),
            )
            .unwrap();
            if r.p_increase <= alpha {
                r_hits += 1;
            }
        }
        (f_hits as f64 / reps as f64, r_hits as f64 / reps as f64)
    }

    #[test]
    fn robust_variance_test_holds_its_level_on_heavy_tails() {
        // Equal variances, the monitor's window sizes (200 current, 300 baseline), one-sided
        // α = 1 %, 4000 replicates (binomial s.e. of a 1 % rate: 0.16 pp).
        let mut rng = StdRng::seed_from_u64(11);
        let mut normal = move || {
            // Box–Muller.
            let (u1, u2): (f64, f64) = (rng.random::<f64>().max(1e-300), rng.random());
            (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
        };
        // Normal data: both tests near the nominal 1 %.
        let (f, r) = false_positive_rates(&mut normal, 4000, (200, 300), 0.01);
        eprintln!("normal data, α = 1 %: F-test {f:.4}, robust {r:.4}");
        assert!((0.004..0.018).contains(&f), "F-test on normal data: {f}");
        assert!(
            (0.004..0.018).contains(&r),
            "robust test on normal data: {r}"
        );
        // Contaminated normal, 95 % N(0, 1) + 5 % N(0, 3²): kurtosis 3·(0.95 + 0.05·81)/
        // (0.95 + 0.05·9)² = 7.653, excess γ₂ = 4.65. Box (1953): Var(ln s²) is (2 + γ₂)/2 =
        // 3.33 times the normal one, so the F-test's 2.326σ critical value sits at
        // 2.326/√3.33 = 1.27σ of the true spread: an actual level near 10 %. Layard's test
        // estimates γ₂ and stays near 1 % (small-sample kurtosis estimates are biased low, so
        // somewhat above).
        let mut rng = StdRng::seed_from_u64(12);
        let mut contaminated = move || {
            let (u1, u2): (f64, f64) = (rng.random::<f64>().max(1e-300), rng.random());
            let z = (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos();
            if rng.random::<f64>() < 0.05 {
                3.0 * z
            } else {
                z
            }
        };
        let (f, r) = false_positive_rates(&mut contaminated, 4000, (200, 300), 0.01);
        eprintln!("contaminated normal, α = 1 %: F-test {f:.4}, robust {r:.4}");
        assert!(
            f > 0.06,
            "the F-test should be far above its level here: {f}"
        );
        assert!(r < 0.025, "the robust test should stay near 1 %: {r}");
    }

    #[test]
    fn line_fit_on_hand_data() {
        // y = 2 + 0.5 x exactly → slope 0.5, intercept 2, R² = 1.
        let pts: Vec<(f64, f64)> = (0..5).map(|i| (i as f64, 2.0 + 0.5 * i as f64)).collect();
        let f = fit_line(&pts).unwrap();
        assert!((f.slope - 0.5).abs() < 1e-14 && (f.intercept - 2.0).abs() < 1e-14);
        assert!((f.r_squared - 1.0).abs() < 1e-14);
        // (1,1),(2,3),(3,2): x̄ = 2, ȳ = 2, Sxy = 1, Sxx = 2, Syy = 2 → slope 0.5,
        // intercept 1, R² = 1²/(2·2) = 0.25 (by hand).
        let f = fit_line(&[(1.0, 1.0), (2.0, 3.0), (3.0, 2.0)]).unwrap();
        assert!((f.slope - 0.5).abs() < 1e-14);
        assert!((f.intercept - 1.0).abs() < 1e-14);
        assert!((f.r_squared - 0.25).abs() < 1e-14);
    }
}
