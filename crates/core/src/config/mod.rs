//! The site file: what a bridge and its sensors are, and how the simulator plays it.
//!
//! One TOML file describes a real bridge for the daemon and, in its optional `[simulator]`
//! section, how the built-in simulator should play it. The file is read into [`file`] structs
//! that mirror it (numbers with units, see [`quantity`]) and then validated, in SI units, into a
//! [`Config`]: the [`Site`] the engine reads (bridge, lanes, channels, temperature sensor, the
//! engine's tuning) beside the service settings (simulator, monitor, alert, daemon), so each room
//! receives only its part. Every problem is reported with the path of the field and what is
//! wrong, and all problems are reported at once.

pub mod alert;
pub mod daemon;
pub(crate) mod file;
pub mod import;
pub mod monitor;
pub(crate) mod quantity;
pub mod simulator;
pub(crate) mod wim;

use std::path::Path;

pub(crate) use alert::AlertConfig;
pub(crate) use daemon::DaemonConfig;
pub(crate) use file::SiteFile;
pub(crate) use monitor::MonitorConfig;
pub use simulator::SimulatorConfig;
pub(crate) use wim::WimConfig;
pub use wim::{LoggerLowpass, LowpassKind};

/// A configuration error: every problem found, each with the field it is about.
#[derive(Debug, thiserror::Error)]
pub enum ConfigError {
    #[error("cannot read site file {path}: {source}")]
    Read {
        path: String,
        #[source]
        source: std::io::Error,
    },
    #[error("site file {path} is not valid TOML for a site: {message}")]
    Parse { path: String, message: String },
    #[error("site file {path} has {} problem(s):\n  - {}", .problems.len(), .problems.join("\n  - "))]
    Invalid { path: String, problems: Vec<String> },
}

/// What a sensor channel measures.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ChannelKind {
    /// Bottom-fibre longitudinal strain.
    Strain,
    /// Vertical acceleration.
    Acceleration,
    /// Vertical deflection.
    Deflection,
}

/// What a channel is used for by the B-WIM engine.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ChannelRole {
    /// Weighing sensor at (or near) mid-span, summed for Moses weighing.
    Weighing,
    /// Free-of-axle-detector sensor: sharp peak per axle, used for axles and speed.
    Fad,
    /// Recorded and served, not used by weighing.
    Monitor,
}

/// Travel direction of a lane along the bridge axis x.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum TravelDirection {
    /// Vehicles enter at x = 0 and leave at x = L.
    Increasing,
    /// Vehicles enter at x = L and leave at x = 0.
    Decreasing,
}

/// A validated bridge, SI units.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct Bridge {
    /// Span lengths, m, in order along x.
    pub spans_m: Vec<f64>,
    /// Deck width, m.
    pub width_m: f64,
    /// Finite elements per span.
    pub elements_per_span: usize,
    /// Young's modulus at the reference temperature, Pa.
    pub youngs_modulus_pa: f64,
    /// Reference temperature of the modulus, °C.
    pub reference_temperature_c: f64,
    /// k_T in E(T) = E_ref·(1 + k_T·(T − T_ref)), 1/°C.
    pub modulus_temperature_coefficient_per_c: f64,
    /// Second moment of area of the whole deck section, m⁴.
    pub second_moment_m4: f64,
    /// Mass per unit length, kg/m.
    pub mass_per_length_kg_per_m: f64,
    /// Distance from the neutral axis to the bottom fibre, m.
    pub neutral_axis_depth_m: f64,
    /// Modal damping ratio imposed on the two Rayleigh modes.
    pub damping_ratio: f64,
    /// The two modes (1-based) that get exactly `damping_ratio` under Rayleigh damping.
    pub damping_modes: [usize; 2],
    /// Rotational spring at the first and last support, N·m/rad (0 = pinned).
    pub end_rotational_stiffness_nm_per_rad: [f64; 2],
}

impl Bridge {
    /// Total length, m.
    pub fn length_m(&self) -> f64 {
        self.spans_m.iter().sum()
    }

    /// Young's modulus at deck temperature `t_c`, Pa.
    pub fn modulus_at(&self, t_c: f64) -> f64 {
        self.youngs_modulus_pa
            * (1.0
                + self.modulus_temperature_coefficient_per_c * (t_c - self.reference_temperature_c))
    }
}

