//! Acceleration-based B-WIM (seed-000 §2): Moses on a derived acceleration signal.
//!
//! seed-000 turns the mid-span strain of one sensor (sensor 6) into an "acceleration" by a second
//! time difference and runs Moses' least squares on it against an acceleration influence line.
//! A plain second difference amplifies white noise by √6·fs² per sample; here the derivative is a
//! Savitzky–Golay quadratic second derivative over `w` samples (default 11 ≈ 21 ms at 512 Hz).
//! Its white-noise gain √Σc_k² is 36× lower than the plain difference's √6 while it keeps 70 % of
//! the amplitude of the 33 Hz first bending mode of the default deck (w = 5: 4.6× and 94 %;
//! w = 21: 183× and 21 %) — the window trades noise against the dynamic content seed-000 uses. A site's accelerometer channel, where
//! configured, is used as measured.
//!
//! Speed dependence (seed-000 §6 item 2): an acceleration line is not speed-invariant. Two lines
//! are used. Uncalibrated: the theoretical design matrix is the same SG second derivative applied
//! to each column of the sensor's static strain line sampled at the measured speed, so it is exact
//! for quasi-static response at any speed. Calibrated: one line per lane in x, stored per unit v²
//! (derived acceleration ÷ v², i.e. ∂²ε/∂s²), resampled by x = v·t and scaled by v² — exact for
//! the quasi-static part and a first-order approximation for the dynamic part away from the
//! calibration speeds (the file records their range).

use super::il::InfluenceLine;
use super::weigh::{AxleLayout, MosesParams, solve};
use crate::model::WeighResult;
use crate::signal::savgol::{SavGolParams, SavitzkyGolay};
use nalgebra::DMatrix;
use std::ops::Range;

/// The quadratic Savitzky–Golay second-derivative filter over `window` samples at `fs` Hz
/// (`signal::savgol`); `None` for a window it cannot build (even, or shorter than 3).
pub fn differentiator(window: usize, fs: f64) -> Option<SavitzkyGolay> {
    SavitzkyGolay::new(SavGolParams::new(window, 2), 2, fs).ok()
}

/// Derived acceleration (strain per s²) of a strain record with a prepared differentiator;
/// zeros when the record is shorter than the window or holds non-finite samples.
pub fn derive_with(sg: &SavitzkyGolay, strain: &[f64]) -> Vec<f64> {
    sg.apply(strain).unwrap_or_else(|_| vec![0.0; strain.len()])
}

/// Derived acceleration (strain per s²) of a strain record at `fs` Hz.
pub fn derive(strain: &[f64], window: usize, fs: f64) -> Vec<f64> {
    match differentiator(window, fs) {
        Some(sg) => derive_with(&sg, strain),
        None => vec![0.0; strain.len()],
    }
}

/// Theoretical acceleration design matrix: SG″ of each column of the static strain line.
pub fn theoretical_design(
    strain_il: &InfluenceLine,
    first_axle_s: &[f64],
    offsets_m: &[f64],
    sg: &SavitzkyGolay,
) -> DMatrix<f64> {
    let n = first_axle_s.len();
    let mut phi = DMatrix::zeros(n, offsets_m.len());
    for (j, d) in offsets_m.iter().enumerate() {
        let col: Vec<f64> = first_axle_s.iter().map(|s| strain_il.at(s - d)).collect();
        let a = derive_with(sg, &col);
        for i in 0..n {
            phi[(i, j)] = a[i];
        }
    }
    phi
}

