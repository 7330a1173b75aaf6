//! The calibration file: influence lines per lane, with their metadata and format version.
//!
//! These are the types the engine reads ([`super::engine::WimEngine::new`] takes a
//! [`Calibration`]) and the calibration procedure ([`super::calibrate`]) writes. They live apart
//! from that procedure, which runs the engine itself, so the engine depends on the file format
//! only and the two modules import no circle. The JSON form (`format_version` 1, additive
//! fields defaulted for older files) is documented in docs/wim.md.

use super::WimError;
use super::il::InfluenceLine;
use crate::config::Site;
use serde::{Deserialize, Serialize};

/// Version of the calibration file format this build writes and reads.
pub const FORMAT_VERSION: u32 = 1;

/// How the lines were calibrated.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum CalibrationMethod {
    Matrix,
    PerTruckAligned,
}

/// One lane's calibrated lines.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct LaneCalibration {
    pub lane: u8,
    /// The weighing channels whose sum the strain line describes.
    pub weighing_channels: Vec<u16>,
    /// Strain line of the weighing sum, strain per N.
    pub strain: InfluenceLine,
    /// Channel of the acceleration line, if calibrated.
    pub acceleration_channel: Option<u16>,
    /// Acceleration line per unit v² (strain·s⁻² per N per (m/s)²).
    pub acceleration: Option<InfluenceLine>,
    pub trucks: usize,
    /// Range of the calibration trucks' deck temperatures, °C.
    pub temperature_range_c: [f64; 2],
    /// Range of their speeds, m/s.
    pub speed_range_mps: [f64; 2],
    /// Effective distance between the lane's FAD sensors for speed, m: the geometric distance
    /// scaled by the median ratio of the trucks' known speeds to the measured ones (absent in
    /// older files: the geometric distance is used).
    #[serde(default)]
    pub fad_distance_m: Option<f64>,
    /// Acceleration lines per speed band (per unit v², like `acceleration`), in increasing
    /// speed; the engine interpolates between the two bands around the measured speed (absent
    /// in older files, and empty when too few trucks: `acceleration` is used).
    #[serde(default)]
    pub acceleration_bands: Vec<SpeedBandLine>,
    /// The strain factor as a function of speed and deck temperature (absent in older files and
    /// when the calibration trucks do not span either: the factor is 1, the line alone).
    #[serde(default)]
    pub factor: Option<FactorModel>,
    /// Transverse factors of the lane's group of shared weighing gauges (`wim::transverse`):
    /// each gauge's share of the lane's response, summing to 1 (absent in older files and for
    /// lanes whose gauges serve them alone: not needed; then the prior of `[wim]`).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub transverse: Vec<GaugeShare>,
    /// Cross-talk into this lane's weighing sum from the other lanes' vehicles (lanes whose
    /// weighing gauges are disjoint from this lane's; shared gauges are separated by
    /// `transverse` instead): per other lane, the response of this lane's sum per unit of that
    /// lane's own sum while its vehicle is alone on the bridge. The engine takes the other
    /// lanes' vehicles out of a lane's sum with them when they overlap (docs/wim.md, "Multiple
    /// presence"). Absent in older files and for one-lane sites: no correction.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub cross_talk: Vec<CrossTalk>,
}

/// The response of a lane's weighing sum to a vehicle in lane `lane`, per unit of lane `lane`'s
/// own weighing sum (dimensionless: both sums are in the channels' units).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct CrossTalk {
    pub lane: u8,
    pub ratio: f64,
}

/// One gauge's transverse factor for a lane.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct GaugeShare {
    pub channel: u16,
    pub share: f64,
}

/// The lane's strain factor g(v, T) = 1 + a_T·(T − T_ref) + a_v·(v − v_ref): the measured
/// response over the line's prediction, fitted on the calibration passes (docs/calibration.md).
/// The line is the line at (T_ref, v_ref); the engine divides a vehicle's strain loads by g.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct FactorModel {
    /// Mean deck temperature of the passes, °C.
    pub reference_temperature_c: f64,
    /// Mean measured speed of the passes, m/s.
    pub reference_speed_mps: f64,
    /// a_T, per °C (`None`: no temperature term).
    pub per_degree_c: Option<f64>,
    /// Its standard error.
    pub per_degree_c_se: Option<f64>,
    /// a_v, per m/s (`None`: no speed term).
    pub per_mps: Option<f64>,
    /// Its standard error.
    pub per_mps_se: Option<f64>,
    /// The passes' temperatures, °C: g is evaluated with T clamped to it.
    pub temperature_range_c: [f64; 2],
    /// The passes' speeds, m/s: g is evaluated with v clamped to it.
    pub speed_range_mps: [f64; 2],
    /// Passes the model was fitted to.
    pub passes: usize,
    /// Standard deviation of the passes' factors about the model (relative).
    pub residual_std: f64,
}

