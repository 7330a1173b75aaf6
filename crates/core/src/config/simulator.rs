//! The `[simulator]` section: how the built-in vehicle–bridge interaction simulator plays a site.
//!
//! Real sites ignore this section. Plain numbers in SI units with the unit in the key name; every
//! field has a documented default (see `docs/physics.md` for their sources), so the section may be
//! left out entirely.
// `!(x >= 0.0)` is deliberate throughout: unlike `x < 0.0` it also rejects NaN.
#![allow(clippy::neg_cmp_op_on_partial_ord)]

use serde::{Deserialize, Serialize};

use super::Channel;

#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SimulatorConfig {
    pub integration: IntegrationConfig,
    pub road: RoadConfig,
    pub sensors: SensorModelConfig,
    pub traffic: TrafficConfig,
    pub environment: EnvironmentConfig,
    /// Damage scenarios applied in order (their stiffness factors multiply).
    pub damage: Vec<DamageScenario>,
    /// What real bridges and loggers do that the plain simulator does not (issue 14): all off
    /// by default, and then the simulator's output is unchanged. `config/hazards.toml` turns
    /// them all on. Docs: `docs/road-and-traffic.md` §5.
    #[serde(skip_serializing_if = "HazardsConfig::is_off")]
    pub hazards: HazardsConfig,
}

/// The `[simulator.hazards]` section (docs/road-and-traffic.md §5). Every field is off by
/// default.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct HazardsConfig {
    /// Draw the axle loads of the articulated classes (`113`, `123`, `1113`) from a mixture of
    /// loading states (empty, part-loaded with a light trailer, loaded), axle group by axle
    /// group, instead of the GVW-share model (`vbi::traffic::LoadingStateModel`).
    pub loading_states: bool,
    /// The logger's anti-alias low-pass, applied to every channel before sampling.
    pub antialias: Option<AntiAliasConfig>,
    /// Strain channels are written in logger units: one unit is this much strain (e.g. 1e-4:
    /// a 60 µε truck peak reads 0.6). The site file is not told (its `units` stay as they are),
    /// as when a logger's gain is unknown; calibration absorbs the scale.
    pub logger_strain_per_unit: Option<f64>,
    /// Temperature-dependent end restraint of the deck (surfacing and bearings stiffen in the
    /// cold): replaces `bridge.end_rotational_stiffness` by k(T) (`vbi::restraint`).
    pub end_restraint: Option<EndRestraintConfig>,
    /// Slow baseline wander of the strain gauges (thermal apparent strain and a slow random
    /// walk), `vbi::sensors::BaselineWander`.
    pub baseline_wander: Option<BaselineWanderConfig>,
}

impl HazardsConfig {
    /// True when every hazard is off (the section may then be left out).
    pub fn is_off(&self) -> bool {
        *self == Self::default()
    }

    /// Problems with the section.
    pub fn validate(&self, sample_rate_hz: Option<u32>, out: &mut Vec<String>) {
        if let Some(a) = &self.antialias {
            super::wim::check_lowpass(
                "hazards.antialias",
                a.cutoff_hz,
                a.order,
                sample_rate_hz,
                out,
            );
        }
        if let Some(u) = self.logger_strain_per_unit
            && !(u > 0.0 && u.is_finite())
        {
            out.push(format!(
                "hazards.logger_strain_per_unit must be > 0, got {u}"
            ));
        }
        if let Some(r) = &self.end_restraint {
            if !(r.alpha_ref >= 0.0 && r.alpha_ref.is_finite()) {
                out.push(format!(
                    "hazards.end_restraint.alpha_ref must be ≥ 0, got {}",
                    r.alpha_ref
                ));
            }
            if !r.reference_c.is_finite() {
                out.push(format!(
                    "hazards.end_restraint.reference_c must be finite, got {}",
                    r.reference_c
                ));
            }
            for (name, v) in [
                ("halving_c", r.halving_c),
                ("update_fraction", r.update_fraction),
            ] {
                if !(v > 0.0 && v.is_finite()) {
                    out.push(format!("hazards.end_restraint.{name} must be > 0, got {v}"));
                }
            }
        }
        if let Some(w) = &self.baseline_wander {
            for (name, v) in [
                ("thermal_strain_per_c", w.thermal_strain_per_c),
                ("thermal_spread", w.thermal_spread),
                ("walk_std", w.walk_std),
            ] {
                if !(v >= 0.0 && v.is_finite()) {
                    out.push(format!(
                        "hazards.baseline_wander.{name} must be ≥ 0, got {v}"
                    ));
                }
            }
            if !(w.walk_time_s > 0.0 && w.walk_time_s.is_finite()) {
                out.push(format!(
                    "hazards.baseline_wander.walk_time_s must be > 0, got {}",
                    w.walk_time_s
                ));
            }
        }
    }
}

