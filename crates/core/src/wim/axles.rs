//! FAD axle detection: axle times on both free-of-axle-detector sensors, spacings, groups, class.
//!
//! A FAD gauge sits where a passing wheel gives a sharp local strain peak on top of the slow global
//! response (field-and-tools.md, SiWIM's `axles` module). The detector: a difference of two moving
//! averages (short − long) removes the global response and keeps the peaks; a two-phase threshold
//! follows — phase 1 keeps the maxima above a fraction of the event's highest peak (heavy axles),
//! phase 2 lowers the level to catch light axles, takes candidates also from the
//! vibration-cancelled pair ([`filtered_pair`]: the deck's first mode reaches both gauges in phase
//! and cancels in their difference) and keeps a light candidate only where that pair confirms it,
//! paired with the other sensor at the delay the heavy axles fixed; maxima are `signal::peaks`'
//! qualified maxima thinned to a minimum separation. A light candidate that a heavier peak's
//! shared ring explains ([`ringing_profile`]: a logger's anti-alias low-pass rings after every
//! sharp FAD peak) is dropped. Axles closer than `group_spacing_m` form a
//! group; the class code has one digit per group (`113` = single, single, tridem).

use super::Reject;
use crate::model::RejectReason;
use crate::signal::filter::{moving_average, moving_average_difference, top_hat};
use crate::signal::peaks::{PeakParams, qualified_peaks as signal_peaks};
use crate::signal::xcorr::{PeakInterpolation, XcorrParams, xcorr_peak};

/// Detector parameters (samples for the windows).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AxleParams {
    pub short_window: usize,
    pub long_window: usize,
    /// Structuring element of the top-hat in [`filtered_pair`], samples.
    pub tophat_window: usize,
    /// Phase-1 level as a fraction of the highest peak.
    pub heavy_ratio: f64,
    /// Phase-2 level as a fraction of the highest peak.
    pub light_ratio: f64,
    /// Minimum level in multiples of the filtered signal's idle σ.
    pub k_sigma: f64,
    /// A maximum must drop on both sides by `(1 − dip)` × the level it is tested against.
    pub dip: f64,
    /// Minimum separation of two axles, samples (before the speed is known).
    pub min_separation: f64,
    /// Minimum axle spacing over the FAD distance: once the FAD delay is known, axles closer
    /// than this fraction of it are one axle.
    pub min_spacing_over_fad: f64,
    /// A candidate seen on one sensor only is kept when the other sensor's filtered value at the
    /// expected time reaches this fraction of the light level (checked later by Moses).
    pub single_sensor_ratio: f64,
    /// Lag search bounds for the FAD pair, samples.
    pub lag_range: (usize, usize),
    /// Drop light candidates that a heavier peak's shared ring explains ([`ringing_profile`]):
    /// on when the site declares no logger low-pass (an undeclared filter may still ring), off
    /// when the FADs are equalised (nothing is left to ring).
    pub ringing_rule: bool,
}

/// A qualified maximum: fractional position and height.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AxlePeak {
    pub pos: f64,
    pub height: f64,
}

/// Axle passage times on the two FAD sensors, in fractional samples of the event.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct AxleTimes {
    pub t1: Vec<f64>,
    pub t2: Vec<f64>,
    /// Phase 1 found different numbers of axles on the two sensors, or a light axle was kept
    /// on one sensor's evidence.
    pub uncertain: bool,
    /// The FAD delay came from the cross-correlation (phase 1's counts differed), not from
    /// paired axles.
    pub delay_from_xcorr: bool,
    /// An axle was kept on one sensor's evidence (a lone candidate the other sensor's signals
    /// confirmed only where it should peak).
    pub lone_kept: bool,
    /// Delay FAD1 → FAD2 from the heavy axles, samples.
    pub lag: f64,
    /// Highest filtered FAD value of the event.
    pub top: f64,
}

fn sigma(x: &[f64]) -> f64 {
    if x.len() < 4 {
        return 0.0;
    }
    let m = x.iter().sum::<f64>() / x.len() as f64;
    (x.iter().map(|v| (v - m) * (v - m)).sum::<f64>() / (x.len() - 1) as f64).sqrt()
}