/// Rows `rows` of [`theoretical_design`] (the same numbers), filtering only the samples those
/// rows' Savitzky–Golay windows read: the Moses window of an event is shorter than the event.
pub fn theoretical_design_rows(
    strain_il: &InfluenceLine,
    first_axle_s: &[f64],
    offsets_m: &[f64],
    sg: &SavitzkyGolay,
    rows: std::ops::Range<usize>,
) -> DMatrix<f64> {
    let n = first_axle_s.len();
    let w = sg.params().window;
    let (i0, i1) = (rows.start.min(n), rows.end.min(n));
    if n < w || i0 >= i1 {
        // Too short to filter (zeros, as `derive_with`), or no rows.
        return DMatrix::zeros(i1.saturating_sub(i0), offsets_m.len());
    }
    let h = w / 2;
    // Window start of output sample i (as `SavitzkyGolay::apply`): the first window near the
    // start, the last near the end, else centred.
    let window = |i: usize| -> (usize, usize) {
        if i < h {
            (i, 0)
        } else if i + h >= n {
            (i + w - n, n - w)
        } else {
            (h, i - h)
        }
    };
    let lo = window(i0).1;
    let hi = window(i1 - 1).1 + w;
    let mut phi = DMatrix::zeros(i1 - i0, offsets_m.len());
    let mut col = Vec::with_capacity(hi - lo);
    for (j, d) in offsets_m.iter().enumerate() {
        col.clear();
        col.extend(first_axle_s[lo..hi].iter().map(|s| strain_il.at(s - d)));
        for i in i0..i1 {
            let (pos, start) = window(i);
            let c = sg.weights(pos).unwrap_or(&[]);
            phi[(i - i0, j)] = c
                .iter()
                .zip(&col[start - lo..start - lo + w])
                .map(|(a, b)| a * b)
                .sum();
        }
    }
    phi
}

/// Calibrated acceleration design matrix: v²·a(s − d_j) with `a` per unit v².
pub fn calibrated_design(
    accel_il: &InfluenceLine,
    first_axle_s: &[f64],
    offsets_m: &[f64],
    speed_mps: f64,
) -> DMatrix<f64> {
    let v2 = speed_mps * speed_mps;
    DMatrix::from_fn(first_axle_s.len(), offsets_m.len(), |i, j| {
        v2 * accel_il.at(first_axle_s[i] - offsets_m[j])
    })
}

/// Calibrated acceleration design matrix from speed-band lines (per unit v², sorted by their
/// speed `(speed_mps, line)`): v²·a_v(s − d_j), a_v the linear blend of the two bands whose
/// speeds bracket `speed_mps` (the nearest band outside their range).
pub fn banded_design(
    bands: &[(f64, &InfluenceLine)],
    first_axle_s: &[f64],
    offsets_m: &[f64],
    speed_mps: f64,
) -> Option<DMatrix<f64>> {
    let (lo, hi, w) = match bands.iter().position(|(v, _)| *v >= speed_mps) {
        None => (bands.last()?.1, bands.last()?.1, 0.0),
        Some(0) => (bands[0].1, bands[0].1, 0.0),
        Some(k) => {
            let (v0, v1) = (bands[k - 1].0, bands[k].0);
            (bands[k - 1].1, bands[k].1, (speed_mps - v0) / (v1 - v0))
        }
    };
    let v2 = speed_mps * speed_mps;
    Some(DMatrix::from_fn(
        first_axle_s.len(),
        offsets_m.len(),
        |i, j| {
            let s = first_axle_s[i] - offsets_m[j];
            v2 * ((1.0 - w) * lo.at(s) + w * hi.at(s))
        },
    ))
}

/// The acceleration lines of a lane, in the order they are preferred.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AccelLines<'a> {
    /// Calibrated speed-band lines (band speed, line per unit v²), increasing speed.
    pub bands: &'a [(f64, InfluenceLine)],
    /// The calibrated line per unit v².
    pub calibrated: Option<&'a InfluenceLine>,
    /// The acceleration source's theoretical strain line (uncalibrated, a strain source only).
    pub theoretical: Option<&'a InfluenceLine>,
}