/// A Butterworth low-pass of the given order (cascaded second-order sections, a first-order one
/// for an odd order), discretised by the bilinear transform prewarped at the cut-off.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct AntiAliasConfig {
    /// −3 dB frequency, Hz (SiWIM exports at 35 Hz).
    pub cutoff_hz: f64,
    /// Filter order (4 = 24 dB/octave).
    #[serde(default = "default_antialias_order")]
    pub order: u32,
}

fn default_antialias_order() -> u32 {
    4
}

/// End restraint that follows the deck temperature: the dimensionless restraint
/// α = k·L/(2·E·I) of each end spring halves every `halving_c` °C above `reference_c`
/// (α(T) = alpha_ref·2^(−(T − reference_c)/halving_c)).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct EndRestraintConfig {
    /// α at `reference_c` (0 = pinned, ∞ = fixed; 1 takes 25 % off the pinned mid-span moment).
    pub alpha_ref: f64,
    /// Reference deck temperature, °C.
    pub reference_c: f64,
    /// Temperature rise that halves the restraint, °C.
    pub halving_c: f64,
    /// Rebuild the bridge when α has moved by this fraction since the last rebuild (the bridge
    /// is rebuilt only while it is empty and at rest).
    #[serde(default = "default_update_fraction")]
    pub update_fraction: f64,
}

fn default_update_fraction() -> f64 {
    0.01
}

/// Slow baseline wander of the strain channels.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct BaselineWanderConfig {
    /// Apparent strain per °C of deck temperature change (gauge/substrate expansion mismatch
    /// and the uncompensated thermal output of the gauge), strain/°C.
    pub thermal_strain_per_c: f64,
    /// Relative spread of that coefficient between gauges (each gauge draws
    /// β·(1 + spread·z), z standard normal).
    #[serde(default)]
    pub thermal_spread: f64,
    /// Standard deviation of a slow Ornstein–Uhlenbeck walk per gauge (strain).
    #[serde(default)]
    pub walk_std: f64,
    /// Its correlation time, s.
    #[serde(default = "default_walk_time_s")]
    pub walk_time_s: f64,
}

fn default_walk_time_s() -> f64 {
    3600.0
}

impl SimulatorConfig {
    /// Problems with the section, each a sentence naming the field.
    pub fn validate(&self, channels: &[Channel]) -> Vec<String> {
        let mut out = Vec::new();
        let i = &self.integration;
        if i.substeps == 0 || i.substeps > 64 {
            out.push(format!(
                "integration.substeps must be 1..=64, got {}",
                i.substeps
            ));
        }
        if i.scheme == IntegrationScheme::WilsonTheta && !(1.37..=2.0).contains(&i.wilson_theta) {
            out.push(format!(
                "integration.wilson_theta must be in [1.37, 2] for unconditional stability, got {}",
                i.wilson_theta
            ));
        }
        self.road.validate(&mut out);
        let s = &self.sensors;
        for (name, v) in [
            ("sensors.strain_noise_std", s.strain_noise_std),
            (
                "sensors.acceleration_noise_std_mps2",
                s.acceleration_noise_std_mps2,
            ),
            ("sensors.deflection_noise_std_m", s.deflection_noise_std_m),
            ("sensors.drift_std", s.drift_std),
        ] {
            if !(v >= 0.0) {
                out.push(format!("{name} must be ≥ 0, got {v}"));
            }
        }
        if !(s.fad_kernel_width_m > 0.0) {
            out.push(format!(
                "sensors.fad_kernel_width_m must be > 0, got {}",
                s.fad_kernel_width_m
            ));
        }
        let mut lanes: Vec<u8> = channels
            .iter()
            .flat_map(|c| c.lanes.iter().copied())
            .collect();
        lanes.sort_unstable();
        lanes.dedup();
        self.traffic.validate(lanes.len(), &mut out);
        self.environment.validate(&mut out);
        for (k, d) in self.damage.iter().enumerate() {
            d.validate(k, &mut out);
        }
        self.hazards.validate(None, &mut out);
        out
    }
}

