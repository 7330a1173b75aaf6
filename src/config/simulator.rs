//! The `[simulator]` section: how the built-in vehicle–bridge interaction simulator plays a site.
//!
//! Real sites ignore this section. Plain numbers in SI units with the unit in the key name; every
//! field has a documented default (see `docs/physics.md` for their sources), so the section may be
//! left out entirely.

use serde::{Deserialize, Serialize};

use super::Channel;

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SimulatorConfig {
    pub integration: IntegrationConfig,
    pub road: RoadConfig,
    pub sensors: SensorModelConfig,
    pub traffic: TrafficConfig,
    pub environment: EnvironmentConfig,
    /// Damage scenarios applied in order (their stiffness factors multiply).
    pub damage: Vec<DamageScenario>,
}

impl Default for SimulatorConfig {
    fn default() -> Self {
        Self {
            integration: IntegrationConfig::default(),
            road: RoadConfig::default(),
            sensors: SensorModelConfig::default(),
            traffic: TrafficConfig::default(),
            environment: EnvironmentConfig::default(),
            damage: Vec::new(),
        }
    }
}

impl SimulatorConfig {
    /// Problems with the section, each a sentence naming the field.
    pub fn validate(&self, _channels: &[Channel]) -> Vec<String> {
        let mut out = Vec::new();
        let i = &self.integration;
        if i.substeps == 0 || i.substeps > 64 {
            out.push(format!(
                "integration.substeps must be 1..=64, got {}",
                i.substeps
            ));
        }
        if i.scheme == Scheme::WilsonTheta && !(1.37..=2.0).contains(&i.wilson_theta) {
            out.push(format!(
                "integration.wilson_theta must be in [1.37, 2] for unconditional stability, got {}",
                i.wilson_theta
            ));
        }
        let r = &self.road;
        if !(r.approach_m >= 0.0) {
            out.push(format!("road.approach_m must be ≥ 0, got {}", r.approach_m));
        }
        if !(r.tyre_patch_m >= 0.0) {
            out.push(format!(
                "road.tyre_patch_m must be ≥ 0, got {}",
                r.tyre_patch_m
            ));
        }
        if let RoadProfileConfig::Iso8608 { class, .. } = &r.profile
            && !matches!(
                class.as_str(),
                "A" | "B" | "C" | "D" | "E" | "F" | "G" | "H"
            )
        {
            out.push(format!(
                "road.profile.class must be one of A..H, got '{class}'"
            ));
        }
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
        for (k, d) in self.damage.iter().enumerate() {
            if !(0.0..1.0).contains(&d.loss) {
                out.push(format!(
                    "damage[{k}].loss must be in [0, 1), got {}",
                    d.loss
                ));
            }
        }
        out
    }
}

/// Time-integration scheme for the coupled vehicle–bridge system.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Scheme {
    /// Wilson-θ (seed-000 uses θ = 1.420815).
    WilsonTheta,
    /// Newmark average acceleration (γ = 1/2, β = 1/4).
    NewmarkAverage,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct IntegrationConfig {
    pub scheme: Scheme,
    pub wilson_theta: f64,
    /// Internal time steps per output sample (the internal rate is `substeps × sample_rate_hz`).
    pub substeps: u32,
    /// Free vibration simulated after the last vehicle leaves the bridge, s.
    pub free_vibration_s: f64,
}

impl Default for IntegrationConfig {
    fn default() -> Self {
        Self {
            scheme: Scheme::WilsonTheta,
            wilson_theta: 1.420815,
            substeps: 4,
            free_vibration_s: 1.0,
        }
    }
}

/// Road surface in each lane's wheel path.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case", deny_unknown_fields)]
pub enum RoadProfileConfig {
    /// Perfectly smooth road, r ≡ 0.
    Smooth,
    /// ISO 8608 class (A–H) at the class-centre level, random phases from `seed`.
    Iso8608 { class: String, seed: u64 },
    /// A measured longitudinal profile: CSV with columns `x_m,elevation_m` (x from the start of
    /// the approach).
    Csv { path: String },
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct RoadConfig {
    pub profile: RoadProfileConfig,
    /// Approach length before the bridge, m.
    pub approach_m: f64,
    /// Tyre-patch moving-average length, m (0 = none).
    pub tyre_patch_m: f64,
}

impl Default for RoadConfig {
    fn default() -> Self {
        Self {
            profile: RoadProfileConfig::Iso8608 {
                class: "A".into(),
                seed: 1,
            },
            approach_m: 100.0,
            tyre_patch_m: 0.24,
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
        }
    }
}

/// Traffic generation (Šentvid-like by default).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct TrafficConfig {
    /// Mean heavy vehicles per day over both lanes (Šentvid 2014: 398,445 a year ≈ 1,090 a day).
    pub vehicles_per_day: f64,
    /// Share of vehicles in each lane, by lane order in the site file.
    pub lane_shares: Vec<f64>,
    /// Relative flow in each hour of the day (24 values; normalised).
    pub hourly_profile: Vec<f64>,
    /// Share of each class (`11`, `12`, `22`, `113`), normalised.
    pub class_mix: Vec<ClassShare>,
    /// Mean and standard deviation of speed, m/s; truncated to `speed_range_mps`.
    pub speed_mean_mps: f64,
    pub speed_std_mps: f64,
    pub speed_range_mps: [f64; 2],
    /// Minimum time headway between two vehicles in the same lane, s.
    pub min_headway_s: f64,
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
            lane_shares: vec![0.8, 0.2],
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
            speed_mean_mps: 24.3,
            speed_std_mps: 1.6,
            speed_range_mps: [15.0, 33.0],
            min_headway_s: 1.0,
        }
    }
}

/// Internal deck temperature: a seasonal plus a daily cycle.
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
