//! Empirical mode decomposition (EMD) and seed-003's period moving-average pre-filter.
//!
//! seed-003 (Meredith & González 2012) locates damage from the first intrinsic mode function
//! (IMF 1) of the bridge acceleration after a moving average whose span is one period of the
//! dominant frequency. The paper only says "EMD, see Huang & Shen (2005)"; the open choices are
//! made here after Huang et al. (1998) and Rilling, Flandrin & Gonçalvès (2003), whose `emd.m` is
//! the Matlab implementation of that era:
//!
//! - Extrema: strict local maxima/minima of the samples; a flat plateau counts once, at its middle
//!   sample (rounded down).
//! - Envelopes: natural cubic splines through the maxima and through the minima (sample index as
//!   abscissa).
//! - Ends: Rilling's `boundary_conditions` rule with `nbsym` (default 2) mirrored extrema per
//!   end. The mirror axis is the first (last) extremum when the end sample lies between it and
//!   the next extremum of the other kind, otherwise the end sample itself, which then also
//!   serves as an extremum of the kind the alternation calls for; if the mirrored points would
//!   not reach past the end, the end sample is used as the axis.
//! - Sifting stop: Rilling's three thresholds (default θ₁ = 0.05, θ₂ = 0.5, α = 0.05 on the
//!   ratio |mean envelope|/amplitude, plus |#extrema − #zero crossings| ≤ 1), or Huang's
//!   Cauchy-type standard deviation `SD = Σ(h_{k−1} − h_k)²/Σh_{k−1}² < threshold`; always at
//!   most `max_sifts` sifts.
//! - Decomposition stops when the residue has fewer than 3 extrema, or after `max_imfs` IMFs.
//!
//! - Pre-filter: seed-003's trailing moving average over one period of the dominant frequency
//!   ([`period_moving_average`], span rounded to whole samples as in the paper) and
//!   [`fractional_moving_average`] over the exact non-integer period (used by
//!   `analysis::damage`).
//!
//! Everything is deterministic; `Σ IMFs + residue` reproduces the input to round-off.

use super::spectrum::dominant_frequency;
use super::{Result, SignalError, check_finite, check_len, check_rate};

/// When to stop sifting one IMF.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum SiftStop {
    /// Rilling, Flandrin & Gonçalvès (2003): stop once the fraction of samples with
    /// `|m(t)|/a(t) > theta1` is at most `alpha`, no sample has it above `theta2`, and the
    /// numbers of extrema and zero crossings differ by at most one.
    Rilling {
        /// Ratio bound that most samples must meet.
        theta1: f64,
        /// Ratio bound that every sample must meet.
        theta2: f64,
        /// Tolerated fraction of samples above `theta1`.
        alpha: f64,
    },
    /// Huang et al. (1998): stop once `Σ(h_{k−1} − h_k)²/Σ h_{k−1}²` falls below `threshold`
    /// (0.2–0.3 in the paper).
    StandardDeviation {
        /// Threshold on the normalised squared difference between successive sifts.
        threshold: f64,
    },
}

impl Default for SiftStop {
    /// Rilling's defaults (0.05, 0.5, 0.05).
    fn default() -> Self {
        SiftStop::Rilling {
            theta1: 0.05,
            theta2: 0.5,
            alpha: 0.05,
        }
    }
}

/// EMD settings.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EmdParams {
    /// Sifting stop rule.
    pub stop: SiftStop,
    /// Maximum number of IMFs (the rest stays in the residue).
    pub max_imfs: usize,
    /// Maximum sifting iterations per IMF.
    pub max_sifts: usize,
    /// Extrema mirrored at each end (Rilling's `nbsym`), ≥ 1.
    pub mirrored_extrema: usize,
}

impl Default for EmdParams {
    /// Rilling's stop rule, at most 10 IMFs, 50 sifts per IMF, 2 mirrored extrema.
    fn default() -> Self {
        Self {
            stop: SiftStop::default(),
            max_imfs: 10,
            max_sifts: 50,
            mirrored_extrema: 2,
        }
    }
}