/// Time-integration scheme for the coupled vehicle–bridge system.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum IntegrationScheme {
    /// Wilson-θ (seed-000 uses θ = 1.420815).
    WilsonTheta,
    /// Newmark average acceleration (γ = 1/2, β = 1/4).
    NewmarkAverage,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct IntegrationConfig {
    pub scheme: IntegrationScheme,
    pub wilson_theta: f64,
    /// Internal time steps per output sample (the internal rate is `substeps × sample_rate_hz`).
    pub substeps: u32,
    /// Free vibration simulated after the last vehicle leaves the bridge, s.
    pub free_vibration_s: f64,
}

impl Default for IntegrationConfig {
    fn default() -> Self {
        Self {
            scheme: IntegrationScheme::WilsonTheta,
            wilson_theta: 1.420815,
            substeps: 4,
            free_vibration_s: 1.0,
        }
    }
}

/// Road surface in each lane's wheel path (see `docs/road-and-traffic.md`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case", deny_unknown_fields)]
pub enum RoadProfileConfig {
    /// Perfectly smooth road, r ≡ 0.
    Smooth,
    /// ISO 8608 class (A–H) at the class-centre level, random phases from `seed` (mixed with the
    /// run seed and the lane id, so lanes differ).
    Iso8608 { class: String, seed: u64 },
    /// A measured longitudinal profile: CSV with columns `x_m,elevation_m` (header optional, `#`
    /// comments), the same for every lane.
    Csv {
        path: String,
        /// The file's x of the bridge entry, m (lane x = file x − entry_x_m).
        #[serde(default)]
        entry_x_m: f64,
        /// Remove the least-squares line (grade) before use.
        #[serde(default = "default_true")]
        detrend: bool,
        /// Gaussian low-pass standard deviation against scanner noise, m (0 = none; seed-002).
        #[serde(default)]
        lowpass_sigma_m: f64,
    },
}

