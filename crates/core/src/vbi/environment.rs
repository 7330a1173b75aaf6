//! Internal deck temperature over time: a seasonal and a daily cycle, plus slow weather.
//!
//! Temperature changes the deck's modulus (`config::Bridge::modulus_at`) and is seed-000's field
//! proxy for a stiffness change, so every simulated crossing needs the internal deck temperature
//! at its time. The internal temperature of a concrete deck lags and damps the air temperature;
//! seed-000's Šentvid culvert spans roughly 6–44 °C over 2014 (Fig. 16). We model it as
//!
//! T(t) = T_mean + A_year·cos(2π(d − d_warm)/365.25) + A_day·cos(2π(h − h_warm)/24) + W(t),
//!
//! where W is a smooth random "weather" component: independent N(0, σ_w) values on a lattice of
//! nodes one correlation time τ apart, each a hash of (seed, node index), joined by a cubic
//! Catmull–Rom spline. W is a pure function of t, so the same t gives the same value regardless
//! of call order, and it costs a few hashes per call.
// `!(x >= 0.0)` is deliberate throughout: unlike `x < 0.0` it also rejects NaN.
#![allow(clippy::neg_cmp_op_on_partial_ord)]

use std::f64::consts::TAU;

use crate::config::simulator::EnvironmentConfig;
use crate::model::NS_PER_S;
use crate::vbi::road::mix_seed;

/// Deterministic deck-temperature model.
#[derive(Debug, Clone)]
pub struct Environment {
    cfg: EnvironmentConfig,
    seed: u64,
}

impl Environment {
    pub fn new(cfg: &EnvironmentConfig, seed: u64) -> Self {
        Self {
            cfg: cfg.clone(),
            seed: mix_seed(seed, 0x7E3A),
        }
    }

    /// Internal deck temperature, °C, at `t_ns` (ns since the Unix epoch).
    pub fn temperature_c(&self, t_ns: i64) -> f64 {
        self.cycles_c(t_ns) + self.weather_c(t_ns)
    }

    /// The deterministic seasonal + daily part, °C.
    pub fn cycles_c(&self, t_ns: i64) -> f64 {
        let t_s = t_ns.div_euclid(NS_PER_S) as f64 + t_ns.rem_euclid(NS_PER_S) as f64 * 1e-9;
        let day = t_s / 86400.0;
        let day_of_year = day.rem_euclid(365.25);
        let hour = (t_s / 3600.0).rem_euclid(24.0);
        let c = &self.cfg;
        c.annual_mean_c
            + c.annual_amplitude_c * (TAU * (day_of_year - c.warmest_day) / 365.25).cos()
            + c.daily_amplitude_c * (TAU * (hour - c.warmest_hour) / 24.0).cos()
    }

    /// The random weather component W(t), °C (0 when `weather_std_c` = 0).
    pub fn weather_c(&self, t_ns: i64) -> f64 {
        let c = &self.cfg;
        if c.weather_std_c <= 0.0 || !(c.weather_correlation_days > 0.0) {
            return 0.0;
        }
        let step_ns = c.weather_correlation_days * 86400.0 * NS_PER_S as f64;
        let u = t_ns as f64 / step_ns;
        let k = u.floor();
        let f = u - k;
        let k = k as i64;
        let p = |i: i64| self.node(k + i);
        let (p0, p1, p2, p3) = (p(-1), p(0), p(1), p(2));
        // Catmull–Rom: passes through the nodes with C¹ continuity.
        let f2 = f * f;
        let f3 = f2 * f;
        let w = 0.5
            * (2.0 * p1
                + (p2 - p0) * f
                + (2.0 * p0 - 5.0 * p1 + 4.0 * p2 - p3) * f2
                + (3.0 * (p1 - p2) + p3 - p0) * f3);
        c.weather_std_c * w
    }