/// The decomposition `x = Σ imfs + residue`.
#[derive(Debug, Clone, PartialEq)]
pub struct Emd {
    /// Intrinsic mode functions, highest frequency first.
    pub imfs: Vec<Vec<f64>>,
    /// What is left after the last IMF.
    pub residue: Vec<f64>,
    /// Sifting iterations used for each IMF.
    pub sifts: Vec<usize>,
}

/// Indices of local maxima and minima (plateaus at their middle sample).
pub fn extrema(x: &[f64]) -> (Vec<usize>, Vec<usize>) {
    let mut maxima = Vec::new();
    let mut minima = Vec::new();
    let mut last_sign = 0i8;
    let mut plateau_start = 0usize;
    for i in 0..x.len().saturating_sub(1) {
        let d = x[i + 1] - x[i];
        let s = if d > 0.0 {
            1
        } else if d < 0.0 {
            -1
        } else {
            0
        };
        if s == 0 {
            continue;
        }
        if last_sign > 0 && s < 0 {
            maxima.push((plateau_start + i) / 2);
        } else if last_sign < 0 && s > 0 {
            minima.push((plateau_start + i) / 2);
        }
        last_sign = s;
        plateau_start = i + 1;
    }
    (maxima, minima)
}

fn zero_crossings(x: &[f64]) -> usize {
    x.windows(2)
        .filter(|w| (w[0] < 0.0) != (w[1] < 0.0))
        .count()
}

/// Natural cubic spline through `(t_k, y_k)` (strictly increasing `t`), evaluated at
/// `0, 1, …, n−1`; outside the knots the end cubic is extended.
fn natural_spline(t: &[f64], y: &[f64], n: usize, out: &mut Vec<f64>) {
    out.clear();
    let m = t.len();
    if m == 1 {
        out.resize(n, y[0]);
        return;
    }
    // Second derivatives M_k (M_0 = M_{m−1} = 0) by the Thomas algorithm.
    let mut second = vec![0.0; m];
    if m > 2 {
        let mut c = vec![0.0; m];
        let mut d = vec![0.0; m];
        for i in 1..m - 1 {
            let h0 = t[i] - t[i - 1];
            let h1 = t[i + 1] - t[i];
            let rhs = 6.0 * ((y[i + 1] - y[i]) / h1 - (y[i] - y[i - 1]) / h0);
            let diag = 2.0 * (h0 + h1) - h0 * c[i - 1];
            c[i] = h1 / diag;
            d[i] = (rhs - h0 * d[i - 1]) / diag;
        }
        for i in (1..m - 1).rev() {
            second[i] = d[i] - c[i] * second[i + 1];
        }
    }
    let mut seg = 0usize;
    for s in 0..n {
        let ts = s as f64;
        while seg + 2 < m && ts > t[seg + 1] {
            seg += 1;
        }
        let (t0, t1) = (t[seg], t[seg + 1]);
        let h = t1 - t0;
        let a = (t1 - ts) / h;
        let b = (ts - t0) / h;
        let v = a * y[seg]
            + b * y[seg + 1]
            + ((a * a * a - a) * second[seg] + (b * b * b - b) * second[seg + 1]) * h * h / 6.0;
        out.push(v);
    }
}