fn default_true() -> bool {
    true
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct RoadConfig {
    pub profile: RoadProfileConfig,
    /// Approach length before the bridge, m.
    pub approach_m: f64,
    /// Extra road before the approach and after the bridge, m (room for the longest vehicle's
    /// rear axles and for the run-out).
    pub margin_m: f64,
    /// Tyre-patch moving-average length, m (0 = none).
    pub tyre_patch_m: f64,
    /// Grid spacing of generated and resampled profiles, m.
    pub dx_m: f64,
    /// Spatial-frequency band of ISO 8608 synthesis, cycle/m.
    pub band_cpm: [f64; 2],
}

impl Default for RoadConfig {
    fn default() -> Self {
        Self {
            profile: RoadProfileConfig::Iso8608 {
                class: "A".into(),
                seed: 1,
            },
            approach_m: 100.0,
            margin_m: 25.0,
            tyre_patch_m: 0.24,
            dx_m: 0.01,
            band_cpm: [0.01, 10.0],
        }
    }
}

impl RoadConfig {
    /// Problems with the road section.
    pub fn validate(&self, out: &mut Vec<String>) {
        if !(self.approach_m >= 0.0 && self.approach_m.is_finite()) {
            out.push(format!(
                "road.approach_m must be ≥ 0, got {}",
                self.approach_m
            ));
        }
        if !(self.margin_m >= 0.0 && self.margin_m.is_finite()) {
            out.push(format!("road.margin_m must be ≥ 0, got {}", self.margin_m));
        }
        if !(self.tyre_patch_m >= 0.0 && self.tyre_patch_m < 2.0) {
            out.push(format!(
                "road.tyre_patch_m must be in [0, 2) m, got {}",
                self.tyre_patch_m
            ));
        }
        if !(self.dx_m > 0.0 && self.dx_m <= 0.1) {
            out.push(format!(
                "road.dx_m must be in (0, 0.1] m, got {}",
                self.dx_m
            ));
        }
        let [lo, hi] = self.band_cpm;
        if !(lo > 0.0 && hi > lo) {
            out.push(format!(
                "road.band_cpm must satisfy 0 < min < max, got [{lo}, {hi}]"
            ));
        } else if self.dx_m > 0.0 && hi > 0.5 / self.dx_m + 1e-9 {
            out.push(format!(
                "road.band_cpm max {hi} cycle/m exceeds the Nyquist frequency {} of road.dx_m",
                0.5 / self.dx_m
            ));
        }
        match &self.profile {
            RoadProfileConfig::Iso8608 { class, .. } => {
                if !matches!(
                    class.as_str(),
                    "A" | "B" | "C" | "D" | "E" | "F" | "G" | "H"
                ) {
                    out.push(format!(
                        "road.profile.class must be one of A..H, got '{class}'"
                    ));
                }
            }
            RoadProfileConfig::Csv {
                path,
                lowpass_sigma_m,
                entry_x_m,
                ..
            } => {
                if path.trim().is_empty() {
                    out.push("road.profile.path must name a CSV file".to_string());
                }
                if !(*lowpass_sigma_m >= 0.0 && lowpass_sigma_m.is_finite()) {
                    out.push(format!(
                        "road.profile.lowpass_sigma_m must be ≥ 0, got {lowpass_sigma_m}"
                    ));
                }
                if !entry_x_m.is_finite() {
                    out.push(format!(
                        "road.profile.entry_x_m must be finite, got {entry_x_m}"
                    ));
                }
            }
            RoadProfileConfig::Smooth => {}
        }
    }
}

/// How sensor readings are synthesised from the bridge response.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SensorModelConfig {
    /// White-noise standard deviation on strain channels (plain strain ratio).
    pub strain_noise_std: f64,
    pub acceleration_noise_std_mps2: f64,
    pub deflection_noise_std_m: f64,
    /// Standard deviation of the slow offset drift on strain channels (plain strain ratio).
    pub drift_std: f64,
    /// Correlation time of the drift, s.
    pub drift_time_s: f64,
    /// Width (standard deviation) of the local load kernel under a FAD sensor, m.
    pub fad_kernel_width_m: f64,
    /// Peak local strain under a FAD sensor per newton of wheel load directly above it.
    pub fad_local_strain_per_n: f64,
    /// Transverse spread of a lane's load across the deck (standard deviation), m.
    pub transverse_spread_m: f64,
    /// How a FAD gauge's local response to a wheel fades with the transverse distance of the
    /// wheel's lane from the gauge's own lane (Gaussian standard deviation), m: what a lane that
    /// borrows a neighbour's FAD pair (`fad = <lane>`) sees on it. Its own lane's wheels give
    /// the full local peak, as before.
    pub fad_transverse_spread_m: f64,
}

impl Default for SensorModelConfig {
    fn default() -> Self {
        Self {
            strain_noise_std: 2e-7,
            acceleration_noise_std_mps2: 0.005,
            deflection_noise_std_m: 2e-6,
            drift_std: 1e-6,
            drift_time_s: 600.0,
            fad_kernel_width_m: 0.15,
            fad_local_strain_per_n: 4e-10,
            transverse_spread_m: 1.5,
            fad_transverse_spread_m: 1.5,
        }
    }
}