/// The band-passed FAD signal the detector works on (`signal::filter`'s moving-average
/// difference; zeros when the input cannot be filtered).
pub fn filtered(fad: &[f64], p: &AxleParams) -> Vec<f64> {
    moving_average_difference(fad, p.short_window, p.long_window)
        .unwrap_or_else(|_| vec![0.0; fad.len()])
}

/// The signals the detector works on, one per FAD sensor of the lane: both sensors smoothed
/// over `short_window`, then each minus `beta` times the other (`beta` = the ratio of the first
/// mode's curvature at the two sensors, 1 for a pair placed symmetrically about mid-span), then a
/// morphological top-hat over `tophat_window`. The deck's vibration reaches both sensors in phase
/// and cancels in the difference; a wheel right over one gauge does not, so each axle stays a
/// positive peak on its own sensor's signal (the other sensor's peaks become valleys, which the
/// top-hat flattens without side lobes). Zeros when the inputs cannot be filtered.
pub fn filtered_pair(fad1: &[f64], fad2: &[f64], beta: f64, p: &AxleParams) -> [Vec<f64>; 2] {
    let zeros = || [vec![0.0; fad1.len()], vec![0.0; fad2.len()]];
    if fad1.len() != fad2.len() || !(beta.is_finite() && beta > 0.0) {
        return zeros();
    }
    let (Ok(s1), Ok(s2)) = (
        moving_average(fad1, p.short_window),
        moving_average(fad2, p.short_window),
    ) else {
        return zeros();
    };
    let d1: Vec<f64> = s1.iter().zip(&s2).map(|(a, b)| a - beta * b).collect();
    let d2: Vec<f64> = s1.iter().zip(&s2).map(|(a, b)| b - a / beta).collect();
    match (top_hat(&d1, p.tophat_window), top_hat(&d2, p.tophat_window)) {
        (Ok(a), Ok(b)) => [a, b],
        _ => zeros(),
    }
}

/// The detector's band-pass ([`filtered`]) of the vibration-cancelled difference `FAD1 −
/// beta·FAD2` (`beta` as in [`filtered_pair`]): each FAD1 wheel a positive peak, each FAD2 wheel
/// a negative one, the deck's first mode cancelled. What [`super::fadfit`] fits. Zeros when the
/// inputs cannot be filtered.
pub fn filtered_difference(fad1: &[f64], fad2: &[f64], beta: f64, p: &AxleParams) -> Vec<f64> {
    if fad1.len() != fad2.len() || !(beta.is_finite() && beta > 0.0) {
        return vec![0.0; fad1.len()];
    }
    let d: Vec<f64> = fad1.iter().zip(fad2).map(|(a, b)| a - beta * b).collect();
    filtered(&d, p)
}

/// Qualified maxima above `level` (`signal::peaks` with a drop of `(1 − dip)·level` on both
/// sides), thinned so that no two are closer than `min_sep` samples (the higher one stays).
pub fn qualified_peaks(x: &[f64], level: f64, min_sep: f64, dip: f64) -> Vec<AxlePeak> {
    // Maxima below 0.95 × the level are skipped before `signal::peaks` walks their flanks (a
    // parabola's vertex lifts a sample by at most a few per cent; the level is applied to the
    // vertex below). Noise maxima are most of the maxima, and their walks most of the cost.
    let xmax = x.iter().copied().fold(0.0f64, f64::max);
    let fraction = if xmax > 0.0 {
        (0.95 * level / xmax).clamp(0.0, 1.0)
    } else {
        0.0
    };
    let found = signal_peaks(x, PeakParams::new(((1.0 - dip) * level).max(0.0), fraction))
        .unwrap_or_default();
    let mut out: Vec<AxlePeak> = Vec::new();
    for p in found.into_iter().filter(|p| p.value > level) {
        let p = AxlePeak {
            pos: p.position,
            height: p.value,
        };
        match out.last_mut() {
            Some(last) if p.pos - last.pos < min_sep => {
                if p.height > last.height {
                    *last = p;
                }
            }
            _ => out.push(p),
        }
    }
    out
}

