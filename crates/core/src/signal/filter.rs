//! Simple smoothing filters and finite differences.
//!
//! SiWIM's FAD axle detector works on the difference of two centred moving averages of different
//! length (a cheap band-pass that turns each axle's strain bump into a peak), and seed-000 §2.4
//! derives "acceleration" from strain as the plain second difference. Both live here, with a
//! causal exponential smoother for slowly varying baselines.
//!
//! Edge rule for the moving averages: the window is centred on every sample and, near the ends,
//! shrinks *symmetrically* to the largest half-width that fits (so the first and last output
//! samples equal the input). A symmetric window keeps the filter zero-phase everywhere and exact
//! on straight lines, at the cost of less smoothing in the first and last `len/2` samples.

use super::{Result, SignalError, check_finite, check_len, check_rate};

/// Prefix sums `p[k] = Σ_{j<k} x[j]` (length `n + 1`).
fn prefix_sums(x: &[f64]) -> Vec<f64> {
    let mut p = Vec::with_capacity(x.len() + 1);
    let mut acc = 0.0;
    p.push(acc);
    for &v in x {
        acc += v;
        p.push(acc);
    }
    p
}

/// Centred moving average of span `len` samples.
///
/// - Odd `len = 2h + 1`: the plain mean of `x[i−h ..= i+h]`.
/// - Even `len = 2h`: the centred "2×h" average over `x[i−h ..= i+h]` with half weight on the
///   two end samples (weights `1/(2len), 1/len, …, 1/len, 1/(2len)`), i.e. the mean of the two
///   length-`len` boxcars that straddle sample `i`. It spans `len` samples and stays zero-phase,
///   where a plain even boxcar would delay the signal by half a sample.
/// - Near the ends the half-width shrinks symmetrically to `min(h, i, n−1−i)` (plain odd mean).
///
/// `len = 1` returns the input. Errors on `len = 0`, an empty or a non-finite input.
pub fn moving_average(x: &[f64], len: usize) -> Result<Vec<f64>> {
    check_window(len)?;
    check_len("moving_average", x, 1)?;
    check_finite(x)?;
    let p = prefix_sums(x);
    let ma = Centred::new(x.len(), len);
    Ok((0..x.len()).map(|i| ma.at(x, &p, i)).collect())
}

fn check_window(len: usize) -> Result<()> {
    if len == 0 {
        return Err(SignalError::InvalidParameter {
            name: "len",
            reason: "moving-average length must be at least 1".into(),
        });
    }
    Ok(())
}

/// One centred moving average of span `len` over `n` samples, read from prefix sums.
#[derive(Clone, Copy)]
struct Centred {
    n: usize,
    h: usize,
    len: usize,
    even: bool,
}

impl Centred {
    fn new(n: usize, len: usize) -> Self {
        Self {
            n,
            h: len / 2,
            len,
            even: len.is_multiple_of(2),
        }
    }

    /// The average at sample `i` of `x` (prefix sums `p`), by the rules of [`moving_average`].
    #[inline]
    fn at(&self, x: &[f64], p: &[f64], i: usize) -> f64 {
        let h = self.h;
        let hi = h.min(i).min(self.n - 1 - i);
        let sum = p[i + hi + 1] - p[i - hi];
        if self.even && hi == h {
            // Full-width even window: half weights on the two end samples.
            (sum - 0.5 * (x[i - h] + x[i + h])) / self.len as f64
        } else {
            sum / (2 * hi + 1) as f64
        }
    }
}

/// Difference of two centred moving averages, `MA_short(x) − MA_long(x)`.
///
/// This is the FAD axle detector's band-pass: the long average follows the slow quasi-static
/// strain of the whole vehicle, the short one keeps each axle's local bump, so their difference
/// peaks at every axle. Requires `1 ≤ short < long`. Both averages are read from one set of
/// prefix sums (the same numbers as two [`moving_average`] calls, in one pass).
pub fn moving_average_difference(x: &[f64], short: usize, long: usize) -> Result<Vec<f64>> {
    if short == 0 || short >= long {
        return Err(SignalError::InvalidParameter {
            name: "short",
            reason: format!("need 1 <= short < long, got short = {short}, long = {long}"),
        });
    }
    check_len("moving_average", x, 1)?;
    check_finite(x)?;
    let n = x.len();
    let p = prefix_sums(x);
    let (s, l) = (Centred::new(n, short), Centred::new(n, long));
    let mut out: Vec<f64> = Vec::with_capacity(n);
    // Where both windows fit whole and are odd (the detector's case), each average is one
    // prefix-sum difference over its length — the same numbers as `Centred::at`, without its
    // clipping; the ends (and even windows) take the general rule.
    let (lo, hi) = if s.even || l.even || n <= 2 * l.h {
        (n, n)
    } else {
        (l.h, n - l.h)
    };
    out.extend((0..lo).map(|i| s.at(x, &p, i) - l.at(x, &p, i)));
    let (hs, hl) = (s.h, l.h);
    let (ws, wl) = (short as f64, long as f64);
    out.extend(
        (lo..hi).map(|i| (p[i + hs + 1] - p[i - hs]) / ws - (p[i + hl + 1] - p[i - hl]) / wl),
    );
    out.extend((hi.max(lo)..n).map(|i| s.at(x, &p, i) - l.at(x, &p, i)));
    Ok(out)
}