/// Where a lane's axle detectors come from (the lane's `fad` key).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum FadSource {
    /// Its own pair of FAD channels (`fad = "own"`, the default).
    #[default]
    Own,
    /// The FAD pair of a neighbouring lane (`fad = 2`).
    Lane(u8),
    /// No FAD: two of its weighing gauges, at different positions along the bridge, detect the
    /// axles from their own peaks (`fad = "none"`).
    WeighingGauges,
}

impl FadSource {
    fn is_own(&self) -> bool {
        *self == FadSource::Own
    }
}

/// A validated lane.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct Lane {
    pub id: u8,
    pub name: String,
    /// Transverse position of the lane centreline from the deck edge, m.
    pub y_m: f64,
    pub direction: TravelDirection,
    /// Channels serving this lane used for weighing (in site order); a channel with
    /// `lanes = [1, 2]` is in both lanes' lists.
    pub weighing_channels: Vec<u16>,
    /// The two channels that detect the lane's axles and give its speed, upstream first in the
    /// lane's travel direction: its own FADs, a neighbour's, or two of its weighing gauges
    /// (`fad_source`).
    pub fad_channels: [u16; 2],
    /// Where `fad_channels` come from (left out of the published site when they are the lane's
    /// own).
    #[serde(skip_serializing_if = "FadSource::is_own")]
    pub fad_source: FadSource,
}

/// A validated sensor channel.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct Channel {
    pub id: u16,
    pub name: String,
    pub kind: ChannelKind,
    pub role: ChannelRole,
    /// The (first) lane the channel serves.
    pub lane: Option<u8>,
    /// Every lane the channel serves (`lane = 1` or `lanes = [1, 2]`), in the file's order;
    /// left out of the published site when it is at most `lane`.
    #[serde(skip_serializing_if = "one_lane_at_most")]
    pub lanes: Vec<u8>,
    /// Longitudinal position from the start of the first span, m.
    pub x_m: f64,
    /// Transverse position from the deck edge, m.
    pub y_m: f64,
    /// Factor from the logger's units to SI (e.g. 1e-6 for microstrain).
    pub scale_to_si: f64,
    /// Logger units as written in the file.
    pub units: String,
}

fn one_lane_at_most(lanes: &[u8]) -> bool {
    lanes.len() <= 1
}

/// The internal deck temperature sensor.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct TemperatureSensor {
    pub id: u16,
    pub name: String,
    /// A reading older than this is treated as missing, s (SiWIM: about 2 minutes).
    pub max_age_s: f64,
}

/// A validated site: the bridge, its lanes and sensors, and the engine's tuning — what the
/// numeric rooms read. The service settings of the same file are beside it in [`Config`].
#[derive(Debug, Clone, PartialEq)]
pub struct Site {
    pub name: String,
    pub sample_rate_hz: u32,
    /// Samples per block per channel (block length × rate).
    pub block_samples: usize,
    pub bridge: Bridge,
    pub lanes: Vec<Lane>,
    pub channels: Vec<Channel>,
    pub temperature: TemperatureSensor,
    /// The B-WIM engine's tuning (defaults when the file has no `[wim]` section).
    pub wim: WimConfig,
}

/// A validated site file: the [`Site`] and the settings of the rooms around the engine. Each room
/// receives only its part: the simulator its [`SimulatorConfig`], the monitor its
/// [`MonitorConfig`], the webhook dispatcher its [`AlertConfig`], and only the daemon the whole.
#[derive(Debug, Clone, PartialEq)]
pub struct Config {
    pub site: Site,
    /// The simulator's settings (defaults when the file has no `[simulator]` section).
    pub simulator: SimulatorConfig,
    /// The damage indicators and alarm rules (defaults when the file has no `[monitor]` section).
    pub monitor: MonitorConfig,
    /// Webhook receivers (none when the file has no `[alert]` section). Never published: it holds
    /// the receivers' HMAC secrets.
    pub alert: AlertConfig,
    /// What `bridgewatch run` ingests, where it stores and serves (defaults without `[daemon]`).
    /// Installation detail, not a property of the bridge: never published.
    pub daemon: DaemonConfig,
}

