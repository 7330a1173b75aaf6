//! Damage scenarios: how the bridge's stiffness changes over a simulation.
//!
//! A global scenario scales EI of every element (seed-000's uniform loss of E); a local one
//! scales EI of the elements whose centre lies in a zone (seed-003). A scenario is a step
//! (`ramp_s = 0`) or a linear ramp from its start to the full loss. Factors of several scenarios
//! multiply.

use crate::config::simulator::{DamageKind, DamageScenario};

/// Stiffness factors as a function of time since the simulation start.
#[derive(Debug, Clone, Default)]
pub struct DamageSchedule {
    scenarios: Vec<DamageScenario>,
}

impl DamageSchedule {
    pub fn new(scenarios: &[DamageScenario]) -> Self {
        Self {
            scenarios: scenarios.to_vec(),
        }
    }

    /// Fraction of scenario `d`'s loss that is in effect at `t_s`.
    fn progress(d: &DamageScenario, t_s: f64) -> f64 {
        if t_s < d.start_s {
            0.0
        } else if d.ramp_s <= 0.0 {
            1.0
        } else {
            ((t_s - d.start_s) / d.ramp_s).min(1.0)
        }
    }

    /// The scenarios, in order.
    pub fn scenarios(&self) -> &[DamageScenario] {
        &self.scenarios
    }

    /// True when no scenario changes anything (every loss is 0 or there is none).
    pub fn is_healthy(&self) -> bool {
        self.scenarios.iter().all(|d| d.loss == 0.0)
    }

    /// True when some local scenario exists (the caller then needs per-element factors).
    pub fn has_local(&self) -> bool {
        self.scenarios
            .iter()
            .any(|d| d.kind == DamageKind::Local && d.loss != 0.0)
    }

    /// Global stiffness factor (1 = healthy) at `t_s` seconds after the simulation start.
    pub fn global_factor(&self, t_s: f64) -> f64 {
        self.scenarios
            .iter()
            .filter(|d| d.kind == DamageKind::Global)
            .map(|d| 1.0 - d.loss * Self::progress(d, t_s))
            .product()
    }

    /// Per-element stiffness factors at `t_s` for elements centred at `element_centres_m`.
    pub fn element_factors(&self, t_s: f64, element_centres_m: &[f64]) -> Vec<f64> {
        element_centres_m
            .iter()
            .map(|&x| {
                self.scenarios
                    .iter()
                    .filter(|d| d.kind == DamageKind::Local && x >= d.x_start_m && x <= d.x_end_m)
                    .map(|d| 1.0 - d.loss * Self::progress(d, t_s))
                    .product()
            })
            .collect()
    }

    /// True when the local-damage factors differ between `t0_s` and `t1_s` (the bridge's mode
    /// shapes must then be recomputed).
    pub fn local_changes_between(&self, t0_s: f64, t1_s: f64) -> bool {
        self.scenarios.iter().any(|d| {
            d.kind == DamageKind::Local && Self::progress(d, t0_s) != Self::progress(d, t1_s)
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn scen(kind: DamageKind, start: f64, ramp: f64, loss: f64) -> DamageScenario {
        DamageScenario {
            kind,
            start_s: start,
            ramp_s: ramp,
            loss,
            x_start_m: 2.8,
            x_end_m: 3.2,
        }
    }

    #[test]
    fn step_and_ramp() {
        let s = DamageSchedule::new(&[scen(DamageKind::Global, 100.0, 0.0, 0.03)]);
        assert_eq!(s.global_factor(99.0), 1.0);
        assert!((s.global_factor(100.0) - 0.97).abs() < 1e-15);
        let r = DamageSchedule::new(&[scen(DamageKind::Global, 0.0, 10.0, 0.1)]);
        assert!((r.global_factor(5.0) - 0.95).abs() < 1e-15);
        assert!((r.global_factor(50.0) - 0.9).abs() < 1e-15);
    }

    #[test]
    fn local_damage_hits_only_its_zone() {
        let s = DamageSchedule::new(&[scen(DamageKind::Local, 0.0, 0.0, 0.3)]);
        let f = s.element_factors(1.0, &[0.1, 2.9, 3.1, 5.9]);
        assert_eq!(f, vec![1.0, 0.7, 0.7, 1.0]);
        assert_eq!(s.global_factor(1.0), 1.0);
        assert!(s.local_changes_between(-1.0, 1.0));
        assert!(s.has_local() && !s.is_healthy());
    }

    #[test]
    fn scenarios_multiply() {
        // A 3 % step and a 10 % ramp half done: (1 − 0.03)·(1 − 0.05) = 0.9215 (hand calculation).
        let s = DamageSchedule::new(&[
            scen(DamageKind::Global, 0.0, 0.0, 0.03),
            scen(DamageKind::Global, 0.0, 100.0, 0.1),
        ]);
        assert!((s.global_factor(50.0) - 0.9215).abs() < 1e-12);
        assert!(DamageSchedule::new(&[]).is_healthy());
        // Two overlapping local zones multiply too: 0.7 · 0.9 = 0.63.
        let mut b = scen(DamageKind::Local, 0.0, 0.0, 0.1);
        b.x_start_m = 3.0;
        b.x_end_m = 4.0;
        let l = DamageSchedule::new(&[scen(DamageKind::Local, 0.0, 0.0, 0.3), b]);
        let f = l.element_factors(1.0, &[2.9, 3.1, 3.5]);
        assert!(
            (f[0] - 0.7).abs() < 1e-12 && (f[1] - 0.63).abs() < 1e-12 && (f[2] - 0.9).abs() < 1e-12
        );
        assert!(!l.local_changes_between(1.0, 2.0));
    }
}