/// The band-passed response around the heavy peaks of `f`, each as a fraction of its peak, the
/// pointwise minimum over them: `r[w + τ]` for τ in −w..=w samples. What every wheel's response
/// shares — the logger's anti-alias ringing (a 4th-order 35 Hz low-pass leaves a positive lobe
/// ~30 ms after each sharp FAD peak) — survives the minimum; a neighbouring axle, at a different
/// distance behind each heavy axle (and behind the last one at none), does not. `None` without
/// a heavy peak.
pub(crate) fn ringing_profile(f: &[f64], heavy: &[AxlePeak], w: usize) -> Option<Vec<f64>> {
    if heavy.is_empty() {
        return None;
    }
    let mut r = vec![f64::INFINITY; 2 * w + 1];
    for h in heavy.iter().filter(|h| h.height > 0.0) {
        let c = h.pos.round() as isize;
        for (k, rk) in r.iter_mut().enumerate() {
            let i = c + k as isize - w as isize;
            let v = usize::try_from(i)
                .ok()
                .and_then(|i| f.get(i))
                .map_or(0.0, |x| x / h.height);
            *rk = rk.min(v);
        }
    }
    r.iter().all(|x| x.is_finite()).then_some(r)
}

/// Whether a light candidate at `pos` (band-passed value `f_at` there) is a heavier peak's
/// ringing: some heavy peak within `w` samples, higher than it, whose shared response
/// ([`ringing_profile`]) at that distance is positive and explains the candidate to within a
/// factor of two (the minimum over peaks is noisy and the ring scales with its own wheel).
fn is_ringing(pos: f64, f_at: f64, heavy: &[AxlePeak], profile: Option<&[f64]>, w: usize) -> bool {
    let Some(r) = profile else {
        return false;
    };
    heavy.iter().any(|h| {
        let d = (pos - h.pos).round();
        if d.abs() > w as f64 || d == 0.0 || h.height <= f_at {
            return false;
        }
        let lobe = r[(d + w as f64) as usize];
        lobe > 0.0 && f_at <= 2.0 * lobe * h.height
    })
}

/// Lag of `b` behind `a` (samples, sub-sample by a parabola) maximising their correlation within
/// `lo..=hi`; `None` when the maximum sits on the window's edge or the signals are empty.
pub fn xcorr_lag(a: &[f64], b: &[f64], lo: usize, hi: usize) -> Option<f64> {
    if lo >= hi {
        return None;
    }
    let params = XcorrParams {
        min_lag: lo as i64,
        max_lag: hi as i64,
        demean: false,
        interpolation: PeakInterpolation::Parabolic,
    };
    let pk = xcorr_peak(a, b, params).ok()?;
    (!pk.at_window_edge).then_some(pk.lag_samples)
}