impl Config {
    /// Read and validate a site file.
    pub fn load(path: impl AsRef<Path>) -> Result<Config, ConfigError> {
        let path = path.as_ref();
        let text = std::fs::read_to_string(path).map_err(|source| ConfigError::Read {
            path: path.display().to_string(),
            source,
        })?;
        Self::from_toml(&text, &path.display().to_string())
    }

    /// Parse and validate site-file text; `origin` names it in errors.
    pub fn from_toml(text: &str, origin: &str) -> Result<Config, ConfigError> {
        let raw: SiteFile = toml::from_str(text).map_err(|e| ConfigError::Parse {
            path: origin.to_string(),
            message: e.to_string(),
        })?;
        let invalid = |problems| ConfigError::Invalid {
            path: origin.to_string(),
            problems,
        };
        let config = raw.validate().map_err(invalid)?;
        // The `[import]` section and the channels' `column`/`scale` are checked against the
        // validated channels (its settings are taken by `ImportConfig::from_toml`).
        import::ImportConfig::build(&raw, &config.site.channels).map_err(invalid)?;
        Ok(config)
    }

    /// The default site file (a model of the Šentvid culvert), compiled into the binary.
    pub fn default_config() -> Config {
        Self::from_toml(DEFAULT_SITE_TOML, "config/default.toml")
            .expect("the bundled default site is valid")
    }

    /// The site as recordings and the API's `/site` show it (no secrets, no installation).
    pub fn published_site(&self) -> PublishedSite {
        PublishedSite {
            site: self.site.clone(),
            simulator: self.simulator.clone(),
            monitor: self.monitor.clone(),
        }
    }
}

/// The site as it is published — the first message of every recording and the API's `/site`:
/// the [`Site`] with the simulator's settings and the monitor's rules, never the alert receivers
/// (HMAC secrets) or the daemon's installation. Serialises as one object, fields in the order
/// `name, sample_rate_hz, block_samples, bridge, lanes, channels, temperature, simulator, wim,
/// monitor` (the shape `docs/mcap.md` and `docs/api.md` describe).
#[derive(Debug, Clone, PartialEq)]
pub struct PublishedSite {
    pub site: Site,
    pub simulator: SimulatorConfig,
    pub monitor: MonitorConfig,
}

impl serde::Serialize for PublishedSite {
    fn serialize<S: serde::Serializer>(&self, serializer: S) -> Result<S::Ok, S::Error> {
        use serde::ser::SerializeStruct;
        let s = &self.site;
        let mut out = serializer.serialize_struct("Site", 10)?;
        out.serialize_field("name", &s.name)?;
        out.serialize_field("sample_rate_hz", &s.sample_rate_hz)?;
        out.serialize_field("block_samples", &s.block_samples)?;
        out.serialize_field("bridge", &s.bridge)?;
        out.serialize_field("lanes", &s.lanes)?;
        out.serialize_field("channels", &s.channels)?;
        out.serialize_field("temperature", &s.temperature)?;
        out.serialize_field("simulator", &self.simulator)?;
        out.serialize_field("wim", &s.wim)?;
        out.serialize_field("monitor", &self.monitor)?;
        out.end()
    }
}

impl Site {
    /// The bridge of the default site file (a model of the Šentvid culvert).
    pub fn default_site() -> Site {
        Config::default_config().site
    }

    /// The channel with number `id`.
    pub fn channel(&self, id: u16) -> Option<&Channel> {
        self.channels.iter().find(|c| c.id == id)
    }

    /// The lane with number `id`.
    pub fn lane(&self, id: u8) -> Option<&Lane> {
        self.lanes.iter().find(|l| l.id == id)
    }

    /// Index of channel `id` in the site's channel order (the order of a Block's channels).
    pub fn channel_index(&self, id: u16) -> Option<usize> {
        self.channels.iter().position(|c| c.id == id)
    }

    /// Block length, s.
    pub fn block_seconds(&self) -> f64 {
        self.block_samples as f64 / f64::from(self.sample_rate_hz)
    }
}

/// The bundled default site file.
pub const DEFAULT_SITE_TOML: &str = include_str!("../../../../config/default.toml");

#[cfg(test)]
mod tests;