/// Mirrored extrema at the left end (Rilling's `boundary_conditions`, 0-based), as
/// `(times, values)` for maxima and for minima.
#[allow(clippy::type_complexity)]
fn left_mirror(
    x: &[f64],
    maxima: &[usize],
    minima: &[usize],
    nbsym: usize,
) -> ((Vec<f64>, Vec<f64>), (Vec<f64>, Vec<f64>)) {
    let take = |v: &[usize], from: usize, count: usize| -> Vec<usize> {
        v.iter().skip(from).take(count).rev().copied().collect()
    };
    let (mut lmax, mut lmin, mut lsym);
    if maxima[0] < minima[0] {
        if x[0] > x[minima[0]] {
            lmax = take(maxima, 1, nbsym);
            lmin = take(minima, 0, nbsym);
            lsym = maxima[0];
        } else {
            lmax = take(maxima, 0, nbsym);
            lmin = take(minima, 0, nbsym - 1);
            lmin.push(0);
            lsym = 0;
        }
    } else if x[0] < x[maxima[0]] {
        lmax = take(maxima, 0, nbsym);
        lmin = take(minima, 1, nbsym);
        lsym = minima[0];
    } else {
        lmax = take(maxima, 0, nbsym - 1);
        lmax.push(0);
        lmin = take(minima, 0, nbsym);
        lsym = 0;
    }
    let mirror = |idx: &[usize], axis: usize| -> Vec<f64> {
        idx.iter().map(|&k| 2.0 * axis as f64 - k as f64).collect()
    };
    let reaches = |ts: &[f64]| ts.first().is_none_or(|&t| t <= 0.0);
    if !(reaches(&mirror(&lmin, lsym)) && reaches(&mirror(&lmax, lsym))) && lsym != 0 {
        if lsym == maxima[0] {
            lmax = take(maxima, 0, nbsym);
        } else {
            lmin = take(minima, 0, nbsym);
        }
        lsym = 0;
    }
    let vals = |idx: &[usize]| -> Vec<f64> { idx.iter().map(|&k| x[k]).collect() };
    (
        (mirror(&lmax, lsym), vals(&lmax)),
        (mirror(&lmin, lsym), vals(&lmin)),
    )
}

/// Upper and lower envelopes of `h`; `None` when there are too few extrema.
struct Envelopes {
    upper: Vec<f64>,
    lower: Vec<f64>,
    n_extrema: usize,
}

fn envelopes(h: &[f64], nbsym: usize) -> Option<Envelopes> {
    let n = h.len();
    let (maxima, minima) = extrema(h);
    if maxima.is_empty() || minima.is_empty() || maxima.len() + minima.len() < 3 {
        return None;
    }
    let ((lt_max, lv_max), (lt_min, lv_min)) = left_mirror(h, &maxima, &minima, nbsym);
    // Right end: the left rule applied to the reversed signal, mapped back.
    let rev: Vec<f64> = h.iter().rev().copied().collect();
    let rmax: Vec<usize> = maxima.iter().rev().map(|&k| n - 1 - k).collect();
    let rmin: Vec<usize> = minima.iter().rev().map(|&k| n - 1 - k).collect();
    let ((rt_max, rv_max), (rt_min, rv_min)) = left_mirror(&rev, &rmax, &rmin, nbsym);
    let build = |lt: Vec<f64>, lv: Vec<f64>, idx: &[usize], rt: Vec<f64>, rv: Vec<f64>| {
        let mut t = lt;
        let mut v = lv;
        t.extend(idx.iter().map(|&k| k as f64));
        v.extend(idx.iter().map(|&k| h[k]));
        // Reversed-signal times map back as n−1−t; reverse to keep them increasing.
        for (tr, vr) in rt.iter().zip(&rv).rev() {
            t.push((n - 1) as f64 - tr);
            v.push(*vr);
        }
        // Drop any knot not strictly after its predecessor (coinciding mirror points).
        let mut tt = Vec::with_capacity(t.len());
        let mut vv = Vec::with_capacity(v.len());
        for (a, b) in t.into_iter().zip(v) {
            if tt.last().is_none_or(|&last| a > last) {
                tt.push(a);
                vv.push(b);
            }
        }
        (tt, vv)
    };
    let (tmax, vmax) = build(lt_max, lv_max, &maxima, rt_max, rv_max);
    let (tmin, vmin) = build(lt_min, lv_min, &minima, rt_min, rv_min);
    let mut upper = Vec::with_capacity(n);
    let mut lower = Vec::with_capacity(n);
    natural_spline(&tmax, &vmax, n, &mut upper);
    natural_spline(&tmin, &vmin, n, &mut lower);
    Some(Envelopes {
        upper,
        lower,
        n_extrema: maxima.len() + minima.len(),
    })
}

