//! Internal deck temperature over time: a seasonal and a daily cycle.
//!
//! The internal temperature of a concrete deck lags and damps the air temperature; seed-000's
//! Šentvid culvert spans roughly 6–44 °C over 2014. We model it as
//! T(t) = T_mean + A_year·cos(2π(d − d_warm)/365.25) + A_day·cos(2π(h − h_warm)/24).

use crate::config::simulator::EnvironmentConfig;
use crate::model::NS_PER_S;

/// Deterministic deck-temperature model.
#[derive(Debug, Clone)]
pub struct Environment {
    cfg: EnvironmentConfig,
}

impl Environment {
    pub fn new(cfg: &EnvironmentConfig, _seed: u64) -> Self {
        Self { cfg: cfg.clone() }
    }

    /// Internal deck temperature, °C, at `t_ns` (ns since the Unix epoch).
    pub fn temperature_c(&self, t_ns: i64) -> f64 {
        let t_s = t_ns as f64 / NS_PER_S as f64;
        let day = t_s / 86400.0;
        let day_of_year = day.rem_euclid(365.25);
        let hour = (t_s / 3600.0).rem_euclid(24.0);
        let c = &self.cfg;
        c.annual_mean_c
            + c.annual_amplitude_c
                * (std::f64::consts::TAU * (day_of_year - c.warmest_day) / 365.25).cos()
            + c.daily_amplitude_c * (std::f64::consts::TAU * (hour - c.warmest_hour) / 24.0).cos()
    }
}
