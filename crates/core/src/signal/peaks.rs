//! Qualified maxima: peak picking that ignores ripples.
//!
//! SiWIM's FAD axle detector counts axles as the "qualified maxima" of the band-passed FAD
//! strain: a local maximum counts only if the signal falls by at least a margin on *both* sides
//! before it rises above the peak again, and the peak reaches a fraction of the largest sample.
//! Each qualified peak is then refined below a sample by a parabola through its neighbours.
//!
//! Drop on each side (the per-side topographic prominence): walk away from the peak until the
//! signal rises above it (to the left: reaches or exceeds it, so of two equal peaks the right
//! one measures its left drop to the valley between them) or the signal ends; the drop is the
//! peak value minus the lowest sample passed. Plateaus count once, at their first sample.

use super::{Result, SignalError, check_finite, parabolic_vertex};

/// Qualification rules for [`qualified_peaks`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PeakParams {
    /// Minimum drop on both sides, in the signal's unit (≥ 0).
    pub min_drop: f64,
    /// Minimum peak value as a fraction of the signal's largest sample (0 ..= 1). Meant for a
    /// signal whose baseline is at zero; 0 disables the rule.
    pub min_fraction_of_max: f64,
}

impl PeakParams {
    /// Peaks that drop by `min_drop` on both sides and reach `min_fraction_of_max` of the maximum.
    pub fn new(min_drop: f64, min_fraction_of_max: f64) -> Self {
        Self {
            min_drop,
            min_fraction_of_max,
        }
    }
}

/// One qualified maximum.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Peak {
    /// Index of the largest sample of the peak.
    pub index: usize,
    /// Sub-sample position of the vertex (parabolic refinement; `index` at the signal ends).
    pub position: f64,
    /// Value of the parabola at `position`.
    pub value: f64,
    /// Drop to the lowest sample on the left before the signal regains the peak.
    pub left_drop: f64,
    /// Drop to the lowest sample on the right before the signal exceeds the peak.
    pub right_drop: f64,
}

