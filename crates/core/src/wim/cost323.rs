//! COST 323 accuracy evaluation of a WIM system against static reference weights.
//!
//! The COST 323 European WIM specification (Jacob et al., 1999/2002) classifies a system per
//! criterion (gross weight, group of axles, single axle, axle of a group) by a tolerance δ: a class
//! is met when the confidence interval [−δ, +δ] holds the relative errors with a probability π of
//! at least π₀. Both follow the specification's accuracy-calculation sheet:
//!
//! * π₀ = 2·Φ(u/k_env − t_{ν,0.975}/√n) − 1, with u = 2.675 (r1, full repeatability), 2.36 (r2,
//!   extended repeatability), 2.155 (RR1, limited reproducibility), 2.0 (RR2, full
//!   reproducibility), k_env = 1, 1.05, 1.1 for environment I, II, III, ν = n − 1, and t the
//!   Student quantile (the sheet's `TINV(0.05; n−1)`).
//! * π(δ) = 1 − T_ν((δ − m)/s − t_{ν,0.975}/√n) − T_ν((δ + m)/s − t_{ν,0.975}/√n), with m and
//!   s the sample mean and standard deviation of the relative errors and T_ν the upper tail of
//!   Student's t (the sheet's `TDIST(·; n−1; 1)`).
//!
//! The tolerance table is the specification's (see /work/shared/reference/field-and-tools.md).
//! Speed and axle spacing have no class in this table; their error statistics are reported.

use super::WimError;
use serde::{Deserialize, Serialize};

/// Test plan of a COST 323 test (how the test trucks repeat).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum TestPlan {
    /// r1: full repeatability (one truck, many passes, same conditions).
    R1,
    /// r2: extended repeatability (a few trucks, many passes).
    R2,
    /// RR1: limited reproducibility (a small fleet of trucks, varied loads).
    RR1,
    /// RR2: full reproducibility (a sample of the traffic flow).
    RR2,
}

/// Environmental conditions of the test.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum EnvironmentalConditions {
    /// I: environmental repeatability (hours).
    I,
    /// II: limited environmental reproducibility (days).
    II,
    /// III: full environmental reproducibility (a year of seasons).
    III,
}

/// The weight criteria of the tolerance table.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum Criterion {
    GrossWeight,
    GroupOfAxles,
    SingleAxle,
    AxleOfGroup,
}

/// Class names and tolerances δ (%) per criterion, best class first.
pub const CLASSES: [(&str, [f64; 4]); 6] = [
    ("A(5)", [5.0, 7.0, 8.0, 10.0]),
    ("B+(7)", [7.0, 10.0, 11.0, 14.0]),
    ("B(10)", [10.0, 13.0, 15.0, 20.0]),
    ("C(15)", [15.0, 18.0, 20.0, 25.0]),
    ("D+(20)", [20.0, 23.0, 25.0, 30.0]),
    ("D(25)", [25.0, 28.0, 30.0, 35.0]),
];

impl Criterion {
    fn column(self) -> usize {
        match self {
            Criterion::GrossWeight => 0,
            Criterion::GroupOfAxles => 1,
            Criterion::SingleAxle => 2,
            Criterion::AxleOfGroup => 3,
        }
    }

    /// Tolerance δ (%) of class index `k` in [`CLASSES`].
    pub fn tolerance_pct(self, k: usize) -> f64 {
        CLASSES[k].1[self.column()]
    }
}

/// Mean, standard deviation and count of a set of relative errors (%).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct ErrorStats {
    pub n: usize,
    pub mean_pct: f64,
    pub std_pct: f64,
}

impl ErrorStats {
    /// Statistics of relative errors given in percent (sample std, n − 1).
    pub fn of(errors_pct: &[f64]) -> Option<Self> {
        let n = errors_pct.len();
        if n < 2 || errors_pct.iter().any(|e| !e.is_finite()) {
            return None;
        }
        let mean = errors_pct.iter().sum::<f64>() / n as f64;
        let var = errors_pct
            .iter()
            .map(|e| (e - mean) * (e - mean))
            .sum::<f64>()
            / (n - 1) as f64;
        Some(Self {
            n,
            mean_pct: mean,
            std_pct: var.sqrt(),
        })
    }
}