    /// Standard-normal value of lattice node `k` (Box–Muller on two hashed uniforms).
    fn node(&self, k: i64) -> f64 {
        let h1 = mix_seed(self.seed, k as u64);
        let h2 = mix_seed(h1, 0xB0C5);
        let u1 = ((h1 >> 11) as f64 + 0.5) / (1u64 << 53) as f64;
        let u2 = (h2 >> 11) as f64 / (1u64 << 53) as f64;
        (-2.0 * u1.ln()).sqrt() * (TAU * u2).cos()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const DAY_NS: i64 = 86400 * NS_PER_S;

    #[test]
    fn cycles_match_the_closed_form() {
        // Default: 25 + 15·cos(2π(d − 200)/365.25) + 4·cos(2π(h − 16)/24); at day 200, 16:00
        // both cosines are 1 → 44 °C; half a year and 12 h later both are −1 → 6 °C.
        let cfg = EnvironmentConfig::default();
        let e = Environment::new(&cfg, 1);
        // (the 16 h offset moves the seasonal term by 2π·(2/3)/365.25: included below).
        let t = 200 * DAY_NS + 16 * 3600 * NS_PER_S;
        let want = 25.0 + 15.0 * (TAU * (2.0 / 3.0) / 365.25).cos() + 4.0;
        assert!((e.temperature_c(t) - want).abs() < 1e-9 && (want - 44.0).abs() < 2e-3);
        // 183.5 days later at 04:00 (16 h + 12 h): the daily term is −4 exactly.
        let d2 = 200.0 + 16.0 / 24.0 + 183.5;
        let t2 = (d2 * 86400.0 * 1e9) as i64;
        let want2 = 25.0 + 15.0 * (TAU * (d2 - 200.0) / 365.25).cos() - 4.0;
        let v = e.temperature_c(t2);
        assert!(
            (v - want2).abs() < 1e-6 && (want2 - 6.0).abs() < 1e-2,
            "{v} vs {want2}"
        );
    }

    #[test]
    fn weather_is_a_smooth_deterministic_function_of_time() {
        let cfg = EnvironmentConfig {
            weather_std_c: 2.0,
            ..EnvironmentConfig::default()
        };
        let a = Environment::new(&cfg, 9);
        let b = Environment::new(&cfg, 9);
        let c = Environment::new(&cfg, 10);
        let ts: Vec<i64> = (0..2000)
            .map(|k| k * 3 * 3600 * NS_PER_S + 1_388_534_400 * NS_PER_S)
            .collect();
        let fwd: Vec<f64> = ts.iter().map(|&t| a.weather_c(t)).collect();
        let back: Vec<f64> = ts.iter().rev().map(|&t| b.weather_c(t)).collect();
        assert!(fwd.iter().zip(back.iter().rev()).all(|(x, y)| x == y));
        assert!(
            fwd.iter()
                .zip(ts.iter().map(|&t| c.weather_c(t)))
                .any(|(x, y)| (x - y).abs() > 0.5)
        );
        // Spread: a Catmull–Rom blend of unit nodes has variance between 0.7 and 1 (node values
        // are exact, mid-interval points average four nodes); 250 days ≈ 83 independent nodes.
        let sd = (fwd.iter().map(|v| v * v).sum::<f64>() / fwd.len() as f64).sqrt();
        assert!(sd > 0.6 * 2.0 && sd < 1.3 * 2.0, "weather sd {sd}");
        // Smooth: over 3 h the change is a small fraction of σ (τ = 3 days).
        let max_step = fwd
            .windows(2)
            .map(|w| (w[1] - w[0]).abs())
            .fold(0.0, f64::max);
        assert!(max_step < 0.25 * 2.0, "max 3-hour change {max_step}");
    }

    #[test]
    fn defaults_span_seed000_range_and_bins_are_populated() {
        // seed-000 Fig. 16: internal temperature spans ≈ 6–44 °C over 2014; its bins
        // 6.5–22, 22–25, 25–30, 30–33, 33–35, 35–44 °C hold equal truck counts. Our defaults must
        // span about that range, and every bin must hold a non-negligible share (≥ 3 %) of the
        // traffic-weighted hours of the year, none more than half.
        let cfg = EnvironmentConfig::default();
        let e = Environment::new(&cfg, 3);
        let profile = crate::config::simulator::TrafficConfig::default().hourly_profile;
        let edges = [6.5, 22.0, 25.0, 30.0, 33.0, 35.0, 44.0];
        let mut bins = [0.0; 6];
        let (mut lo, mut hi, mut total) = (f64::INFINITY, f64::NEG_INFINITY, 0.0);
        for k in 0..(365 * 24 * 4) {
            let t = cfg.start_unix_s * NS_PER_S + k as i64 * 900 * NS_PER_S;
            let v = e.temperature_c(t);
            lo = lo.min(v);
            hi = hi.max(v);
            let w = profile[(k / 4) % 24];
            total += w;
            if let Some(b) = edges.windows(2).position(|w2| v >= w2[0] && v < w2[1]) {
                bins[b] += w;
            }
        }
        assert!(
            (lo - 6.0).abs() < 1.5 && (hi - 44.0).abs() < 1.5,
            "range {lo}..{hi}"
        );
        for b in bins {
            assert!(b / total > 0.03 && b / total < 0.5, "{bins:?}");
        }
    }
}