/// Empirical mode decomposition of `x` (at least 4 samples).
pub fn emd(x: &[f64], params: EmdParams) -> Result<Emd> {
    check_len("emd", x, 4)?;
    check_finite(x)?;
    if params.mirrored_extrema == 0 || params.max_sifts == 0 {
        return Err(SignalError::InvalidParameter {
            name: "mirrored_extrema",
            reason: "mirrored_extrema and max_sifts must be at least 1".into(),
        });
    }
    let scale = x.iter().fold(0.0f64, |m, v| m.max(v.abs()));
    let mut residue = x.to_vec();
    let mut imfs = Vec::new();
    let mut sifts = Vec::new();
    let mut mean = vec![0.0; x.len()];
    while imfs.len() < params.max_imfs {
        let (mx, mn) = extrema(&residue);
        if mx.len() + mn.len() < 3 {
            break;
        }
        let mut h = residue.clone();
        let mut count = 0;
        while count < params.max_sifts {
            let Some(env) = envelopes(&h, params.mirrored_extrema) else {
                break;
            };
            for ((m, u), l) in mean.iter_mut().zip(&env.upper).zip(&env.lower) {
                *m = 0.5 * (u + l);
            }
            let stop = match params.stop {
                SiftStop::Rilling {
                    theta1,
                    theta2,
                    alpha,
                } => {
                    let mut above1 = 0usize;
                    let mut above2 = false;
                    for ((m, u), l) in mean.iter().zip(&env.upper).zip(&env.lower) {
                        let amp = 0.5 * (u - l).abs();
                        let ratio = m.abs() / amp;
                        if ratio.is_nan() || ratio > theta1 {
                            above1 += 1;
                        }
                        if ratio.is_nan() || ratio > theta2 {
                            above2 = true;
                        }
                    }
                    let unsettled = above1 as f64 / h.len() as f64 > alpha || above2;
                    let zc = zero_crossings(&h);
                    !unsettled && env.n_extrema.abs_diff(zc) <= 1
                }
                SiftStop::StandardDeviation { .. } => false,
            };
            if stop {
                break;
            }
            let energy: f64 = h.iter().map(|v| v * v).sum();
            let change: f64 = mean.iter().map(|v| v * v).sum();
            h.iter_mut().zip(&mean).for_each(|(a, m)| *a -= m);
            count += 1;
            if let SiftStop::StandardDeviation { threshold } = params.stop
                && change < threshold * energy
            {
                break;
            }
            // A mode that has shrunk to round-off is finished.
            if h.iter().fold(0.0f64, |m, v| m.max(v.abs())) < 1e-10 * scale {
                break;
            }
        }
        residue.iter_mut().zip(&h).for_each(|(r, v)| *r -= v);
        imfs.push(h);
        sifts.push(count);
    }
    Ok(Emd {
        imfs,
        residue,
        sifts,
    })
}

/// Trailing moving average of seed-003 §3.1: `y_k = (1/N) Σ_{j<N} x_{k+j}`,
/// `k = 0 … n−N` (length `n − N + 1`). Sample `k` of the output belongs to time
/// `k + (N−1)/2` samples of the input (the window's centre; the paper writes `N/2`).
pub fn trailing_moving_average(x: &[f64], span: usize) -> Result<Vec<f64>> {
    if span == 0 {
        return Err(SignalError::InvalidParameter {
            name: "span",
            reason: "span must be at least 1".into(),
        });
    }
    check_len("trailing_moving_average", x, span)?;
    check_finite(x)?;
    let mut acc: f64 = x[..span].iter().sum();
    let mut y = Vec::with_capacity(x.len() - span + 1);
    y.push(acc / span as f64);
    for k in 1..=x.len() - span {
        acc += x[k + span - 1] - x[k - 1];
        y.push(acc / span as f64);
    }
    Ok(y)
}