/// Causal exponential smoothing `y_i = y_{i−1} + α (x_i − y_{i−1})`, started at `y_0 = x_0`.
///
/// `α ∈ (0, 1]`; its group delay at low frequency is `(1 − α)/α` samples, so use it for
/// baselines and slow trends, not for timing. `α = 1` returns the input.
pub fn exponential_smoothing(x: &[f64], alpha: f64) -> Result<Vec<f64>> {
    if !(alpha > 0.0 && alpha <= 1.0) {
        return Err(SignalError::InvalidParameter {
            name: "alpha",
            reason: format!("smoothing factor must be in (0, 1], got {alpha}"),
        });
    }
    check_len("exponential_smoothing", x, 1)?;
    check_finite(x)?;
    let mut y = Vec::with_capacity(x.len());
    let mut state = x[0];
    for &v in x {
        state += alpha * (v - state);
        y.push(state);
    }
    Ok(y)
}

/// First derivative by central differences, `(x_{i+1} − x_{i−1}) · fs/2`; the two ends use the
/// one-sided second-order formulas `(−3x_0 + 4x_1 − x_2) · fs/2` (and mirrored), so the result
/// is exact on quadratics everywhere. Needs at least 3 samples.
pub fn first_difference(x: &[f64], fs_hz: f64) -> Result<Vec<f64>> {
    check_rate(fs_hz)?;
    check_len("first_difference", x, 3)?;
    check_finite(x)?;
    let n = x.len();
    let k = 0.5 * fs_hz;
    let mut d = Vec::with_capacity(n);
    d.push((-3.0 * x[0] + 4.0 * x[1] - x[2]) * k);
    for i in 1..n - 1 {
        d.push((x[i + 1] - x[i - 1]) * k);
    }
    d.push((3.0 * x[n - 1] - 4.0 * x[n - 2] + x[n - 3]) * k);
    Ok(d)
}

/// Second derivative by the plain second difference of seed-000 §2.4,
/// `a_i = (x_{i+1} − 2x_i + x_{i−1}) · fs²`. Each end sample repeats its neighbour's value (the
/// second difference centred one sample in), which is exact on quadratics. Needs at least
/// 3 samples. Noise gain: white noise of standard deviation σ comes out with `σ·fs²·√6`.
pub fn second_difference(x: &[f64], fs_hz: f64) -> Result<Vec<f64>> {
    check_rate(fs_hz)?;
    check_len("second_difference", x, 3)?;
    check_finite(x)?;
    let n = x.len();
    let k = fs_hz * fs_hz;
    let mut d = Vec::with_capacity(n);
    d.push(0.0);
    for i in 1..n - 1 {
        d.push((x[i + 1] - 2.0 * x[i] + x[i - 1]) * k);
    }
    d[0] = d[1];
    d.push(d[n - 2]);
    Ok(d)
}

/// Running minimum (`max = false`) or maximum over a centred window of `2h + 1` samples; the
/// window is clipped at the ends. Van Herk / Gil–Werman: the input padded by `h` neutral values
/// on each side is cut into blocks of the window's length; a window then spans the tail of one
/// block and the head of the next, so its extreme is that of a suffix extreme and a prefix
/// extreme — about three comparisons per sample whatever the window (the naive scan takes 2h).
fn running_extreme(x: &[f64], h: usize, max: bool) -> Vec<f64> {
    if max {
        running_extreme_by(x, h, f64::NEG_INFINITY, f64::max)
    } else {
        running_extreme_by(x, h, f64::INFINITY, f64::min)
    }
}

/// [`running_extreme`] with `pick` the extreme of two values and `pad` its neutral value.
fn running_extreme_by(x: &[f64], h: usize, pad: f64, pick: impl Fn(f64, f64) -> f64) -> Vec<f64> {
    let n = x.len();
    let w = 2 * h + 1;
    let mut y = Vec::with_capacity(n + 2 * h);
    y.resize(h, pad);
    y.extend_from_slice(x);
    y.resize(n + 2 * h, pad);
    // prefix[j]: extreme from the start of j's block to j; suffix[j]: from j to its block's end.
    let mut prefix = y.clone();
    for b in prefix.chunks_mut(w) {
        for j in 1..b.len() {
            b[j] = pick(b[j - 1], b[j]);
        }
    }
    let mut suffix = y;
    for b in suffix.chunks_mut(w) {
        for j in (0..b.len() - 1).rev() {
            b[j] = pick(b[j + 1], b[j]);
        }
    }
    // Output i's window is y[i ..= i + 2h].
    (0..n).map(|i| pick(suffix[i], prefix[i + 2 * h])).collect()
}

