//! Influence lines: the response to a unit axle load as a function of the axle's position.
//!
//! Moses weighing (Moses 1979) and its acceleration variant (seed-000 §2.1) model a measured
//! response as Σ_j W_j·I(x − d_j). This module holds the sampled line and the closed-form static
//! line of a simply supported beam used when no calibration exists. Positions are in the lane's
//! travel coordinate `s` (0 where vehicles enter the bridge), so one code path serves both
//! directions.

use crate::config::{Site, TravelDirection};
use serde::{Deserialize, Serialize};

/// A sampled influence line: `ordinates[k]` is the response at `s = x0_m + k·dx_m` to a unit load
/// (1 N); linear interpolation between samples, zero outside.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct InfluenceLine {
    pub x0_m: f64,
    pub dx_m: f64,
    pub ordinates: Vec<f64>,
}

impl InfluenceLine {
    /// The response at lane coordinate `s` to a unit load.
    #[inline]
    pub fn at(&self, s: f64) -> f64 {
        let u = (s - self.x0_m) / self.dx_m;
        if u.is_nan() || u < 0.0 {
            return 0.0;
        }
        let k = u.floor() as usize;
        if k + 1 >= self.ordinates.len() {
            return if k + 1 == self.ordinates.len() && u == k as f64 {
                self.ordinates[k]
            } else {
                0.0
            };
        }
        let f = u - k as f64;
        self.ordinates[k] * (1.0 - f) + self.ordinates[k + 1] * f
    }

    /// Lane coordinate of the last ordinate, m.
    pub fn end_m(&self) -> f64 {
        self.x0_m + self.dx_m * (self.ordinates.len().saturating_sub(1)) as f64
    }

    /// Position and value of the largest |ordinate|.
    pub fn peak(&self) -> (f64, f64) {
        let (k, v) = self
            .ordinates
            .iter()
            .enumerate()
            .max_by(|a, b| a.1.abs().total_cmp(&b.1.abs()))
            .map_or((0, 0.0), |(k, v)| (k, *v));
        (self.x0_m + k as f64 * self.dx_m, v)
    }

    /// Sample a function on `[x0, x0 + (n−1)·dx]`.
    pub fn from_fn(x0_m: f64, dx_m: f64, n: usize, f: impl Fn(f64) -> f64) -> Self {
        let ordinates = (0..n).map(|k| f(x0_m + k as f64 * dx_m)).collect();
        Self {
            x0_m,
            dx_m,
            ordinates,
        }
    }
}

/// Bending moment at `a` of a simply supported span `l` under a unit load at `x` (N·m per N).
pub fn ss_moment(a: f64, x: f64, l: f64) -> f64 {
    if !(0.0..=l).contains(&x) {
        0.0
    } else if x <= a {
        x * (l - a) / l
    } else {
        a * (l - x) / l
    }
}

/// Position along the bridge axis of a lane coordinate.
pub fn bridge_x(direction: TravelDirection, length_m: f64, s: f64) -> f64 {
    match direction {
        TravelDirection::Increasing => s,
        TravelDirection::Decreasing => length_m - s,
    }
}

/// Lane coordinate of a sensor at bridge position `x`.
pub fn lane_s(direction: TravelDirection, length_m: f64, x: f64) -> f64 {
    bridge_x(direction, length_m, x)
}

/// The theoretical static strain line of the sum of `channels` for a lane: bottom-fibre strain
/// M(x_k; s)·c/(E·I) of a simply supported beam of the whole deck section, summed over the
/// channels. It assumes the load spreads evenly over the width (each sensor sees the section's
/// mean strain); calibration replaces it. Sampled every `dx_m` over the bridge.
pub fn theoretical_strain(
    site: &Site,
    direction: TravelDirection,
    channels: &[u16],
    dx_m: f64,
) -> InfluenceLine {
    let l = site.bridge.length_m();
    let b = &site.bridge;
    let k = b.neutral_axis_depth_m / (b.youngs_modulus_pa * b.second_moment_m4);
    let xs: Vec<f64> = channels
        .iter()
        .filter_map(|c| site.channel(*c))
        .map(|c| c.x_m)
        .collect();
    let n = (l / dx_m).round() as usize + 1;
    InfluenceLine::from_fn(0.0, dx_m, n, |s| {
        let x = bridge_x(direction, l, s);
        xs.iter().map(|a| ss_moment(*a, x, l) * k).sum()
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn midspan_moment_is_quarter_span() {
        // Closed form: M(L/2; L/2) = L/4 per unit load.
        assert!((ss_moment(3.0, 3.0, 6.0) - 1.5).abs() < 1e-12);
        assert!((ss_moment(3.0, 1.0, 6.0) - 0.5).abs() < 1e-12);
        assert_eq!(ss_moment(3.0, -0.1, 6.0), 0.0);
    }

    #[test]
    fn theoretical_sum_peaks_at_midspan_with_closed_form_value() {
        let site = Site::default_site();
        let lane = &site.lanes[0];
        let il = theoretical_strain(&site, lane.direction, &lane.weighing_channels, 0.01);
        let (x, v) = il.peak();
        // 6 sensors × (L/4)·c/(E I) = 6 × 1.5 × 0.35 / (35e9 × 0.114) per N.
        let expected = 6.0 * 1.5 * 0.35 / (35e9 * 0.114);
        assert!((x - 3.0).abs() < 1e-9, "peak at {x}");
        assert!((v - expected).abs() / expected < 1e-12);
        // Linear interpolation between grid points of a piecewise-linear line is exact.
        assert!((il.at(1.234) - 6.0 * 1.234 * 0.5 * 0.35 / (35e9 * 0.114)).abs() < 1e-20);
    }
}