/// The lane shares of a site file that gives none: two lanes share as at Šentvid (0.8 slow lane,
/// 0.2 fast lane, as the default site always did); any other count shares equally (one lane: 1).
pub(crate) fn default_lane_shares(n_lanes: usize) -> Vec<f64> {
    match n_lanes {
        2 => vec![0.8, 0.2],
        0 => Vec::new(),
        n => vec![1.0 / n as f64; n],
    }
}

/// Traffic generation (Šentvid-like by default; sources in `docs/road-and-traffic.md`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct TrafficConfig {
    /// Mean heavy vehicles per day over both lanes (Šentvid 2014: 398,445 a year ≈ 1,090 a day).
    pub vehicles_per_day: f64,
    /// Share of vehicles in each lane, by lane order in the site file. Empty (left out of the
    /// file): [`default_lane_shares`] for the lane count (two lanes: the Šentvid 0.8/0.2); the
    /// site file's validation writes them in.
    pub lane_shares: Vec<f64>,
    /// Relative flow in each hour of the day (24 values, hour 0 = 00:00–01:00 of the simulation
    /// clock, UTC; normalised).
    pub hourly_profile: Vec<f64>,
    /// Share of each class (`11`, `12`, `22`, `113`), normalised.
    pub class_mix: Vec<ClassShare>,
    /// Mean and standard deviation of speed, m/s; truncated to `speed_range_mps`.
    pub speed_mean_mps: f64,
    pub speed_std_mps: f64,
    pub speed_range_mps: [f64; 2],
    /// Minimum time headway between two vehicles in the same lane, s.
    pub min_headway_s: f64,
    /// Play only this class (e.g. `"113"`), ignoring the mix.
    pub only_class: Option<String>,
    /// Play single-presence traffic only: one vehicle on the bridge at a time (accuracy tests).
    pub single_presence: bool,
    /// In single-presence mode, the minimum gap between a vehicle leaving the bridge and the next
    /// arriving, s.
    pub single_presence_gap_s: f64,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ClassShare {
    pub class: String,
    pub share: f64,
}

impl Default for TrafficConfig {
    fn default() -> Self {
        Self {
            vehicles_per_day: 1090.0,
            lane_shares: Vec::new(),
            hourly_profile: vec![
                0.3, 0.25, 0.25, 0.3, 0.5, 0.9, 1.3, 1.5, 1.5, 1.45, 1.4, 1.4, 1.35, 1.4, 1.4,
                1.35, 1.3, 1.2, 1.0, 0.8, 0.6, 0.5, 0.4, 0.35,
            ],
            class_mix: vec![
                ClassShare {
                    class: "11".into(),
                    share: 0.25,
                },
                ClassShare {
                    class: "12".into(),
                    share: 0.12,
                },
                ClassShare {
                    class: "22".into(),
                    share: 0.08,
                },
                ClassShare {
                    class: "113".into(),
                    share: 0.55,
                },
            ],
            // seed-000: 23.5–25.5 m/s holds 70 % of speeds → σ = 1/1.036 ≈ 0.97 m/s.
            speed_mean_mps: 24.5,
            speed_std_mps: 0.97,
            speed_range_mps: [15.0, 33.0],
            min_headway_s: 1.0,
            only_class: None,
            single_presence: false,
            single_presence_gap_s: 2.0,
        }
    }
}

/// Codes of the traffic mix: the four truck classes, and `lab` (seed-004's model vehicle).
const TRAFFIC_CLASSES: [&str; 7] = ["11", "12", "22", "113", "123", "1113", "lab"];