/// Detect axles on the filtered FAD signals `f1`, `f2` ([`filtered`]), with `g1`, `g2` the
/// vibration-cancelled pair ([`filtered_pair`]); `idle` samples at the start are empty.
///
/// Phase 1 takes the heavy axles from `f`. Phase 2 takes light candidates from `f` and from
/// `g` (where the deck's vibration cancels, so a light axle hidden in it shows), and keeps a
/// light candidate only where `g` confirms it: a peak of `f` that `g` does not show is the
/// vibration, not a wheel.
pub fn detect(f1: &[f64], f2: &[f64], g: [&[f64]; 2], idle: usize, p: &AxleParams) -> AxleTimes {
    let idle = idle.min(f1.len()).min(f2.len());
    let floor = p.k_sigma * sigma(&f1[..idle]).max(sigma(&f2[..idle]));
    let top = f1.iter().chain(f2).copied().fold(0.0, f64::max);
    if top <= floor || top <= 0.0 {
        return AxleTimes {
            top,
            ..Default::default()
        };
    }
    let heavy =
        |x: &[f64]| qualified_peaks(x, (p.heavy_ratio * top).max(floor), p.min_separation, p.dip);
    let (h1, h2) = (heavy(f1), heavy(f2));
    let uncertain = h1.len() != h2.len();
    let fail = AxleTimes {
        uncertain: true,
        top,
        ..Default::default()
    };
    let lag = if !uncertain && !h1.is_empty() {
        let mut d: Vec<f64> = h1.iter().zip(&h2).map(|(a, b)| b.pos - a.pos).collect();
        d.sort_by(f64::total_cmp);
        d[d.len() / 2]
    } else {
        match xcorr_lag(
            f1,
            f2,
            p.lag_range.0,
            p.lag_range.1.min(f1.len().saturating_sub(3)),
        ) {
            Some(l) => l,
            None => return fail,
        }
    };
    if lag.is_nan() || lag <= 0.0 {
        return fail;
    }
    // Phase 2: light candidates, confirmed by the vibration-free signal, paired at the delay.
    let level = (p.light_ratio * top).max(floor);
    let min_sep = p.min_separation.max(p.min_spacing_over_fad * lag);
    let g_ok = g[0].len() == f1.len() && g[1].len() == f2.len();
    let g_idle = idle.min(g[0].len()).min(g[1].len());
    let g_floor = p.k_sigma * sigma(&g[0][..g_idle]).max(sigma(&g[1][..g_idle]));
    let g_top = g[0].iter().chain(g[1]).copied().fold(0.0, f64::max);
    let g_level = (p.light_ratio * g_top).max(g_floor);
    // The logger's ringing, measured on this event's heavy peaks over half the FAD delay.
    let ring_w = (0.5 * lag).round().max(1.0) as usize;
    let candidates = |f: &[f64], gs: &[f64], heavy: &[AxlePeak]| -> Vec<AxlePeak> {
        let profile = if p.ringing_rule {
            ringing_profile(f, heavy, ring_w)
        } else {
            None
        };
        let f_at = |x: f64| f.get(x.round().max(0.0) as usize).copied().unwrap_or(0.0);
        let ringing =
            |a: &AxlePeak| is_ringing(a.pos, f_at(a.pos), heavy, profile.as_deref(), ring_w);
        let mut c = qualified_peaks(f, level, min_sep, p.dip);
        if g_ok {
            let at = |x: f64| gs.get(x.round().max(0.0) as usize).copied().unwrap_or(0.0);
            c.retain(|a| {
                heavy.iter().any(|h| (h.pos - a.pos).abs() < 0.5)
                    || at(a.pos) >= p.single_sensor_ratio * g_level
            });
            for b in qualified_peaks(gs, g_level, min_sep, p.dip) {
                if c.iter().all(|a| (a.pos - b.pos).abs() >= 0.5 * min_sep) {
                    c.push(AxlePeak {
                        pos: b.pos,
                        height: b.height * level / g_level.max(1e-300),
                    });
                }
            }
            c.sort_by(|a, b| a.pos.total_cmp(&b.pos));
        }
        c.retain(|a| heavy.iter().any(|h| (h.pos - a.pos).abs() < 0.5) || !ringing(a));
        c
    };
    let (c1, c2) = (candidates(f1, g[0], &h1), candidates(f2, g[1], &h2));
    let tol = (0.06 * lag).max(3.0);
    let mut axles: Vec<(f64, f64, f64)> = Vec::new(); // (t1, t2, height)
    let mut used = vec![false; c2.len()];
    let mut lone = Vec::new();
    for a in &c1 {
        let best = c2
            .iter()
            .enumerate()
            .filter(|(k, b)| !used[*k] && (b.pos - a.pos - lag).abs() < tol)
            .min_by(|x, y| {
                (x.1.pos - a.pos - lag)
                    .abs()
                    .total_cmp(&(y.1.pos - a.pos - lag).abs())
            });
        match best {
            Some((k, b)) => {
                used[k] = true;
                axles.push((a.pos, b.pos, a.height.max(b.height)));
            }
            None => lone.push((a.pos, a.pos + lag, a.height, 1)),
        }
    }
    for (k, b) in c2.iter().enumerate() {
        if !used[k] {
            lone.push((b.pos - lag, b.pos, b.height, 0));
        }
    }
    // A light axle can hide on one sensor — in the deck's vibration, or (on a tridem passing
    // the gauge nearer the entry) under the negative band-passed kink of the next axle entering
    // the bridge a few samples earlier: keep a lone candidate when the other sensor's `f`, or
    // its vibration-cancelled `g`, is clearly positive where it should peak (Moses weeds out
    // ghosts).
    let mut extra = false;
    let fs = [f1, f2];
    for (t1, t2, h, other) in lone {
        let i = if other == 1 { t2 } else { t1 }.round();
        if i < 0.0 || t1 < 0.0 {
            continue;
        }
        let i = i as usize;
        let by_f = fs[other]
            .get(i)
            .is_some_and(|x| *x >= p.single_sensor_ratio * level);
        let by_g = g_ok
            && g[other]
                .get(i)
                .is_some_and(|x| *x >= p.single_sensor_ratio * g_level);
        if by_f || by_g {
            axles.push((t1, t2, h));
            extra = true;
        }
    }
    axles.sort_by(|a, b| a.0.total_cmp(&b.0));
    let mut kept: Vec<(f64, f64, f64)> = Vec::new();
    for a in axles {
        match kept.last_mut() {
            Some(last) if a.0 - last.0 < min_sep => {
                if a.2 > last.2 {
                    *last = a;
                }
            }
            _ => kept.push(a),
        }
    }
    AxleTimes {
        t1: kept.iter().map(|a| a.0).collect(),
        t2: kept.iter().map(|a| a.1).collect(),
        uncertain: uncertain || extra,
        delay_from_xcorr: uncertain || h1.is_empty(),
        lone_kept: extra,
        lag,
        top,
    }
}