/// Morphological white top-hat `x − opening(x)` with a flat structuring element of `len`
/// samples (odd; an even `len` is rounded up). The opening (running minimum, then running
/// maximum) follows the signal under every peak narrower than the element, so the top-hat keeps
/// those peaks on a zero floor, is never negative, and — unlike a moving-average difference —
/// adds no negative side lobes around them. Used by the FAD axle detector on the difference of
/// the two FAD signals, where one sensor's side lobes would pass for the other's axles.
/// Errors on `len = 0`, an empty or a non-finite input.
pub fn top_hat(x: &[f64], len: usize) -> Result<Vec<f64>> {
    if len == 0 {
        return Err(SignalError::InvalidParameter {
            name: "len",
            reason: "top-hat element must be at least 1 sample".into(),
        });
    }
    check_len("top_hat", x, 1)?;
    check_finite(x)?;
    let h = len / 2;
    let opening = running_extreme(&running_extreme(x, h, false), h, true);
    Ok(x.iter().zip(&opening).map(|(a, b)| a - b).collect())
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::f64::consts::PI;

    #[test]
    fn moving_average_of_constant_is_constant_everywhere() {
        // Any normalised average of a constant is that constant (weights sum to 1).
        let x = vec![2.5; 50];
        for len in [1, 2, 3, 4, 7, 10, 49, 50, 80] {
            let y = moving_average(&x, len).unwrap();
            for (i, v) in y.iter().enumerate() {
                assert!((v - 2.5).abs() < 1e-13, "len {len} i {i}: {v}");
            }
        }
    }

    #[test]
    fn moving_average_of_linear_is_linear_including_ends() {
        // A symmetric window averages a line to its centre value: exact (round-off only).
        let x: Vec<f64> = (0..64).map(|i| 0.7 * i as f64 - 3.0).collect();
        for len in [2, 5, 8, 15] {
            let y = moving_average(&x, len).unwrap();
            for (i, (a, b)) in y.iter().zip(&x).enumerate() {
                assert!((a - b).abs() < 1e-12, "len {len} i {i}: {a} vs {b}");
            }
        }
    }

    #[test]
    fn moving_average_gain_on_a_tone_matches_dirichlet_kernel() {
        // Odd boxcar of length L: H(ω) = sin(Lω/2) / (L sin(ω/2)); the even 2×h average is the
        // boxcar of length L convolved with [½, ½], so H(ω)·cos(ω/2). Checked away from the ends.
        let w = 2.0 * PI * 0.031; // rad/sample
        let x: Vec<f64> = (0..400).map(|i| (w * i as f64 + 0.4).sin()).collect();
        for len in [5usize, 9, 6, 12] {
            let l = len as f64;
            let mut gain = (l * w / 2.0).sin() / (l * (w / 2.0).sin());
            if len.is_multiple_of(2) {
                gain *= (w / 2.0).cos();
            }
            let y = moving_average(&x, len).unwrap();
            for i in len..400 - len {
                let expect = gain * x[i];
                assert!((y[i] - expect).abs() < 1e-12, "len {len} i {i}");
            }
        }
    }

    #[test]
    fn running_extremes_match_a_direct_scan_of_every_window() {
        // Reference: the definition itself, min/max of x[i−h ..= i+h] clipped to the record,
        // scanned directly; exact equality (min and max do no arithmetic).
        let x: Vec<f64> = (0..97)
            .map(|i| ((i * 37 % 23) as f64 - 11.0) * (1.0 + 0.1 * (i % 5) as f64))
            .collect();
        for n in [1, 2, 5, 20, 97] {
            for h in [0, 1, 3, 10, 60] {
                let xs = &x[..n];
                for max in [false, true] {
                    let got = running_extreme(xs, h, max);
                    for (i, g) in got.iter().enumerate() {
                        let w = &xs[i.saturating_sub(h)..(i + h + 1).min(n)];
                        let want = if max {
                            w.iter().copied().fold(f64::NEG_INFINITY, f64::max)
                        } else {
                            w.iter().copied().fold(f64::INFINITY, f64::min)
                        };
                        assert_eq!(*g, want, "n {n} h {h} max {max} i {i}");
                    }
                }
            }
        }
    }

    #[test]
    fn moving_average_difference_hand_example() {
        // x = [0,0,0,6,0,0,0]; MA3 at index 3 = 2, MA5 at index 3 = 6/5 → difference 0.8.
        let x = [0.0, 0.0, 0.0, 6.0, 0.0, 0.0, 0.0];
        let d = moving_average_difference(&x, 3, 5).unwrap();
        assert!((d[3] - 0.8).abs() < 1e-14);
        // Index 1: MA3 over [0,1,2] = 0; the 5-window shrinks to 3 → 0; difference 0.
        assert!(d[1].abs() < 1e-14);
        assert!(moving_average_difference(&x, 5, 3).is_err());
        // A constant has no bumps: zero everywhere.
        let c = moving_average_difference(&[4.0; 30], 3, 11).unwrap();
        assert!(c.iter().all(|v| v.abs() < 1e-13));
    }

    #[test]
    fn exponential_smoothing_step_response() {
        // Step from 0 to 1 at index 10: y_{10+k} = 1 − (1 − α)^{k+1} (geometric series).
        let alpha = 0.2;
        let x: Vec<f64> = (0..40).map(|i| if i < 10 { 0.0 } else { 1.0 }).collect();
        let y = exponential_smoothing(&x, alpha).unwrap();
        for k in 0..30 {
            let expect = 1.0 - (1.0 - alpha).powi(k as i32 + 1);
            assert!((y[10 + k] - expect).abs() < 1e-14, "k {k}");
        }
        assert!(exponential_smoothing(&x, 0.0).is_err());
        assert!(exponential_smoothing(&x, 1.5).is_err());
    }

    #[test]
    fn differences_are_exact_on_quadratics() {
        // x(t) = 3 + 2t − 5t², t = i/fs: x' = 2 − 10t, x'' = −10 (closed form).
        let fs = 512.0;
        let x: Vec<f64> = (0..100)
            .map(|i| {
                let t = i as f64 / fs;
                3.0 + 2.0 * t - 5.0 * t * t
            })
            .collect();
        let d1 = first_difference(&x, fs).unwrap();
        let d2 = second_difference(&x, fs).unwrap();
        for i in 0..100 {
            let t = i as f64 / fs;
            assert!(
                (d1[i] - (2.0 - 10.0 * t)).abs() < 1e-9,
                "d1 i {i}: {}",
                d1[i]
            );
            // fs² = 2.6e5 amplifies round-off of O(1e-16) samples to ~1e-10 relative.
            assert!((d2[i] + 10.0).abs() < 1e-6, "d2 i {i}: {}", d2[i]);
        }
    }

    #[test]
    fn second_difference_of_tone_matches_discrete_closed_form() {
        // For x = sin(ωn): x_{n+1} − 2x_n + x_{n−1} = (2cos ω − 2) x_n exactly.
        let fs = 512.0;
        let w = 2.0 * PI * 32.9 / fs;
        let x: Vec<f64> = (0..256).map(|i| (w * i as f64).sin()).collect();
        let d2 = second_difference(&x, fs).unwrap();
        for i in 1..255 {
            let expect = (2.0 * w.cos() - 2.0) * x[i] * fs * fs;
            assert!((d2[i] - expect).abs() < 1e-8 * fs * fs, "i {i}");
        }
    }

    #[test]
    fn bad_inputs_are_errors() {
        assert!(moving_average(&[], 3).is_err());
        assert!(moving_average(&[1.0], 0).is_err());
        assert_eq!(
            moving_average(&[1.0, f64::NAN], 3),
            Err(SignalError::NonFinite { index: 1 })
        );
        assert!(second_difference(&[1.0, 2.0], 512.0).is_err());
        assert!(first_difference(&[1.0, 2.0, 3.0], 0.0).is_err());
    }

    #[test]
    fn top_hat_keeps_narrow_peaks_on_a_zero_floor_and_drops_slow_trends() {
        // A ramp 0.1·i plus a 3-sample spike of height 2 at 49..=51, element 9 (h = 4). Away
        // from the spike the erosion is the ramp shifted by 4 samples and the dilation shifts it
        // back: the opening is the ramp, top-hat 0. Next to the spike the erosion's minimum is
        // the first ramp sample after it (x[52] = 5.2) and the dilation spreads that over the
        // spike, so there the top-hat is x[i] − 5.2 = 1.7, 1.8, 1.9 (by hand).
        let x: Vec<f64> = (0..100)
            .map(|i| 0.1 * i as f64 + if (49..=51).contains(&i) { 2.0 } else { 0.0 })
            .collect();
        let y = top_hat(&x, 9).unwrap();
        // In the last h samples the clipped window makes the opening lag the rising ramp.
        for (i, v) in y.iter().enumerate().take(96) {
            let expect = if (49..=51).contains(&i) {
                2.0 - 0.1 * (52 - i) as f64
            } else {
                0.0
            };
            assert!((v - expect).abs() < 1e-9, "{i}: {v}");
        }
        assert!(top_hat(&x, 0).is_err() && top_hat(&[], 3).is_err());
    }
}