impl TrafficConfig {
    /// Problems with the traffic section for a site of `n_lanes` lanes.
    pub fn validate(&self, n_lanes: usize, out: &mut Vec<String>) {
        if !(self.vehicles_per_day > 0.0 && self.vehicles_per_day.is_finite()) {
            out.push(format!(
                "traffic.vehicles_per_day must be > 0, got {}",
                self.vehicles_per_day
            ));
        }
        if !self.lane_shares.is_empty() && self.lane_shares.len() != n_lanes {
            out.push(format!(
                "traffic.lane_shares needs one share per lane ({n_lanes}), got {}",
                self.lane_shares.len()
            ));
        }
        if self
            .lane_shares
            .iter()
            .any(|s| !(*s >= 0.0 && s.is_finite()))
            || !(self.lane_shares.iter().sum::<f64>() > 0.0)
        {
            out.push(format!(
                "traffic.lane_shares must be ≥ 0 with a positive sum, got {:?}",
                self.lane_shares
            ));
        }
        if self.hourly_profile.len() != 24 {
            out.push(format!(
                "traffic.hourly_profile needs 24 values, got {}",
                self.hourly_profile.len()
            ));
        }
        if self
            .hourly_profile
            .iter()
            .any(|s| !(*s >= 0.0 && s.is_finite()))
            || !(self.hourly_profile.iter().sum::<f64>() > 0.0)
        {
            out.push("traffic.hourly_profile values must be ≥ 0 with a positive sum".to_string());
        }
        if self.class_mix.is_empty() && self.only_class.is_none() {
            out.push("traffic.class_mix must list at least one class".to_string());
        }
        for (k, c) in self.class_mix.iter().enumerate() {
            if !TRAFFIC_CLASSES.contains(&c.class.as_str()) {
                out.push(format!(
                    "traffic.class_mix[{k}].class must be one of 11, 12, 22, 113, 123, 1113, lab, got '{}'",
                    c.class
                ));
            }
            if !(c.share >= 0.0 && c.share.is_finite()) {
                out.push(format!(
                    "traffic.class_mix[{k}].share must be ≥ 0, got {}",
                    c.share
                ));
            }
            if self.class_mix[..k].iter().any(|d| d.class == c.class) {
                out.push(format!("traffic.class_mix lists class '{}' twice", c.class));
            }
        }
        if self.only_class.is_none() && !(self.class_mix.iter().map(|c| c.share).sum::<f64>() > 0.0)
        {
            out.push("traffic.class_mix shares must have a positive sum".to_string());
        }
        if let Some(c) = &self.only_class
            && !TRAFFIC_CLASSES.contains(&c.as_str())
        {
            out.push(format!(
                "traffic.only_class must be one of 11, 12, 22, 113, 123, 1113, lab, got '{c}'"
            ));
        }
        let [lo, hi] = self.speed_range_mps;
        if !(lo > 0.0 && hi > lo && hi.is_finite()) {
            out.push(format!(
                "traffic.speed_range_mps must satisfy 0 < min < max, got [{lo}, {hi}]"
            ));
        } else if !(self.speed_mean_mps >= lo && self.speed_mean_mps <= hi) {
            out.push(format!(
                "traffic.speed_mean_mps {} must lie inside speed_range_mps [{lo}, {hi}]",
                self.speed_mean_mps
            ));
        }
        if !(self.speed_std_mps >= 0.0 && self.speed_std_mps.is_finite()) {
            out.push(format!(
                "traffic.speed_std_mps must be ≥ 0 (0 = every vehicle at the mean speed), got {}",
                self.speed_std_mps
            ));
        }
        if !(self.min_headway_s >= 0.0 && self.min_headway_s.is_finite()) {
            out.push(format!(
                "traffic.min_headway_s must be ≥ 0, got {}",
                self.min_headway_s
            ));
        }
        if !(self.single_presence_gap_s >= 0.0 && self.single_presence_gap_s.is_finite()) {
            out.push(format!(
                "traffic.single_presence_gap_s must be ≥ 0, got {}",
                self.single_presence_gap_s
            ));
        }
    }
}

/// Internal deck temperature: a seasonal plus a daily cycle plus a smooth random weather
/// component (see `docs/road-and-traffic.md`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct EnvironmentConfig {
    /// Start of the simulation, s since the Unix epoch (default 2014-01-01T00:00:00Z).
    pub start_unix_s: i64,
    pub annual_mean_c: f64,
    pub annual_amplitude_c: f64,
    pub daily_amplitude_c: f64,
    /// Day of the year (0-based) of the warmest internal temperature.
    pub warmest_day: f64,
    /// Hour of the day of the daily maximum.
    pub warmest_hour: f64,
    /// Standard deviation of the slow random weather component, °C (0 = none).
    pub weather_std_c: f64,
    /// Correlation time of the weather component, days.
    pub weather_correlation_days: f64,
}