/// The qualified maxima of `x`, in order of position. An interior sample is a local maximum when
/// it exceeds its left neighbour and is not below its right one; the first and last samples are
/// never peaks (a peak needs a drop on both sides within the record).
pub fn qualified_peaks(x: &[f64], params: PeakParams) -> Result<Vec<Peak>> {
    if !(params.min_drop >= 0.0 && params.min_drop.is_finite()) {
        return Err(SignalError::InvalidParameter {
            name: "min_drop",
            reason: format!("must be finite and >= 0, got {}", params.min_drop),
        });
    }
    if !(0.0..=1.0).contains(&params.min_fraction_of_max) {
        return Err(SignalError::InvalidParameter {
            name: "min_fraction_of_max",
            reason: format!("must be in [0, 1], got {}", params.min_fraction_of_max),
        });
    }
    check_finite(x)?;
    let n = x.len();
    if n < 3 {
        return Ok(Vec::new());
    }
    let xmax = x.iter().copied().fold(f64::NEG_INFINITY, f64::max);
    let threshold = params.min_fraction_of_max * xmax;
    let mut peaks = Vec::new();
    for i in 1..n - 1 {
        let v = x[i];
        if !(v > x[i - 1] && v >= x[i + 1]) || v < threshold {
            continue;
        }
        // Left: until a sample reaches the peak (or the start).
        let mut low = v;
        for &u in x[..i].iter().rev() {
            if u >= v {
                break;
            }
            low = low.min(u);
        }
        let left_drop = v - low;
        // Right: until a sample exceeds the peak (or the end).
        let mut low = v;
        for &u in &x[i + 1..] {
            if u > v {
                break;
            }
            low = low.min(u);
        }
        let right_drop = v - low;
        if left_drop < params.min_drop || right_drop < params.min_drop || left_drop == 0.0 {
            continue;
        }
        // A plateau's right neighbour equals the peak; refine only strict maxima.
        let (offset, value) = if x[i + 1] < v {
            parabolic_vertex(x[i - 1], v, x[i + 1])
        } else {
            (0.0, v)
        };
        peaks.push(Peak {
            index: i,
            position: i as f64 + offset,
            value,
            left_drop,
            right_drop,
        });
    }
    Ok(peaks)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn hand_example() {
        // x = [0, 3, 1, 2, 0.5, 5, 0], margin 1.5 (hand calculation):
        // i=1 (3): left drop 3, right: walk to i=5 (5 > 3), lowest 0.5 → 2.5 → qualified.
        // i=3 (2): left: walk to i=1 (3 ≥ 2), lowest 1 → drop 1 < 1.5 → rejected.
        // i=5 (5): left drop 5 − 0 = 5, right drop 5 → qualified.
        let x = [0.0, 3.0, 1.0, 2.0, 0.5, 5.0, 0.0];
        let p = qualified_peaks(&x, PeakParams::new(1.5, 0.0)).unwrap();
        let idx: Vec<usize> = p.iter().map(|p| p.index).collect();
        assert_eq!(idx, vec![1, 5]);
        assert_eq!((p[0].left_drop, p[0].right_drop), (3.0, 2.5));
        // Fraction 0.7 of max 5 = 3.5 removes the peak of 3.
        let p = qualified_peaks(&x, PeakParams::new(1.5, 0.7)).unwrap();
        assert_eq!(p.len(), 1);
        assert_eq!(p[0].index, 5);
        // Margin 0 and no fraction keeps every local maximum.
        assert_eq!(
            qualified_peaks(&x, PeakParams::new(0.0, 0.0))
                .unwrap()
                .len(),
            3
        );
    }

    #[test]
    fn two_axle_bumps_with_ripple_are_found_and_refined() {
        // Two Gaussian "axles" (σ = 5 samples) at 100.3 and 180.7 with heights 1 and 0.6.
        // Clean: parabolic bias on a Gaussian of σ = 5 is |d(4d²−1)|/(4σ²) < 0.002 sample.
        // With a ripple of amplitude 0.02 and period 7 samples, margin 0.1 must reject every
        // ripple maximum; the ripple's slope (≤ 0.018/sample) over the bump's curvature
        // (h/σ² = 0.04 and 0.024) moves the vertices by ≤ 0.45 and 0.75 sample: check < 1.
        let bump = |i: f64, c: f64, h: f64| h * (-0.5 * ((i - c) / 5.0).powi(2)).exp();
        let clean: Vec<f64> = (0..300)
            .map(|i| bump(i as f64, 100.3, 1.0) + bump(i as f64, 180.7, 0.6))
            .collect();
        let p = qualified_peaks(&clean, PeakParams::new(0.1, 0.2)).unwrap();
        assert_eq!(p.len(), 2);
        assert!((p[0].position - 100.3).abs() < 0.01, "{:?}", p[0]);
        assert!((p[1].position - 180.7).abs() < 0.01, "{:?}", p[1]);
        assert!((p[0].value - 1.0).abs() < 0.01);
        let rippled: Vec<f64> = clean
            .iter()
            .enumerate()
            .map(|(i, v)| v + 0.02 * (2.0 * std::f64::consts::PI * i as f64 / 7.0).sin())
            .collect();
        let p = qualified_peaks(&rippled, PeakParams::new(0.1, 0.2)).unwrap();
        assert_eq!(p.len(), 2, "{p:?}");
        assert!((p[0].position - 100.3).abs() < 1.0);
        assert!((p[1].position - 180.7).abs() < 1.0);
    }

    #[test]
    fn equal_twin_peaks_both_qualify() {
        // Two equal maxima of 2 separated by a valley of 0.5: both drop by 1.5 towards it.
        let x = [0.0, 2.0, 0.5, 2.0, 0.0];
        let p = qualified_peaks(&x, PeakParams::new(1.0, 0.0)).unwrap();
        assert_eq!(p.iter().map(|p| p.index).collect::<Vec<_>>(), vec![1, 3]);
        assert_eq!(p[1].left_drop, 1.5);
    }

    #[test]
    fn bad_parameters_are_errors() {
        assert!(qualified_peaks(&[0.0, 1.0, 0.0], PeakParams::new(-1.0, 0.0)).is_err());
        assert!(qualified_peaks(&[0.0, 1.0, 0.0], PeakParams::new(0.1, 1.5)).is_err());
        assert!(qualified_peaks(&[0.0, f64::NAN, 0.0], PeakParams::new(0.1, 0.0)).is_err());
        assert!(
            qualified_peaks(&[1.0, 2.0], PeakParams::new(0.1, 0.0))
                .unwrap()
                .is_empty()
        );
    }
}
