//! Time–frequency and EMD analysis of one event's bridge acceleration (issue 6).
//!
//! Two of the papers read the bridge's state from the shape of its acceleration under a vehicle
//! rather than from weights: seed-003 locates damage from the first IMF of the period-averaged
//! acceleration ([`damage`]), seed-004 follows the bridge frequency through the crossing with a
//! normalised CWT ([`frequency`]). [`analyze_event`] runs both on one event and bundles the
//! numbers and the maps into an [`EventAnalysis`] (serde) that `bridgewatch analyze` writes as
//! JSON and plots, and that the API can serve. A caller with an [`EventSignals`] and its
//! [`VehicleRecord`] from anywhere (a recording, the database) calls [`analyze_signals`].
//!
//! Pure like the numeric rooms: synchronous, deterministic, no I/O; built on `signal`.
//! Algorithms, choices and the studies' numbers: `docs/analysis.md`.

pub(crate) mod damage;
pub(crate) mod frequency;
pub(crate) mod site;

use serde::{Deserialize, Serialize};
use thiserror::Error;

use crate::model::{EventSignals, NS_PER_S, VehicleRecord};
use crate::signal::SignalError;

pub use damage::{DamageAnalysis, DamageLocation, DamageLocatorParams, locate_damage};
pub use frequency::{FrequencyAnalysis, FrequencyTrack, FrequencyTrackParams, track_frequency};
pub use site::analysis_for;

/// Serde for `f64` fields that may hold NaN ("no value"): NaN is written as `null` (JSON has no
/// NaN) and `null` reads back as NaN, so an [`EventAnalysis`] survives a JSON round trip.
pub(crate) mod nan_as_null {
    use serde::{Deserialize, Deserializer, Serializer};

    pub fn serialize<S: Serializer>(v: &f64, s: S) -> Result<S::Ok, S::Error> {
        if v.is_finite() {
            s.serialize_f64(*v)
        } else {
            s.serialize_none()
        }
    }

    pub fn deserialize<'de, D: Deserializer<'de>>(d: D) -> Result<f64, D::Error> {
        Ok(Option::<f64>::deserialize(d)?.unwrap_or(f64::NAN))
    }

    /// The same for a `Vec<f64>`.
    pub(crate) mod vec {
        use serde::{Deserialize, Deserializer, Serializer, ser::SerializeSeq};

        pub fn serialize<S: Serializer>(v: &[f64], s: S) -> Result<S::Ok, S::Error> {
            let mut seq = s.serialize_seq(Some(v.len()))?;
            for x in v {
                seq.serialize_element(&Some(*x).filter(|x| x.is_finite()))?;
            }
            seq.end()
        }

        pub fn deserialize<'de, D: Deserializer<'de>>(d: D) -> Result<Vec<f64>, D::Error> {
            Ok(Vec::<Option<f64>>::deserialize(d)?
                .into_iter()
                .map(|x| x.unwrap_or(f64::NAN))
                .collect())
        }
    }
}

/// Everything that can go wrong in the `analysis` room.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum AnalysisError {
    #[error(transparent)]
    Signal(#[from] SignalError),
    #[error("invalid parameter `{name}`: {reason}")]
    InvalidParameter { name: &'static str, reason: String },
    /// The crossing does not fit in the record.
    #[error("crossing outside the record: {0}")]
    OutsideRecord(String),
    /// The event has no acceleration signal.
    #[error("the event has no acceleration signal")]
    NoAcceleration,
    /// The site cannot be analysed (no acceleration source, no bridge model).
    #[error("site: {0}")]
    Site(String),
}

/// The kinematics of one crossing, relative to the record being analysed.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Crossing {
    /// Time the first axle reaches the bridge start (x = 0), s from the first sample.
    pub entry_s: f64,
    /// Constant vehicle speed, m/s.
    pub speed_mps: f64,
    /// Bridge (span) length, m.
    pub bridge_length_m: f64,
    /// Position of the acceleration sensor along the bridge, m.
    pub sensor_x_m: f64,
    /// First-to-last axle distance, m (0 for one axle); the vehicle centre is at half of it.
    pub wheelbase_m: f64,
}