impl Default for EnvironmentConfig {
    fn default() -> Self {
        Self {
            start_unix_s: 1_388_534_400,
            annual_mean_c: 25.0,
            annual_amplitude_c: 15.0,
            daily_amplitude_c: 4.0,
            warmest_day: 200.0,
            warmest_hour: 16.0,
            weather_std_c: 0.0,
            weather_correlation_days: 3.0,
        }
    }
}

impl EnvironmentConfig {
    /// Problems with the environment section.
    pub fn validate(&self, out: &mut Vec<String>) {
        for (name, v) in [
            ("environment.annual_mean_c", self.annual_mean_c),
            ("environment.warmest_day", self.warmest_day),
            ("environment.warmest_hour", self.warmest_hour),
        ] {
            if !v.is_finite() {
                out.push(format!("{name} must be finite, got {v}"));
            }
        }
        for (name, v) in [
            ("environment.annual_amplitude_c", self.annual_amplitude_c),
            ("environment.daily_amplitude_c", self.daily_amplitude_c),
            ("environment.weather_std_c", self.weather_std_c),
        ] {
            if !(v >= 0.0 && v.is_finite()) {
                out.push(format!("{name} must be ≥ 0, got {v}"));
            }
        }
        if !(self.weather_correlation_days > 0.0 && self.weather_correlation_days.is_finite()) {
            out.push(format!(
                "environment.weather_correlation_days must be > 0, got {}",
                self.weather_correlation_days
            ));
        }
    }
}

/// A change of bridge stiffness during the simulation.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DamageScenario {
    /// What changes.
    pub kind: DamageKind,
    /// When the change starts, s after the simulation start.
    pub start_s: f64,
    /// For a ramp, how long it takes to reach `loss`, s.
    #[serde(default)]
    pub ramp_s: f64,
    /// Fractional stiffness loss, 0..1 (0.03 = 3 %).
    pub loss: f64,
    /// For local damage: the damaged zone, m from the start of the bridge.
    #[serde(default)]
    pub x_start_m: f64,
    #[serde(default)]
    pub x_end_m: f64,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum DamageKind {
    /// Uniform loss of EI over the whole bridge (seed-000).
    Global,
    /// Loss of EI in the elements between `x_start_m` and `x_end_m` (seed-003).
    Local,
}