impl AccelLines<'_> {
    /// The design rows of the Moses `window` of an event for offsets `offsets_m` at `speed_mps`
    /// (`first_axle_s` over the whole event): the banded lines if any, else the calibrated line,
    /// else SG″ of the theoretical strain line; `None` without a line.
    pub fn design(
        &self,
        first_axle_s: &[f64],
        window: Range<usize>,
        offsets_m: &[f64],
        speed_mps: f64,
        sg: &SavitzkyGolay,
    ) -> Option<DMatrix<f64>> {
        let bands: Vec<(f64, &InfluenceLine)> = self.bands.iter().map(|(v, l)| (*v, l)).collect();
        let s_win = &first_axle_s[window.clone()];
        match (self.calibrated, self.theoretical) {
            _ if !bands.is_empty() => banded_design(&bands, s_win, offsets_m, speed_mps),
            (Some(il), _) => Some(calibrated_design(il, s_win, offsets_m, speed_mps)),
            (None, Some(sil)) => Some(theoretical_design_rows(
                sil,
                first_axle_s,
                offsets_m,
                sg,
                window,
            )),
            _ => None,
        }
    }
}

/// What acceleration B-WIM reads besides the event.
#[derive(Debug, Clone, Copy)]
pub struct AccelSetup<'a> {
    /// The second-derivative filter.
    pub sg: &'a SavitzkyGolay,
    /// The source is a strain channel whose acceleration is derived (else measured).
    pub derive: bool,
    pub lines: AccelLines<'a>,
    /// Pre-trigger margin, samples (the idle noise of the derived signal is read there).
    pub pre_margin: usize,
    /// The filter's window, samples (its start-up is left out of the noise).
    pub sg_window: usize,
    pub moses: MosesParams,
}

/// Acceleration B-WIM of one event.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct AccelWeighing {
    /// The (derived) acceleration over the event.
    pub signal: Vec<f32>,
    /// Its Moses fit over the event (zero outside the window; empty without a solve).
    pub fit: Vec<f32>,
    /// The Moses result, when the solve succeeded.
    pub result: Option<WeighResult>,
}