impl Crossing {
    fn validate(&self) -> Result<(), AnalysisError> {
        let ok = self.entry_s.is_finite()
            && self.speed_mps.is_finite()
            && self.speed_mps > 0.0
            && self.bridge_length_m.is_finite()
            && self.bridge_length_m > 0.0
            && self.sensor_x_m.is_finite()
            && self.wheelbase_m.is_finite()
            && self.wheelbase_m >= 0.0;
        if ok {
            Ok(())
        } else {
            Err(AnalysisError::InvalidParameter {
                name: "crossing",
                reason: format!("need a finite entry, speed > 0, length > 0: {self:?}"),
            })
        }
    }
}

/// Settings of [`analyze_event`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AnalysisParams {
    /// Empty-bridge first frequency, Hz (from the model or a free-vibration measurement).
    pub reference_hz: f64,
    pub frequency: FrequencyTrackParams,
    pub damage: DamageLocatorParams,
    /// Largest number of time columns kept in the JSON/plot map (the map is decimated).
    pub map_columns: usize,
}

impl AnalysisParams {
    /// Defaults around a bridge whose first frequency is `reference_hz`: the CWT band ±40 %
    /// around it, the moving-average dominant frequency searched from half of it up.
    pub fn for_bridge(reference_hz: f64, fs_hz: f64) -> Self {
        let damage = DamageLocatorParams {
            dominant_band_hz: Some((0.5 * reference_hz, 0.45 * fs_hz)),
            ..Default::default()
        };
        Self {
            reference_hz,
            frequency: FrequencyTrackParams::around(reference_hz),
            damage,
            map_columns: 256,
        }
    }
}

/// The normalised CWT energy map, decimated in time for storage and plots.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct EnergyMap {
    /// Pseudo-frequency of each row, Hz (ascending).
    pub freqs_hz: Vec<f64>,
    /// Time of each column, s from the first sample.
    pub times_s: Vec<f64>,
    /// `values[row][column]`: share of the instantaneous energy (each full column sums to 1).
    pub values: Vec<Vec<f32>>,
    /// The ridge at the same columns, Hz (`None` where the map has no energy).
    pub ridge_hz: Vec<Option<f64>>,
}

/// The IMFs of the period-averaged on-bridge acceleration.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Imfs {
    /// Time of sample 0, s from the first sample of the record.
    pub t0_s: f64,
    /// Sample rate, Hz.
    pub sample_rate_hz: f64,
    /// The averaged signal the EMD decomposed.
    pub filtered: Vec<f64>,
    /// IMFs, highest frequency first.
    pub imfs: Vec<Vec<f64>>,
}

/// Everything `analyze` reports about one event.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct EventAnalysis {
    /// Time of the first sample, ns since the Unix epoch.
    pub start_ns: i64,
    pub sample_rate_hz: f64,
    pub crossing: Crossing,
    /// The analysed acceleration (units of the source: m/s², or strain/s² when derived).
    pub acceleration: Vec<f64>,
    /// seed-004: the ridge and the frequency shift.
    pub frequency: FrequencyTrack,
    pub energy_map: EnergyMap,
    /// seed-003: the IMFs and the damage location.
    pub imfs: Imfs,
    pub damage: DamageLocation,
}