/// Group index per axle: consecutive axles closer than `group_spacing_m` share a group.
pub fn groups(spacings_m: &[f64], group_spacing_m: f64) -> Vec<usize> {
    let mut g = vec![0];
    for s in spacings_m {
        let last = *g.last().unwrap();
        g.push(if *s < group_spacing_m { last } else { last + 1 });
    }
    g
}

/// Class code: the number of axles in each group, in order (`113`).
pub fn class_code(groups: &[usize]) -> String {
    let mut out = String::new();
    let mut k = 0;
    while k < groups.len() {
        let n = groups[k..].iter().take_while(|g| **g == groups[k]).count();
        out.push(char::from_digit(n.min(9) as u32, 10).unwrap_or('9'));
        k += n;
    }
    out
}

/// Stage: the axles of an event on its FAD pair — the raw samples `fad` and their band-pass
/// `f` ([`filtered`]); the vibration-cancelled pair ([`filtered_pair`], `beta` the first mode's
/// curvature ratio) is built here for the light-axle checks. `idle` is the pre-trigger margin,
/// samples. Rejects an event without axles.
pub fn detect_event(
    fad: [&[f64]; 2],
    f: [&[f64]; 2],
    beta: f64,
    idle: usize,
    p: &AxleParams,
) -> Result<AxleTimes, Reject> {
    let [g1, g2] = filtered_pair(fad[0], fad[1], beta, p);
    let times = detect(f[0], f[1], [&g1, &g2], idle, p);
    if times.t1.is_empty() {
        return Err(Reject::new(
            RejectReason::NoAxles,
            "no axle found on the FAD sensors",
        ));
    }
    Ok(times)
}