/// The class a criterion reaches.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CriterionResult {
    pub criterion: Criterion,
    pub stats: ErrorStats,
    /// Required confidence level π₀ (0–1).
    pub pi0: f64,
    /// Smallest δ (%) with π(δ) ≥ π₀.
    pub delta_min_pct: f64,
    /// Best class of the table met, `None` when even D(25) fails ("E").
    pub class: Option<String>,
    /// π at the tolerance of that class.
    pub pi_at_class: Option<f64>,
}

/// Required confidence level π₀ for `n` vehicles under `plan` and `env`.
pub fn pi0(n: usize, plan: TestPlan, env: EnvironmentalConditions) -> Result<f64, WimError> {
    if n < 2 {
        return Err(WimError::Cost323(format!(
            "needs at least 2 values, got {n}"
        )));
    }
    let u = match plan {
        TestPlan::R1 => 2.675,
        TestPlan::R2 => 2.36,
        TestPlan::RR1 => 2.155,
        TestPlan::RR2 => 2.0,
    };
    let k = match env {
        EnvironmentalConditions::I => 1.0,
        EnvironmentalConditions::II => 1.05,
        EnvironmentalConditions::III => 1.1,
    };
    let nu = (n - 1) as f64;
    Ok(2.0 * normal_cdf(u / k - student_t_quantile(0.975, nu) / (n as f64).sqrt()) - 1.0)
}

/// Confidence level π that [−δ, δ] (%) holds the errors with statistics `st`.
pub fn pi(st: &ErrorStats, delta_pct: f64) -> f64 {
    let nu = (st.n - 1) as f64;
    let c = student_t_quantile(0.975, nu) / (st.n as f64).sqrt();
    let s = st.std_pct.max(1e-12);
    let a = (delta_pct - st.mean_pct) / s - c;
    let b = (delta_pct + st.mean_pct) / s - c;
    1.0 - student_t_sf(a, nu) - student_t_sf(b, nu)
}

/// Classify one criterion.
pub fn classify(
    criterion: Criterion,
    errors_pct: &[f64],
    plan: TestPlan,
    env: EnvironmentalConditions,
) -> Result<CriterionResult, WimError> {
    let stats = ErrorStats::of(errors_pct).ok_or_else(|| {
        WimError::Cost323(format!("{criterion:?}: needs at least 2 finite errors"))
    })?;
    let p0 = pi0(stats.n, plan, env)?;
    // π(δ) rises monotonically with δ: bisection for δ_min.
    let (mut lo, mut hi) = (0.0, 1000.0);
    if pi(&stats, hi) < p0 {
        lo = hi;
    } else {
        for _ in 0..100 {
            let mid = 0.5 * (lo + hi);
            if pi(&stats, mid) >= p0 {
                hi = mid
            } else {
                lo = mid
            }
        }
    }
    let best = (0..CLASSES.len()).find(|&k| pi(&stats, criterion.tolerance_pct(k)) >= p0);
    Ok(CriterionResult {
        criterion,
        stats,
        pi0: p0,
        delta_min_pct: hi.max(lo),
        class: best.map(|k| CLASSES[k].0.to_string()),
        pi_at_class: best.map(|k| pi(&stats, criterion.tolerance_pct(k))),
    })
}