/// Analyse one event's acceleration `acc` (module docs).
pub fn analyze_event(
    acc: &[f64],
    fs_hz: f64,
    start_ns: i64,
    crossing: Crossing,
    params: &AnalysisParams,
) -> Result<EventAnalysis, AnalysisError> {
    if acc.is_empty() {
        return Err(AnalysisError::NoAcceleration);
    }
    let fa = track_frequency(
        acc,
        fs_hz,
        &crossing,
        params.reference_hz,
        &params.frequency,
    )?;
    let da = locate_damage(acc, fs_hz, &crossing, &params.damage)?;
    let n = acc.len();
    let step = n.div_ceil(params.map_columns.max(1)).max(1);
    let cols: Vec<usize> = (0..n).step_by(step).collect();
    let map = &fa.map;
    let energy_map = EnergyMap {
        freqs_hz: map.freqs_hz.clone(),
        times_s: cols.iter().map(|&k| k as f64 / fs_hz).collect(),
        values: (0..map.power.nrows())
            .map(|r| cols.iter().map(|&k| map.power[(r, k)] as f32).collect())
            .collect(),
        ridge_hz: cols
            .iter()
            .map(|&k| Some(fa.track.ridge_hz[k]).filter(|f| f.is_finite()))
            .collect(),
    };
    Ok(EventAnalysis {
        start_ns,
        sample_rate_hz: fs_hz,
        crossing,
        acceleration: acc.to_vec(),
        frequency: fa.track,
        energy_map,
        imfs: Imfs {
            t0_s: da.location.window_t0_s,
            sample_rate_hz: fs_hz,
            filtered: da.filtered,
            imfs: da.imfs,
        },
        damage: da.location,
    })
}

/// [`analyze_event`] on the acceleration of an event the B-WIM engine emitted: the entry time
/// and speed come from its record, the span and sensor position from the caller (the site).
pub fn analyze_signals(
    signals: &EventSignals,
    record: &VehicleRecord,
    bridge_length_m: f64,
    sensor_x_m: f64,
    params: &AnalysisParams,
) -> Result<EventAnalysis, AnalysisError> {
    if signals.acceleration.is_empty() {
        return Err(AnalysisError::NoAcceleration);
    }
    let acc: Vec<f64> = signals.acceleration.iter().map(|&v| f64::from(v)).collect();
    let crossing = Crossing {
        entry_s: (record.time_ns - signals.start_ns) as f64 / NS_PER_S as f64,
        speed_mps: record.speed_mps,
        bridge_length_m,
        sensor_x_m,
        wheelbase_m: record.spacings_m.iter().sum(),
    };
    analyze_event(
        &acc,
        f64::from(signals.sample_rate_hz),
        signals.start_ns,
        crossing,
        params,
    )
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::f64::consts::PI;

    /// A 33 Hz decaying tone after 0.5 s of silence: the analysis serialises to JSON and reads
    /// back to the same JSON, NaN ("no value", as an empty map column gives) ↔ `null`, and the
    /// decimated map keeps at most `map_columns` columns.
    #[test]
    fn event_analysis_round_trips_through_json() {
        let fs = 512.0;
        let acc: Vec<f64> = (0..2048)
            .map(|i| {
                let t = i as f64 / fs - 0.5;
                if t < 0.0 {
                    0.0
                } else {
                    (-2.0 * t).exp() * (2.0 * PI * 33.0 * t).sin() + 0.1 * t
                }
            })
            .collect();
        let crossing = Crossing {
            entry_s: 0.6,
            speed_mps: 10.0,
            bridge_length_m: 6.0,
            sensor_x_m: 3.0,
            wheelbase_m: 0.0,
        };
        let mut params = AnalysisParams::for_bridge(33.0, fs);
        params.frequency.pad_s = 0.0;
        let mut a = analyze_event(&acc, fs, 7, crossing, &params).unwrap();
        a.frequency.ridge_hz[0] = f64::NAN;
        a.damage.noise_sigma = f64::NAN;
        assert!(a.energy_map.times_s.len() <= 256);
        let json = serde_json::to_string(&a).unwrap();
        let back: EventAnalysis = serde_json::from_str(&json).unwrap();
        assert_eq!(serde_json::to_string(&back).unwrap(), json);
        assert!(back.frequency.ridge_hz[0].is_nan() && back.damage.noise_sigma.is_nan());
        assert!(json.contains("\"noise_sigma\":null"));
        assert!(analyze_event(&[], fs, 0, crossing, &params).is_err());
    }
}