/// Where the vehicles of an event start: axle indices `[0, …, n]`, a cut before every axle
/// further than `max_spacing_m` behind the previous one (FAD1 times `t_axle` in samples at `fs`
/// Hz, speed `v` m/s). Consecutive cuts bound one vehicle's axles.
pub fn vehicle_cuts(t_axle: &[f64], v: f64, fs: f64, max_spacing_m: f64) -> Vec<usize> {
    let mut cuts = vec![0];
    for j in 1..t_axle.len() {
        if (t_axle[j] - t_axle[j - 1]) * v / fs > max_spacing_m {
            cuts.push(j);
        }
    }
    cuts.push(t_axle.len());
    cuts
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn vehicles_are_cut_at_long_gaps() {
        // 20 m/s at 512 Hz: 50 samples = 1.95 m (one vehicle), 350 samples = 13.67 m > 12 m.
        let t = [0.0, 50.0, 400.0, 450.0];
        assert_eq!(vehicle_cuts(&t, 20.0, 512.0, 12.0), vec![0, 2, 4]);
        assert_eq!(vehicle_cuts(&t[..2], 20.0, 512.0, 12.0), vec![0, 2]);
    }

    #[test]
    fn groups_and_class_codes_of_standard_trucks() {
        // Artic5: 3.6 m, 5.8 m, then a tridem at 1.31 m → groups 0,1,2,2,2 → "113".
        let g = groups(&[3.6, 5.8, 1.31, 1.31], 2.0);
        assert_eq!(g, vec![0, 1, 2, 2, 2]);
        assert_eq!(class_code(&g), "113");
        assert_eq!(class_code(&groups(&[4.5], 2.0)), "11");
        assert_eq!(class_code(&groups(&[4.2, 1.35], 2.0)), "12");
        assert_eq!(class_code(&groups(&[1.9, 3.4, 1.35], 2.0)), "22");
        assert_eq!(class_code(&groups(&[], 2.0)), "1");
    }

    #[test]
    fn the_shared_ring_of_heavy_peaks_is_told_from_a_light_axle() {
        // Two heavy unit peaks at 100 and 200, each followed by a ring of 0.15 at +15 samples
        // (a low-passed logger); behind the first, a real light axle of 0.2 at +27. The profile
        // (minimum over both peaks) holds the ring at +15 and not the axle at +27 (the second
        // peak has nothing there): a 0.12 candidate at 215 is the ring, the 0.2 axle at 127 is not.
        let bump = |i: f64, c: f64, h: f64| h * (-(i - c).powi(2) / 8.0).exp();
        let f: Vec<f64> = (0..320)
            .map(|i| {
                let i = i as f64;
                bump(i, 100.0, 1.0)
                    + bump(i, 115.0, 0.15)
                    + bump(i, 127.0, 0.2)
                    + bump(i, 200.0, 1.0)
                    + bump(i, 215.0, 0.15)
            })
            .collect();
        let heavy = [
            AxlePeak {
                pos: 100.0,
                height: 1.0,
            },
            AxlePeak {
                pos: 200.0,
                height: 1.0,
            },
        ];
        let w = 30;
        let r = ringing_profile(&f, &heavy, w).unwrap();
        assert!((r[w + 15] - 0.15).abs() < 0.01, "{}", r[w + 15]);
        assert!(r[w + 27] < 0.01, "{}", r[w + 27]);
        assert!(is_ringing(215.0, 0.12, &heavy, Some(&r), w));
        assert!(!is_ringing(127.0, f[127], &heavy, Some(&r), w));
        // Beyond the window, or without a profile, nothing is ringing.
        assert!(!is_ringing(140.0, 0.01, &heavy, Some(&r), w));
        assert!(!is_ringing(215.0, 0.12, &heavy, None, w));
    }

    #[test]
    fn detects_a_light_steer_axle_next_to_heavy_axles() {
        // Gaussian axle peaks of heights 0.2, 1, 1 on FAD1 at 100, 160, 185 and on FAD2 70 samples
        // later. Phase 1 (0.3 × max) misses the 0.2 axle; phase 2 (0.1) confirmed on FAD2 finds it.
        let g = |t: f64, c: f64| (-(t - c).powi(2) / 18.0).exp();
        let axles = [(100.0, 0.2), (160.0, 1.0), (185.0, 1.0)];
        let f1: Vec<f64> = (0..400)
            .map(|i| axles.iter().map(|(c, h)| h * g(i as f64, *c)).sum())
            .collect();
        let f2: Vec<f64> = (0..400)
            .map(|i| axles.iter().map(|(c, h)| h * g(i as f64, c + 70.0)).sum())
            .collect();
        let p = AxleParams {
            short_window: 1,
            long_window: 1,
            tophat_window: 1,
            heavy_ratio: 0.3,
            light_ratio: 0.1,
            k_sigma: 6.0,
            dip: 0.7,
            min_separation: 8.0,
            min_spacing_over_fad: 0.0,
            single_sensor_ratio: 0.5,
            lag_range: (10, 300),
            ringing_rule: true,
        };
        let a = detect(&f1, &f2, [&[], &[]], 50, &p);
        assert_eq!(a.t1.len(), 3, "{a:?}");
        for (t, (c, _)) in a.t1.iter().zip(axles) {
            assert!((t - c).abs() < 0.05);
        }
        assert!((a.lag - 70.0).abs() < 0.05);
    }

    /// Two isolated heavy axles (Gaussian FAD peaks of σ = 3.5 samples, a 0.15 m wheel kernel at
    /// 22 m/s, on a slow global response; FAD2 56 samples later, 27.4 m/s over 3 m) through the
    /// logger's 4th-order 35 Hz low-pass: the detector with the ringing rule off finds a ghost
    /// behind an axle (the ring's positive lobe, 0.96 m behind it); on the same data equalised
    /// (`signal::equalise`) it finds the two axles only, at the true times plus the low-pass's
    /// group delay τ (to 0.3 sample).
    #[test]
    fn the_equalised_fads_have_no_ghost_behind_an_isolated_axle() {
        use crate::signal::butter::ButterworthLowpass;
        use crate::signal::equalise::Equaliser;
        let fs = 512.0;
        let (lag, axles) = (56.0, [200.0, 400.0]);
        let fad = |shift: f64| -> Vec<f64> {
            (0..800)
                .map(|i| {
                    let t = i as f64;
                    let global =
                        0.3 * (-(t - 300.0 - shift).powi(2) / (2.0 * 90.0f64.powi(2))).exp();
                    global
                        + axles
                            .iter()
                            .map(|c| (-(t - c - shift).powi(2) / (2.0 * 3.5 * 3.5)).exp())
                            .sum::<f64>()
                })
                .collect()
        };
        let (s1, s2) = (fad(0.0), fad(lag));
        let lp = ButterworthLowpass::new(4, 35.0, fs).unwrap();
        let (x1, x2) = (lp.filter(&s1).unwrap(), lp.filter(&s2).unwrap());
        let odd = |x: f64| (x.round() as usize) | 1;
        let p = AxleParams {
            short_window: odd(0.006 * fs),
            long_window: odd(0.03 * fs),
            tophat_window: odd(0.04 * fs),
            heavy_ratio: 0.3,
            light_ratio: 0.07,
            k_sigma: 6.0,
            dip: 0.7,
            min_separation: 0.9 * fs / 50.0,
            min_spacing_over_fad: 0.3,
            single_sensor_ratio: 0.5,
            lag_range: (1, 1536),
            ringing_rule: false,
        };
        let times = |a: &[f64], b: &[f64]| {
            let [g1, g2] = filtered_pair(a, b, 1.0, &p);
            detect(&filtered(a, &p), &filtered(b, &p), [&g1, &g2], 100, &p)
        };
        let eq = Equaliser::new(&lp, 1024).unwrap();
        let [y1, y2] = eq.apply_pair(&x1, &x2).unwrap();
        // The band-passed ring: the raw low-passed FAD has a positive lobe 18 samples (35 ms)
        // after the axle's peak, ~10 % of it; the equalised one has none above 0.5 %.
        let lobe = |x: &[f64]| {
            let f = filtered(x, &p);
            let pk = (150..250).max_by(|a, b| f[*a].total_cmp(&f[*b])).unwrap();
            (pk + 6..pk + 45).map(|i| f[i]).fold(f64::MIN, f64::max) / f[pk]
        };
        assert!(lobe(&x1) > 0.05, "raw lobe {}", lobe(&x1));
        assert!(lobe(&y1) < 0.005, "equalised lobe {}", lobe(&y1));
        let raw = times(&x1, &x2);
        assert!(raw.t1.len() > 2, "the ring gives no ghost: {:?}", raw.t1);
        let a = times(&y1, &y2);
        assert_eq!(a.t1.len(), 2, "{:?}", a.t1);
        for (t, c) in a.t1.iter().zip(axles) {
            assert!((t - c - eq.delay_samples()).abs() < 0.3, "{t} vs {c}");
        }
        assert!((a.lag - lag).abs() < 0.3, "{}", a.lag);
    }
}
