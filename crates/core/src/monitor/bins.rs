//! Temperature bins: the deck temperature changes the bridge's stiffness (seed-000 §4), so the
//! indicators only compare vehicles that crossed at similar temperatures.
//!
//! Edges are either fixed in the config or learnt once from the baseline period so that every
//! bin holds the same number of vehicles (seed-000: six bins of 868 trucks).

use serde::{Deserialize, Serialize};

use crate::signal::stats::quantile_sorted;

/// Bin edges, °C, increasing; bin i is [edges[i], edges[i+1]), the last bin closed.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TemperatureBins {
    pub edges_c: Vec<f64>,
    /// Temperatures beyond the outer edges go to the end bins instead of no bin.
    pub open_ends: bool,
}

impl TemperatureBins {
    pub fn count(&self) -> usize {
        self.edges_c.len().saturating_sub(1)
    }

    /// The bin of temperature `t_c`, or `None` when it is out of range (or not finite).
    pub fn bin_of(&self, t_c: f64) -> Option<usize> {
        let n = self.count();
        if n == 0 || !t_c.is_finite() {
            return None;
        }
        let (lo, hi) = (self.edges_c[0], self.edges_c[n]);
        if t_c < lo {
            return self.open_ends.then_some(0);
        }
        if t_c > hi {
            return self.open_ends.then_some(n - 1);
        }
        // Number of inner edges ≤ t: the index of the bin.
        let k = self.edges_c[1..n].partition_point(|&e| e <= t_c);
        Some(k.min(n - 1))
    }

    /// Bounds of bin `i`, °C.
    pub fn bounds(&self, i: usize) -> (f64, f64) {
        (self.edges_c[i], self.edges_c[i + 1])
    }

    /// Equal-count edges from a sample of temperatures: the k-quantiles (type 7, linear between
    /// order statistics) with the minimum and maximum as outer edges. `None` when the sample has
    /// fewer than `bins` values or the edges would not be strictly increasing (too many ties).
    pub fn learn_equal_count(temps_c: &[f64], bins: usize) -> Option<TemperatureBins> {
        let mut s: Vec<f64> = temps_c.iter().copied().filter(|t| t.is_finite()).collect();
        if bins == 0 || s.len() < bins {
            return None;
        }
        s.sort_by(f64::total_cmp);
        let edges_c: Vec<f64> = (0..=bins)
            .map(|i| quantile_sorted(&s, i as f64 / bins as f64))
            .collect::<Option<_>>()?;
        if edges_c.windows(2).any(|w| w[0] >= w[1]) {
            return None;
        }
        Some(TemperatureBins {
            edges_c,
            open_ends: true,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn equal_count_edges_are_the_quantiles() {
        // Temperatures 1, 2, …, 600 °C in a scrambled order (stride 7 is coprime with 600).
        // Six bins → type-7 quantiles at q = i/6: h = 599·i/6, edge = 1 + h, i.e. 1, 100.8333,
        // 200.6667, 300.5, 400.3333, 500.1667, 600 (by hand), and 100 values per bin.
        let temps: Vec<f64> = (0..600).map(|i| ((i * 7) % 600 + 1) as f64).collect();
        let b = TemperatureBins::learn_equal_count(&temps, 6).unwrap();
        let expected = [
            1.0,
            100.8333333,
            200.6666667,
            300.5,
            400.3333333,
            500.1666667,
            600.0,
        ];
        for (e, x) in b.edges_c.iter().zip(expected) {
            assert!((e - x).abs() < 1e-6, "{e} vs {x}");
        }
        let mut counts = [0usize; 6];
        for t in &temps {
            counts[b.bin_of(*t).unwrap()] += 1;
        }
        assert_eq!(counts, [100; 6]);
    }

    #[test]
    fn seed000_like_sample_gives_868_per_bin() {
        // 5208 distinct temperatures → six bins of exactly 868 (seed-000 §4: 6 × 868 = 5208).
        let temps: Vec<f64> = (0..5208)
            .map(|i| 6.5 + 37.5 * ((i * 331) % 5208) as f64 / 5207.0)
            .collect();
        let b = TemperatureBins::learn_equal_count(&temps, 6).unwrap();
        let mut counts = [0usize; 6];
        for t in &temps {
            counts[b.bin_of(*t).unwrap()] += 1;
        }
        assert_eq!(counts, [868; 6]);
        assert!((b.edges_c[0] - 6.5).abs() < 1e-12 && (b.edges_c[6] - 44.0).abs() < 1e-12);
    }

    #[test]
    fn fixed_edges_and_open_ends() {
        let mut b = TemperatureBins {
            edges_c: vec![6.5, 22.0, 25.0, 30.0, 33.0, 35.0, 44.0],
            open_ends: false,
        };
        assert_eq!(b.bin_of(6.5), Some(0));
        assert_eq!(b.bin_of(21.999), Some(0));
        assert_eq!(b.bin_of(22.0), Some(1));
        assert_eq!(b.bin_of(34.0), Some(4));
        assert_eq!(b.bin_of(44.0), Some(5));
        assert_eq!(b.bin_of(44.1), None);
        assert_eq!(b.bin_of(-3.0), None);
        assert_eq!(b.bin_of(f64::NAN), None);
        b.open_ends = true;
        assert_eq!(b.bin_of(-3.0), Some(0));
        assert_eq!(b.bin_of(50.0), Some(5));
    }
}