/// Moving average over a non-integer `period` (samples), with the same output length and
/// alignment as the trailing average over `span` samples: output `k` is the mean of a box of
/// width `period` centred on input `k + (span − 1)/2`, each sample weighted by the overlap of
/// its cell `[i − ½, i + ½]` with the box (so the weights sum to `period`, the end samples
/// fractionally). A sinusoid of period `period` then averages to (nearly) zero, where the
/// rounded span leaves `|sin(πN/P)/(N sin(π/P))|` of it (2.8 % for P = 15.56, N = 16).
pub fn fractional_moving_average(x: &[f64], period: f64, span: usize) -> Vec<f64> {
    let n = x.len();
    let n_out = (n + 1).saturating_sub(span);
    let centre_off = (span as f64 - 1.0) / 2.0;
    let half = 0.5 * period;
    (0..n_out)
        .map(|k| {
            let (a, b) = (k as f64 + centre_off - half, k as f64 + centre_off + half);
            let lo = (a - 0.5).floor().max(0.0) as usize;
            let hi = ((b + 0.5).ceil() as usize).min(n - 1);
            let (mut acc, mut w) = (0.0, 0.0);
            for (i, v) in x.iter().enumerate().take(hi + 1).skip(lo) {
                let c = i as f64;
                let overlap = ((c + 0.5).min(b) - (c - 0.5).max(a)).max(0.0);
                acc += overlap * v;
                w += overlap;
            }
            if w > 0.0 { acc / w } else { 0.0 }
        })
        .collect()
}

/// Output of [`period_moving_average`].
#[derive(Debug, Clone, PartialEq)]
pub struct PeriodAverage {
    /// The averaged signal (length `n − span + 1`).
    pub samples: Vec<f64>,
    /// Span `N = round(fs/f_dom)` in samples.
    pub span: usize,
    /// Dominant frequency used, Hz.
    pub dominant_freq_hz: f64,
    /// Input-sample position of output sample 0: `(N−1)/2`.
    pub offset_samples: f64,
}

