//! seed-004's frequency-shift tracking: the CWT ridge of bridge acceleration through a crossing.
//!
//! seed-004 (§3.2, §5.3; seed-004_freq.md) follows the bridge's first frequency while a vehicle
//! crosses with a Modified Littlewood–Paley CWT of mid-span acceleration, zero-padded, normalised
//! by the instantaneous energy, and reads the frequency at the instant the vehicle is at
//! mid-span against the empty-bridge frequency (2.69 Hz → 2.43 Hz for V1, −9.7 %). Here:
//!
//! 1. CWT ([`crate::signal::cwt::cwt`]) on `n_freqs` log-spaced pseudo-frequencies in `band_hz`,
//!    `pad_s` of zeros each side (seed-004: 2 s for the beam), normalised so every time column
//!    sums to 1.
//! 2. Ridge with a continuity penalty (dynamic programming; `ridge_penalty` in ln-power per row).
//! 3. The shift: the ridge at the time the vehicle's centre (first axle + half the wheelbase) is
//!    at mid-span, its relative difference from `reference_hz`, and the ridge minimum over the
//!    time the first axle is on the bridge, with the vehicle-centre position at that minimum.
//!    The paper smooths its slice over five crossings; one crossing is read here as it is, and
//!    the ridge value at mid-span is the median over ±`midspan_window_m` of travel.

use serde::{Deserialize, Serialize};

use super::{AnalysisError, Crossing};
use crate::signal::cwt::{CwtNormalisation, CwtParams, Scalogram, Wavelet, cwt};

/// Settings of the frequency tracker.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FrequencyTrackParams {
    /// Mother wavelet; seed-004 uses MLP (σ = 1.25 here, see `signal::cwt`).
    pub wavelet: Wavelet,
    /// Band of the map and of the ridge search, Hz.
    pub band_hz: (f64, f64),
    /// Number of log-spaced pseudo-frequencies.
    pub n_freqs: usize,
    /// Zeros added at each end, s (seed-004: 2 s for the beam).
    pub pad_s: f64,
    /// Ridge continuity penalty, ln-power per row step (0: argmax per sample).
    pub ridge_penalty: f64,
    /// Half-width of travel around mid-span over which the mid-span value is the median, m.
    pub midspan_window_m: f64,
}

impl FrequencyTrackParams {
    /// MLP, 96 frequencies, 2 s padding, penalty 0.5, ±0.1 m, around `reference_hz` (±40 %).
    pub fn around(reference_hz: f64) -> Self {
        Self {
            wavelet: Wavelet::littlewood_paley(),
            band_hz: (0.6 * reference_hz, 1.4 * reference_hz),
            n_freqs: 96,
            pad_s: 2.0,
            ridge_penalty: 0.5,
            midspan_window_m: 0.1,
        }
    }
}

/// The frequency track of one crossing.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct FrequencyTrack {
    /// Empty-bridge frequency the shift is measured against, Hz.
    pub reference_hz: f64,
    /// Ridge frequency at every sample, Hz (NaN where the map has no energy; `null` in JSON).
    #[serde(with = "super::nan_as_null::vec")]
    pub ridge_hz: Vec<f64>,
    /// Ridge at the time the vehicle centre is at mid-span (median over the window), Hz.
    pub midspan_hz: Option<f64>,
    /// `midspan_hz / reference_hz − 1`.
    pub midspan_shift: Option<f64>,
    /// Lowest ridge value while the first axle is on the bridge, Hz.
    pub min_hz: Option<f64>,
    /// `min_hz / reference_hz − 1`.
    pub min_shift: Option<f64>,
    /// Position of the vehicle centre at that minimum, m from the bridge start.
    pub min_position_m: Option<f64>,
}

/// The normalised scalogram and the track read from it.
#[derive(Debug, Clone, PartialEq)]
pub struct FrequencyAnalysis {
    /// Energy-normalised map (each column sums to 1).
    pub map: Scalogram,
    pub track: FrequencyTrack,
}