pub(crate) use crate::signal::special::{normal_cdf, student_t_quantile, student_t_sf};

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn special_functions_match_tables_and_closed_forms() {
        // Φ(1) = 0.841344746, Φ(1.96) = 0.975002105 (normal tables).
        assert!((normal_cdf(1.0) - 0.841_344_746).abs() < 2e-7);
        assert!((normal_cdf(1.96) - 0.975_002_105).abs() < 2e-7);
        // ν = 1 is Cauchy: P(T > 1) = 1/4. ν = 2: P(T ≤ t) = 1/2 + t/(2√(2 + t²)).
        assert!((student_t_sf(1.0, 1.0) - 0.25).abs() < 1e-10);
        let t: f64 = 1.7;
        assert!(
            (1.0 - student_t_sf(t, 2.0) - (0.5 + t / (2.0 * (2.0 + t * t).sqrt()))).abs() < 1e-10
        );
        // t tables: t(0.975; 9) = 2.262157, t(0.975; 29) = 2.045230.
        assert!((student_t_quantile(0.975, 9.0) - 2.262_157).abs() < 1e-5);
        assert!((student_t_quantile(0.975, 29.0) - 2.045_230).abs() < 1e-5);
    }

    #[test]
    fn pi0_hand_values() {
        // r1, environment I, n = 10: 2Φ(2.675 − 2.262157/√10) − 1 = 2Φ(1.959645) − 1 = 0.94996.
        assert!(
            (pi0(10, TestPlan::R1, EnvironmentalConditions::I).unwrap() - 0.949_96).abs() < 5e-5
        );
        // RR2, environment III, n = 30: 2Φ(2/1.1 − 2.045230/√30) − 1 = 2Φ(1.444766) − 1 = 0.85147.
        assert!(
            (pi0(30, TestPlan::RR2, EnvironmentalConditions::III).unwrap() - 0.851_47).abs() < 5e-5
        );
        assert!(pi0(1, TestPlan::R1, EnvironmentalConditions::I).is_err());
    }

    #[test]
    fn pi_matches_closed_form_for_three_vehicles() {
        // n = 3 → ν = 2, where the t CDF is closed form; t(0.975; 2) = 4.302653.
        let st = ErrorStats {
            n: 3,
            mean_pct: 1.0,
            std_pct: 2.0,
        };
        let c = 4.302_653 / 3f64.sqrt();
        let cdf2 = |t: f64| 0.5 + t / (2.0 * (2.0 + t * t).sqrt());
        let a = (10.0 - 1.0) / 2.0 - c;
        let b = (10.0 + 1.0) / 2.0 - c;
        let expected = cdf2(a) - (1.0 - cdf2(b)); // = 0.862017 by hand
        assert!((pi(&st, 10.0) - expected).abs() < 1e-6);
        assert!((expected - 0.862_017).abs() < 1e-5);
    }

    #[test]
    fn classification_of_a_hand_example() {
        // 30 errors: mean 0.5 %, std ≈ 1.5 %. π at δ = 5: a = 4.5/1.5 − 0.3734 = 2.627,
        // b = 5.5/1.5 − 0.3734 = 3.293 → π ≈ 1 − 0.0068 − 0.0013 ≈ 0.992 ≥ π₀(RR2, I, 30) = 0.8962.
        let errors: Vec<f64> = (0..30)
            .map(|i| 0.5 + 1.5 * ((i as f64 - 14.5) / 8.80341))
            .collect();
        let st = ErrorStats::of(&errors).unwrap();
        assert!((st.mean_pct - 0.5).abs() < 1e-12 && (st.std_pct - 1.5).abs() < 1e-4);
        let r = classify(
            Criterion::GrossWeight,
            &errors,
            TestPlan::RR2,
            EnvironmentalConditions::I,
        )
        .unwrap();
        assert_eq!(r.class.as_deref(), Some("A(5)"));
        assert!((r.pi0 - 0.8962).abs() < 1e-3, "{}", r.pi0);
        assert!(
            (r.pi_at_class.unwrap() - 0.992).abs() < 2e-3,
            "{:?}",
            r.pi_at_class
        );
        // δ_min solves π(δ_min) = π₀.
        assert!((pi(&st, r.delta_min_pct) - r.pi0).abs() < 1e-9);
        // A spread of 6 % fails A(5) and B+(7) on gross weight.
        let wide: Vec<f64> = errors.iter().map(|e| 4.0 * (e - 0.5)).collect();
        let r = classify(
            Criterion::GrossWeight,
            &wide,
            TestPlan::RR2,
            EnvironmentalConditions::I,
        )
        .unwrap();
        assert!(
            !matches!(r.class.as_deref(), Some("A(5)") | Some("B+(7)")),
            "{:?}",
            r.class
        );
    }
}
