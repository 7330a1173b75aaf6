//! seed-003's damage location: IMF 1 of the period-averaged acceleration, its peak, x* = v·t*.
//!
//! Meredith & González (2012) §3 (seed-003_emd.md §1, §3): the bridge acceleration under a
//! crossing vehicle is a "static" triangle, a "dynamic" part at the dominant bridge frequency and
//! a small "damage" part where the vehicle is over the damaged zone (the curvature of the
//! deflection influence line jumps by `1/(1 − loss)` there). A moving average over one period of
//! the dominant frequency removes most of the dynamic part, EMD's first IMF removes the triangle,
//! and a distinct positive peak of IMF 1 at time t* after the vehicle entered marks damage at
//! x* = v·t*. The paper reads the peak by eye; the rule here is explicit
//! ([`DamageLocatorParams`]):
//!
//! 1. `f_dom` = interpolated FFT peak in `dominant_band_hz` of the part of the record while the
//!    first axle is on the bridge (the vehicle's mass lowers the bridge frequency while it is
//!    on, and that is the oscillation to null).
//! 2. Moving average over one period `P = fs/f_dom`: by default over the exact, non-integer
//!    period ([`crate::signal::emd::fractional_moving_average`]; the paper's rounded span `N = round(P)` leaves
//!    2.8 % of the tone for P = 15.56), and applied `passes` = 2 times (a triangular window:
//!    the residual of the tone, whose frequency drifts as the vehicle moves, is squared). The
//!    input is the on-bridge window of the first axle, `[t_entry, t_entry + L/v]`, widened by
//!    the averages' half-lengths so the output covers the window (the paper's "relocate by half
//!    a span").
//! 3. `trim_periods` periods cut from each end (the acceleration has an impulse when an axle
//!    enters or leaves a pinned end, where the influence line starts with a finite slope; the
//!    average spreads it over one span), then EMD of the rest ([`crate::signal::emd::emd`]:
//!    Rilling stop rule, 2 mirrored extrema, at most 10 IMFs and 50 sifts).
//! 4. Search zone: the trimmed window less `end_exclusion_periods` periods at each end (EMD end
//!    effects), less `support_zone_fraction` of the span next to each support (the damage
//!    signature is proportional to the influence-line curvature at the damage, zero at a
//!    support, and the entry transient is largest there), optionally less
//!    `sensor_exclusion_m` around the sensor-pass time `x_s/v` (seed-003 §4.5's extra peak of
//!    a sensor on the wheel path; not needed on the beam model, docs/analysis.md).
//! 5. Peak: the largest IMF-1 value in the search zone. Noise scale σ̂ = 1.4826·MAD of IMF 1
//!    over the whole trimmed window less its end exclusions and less one span either side of
//!    the peak (the median absolute deviation is robust to the peak and to the short entry
//!    transient, unlike the standard deviation). Detected when the peak is positive and exceeds
//!    `kappa`·σ̂ (κ = 6: above every
//!    healthy run of the study, docs/analysis.md).
//! 6. x* = v·(t* − t_entry) with t* refined by a parabola through the peak sample and its
//!    neighbours. The peak belongs to the first axle; with several axles each gives one and
//!    the strongest wins (the caller knows the axle offsets).

pub(crate) use crate::signal::stats::robust_sigma;
use serde::{Deserialize, Serialize};

use super::{AnalysisError, Crossing};
use crate::signal::emd::{EmdParams, emd, fractional_moving_average, period_moving_average};
use crate::signal::parabolic_vertex;

/// Settings of the damage locator.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DamageLocatorParams {
    /// Band searched for the dominant frequency, Hz; `None`: 1 Hz to 0.45·fs.
    pub dominant_band_hz: Option<(f64, f64)>,
    /// EMD settings (IMF 1 is used; the rest are kept for plots).
    pub emd: EmdParams,
    /// Detection threshold in robust standard deviations of IMF 1.
    pub kappa: f64,
    /// Dominant periods cut from each end of the averaged window before the EMD (the entry and
    /// exit impulses of the acceleration, spread over a span by the average).
    pub trim_periods: f64,
    /// Dominant periods excluded from the search at each end of the trimmed window (EMD end
    /// effects).
    pub end_exclusion_periods: f64,
    /// Share of the span excluded from the search next to each support: the damage signature is
    /// proportional to the curvature of the sensor's deflection influence line at the damage,
    /// which falls to zero at the supports, while the entry and exit transients are largest
    /// there.
    pub support_zone_fraction: f64,
    /// Half-width of the zone around the sensor excluded from the search, m (0: none).
    pub sensor_exclusion_m: f64,
    /// Average over the exact (non-integer) period `fs/f_dom` instead of its rounded span
    /// ([`crate::signal::emd::fractional_moving_average`]).
    pub fractional_span: bool,
    /// Number of moving-average passes (seed-003: 1; 2 here, docs/analysis.md).
    pub passes: usize,
}