impl DamageScenario {
    /// Problems with scenario number `k`.
    pub fn validate(&self, k: usize, out: &mut Vec<String>) {
        if !(0.0..1.0).contains(&self.loss) {
            out.push(format!(
                "damage[{k}].loss must be in [0, 1), got {}",
                self.loss
            ));
        }
        if !self.start_s.is_finite() {
            out.push(format!(
                "damage[{k}].start_s must be finite, got {}",
                self.start_s
            ));
        }
        if !(self.ramp_s >= 0.0 && self.ramp_s.is_finite()) {
            out.push(format!(
                "damage[{k}].ramp_s must be ≥ 0, got {}",
                self.ramp_s
            ));
        }
        if self.kind == DamageKind::Local
            && !(self.x_start_m.is_finite()
                && self.x_end_m.is_finite()
                && self.x_end_m > self.x_start_m)
        {
            out.push(format!(
                "damage[{k}] is local and needs x_start_m < x_end_m, got [{}, {}]",
                self.x_start_m, self.x_end_m
            ));
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::Config;

    type Edit = Box<dyn FnOnce(&mut SimulatorConfig)>;

    fn problems(edit: impl FnOnce(&mut SimulatorConfig)) -> Vec<String> {
        let config = Config::default_config();
        let mut sim = config.simulator.clone();
        edit(&mut sim);
        sim.validate(&config.site.channels)
    }

    #[test]
    fn defaults_are_valid() {
        assert!(problems(|_| {}).is_empty(), "{:?}", problems(|_| {}));
    }

    #[test]
    fn road_traffic_environment_damage_problems_name_their_field() {
        let cases: Vec<(Edit, &str)> = vec![
            (
                Box::new(|s| {
                    s.road.profile = RoadProfileConfig::Iso8608 {
                        class: "J".into(),
                        seed: 1,
                    }
                }),
                "road.profile.class",
            ),
            (Box::new(|s| s.road.band_cpm = [0.01, 80.0]), "Nyquist"),
            (Box::new(|s| s.road.margin_m = f64::NAN), "road.margin_m"),
            (
                Box::new(|s| s.traffic.lane_shares = vec![1.0]),
                "one share per lane (2)",
            ),
            (
                Box::new(|s| s.traffic.hourly_profile.pop().map(|_| ()).unwrap_or(())),
                "24 values",
            ),
            (
                Box::new(|s| s.traffic.class_mix[0].class = "9".into()),
                "class_mix[0].class",
            ),
            (
                Box::new(|s| s.traffic.speed_mean_mps = 40.0),
                "inside speed_range_mps",
            ),
            (
                Box::new(|s| s.traffic.only_class = Some("5".into())),
                "only_class",
            ),
            (
                Box::new(|s| s.environment.weather_correlation_days = 0.0),
                "weather_correlation_days",
            ),
            (
                Box::new(|s| {
                    s.damage.push(DamageScenario {
                        kind: DamageKind::Local,
                        start_s: 0.0,
                        ramp_s: -1.0,
                        loss: 0.1,
                        x_start_m: 3.0,
                        x_end_m: 2.0,
                    })
                }),
                "damage[0]",
            ),
        ];
        for (edit, needle) in cases {
            let p = problems(edit);
            assert!(
                p.iter().any(|m| m.contains(needle)),
                "expected '{needle}' in {p:?}"
            );
        }
    }

    /// The hazards section: off by default; each bad value is named; the preset file loads.
    #[test]
    fn hazards_validate_and_the_preset_loads() {
        assert!(HazardsConfig::default().is_off());
        let mut h = HazardsConfig {
            antialias: Some(AntiAliasConfig {
                cutoff_hz: 300.0,
                order: 0,
            }),
            logger_strain_per_unit: Some(0.0),
            end_restraint: Some(EndRestraintConfig {
                alpha_ref: -1.0,
                reference_c: f64::NAN,
                halving_c: 0.0,
                update_fraction: 0.01,
            }),
            baseline_wander: Some(BaselineWanderConfig {
                thermal_strain_per_c: -1.0,
                thermal_spread: 0.0,
                walk_std: 0.0,
                walk_time_s: 0.0,
            }),
            ..Default::default()
        };
        let mut out = Vec::new();
        h.validate(Some(512), &mut out);
        for needle in [
            "antialias.cutoff_hz 300 must be below the Nyquist frequency 256",
            "antialias.order",
            "logger_strain_per_unit",
            "end_restraint.alpha_ref",
            "end_restraint.reference_c",
            "end_restraint.halving_c",
            "baseline_wander.thermal_strain_per_c",
            "baseline_wander.walk_time_s",
        ] {
            assert!(
                out.iter().any(|m| m.contains(needle)),
                "{needle} in {out:?}"
            );
        }
        h.loading_states = true;
        assert!(!h.is_off());
        let config = crate::config::Config::load(concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/../../config/hazards.toml"
        ))
        .unwrap();
        let hz = &config.simulator.hazards;
        assert!(hz.loading_states && hz.antialias.is_some() && hz.logger_strain_per_unit.is_some());
        assert!(hz.end_restraint.is_some() && hz.baseline_wander.is_some());
        assert_eq!(config.simulator.traffic.vehicles_per_day, 10000.0);
        let mut out = Vec::new();
        hz.validate(Some(config.site.sample_rate_hz), &mut out);
        assert!(out.is_empty(), "{out:?}");
    }
}
