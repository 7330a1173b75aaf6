//! FAD axle detection: axle times on both free-of-axle-detector sensors, spacings, groups, class.
//!
//! A FAD gauge sits where a passing wheel gives a sharp local strain peak on top of the slow global
//! response (field-and-tools.md, SiWIM's `axles` module). The detector: a difference of two moving
//! averages (short − long) removes the global response and keeps the peaks; a two-phase threshold
//! follows — phase 1 keeps the maxima above a fraction of the event's highest peak (heavy axles),
//! phase 2 lowers the level to catch light axles but accepts a candidate only when the other FAD
//! sensor shows one at the delay the heavy axles fixed; maxima are qualified by a minimum
//! separation and a dip between neighbours. Axles closer than `group_spacing_m` form a group; the
//! class code has one digit per group (`113` = single, single, tridem).

use super::dsp::{dma, qualified_peaks, xcorr_lag};

/// Detector parameters (samples for the windows).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AxleParams {
    pub short_window: usize,
    pub long_window: usize,
    /// Phase-1 level as a fraction of the highest peak.
    pub heavy_ratio: f64,
    /// Phase-2 level as a fraction of the highest peak.
    pub light_ratio: f64,
    /// Minimum level in multiples of the filtered signal's idle σ.
    pub k_sigma: f64,
    /// Dip between neighbouring maxima, as a fraction of the lower one.
    pub dip: f64,
    /// Minimum separation of two axles, samples.
    pub min_separation: f64,
    /// Lag search bounds for the FAD pair, samples.
    pub lag_range: (usize, usize),
}

/// Axle passage times on the two FAD sensors, in fractional samples of the event.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct AxleTimes {
    pub t1: Vec<f64>,
    pub t2: Vec<f64>,
    /// Phase 1 found different numbers of axles on the two sensors.
    pub uncertain: bool,
    /// Delay FAD1 → FAD2 from the heavy axles, samples.
    pub lag: f64,
}

fn sigma(x: &[f64]) -> f64 {
    if x.len() < 4 {
        return 0.0;
    }
    let m = x.iter().sum::<f64>() / x.len() as f64;
    (x.iter().map(|v| (v - m) * (v - m)).sum::<f64>() / (x.len() - 1) as f64).sqrt()
}

/// The band-passed FAD signal the detector works on.
pub fn filtered(fad: &[f64], p: &AxleParams) -> Vec<f64> {
    dma(fad, p.short_window, p.long_window)
}

/// Detect axles on the filtered FAD signals `f1`, `f2`; `idle` samples at the start are empty.
pub fn detect(f1: &[f64], f2: &[f64], idle: usize, p: &AxleParams) -> AxleTimes {
    let idle = idle.min(f1.len()).min(f2.len());
    let floor = p.k_sigma * sigma(&f1[..idle]).max(sigma(&f2[..idle]));
    let top = f1.iter().chain(f2).copied().fold(0.0, f64::max);
    if top <= floor || top <= 0.0 {
        return AxleTimes::default();
    }
    let heavy =
        |x: &[f64]| qualified_peaks(x, (p.heavy_ratio * top).max(floor), p.min_separation, p.dip);
    let (h1, h2) = (heavy(f1), heavy(f2));
    let uncertain = h1.len() != h2.len();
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
            None => {
                return AxleTimes {
                    uncertain: true,
                    ..Default::default()
                };
            }
        }
    };
    if lag.is_nan() || lag <= 0.0 {
        return AxleTimes {
            uncertain: true,
            ..Default::default()
        };
    }
    // Phase 2: light candidates confirmed on the other sensor at the heavy axles' delay.
    let light =
        |x: &[f64]| qualified_peaks(x, (p.light_ratio * top).max(floor), p.min_separation, p.dip);
    let (c1, c2) = (light(f1), light(f2));
    let tol = (0.06 * lag).max(3.0);
    let mut t1 = Vec::new();
    let mut t2 = Vec::new();
    let mut used = vec![false; c2.len()];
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
        if let Some((k, b)) = best {
            used[k] = true;
            t1.push(a.pos);
            t2.push(b.pos);
        }
    }
    AxleTimes {
        t1,
        t2,
        uncertain,
        lag,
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

#[cfg(test)]
mod tests {
    use super::*;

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
            heavy_ratio: 0.3,
            light_ratio: 0.1,
            k_sigma: 6.0,
            dip: 0.7,
            min_separation: 8.0,
            lag_range: (10, 300),
        };
        let a = detect(&f1, &f2, 50, &p);
        assert_eq!(a.t1.len(), 3, "{a:?}");
        for (t, (c, _)) in a.t1.iter().zip(axles) {
            assert!((t - c).abs() < 0.05);
        }
        assert!((a.lag - 70.0).abs() < 0.05);
    }
}