impl Default for DamageLocatorParams {
    /// Rilling-stop EMD, κ = 6, two fractional-period passes, one period trimmed and one more
    /// excluded at each end, 30 % of the span next to each support excluded, no sensor
    /// exclusion (docs/analysis.md).
    fn default() -> Self {
        Self {
            dominant_band_hz: None,
            emd: EmdParams::default(),
            kappa: 6.0,
            trim_periods: 1.0,
            end_exclusion_periods: 1.0,
            sensor_exclusion_m: 0.0,
            support_zone_fraction: 0.3,
            fractional_span: true,
            passes: 2,
        }
    }
}

/// What the locator found.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct DamageLocation {
    /// The peak exceeds the threshold.
    pub detected: bool,
    /// x* = v·(t* − t_entry) of the largest IMF-1 peak in the search zone, m from the bridge
    /// start (reported even when below the threshold; `None` when the zone is empty).
    pub location_m: Option<f64>,
    /// Time of that peak, s from the first sample of the record.
    pub peak_time_s: Option<f64>,
    /// IMF-1 value at the peak (units of the input).
    #[serde(with = "super::nan_as_null")]
    pub peak_value: f64,
    /// Robust noise scale 1.4826·MAD of IMF 1 over the trimmed window less its end exclusions
    /// and less one span either side of the peak.
    #[serde(with = "super::nan_as_null")]
    pub noise_sigma: f64,
    /// `kappa · noise_sigma`.
    #[serde(with = "super::nan_as_null")]
    pub threshold: f64,
    /// `peak_value / noise_sigma`.
    #[serde(with = "super::nan_as_null")]
    pub peak_to_noise: f64,
    /// Dominant frequency used for the moving average, Hz.
    #[serde(with = "super::nan_as_null")]
    pub dominant_freq_hz: f64,
    /// Moving-average span, samples.
    pub span_samples: usize,
    /// Time of sample 0 of `filtered` and of every IMF, s from the first sample of the record.
    pub window_t0_s: f64,
    /// Search zone, s from the first sample of the record (one or two intervals).
    pub search_zones_s: Vec<(f64, f64)>,
}

/// The locator's result together with the signals it worked on (for plots and JSON).
#[derive(Debug, Clone, PartialEq)]
pub struct DamageAnalysis {
    pub location: DamageLocation,
    /// The period-averaged on-bridge window.
    pub filtered: Vec<f64>,
    /// Its IMFs, highest frequency first.
    pub imfs: Vec<Vec<f64>>,
    /// Sample rate, Hz.
    pub fs_hz: f64,
}