/// seed-003's MAF: the dominant frequency of `x` in `band_hz` (interpolated FFT peak), then a
/// trailing moving average over one period `N = round(fs/f_dom)` samples.
pub fn period_moving_average(x: &[f64], fs_hz: f64, band_hz: (f64, f64)) -> Result<PeriodAverage> {
    check_rate(fs_hz)?;
    let peak = dominant_frequency(x, fs_hz, band_hz.0, band_hz.1)?;
    let span = ((fs_hz / peak.freq_hz).round() as usize).max(1);
    let samples = trailing_moving_average(x, span)?;
    Ok(PeriodAverage {
        samples,
        span,
        dominant_freq_hz: peak.freq_hz,
        offset_samples: (span as f64 - 1.0) / 2.0,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::f64::consts::PI;

    fn correlation(a: &[f64], b: &[f64]) -> f64 {
        let ma = a.iter().sum::<f64>() / a.len() as f64;
        let mb = b.iter().sum::<f64>() / b.len() as f64;
        let (mut sab, mut saa, mut sbb) = (0.0, 0.0, 0.0);
        for (x, y) in a.iter().zip(b) {
            sab += (x - ma) * (y - mb);
            saa += (x - ma) * (x - ma);
            sbb += (y - mb) * (y - mb);
        }
        sab / (saa * sbb).sqrt()
    }

    fn assert_reconstructs(x: &[f64], d: &Emd) {
        let scale = x.iter().fold(0.0f64, |m, v| m.max(v.abs()));
        for i in 0..x.len() {
            let s: f64 = d.imfs.iter().map(|m| m[i]).sum::<f64>() + d.residue[i];
            assert!((s - x[i]).abs() < 1e-12 * scale, "i {i}: {s} vs {}", x[i]);
        }
    }

    #[test]
    fn extrema_with_plateaus_hand_example() {
        // 0 1 1 1 0 −1 −1 0 2 2 1: maxima at the middle of [1,3] → 2 and of [8,9] → 8;
        // minimum at the middle of [5,6] → 5.
        let x = [0.0, 1.0, 1.0, 1.0, 0.0, -1.0, -1.0, 0.0, 2.0, 2.0, 1.0];
        assert_eq!(extrema(&x), (vec![2, 8], vec![5]));
    }

    #[test]
    fn natural_spline_reproduces_a_line_and_interpolates_knots() {
        // A natural cubic spline through collinear points is that line (M = 0 solves the system).
        let t = [-3.0, 0.5, 4.0, 9.0];
        let y: Vec<f64> = t.iter().map(|v| 2.0 * v - 1.0).collect();
        let mut out = Vec::new();
        natural_spline(&t, &y, 10, &mut out);
        for (s, v) in out.iter().enumerate() {
            assert!((v - (2.0 * s as f64 - 1.0)).abs() < 1e-12);
        }
        // Knots at integer positions are interpolated exactly.
        let t = [0.0, 2.0, 3.0, 7.0];
        let y = [1.0, -2.0, 0.5, 4.0];
        natural_spline(&t, &y, 8, &mut out);
        for (tk, yk) in t.iter().zip(y) {
            assert!((out[*tk as usize] - yk).abs() < 1e-12);
        }
    }

    #[test]
    fn two_separated_tones_are_recovered() {
        // 40 Hz (amplitude 1) + 5 Hz (amplitude 2), 4 s at 512 Hz: a frequency ratio of 8 is far
        // inside the range where EMD separates tones (Rilling & Flandrin 2008: ratio < ~0.5).
        // IMF 1 ≈ 40 Hz and IMF 2 ≈ 5 Hz with correlation > 0.95 away from the ends (0.5 s).
        let fs = 512.0;
        let n = 2048;
        let hi: Vec<f64> = (0..n)
            .map(|i| (2.0 * PI * 40.0 * i as f64 / fs).sin())
            .collect();
        let lo: Vec<f64> = (0..n)
            .map(|i| 2.0 * (2.0 * PI * 5.0 * i as f64 / fs + 0.4).sin())
            .collect();
        let x: Vec<f64> = hi.iter().zip(&lo).map(|(a, b)| a + b).collect();
        for stop in [
            SiftStop::default(),
            SiftStop::StandardDeviation { threshold: 0.2 },
        ] {
            let d = emd(
                &x,
                EmdParams {
                    stop,
                    ..Default::default()
                },
            )
            .unwrap();
            assert!(d.imfs.len() >= 2, "{stop:?}: {} IMFs", d.imfs.len());
            let inner = 256..n - 256;
            let c1 = correlation(&d.imfs[0][inner.clone()], &hi[inner.clone()]);
            let c2 = correlation(&d.imfs[1][inner.clone()], &lo[inner.clone()]);
            assert!(c1 > 0.95 && c2 > 0.95, "{stop:?}: c1 {c1}, c2 {c2}");
            assert!(d.sifts.iter().all(|&s| s <= 50));
            assert_reconstructs(&x, &d);
        }
    }

    #[test]
    fn chirp_plus_tone_are_separated() {
        // Linear chirp 30 → 60 Hz (amplitude 1) + 4 Hz tone (amplitude 1.5), 4 s at 512 Hz:
        // IMF 1 follows the chirp, IMF 2 the tone (correlation > 0.95 away from the ends).
        let fs = 512.0;
        let n = 2048;
        let dur = n as f64 / fs;
        let chirp: Vec<f64> = (0..n)
            .map(|i| {
                let t = i as f64 / fs;
                (2.0 * PI * (30.0 * t + 0.5 * (30.0 / dur) * t * t)).sin()
            })
            .collect();
        let tone: Vec<f64> = (0..n)
            .map(|i| 1.5 * (2.0 * PI * 4.0 * i as f64 / fs).cos())
            .collect();
        let x: Vec<f64> = chirp.iter().zip(&tone).map(|(a, b)| a + b).collect();
        let d = emd(&x, EmdParams::default()).unwrap();
        let inner = 256..n - 256;
        let c1 = correlation(&d.imfs[0][inner.clone()], &chirp[inner.clone()]);
        let c2 = correlation(&d.imfs[1][inner.clone()], &tone[inner.clone()]);
        assert!(c1 > 0.95 && c2 > 0.95, "c1 {c1}, c2 {c2}");
        assert_reconstructs(&x, &d);
    }

    #[test]
    fn caps_are_respected_and_monotone_input_is_residue() {
        let fs = 512.0;
        let x: Vec<f64> = (0..1024)
            .map(|i| {
                let t = i as f64 / fs;
                (2.0 * PI * 50.0 * t).sin() + (2.0 * PI * 9.0 * t).sin() + t
            })
            .collect();
        let d = emd(
            &x,
            EmdParams {
                max_imfs: 1,
                max_sifts: 3,
                ..Default::default()
            },
        )
        .unwrap();
        assert_eq!(d.imfs.len(), 1);
        assert!(d.sifts[0] <= 3);
        assert_reconstructs(&x, &d);
        // A straight line has no extrema: no IMF, the residue is the input.
        let line: Vec<f64> = (0..100).map(|i| 0.5 * i as f64).collect();
        let d = emd(&line, EmdParams::default()).unwrap();
        assert!(d.imfs.is_empty());
        assert_eq!(d.residue, line);
        assert!(emd(&[1.0, 2.0], EmdParams::default()).is_err());
    }

    #[test]
    fn period_moving_average_nulls_the_dominant_tone() {
        // seed-003 §6 claim 1: a tone with an integer-sample period (512/32 = 16 samples) is
        // removed exactly by a moving average over one period (the sum of a sinusoid over a
        // full period is zero), leaving the slow component: here a ramp, which a centred
        // average keeps exactly (value at the window centre (N−1)/2).
        let fs = 512.0;
        let x: Vec<f64> = (0..1024)
            .map(|i| {
                let t = i as f64 / fs;
                3.0 * (2.0 * PI * 32.0 * t).sin() + 0.2 * t
            })
            .collect();
        let p = period_moving_average(&x, fs, (5.0, 200.0)).unwrap();
        assert_eq!(p.span, 16);
        assert!((p.dominant_freq_hz - 32.0).abs() < 0.05);
        assert_eq!(p.samples.len(), 1024 - 16 + 1);
        for (k, v) in p.samples.iter().enumerate() {
            let t = (k as f64 + p.offset_samples) / fs;
            assert!((v - 0.2 * t).abs() < 1e-12, "k {k}: {v}");
        }
    }

    #[test]
    fn fractional_average_nulls_a_tone_of_non_integer_period() {
        // 32.9 Hz at 512 Hz: P = 15.562 samples. The rounded span N = 16 passes
        // |sin(πN/P)/(N sin(π/P))| = 2.8 % of the tone (closed form of the boxcar's response).
        // The cell-overlap box of width P has its continuous null exactly at 1/P; only the
        // aliases of the sampled weights remain, of order |sin(πP)|/(πP)·|sinc(1 + 1/P)| ≲ 0.2 %
        // (measured 0.034 %).
        // Asserted: < 0.5 % of the amplitude away from the ends, and the ramp kept exactly
        // (a symmetric average of a linear function is its centre value).
        let fs = 512.0;
        let f = 32.9;
        let p = fs / f;
        let x: Vec<f64> = (0..2048)
            .map(|i| {
                let t = i as f64 / fs;
                (2.0 * PI * f * t).sin() + 0.5 * t
            })
            .collect();
        let n = 16usize;
        let frac = fractional_moving_average(&x, p, n);
        let whole = trailing_moving_average(&x, n).unwrap();
        assert_eq!(frac.len(), whole.len());
        let ramp = |k: usize| 0.5 * (k as f64 + (n as f64 - 1.0) / 2.0) / fs;
        let worst = |y: &[f64]| {
            y.iter()
                .enumerate()
                .skip(n)
                .take(y.len() - 2 * n)
                .map(|(k, v)| (v - ramp(k)).abs())
                .fold(0.0f64, f64::max)
        };
        let expect_whole = ((PI * n as f64 / p).sin() / (n as f64 * (PI / p).sin())).abs();
        assert!(
            (worst(&whole) / expect_whole - 1.0).abs() < 0.02,
            "{}",
            worst(&whole)
        );
        assert!(worst(&frac) < 5e-3, "{}", worst(&frac));
    }
}