impl FactorModel {
    /// g(v, T), v and T clamped to the calibration's ranges; without a temperature, T_ref.
    pub fn at(&self, speed_mps: f64, temperature_c: Option<f64>) -> f64 {
        let clamp = |x: f64, [a, b]: [f64; 2]| {
            if a.is_finite() && b.is_finite() && a <= b {
                x.clamp(a, b)
            } else {
                x
            }
        };
        let mut g = 1.0;
        if let (Some(a), Some(t)) = (self.per_degree_c, temperature_c)
            && t.is_finite()
        {
            g += a * (clamp(t, self.temperature_range_c) - self.reference_temperature_c);
        }
        if let Some(a) = self.per_mps
            && speed_mps.is_finite()
        {
            g += a * (clamp(speed_mps, self.speed_range_mps) - self.reference_speed_mps);
        }
        g
    }

    /// Finite coefficients and a factor that stays positive over the calibrated ranges.
    fn is_valid(&self) -> bool {
        let ok = |x: Option<f64>| x.is_none_or(f64::is_finite);
        let (v, t) = (self.speed_range_mps, self.temperature_range_c);
        ok(self.per_degree_c)
            && ok(self.per_mps)
            && (self.per_degree_c.is_none() || self.reference_temperature_c.is_finite())
            && (self.per_mps.is_none() || self.reference_speed_mps.is_finite())
            && [(v[0], t[0]), (v[0], t[1]), (v[1], t[0]), (v[1], t[1])]
                .iter()
                .all(|&(v, t)| {
                    let g = self.at(v, Some(t));
                    g.is_finite() && g > 0.0
                })
    }
}

/// An acceleration line calibrated on the trucks of one speed band.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SpeedBandLine {
    /// Mean measured speed of the band's trucks, m/s (where the line applies exactly).
    pub speed_mps: f64,
    /// Slowest and fastest of them, m/s.
    pub speed_range_mps: [f64; 2],
    pub trucks: usize,
    pub line: InfluenceLine,
}

/// A calibration file.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Calibration {
    pub format_version: u32,
    pub site: String,
    /// When it was made, as the caller states it (e.g. RFC 3339).
    pub created: String,
    pub method: CalibrationMethod,
    pub lanes: Vec<LaneCalibration>,
}

impl Calibration {
    pub fn lane(&self, id: u8) -> Option<&LaneCalibration> {
        self.lanes.iter().find(|l| l.lane == id)
    }

    pub fn to_json(&self) -> String {
        serde_json::to_string_pretty(self).expect("calibration serialises")
    }

    /// Parse a calibration file, refusing other format versions.
    pub fn from_json(text: &str) -> Result<Self, WimError> {
        let v: serde_json::Value =
            serde_json::from_str(text).map_err(|e| WimError::CalibrationFile(e.to_string()))?;
        match v.get("format_version").and_then(|x| x.as_u64()) {
            Some(x) if x == u64::from(FORMAT_VERSION) => {}
            Some(x) => {
                return Err(WimError::CalibrationFile(format!(
                    "format version {x}, this build reads {FORMAT_VERSION}"
                )));
            }
            None => return Err(WimError::CalibrationFile("no format_version".into())),
        }
        serde_json::from_value(v).map_err(|e| WimError::CalibrationFile(e.to_string()))
    }

    /// The calibration must name lanes and channels of `site` as the site has them.
    pub fn check_site(&self, site: &Site) -> Result<(), WimError> {
        for l in &self.lanes {
            let lane = site.lane(l.lane).ok_or(WimError::UnknownLane(l.lane))?;
            if lane.weighing_channels != l.weighing_channels {
                return Err(WimError::CalibrationFile(format!(
                    "lane {}: calibrated on channels {:?}, the site weighs with {:?}",
                    l.lane, l.weighing_channels, lane.weighing_channels
                )));
            }
            let bad = |il: &InfluenceLine| {
                (il.dx_m.is_nan() || il.dx_m <= 0.0)
                    || il.ordinates.len() < 2
                    || il.ordinates.iter().any(|x| !x.is_finite())
            };
            if bad(&l.strain)
                || l.acceleration.as_ref().is_some_and(bad)
                || l.acceleration_bands.iter().any(|b| bad(&b.line))
                || l.acceleration_bands
                    .windows(2)
                    .any(|w| !(w[0].speed_mps < w[1].speed_mps))
            {
                return Err(WimError::CalibrationFile(format!(
                    "lane {}: malformed influence line",
                    l.lane
                )));
            }
            if l.transverse
                .iter()
                .any(|g| !g.share.is_finite() || site.channel(g.channel).is_none())
            {
                return Err(WimError::CalibrationFile(format!(
                    "lane {}: a transverse factor is not finite or names a channel the site \
                     does not have",
                    l.lane
                )));
            }
            if l.cross_talk.iter().any(|c| {
                !(c.ratio.is_finite() && c.ratio.abs() < 1.0)
                    || c.lane == l.lane
                    || site.lane(c.lane).is_none()
            }) {
                return Err(WimError::CalibrationFile(format!(
                    "lane {}: a cross-talk ratio is not finite, not below 1 in magnitude, or names                      this lane or a lane the site does not have",
                    l.lane
                )));
            }
            if l.factor.is_some_and(|f| !f.is_valid()) {
                return Err(WimError::CalibrationFile(format!(
                    "lane {}: malformed speed/temperature factor (non-finite, or not positive \
                     over its ranges)",
                    l.lane
                )));
            }
        }
        Ok(())
    }
}