/// Run seed-003's locator on acceleration `acc` sampled at `fs_hz` (module docs).
pub fn locate_damage(
    acc: &[f64],
    fs_hz: f64,
    crossing: &Crossing,
    params: &DamageLocatorParams,
) -> Result<DamageAnalysis, AnalysisError> {
    crossing.validate()?;
    if !(params.kappa > 0.0)
        || !(params.end_exclusion_periods >= 0.0)
        || !(params.trim_periods >= 0.0)
        || !(0.0..0.5).contains(&params.support_zone_fraction)
    {
        return Err(AnalysisError::InvalidParameter {
            name: "kappa",
            reason:
                "need kappa > 0, trim and end exclusions ≥ 0, support_zone_fraction in [0, 0.5)"
                    .into(),
        });
    }
    let band = params
        .dominant_band_hz
        .unwrap_or((1.0, 0.45 * fs_hz.max(0.0)));
    let v = crossing.speed_mps;
    let entry = crossing.entry_s * fs_hz;
    let exit = (crossing.entry_s + crossing.bridge_length_m / v) * fs_hz;
    // The dominant frequency of the on-bridge part: the vehicle's mass lowers the bridge
    // frequency while it is on, and that is the oscillation the average must null.
    let (j0, j1) = (
        (entry.max(0.0) as usize).min(acc.len()),
        (exit.ceil().max(0.0) as usize).min(acc.len()),
    );
    let on_bridge = if j1 >= j0 + 16 { &acc[j0..j1] } else { acc };
    let probe = period_moving_average(on_bridge, fs_hz, band)?;
    let period = fs_hz / probe.dominant_freq_hz;
    let span = probe.span;
    let passes = params.passes.max(1);
    let half = passes as f64 * (span as f64 - 1.0) / 2.0;
    // Input window whose average covers [entry, exit].
    let i0 = (entry - half).round().max(0.0) as usize;
    let i1 = ((exit + half).round() as usize + 1).min(acc.len());
    if i1 <= i0 + passes * span + 4 {
        return Err(AnalysisError::OutsideRecord(format!(
            "on-bridge window [{:.3}, {:.3}] s holds too few samples of a {}-sample record",
            crossing.entry_s,
            exit / fs_hz,
            acc.len()
        )));
    }
    let mut averaged = acc[i0..i1].to_vec();
    for _ in 0..params.passes.max(1) {
        averaged = if params.fractional_span {
            fractional_moving_average(&averaged, period, span)
        } else {
            crate::signal::emd::trailing_moving_average(&averaged, span)?
        };
    }
    let trim = (params.trim_periods * span as f64).ceil() as usize;
    if averaged.len() <= 2 * trim + 4 {
        return Err(AnalysisError::OutsideRecord(format!(
            "the averaged on-bridge window ({} samples) is shorter than the trimmed ends",
            averaged.len()
        )));
    }
    let filtered = averaged[trim..averaged.len() - trim].to_vec();
    let t0 = (i0 as f64 + half + trim as f64) / fs_hz;
    let dec = emd(&filtered, params.emd)?;
    let n = filtered.len();
    let time = |k: usize| t0 + k as f64 / fs_hz;
    let end_skip = (params.end_exclusion_periods * span as f64).ceil() as usize;
    let t_sensor = crossing.entry_s + crossing.sensor_x_m / v;
    let sensor_half_s = params.sensor_exclusion_m / v;
    let keep: Vec<usize> = (end_skip..n.saturating_sub(end_skip))
        .filter(|&k| sensor_half_s <= 0.0 || (time(k) - t_sensor).abs() > sensor_half_s)
        .filter(|&k| {
            let x = v * (time(k) - crossing.entry_s);
            let margin = params.support_zone_fraction * crossing.bridge_length_m;
            x >= margin && x <= crossing.bridge_length_m - margin
        })
        .collect();
    let mut zones: Vec<(f64, f64)> = Vec::new();
    for w in keep.chunk_by(|a, b| b == &(a + 1)) {
        zones.push((time(w[0]), time(w[w.len() - 1])));
    }
    let dominant_freq_hz = probe.dominant_freq_hz;
    let imf1 = dec.imfs.first();
    let (location, peak_time_s, peak_value, noise_sigma) = match imf1 {
        Some(imf) if !keep.is_empty() => {
            let &kmax = keep
                .iter()
                .max_by(|&&a, &&b| imf[a].total_cmp(&imf[b]))
                .expect("keep is non-empty");
            // Noise scale: IMF 1 over the whole trimmed window less its end zones (transients
            // near the supports included: they are the record's noise floor), less one span
            // either side of the peak (the peak must not set its own threshold).
            let vals: Vec<f64> = (end_skip..n.saturating_sub(end_skip))
                .filter(|&j| j.abs_diff(kmax) > span)
                .map(|j| imf[j])
                .collect();
            let sigma = robust_sigma(&vals);
            let (delta, value) = if kmax > 0 && kmax + 1 < n {
                parabolic_vertex(imf[kmax - 1], imf[kmax], imf[kmax + 1])
            } else {
                (0.0, imf[kmax])
            };
            let t_peak = t0 + (kmax as f64 + delta) / fs_hz;
            (
                Some(v * (t_peak - crossing.entry_s)),
                Some(t_peak),
                value,
                sigma,
            )
        }
        _ => (None, None, 0.0, f64::NAN),
    };
    let threshold = params.kappa * noise_sigma;
    let detected = location.is_some() && peak_value > threshold && peak_value > 0.0;
    Ok(DamageAnalysis {
        location: DamageLocation {
            detected,
            location_m: location,
            peak_time_s,
            peak_value,
            noise_sigma,
            threshold,
            peak_to_noise: peak_value / noise_sigma,
            dominant_freq_hz,
            span_samples: span,
            window_t0_s: t0,
            search_zones_s: zones,
        },
        filtered,
        imfs: dec.imfs,
        fs_hz,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::f64::consts::PI;

    #[test]
    fn robust_sigma_of_known_samples() {
        // Hand calculation: median of {1,2,3,4,100} is 3, deviations {2,1,0,1,97}, their
        // median 1 → 1.4826; the outlier 100 does not move it.
        assert!((robust_sigma(&[1.0, 2.0, 3.0, 4.0, 100.0]) - 1.4826).abs() < 1e-12);
        assert!(robust_sigma(&[]).is_nan());
    }

    /// A synthetic seed-003 signal: static triangle peaking at the sensor (x_s = 3 m), a 33 Hz
    /// dynamic part with an integer-sample period (512/32 = 16 samples), and a rectangular
    /// "damage" bump while the load is over 4.0–4.2 m (v = 5 m/s: t = 0.80–0.84 s after entry,
    /// entry at 0.5 s) of 43 % of the triangle — the curvature jump 1/(1 − 0.3) − 1 of a 30 %
    /// stiffness loss — and a weak 48 Hz ripple that the average passes. The MAF nulls the 32 Hz tone exactly; IMF 1 must peak over
    /// the bump, so x* = 4.1 m within half the bump width plus one sample of travel (0.11 m).
    #[test]
    fn synthetic_bump_is_located() {
        let fs = 512.0;
        let v = 5.0;
        let l = 6.0;
        let entry = 0.5;
        let n = ((entry + l / v + 0.5) * fs) as usize;
        let acc: Vec<f64> = (0..n)
            .map(|i| {
                let t = i as f64 / fs;
                let x = v * (t - entry);
                let tri = if (0.0..=l).contains(&x) {
                    1.0 - (x - 3.0).abs() / 3.0
                } else {
                    0.0
                };
                let bump = if (4.0..4.2).contains(&x) {
                    0.43 * tri
                } else {
                    0.0
                };
                // A weak 48 Hz ripple the 16-sample average passes at 21.5 %.
                let other = 2e-3 * (2.0 * PI * 48.0 * t).sin();
                tri + bump + 0.5 * (2.0 * PI * 32.0 * t).sin() + other
            })
            .collect();
        let crossing = Crossing {
            entry_s: entry,
            speed_mps: v,
            bridge_length_m: l,
            sensor_x_m: 3.0,
            wheelbase_m: 0.0,
        };
        let params = DamageLocatorParams {
            dominant_band_hz: Some((10.0, 100.0)),
            ..Default::default()
        };
        let d = locate_damage(&acc, fs, &crossing, &params).unwrap();
        assert_eq!(d.location.span_samples, 16, "{:?}", d.location);
        let x = d.location.location_m.unwrap();
        assert!((x - 4.1).abs() < 0.11, "{:?}", d.location);
        assert!(d.location.detected, "{:?}", d.location);
    }

    #[test]
    fn bad_crossings_are_errors() {
        let acc = vec![0.0; 1024];
        let mut c = Crossing {
            entry_s: 0.1,
            speed_mps: 0.0,
            bridge_length_m: 6.0,
            sensor_x_m: 3.0,
            wheelbase_m: 0.0,
        };
        let p = DamageLocatorParams::default();
        assert!(locate_damage(&acc, 512.0, &c, &p).is_err());
        c.speed_mps = 10.0;
        c.entry_s = 100.0;
        assert!(matches!(
            locate_damage(&acc, 512.0, &c, &p),
            Err(AnalysisError::OutsideRecord(_)) | Err(AnalysisError::Signal(_))
        ));
    }
}