/// Stage: Moses on the acceleration source's samples `x` of an event, with the strain stage's
/// axle `layout` and speed `v`. A failed solve leaves no result (the strain weights stand).
pub fn weigh_event(x: Vec<f64>, layout: &AxleLayout, v: f64, s: &AccelSetup) -> AccelWeighing {
    let a = if s.derive { derive_with(s.sg, &x) } else { x };
    let mut out = AccelWeighing::default();
    let w = layout.window.clone();
    let rows = s
        .lines
        .design(&layout.first_axle_s, w.clone(), &layout.offsets_m, v, s.sg);
    if let Some(rows) = rows {
        // Idle noise of the derived signal from the pre-trigger margin.
        let m = s.pre_margin.min(a.len()).max(2);
        let pre = &a[(s.sg_window / 2).min(m - 1)..m];
        let nv = if pre.len() > 2 {
            pre.iter().map(|x| x * x).sum::<f64>() / pre.len() as f64
        } else {
            f64::NAN
        };
        if let Ok(f) = solve(&rows, &a[w.clone()], &layout.groups, nv, &s.moses) {
            out.fit = vec![0.0f32; layout.first_axle_s.len()];
            for (i, y) in f.fit.iter().enumerate() {
                out.fit[w.start + i] = *y as f32;
            }
            out.result = Some(f.result);
        }
    }
    out.signal = a.iter().map(|x| *x as f32).collect();
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn design_rows_are_the_rows_of_the_full_design() {
        // Reference: `theoretical_design` on the whole record (SG over every column), then the
        // rows; exact equality, including rows in the filter's first and last windows.
        let il = InfluenceLine {
            x0_m: -1.0,
            dx_m: 0.05,
            ordinates: (0..200).map(|k| (k as f64 * 0.07).sin()).collect(),
        };
        let s: Vec<f64> = (0..300).map(|i| -2.0 + i as f64 * 0.04).collect();
        let sg = differentiator(11, 512.0).unwrap();
        let offsets = [0.0, 1.3, 4.1];
        let full = theoretical_design(&il, &s, &offsets, &sg);
        for (i0, i1) in [(0, 300), (0, 3), (3, 8), (40, 260), (295, 300), (120, 121)] {
            let part = theoretical_design_rows(&il, &s, &offsets, &sg, i0..i1);
            assert_eq!(part, full.rows(i0, i1 - i0).into_owned(), "rows {i0}..{i1}");
        }
    }

    #[test]
    fn derived_acceleration_of_a_sinusoid() {
        // ε = A sin(2π f t): ε″ = −(2π f)² ε. At f = 2 Hz, fs = 512, w = 21 the quadratic SG
        // window spans ±0.25 rad of phase; its gain Σc_k·cos(kθ)/(−θ²) is 0.9953 (computed by hand from the coefficients); allow 1 %.
        let fs = 512.0;
        let f = 2.0;
        let x: Vec<f64> = (0..1024)
            .map(|i| (2.0 * std::f64::consts::PI * f * i as f64 / fs).sin())
            .collect();
        let a = derive(&x, 21, fs);
        let w2 = (2.0 * std::f64::consts::PI * f).powi(2);
        for i in [200, 300, 333] {
            assert!(
                (a[i] + w2 * x[i]).abs() < 0.01 * w2,
                "{} vs {}",
                a[i],
                -w2 * x[i]
            );
        }
    }

    #[test]
    fn theoretical_design_equals_v2_times_calibrated_line_of_the_same_shape() {
        // For a smooth line I(s) = exp(−(s−3)²/2), SG″ in time of I(v t) ≈ v²·I″(s).
        let il = InfluenceLine::from_fn(-2.0, 0.001, 10_001, |s| (-(s - 3.0).powi(2) / 2.0).exp());
        let d2 = InfluenceLine::from_fn(-2.0, 0.001, 10_001, |s| {
            ((s - 3.0).powi(2) - 1.0) * (-(s - 3.0).powi(2) / 2.0).exp()
        });
        let v = 20.0;
        let fs = 512.0;
        let s: Vec<f64> = (0..300).map(|i| v * i as f64 / fs).collect();
        let a = theoretical_design(&il, &s, &[0.0], &differentiator(11, fs).unwrap());
        let b = calibrated_design(&d2, &s, &[0.0], v);
        // Window of 11 samples = 0.43 m, small against the 1 m σ of the bump: the quadratic fit's
        // curvature error is O((w·v/fs)²/σ²) ≈ 1 %; allow 3 % of the peak.
        let peak = b.iter().fold(0.0f64, |m, x| m.max(x.abs()));
        for i in 10..290 {
            assert!(
                (a[(i, 0)] - b[(i, 0)]).abs() < 0.03 * peak,
                "{i}: {} vs {}",
                a[(i, 0)],
                b[(i, 0)]
            );
        }
    }

    #[test]
    fn banded_design_blends_the_two_bands_around_the_speed() {
        // Constant lines 1 at 20 m/s and 3 at 24 m/s: at 23 m/s the blend is 1 + 3/4·2 = 2.5,
        // times v² = 529; below the first band its line (1·v²), above the last its line (3·v²).
        let c = |k: f64| InfluenceLine::from_fn(-1.0, 0.1, 100, move |_| k);
        let (a, b) = (c(1.0), c(3.0));
        let bands = [(20.0, &a), (24.0, &b)];
        let s = [0.0, 1.0, 2.0];
        let m = banded_design(&bands, &s, &[0.0, 0.5], 23.0).unwrap();
        assert!(m.iter().all(|x| (x - 2.5 * 529.0).abs() < 1e-9), "{m}");
        let m = banded_design(&bands, &s, &[0.0], 18.0).unwrap();
        assert!(m.iter().all(|x| (x - 324.0).abs() < 1e-9));
        let m = banded_design(&bands, &s, &[0.0], 25.0).unwrap();
        assert!(m.iter().all(|x| (x - 3.0 * 625.0).abs() < 1e-9));
        assert!(banded_design(&[], &s, &[0.0], 25.0).is_none());
    }
}