/// Track the bridge frequency in `acc` (module docs).
pub fn track_frequency(
    acc: &[f64],
    fs_hz: f64,
    crossing: &Crossing,
    reference_hz: f64,
    params: &FrequencyTrackParams,
) -> Result<FrequencyAnalysis, AnalysisError> {
    crossing.validate()?;
    let (lo, hi) = params.band_hz;
    if !(lo > 0.0 && hi > lo) || params.n_freqs < 2 || !(params.pad_s >= 0.0) {
        return Err(AnalysisError::InvalidParameter {
            name: "band_hz",
            reason: format!(
                "need 0 < lo < hi, n_freqs ≥ 2, pad_s ≥ 0; got {:?}, {}, {}",
                params.band_hz, params.n_freqs, params.pad_s
            ),
        });
    }
    if !(reference_hz > 0.0) {
        return Err(AnalysisError::InvalidParameter {
            name: "reference_hz",
            reason: format!("must be > 0, got {reference_hz}"),
        });
    }
    let mut cp = CwtParams::log_spaced(params.wavelet, lo, hi, params.n_freqs)
        .with_padding((params.pad_s * fs_hz).round() as usize);
    cp.normalisation = CwtNormalisation::Amplitude;
    let map = cwt(acc, fs_hz, &cp)?.normalised();
    let ridge_hz = map.ridge(params.ridge_penalty);
    let v = crossing.speed_mps;
    let l = crossing.bridge_length_m;
    let centre_at = |t: f64| v * (t - crossing.entry_s) - 0.5 * crossing.wheelbase_m;
    let n = ridge_hz.len();
    let t_of = |k: usize| k as f64 / fs_hz;
    // Median of the ridge while the centre is within ±window of mid-span.
    let near: Vec<f64> = (0..n)
        .filter(|&k| (centre_at(t_of(k)) - 0.5 * l).abs() <= params.midspan_window_m)
        .map(|k| ridge_hz[k])
        .filter(|f| f.is_finite())
        .collect();
    let midspan_hz = if near.is_empty() {
        None
    } else {
        let mut s = near;
        s.sort_by(f64::total_cmp);
        Some(s[s.len() / 2])
    };
    let on: Vec<usize> = (0..n)
        .filter(|&k| {
            let x = v * (t_of(k) - crossing.entry_s);
            (0.0..=l).contains(&x) && ridge_hz[k].is_finite()
        })
        .collect();
    let kmin = on
        .iter()
        .copied()
        .min_by(|&a, &b| ridge_hz[a].total_cmp(&ridge_hz[b]));
    let track = FrequencyTrack {
        reference_hz,
        midspan_shift: midspan_hz.map(|f| f / reference_hz - 1.0),
        midspan_hz,
        min_hz: kmin.map(|k| ridge_hz[k]),
        min_shift: kmin.map(|k| ridge_hz[k] / reference_hz - 1.0),
        min_position_m: kmin.map(|k| centre_at(t_of(k))),
        ridge_hz,
    };
    Ok(FrequencyAnalysis { map, track })
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::f64::consts::PI;

    /// A frequency-modulated tone whose frequency dips along sin² from 2.69 Hz to 2.27 Hz and
    /// back while a "vehicle" (v = 0.93 m/s, L = 5.4 m, entry at 2 s) crosses — the stand-in of
    /// seed-004_freq.md §3.2 for the V1 eigen-curve. Sampled at 128 Hz. A narrow-band MLP slice
    /// averages the curved frequency law over its time support, biased towards 2.69 Hz: the
    /// reference's table gives 2.35 Hz at σ = 1.19 and 2.28 Hz at σ = 1.3, so σ = 1.25 must read
    /// 2.25–2.36 Hz at mid-span (measured 2.32 Hz), a shift between −12 % and −16.5 %, and the
    /// ridge minimum must sit within 0.5 m of mid-span.
    #[test]
    fn dip_of_a_synthetic_fm_tone_is_tracked() {
        let fs = 128.0;
        let (v, l, entry) = (0.93, 5.4, 2.0);
        let dur = entry + l / v + 2.0;
        let n = (dur * fs) as usize;
        let mut phase = 0.0;
        let acc: Vec<f64> = (0..n)
            .map(|i| {
                let t = i as f64 / fs;
                let x = v * (t - entry);
                let f = if (0.0..=l).contains(&x) {
                    2.69 - 0.42 * (PI * x / l).sin().powi(2)
                } else {
                    2.69
                };
                phase += 2.0 * PI * f / fs;
                phase.sin()
            })
            .collect();
        let c = Crossing {
            entry_s: entry,
            speed_mps: v,
            bridge_length_m: l,
            sensor_x_m: 2.7,
            wheelbase_m: 0.0,
        };
        let p = FrequencyTrackParams::around(2.69);
        let a = track_frequency(&acc, fs, &c, 2.69, &p).unwrap();
        let mid = a.track.midspan_hz.unwrap();
        assert!(mid > 2.25 && mid < 2.36, "{mid}");
        assert!(
            (a.track.min_position_m.unwrap() - 2.7).abs() < 0.5,
            "{:?}",
            a.track
        );
        let shift = a.track.midspan_shift.unwrap();
        assert!(shift < -0.12 && shift > -0.165, "{shift}");
    }
}
