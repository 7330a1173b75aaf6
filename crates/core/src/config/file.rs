//! The site file as written: TOML structs with units, and their validation into a [`Config`].

use super::quantity::{Dimension, Quantity};
use super::{
    Bridge, Channel, ChannelKind, ChannelRole, Config, FadSource, Lane, SimulatorConfig, Site,
    TemperatureSensor, TravelDirection,
};
use serde::{Deserialize, Serialize};

#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SiteFile {
    pub site: SiteSection,
    pub bridge: BridgeSection,
    #[serde(default, rename = "lane")]
    pub lanes: Vec<LaneSection>,
    #[serde(default, rename = "channel")]
    pub channels: Vec<ChannelSection>,
    pub temperature: TemperatureSection,
    #[serde(default)]
    pub simulator: SimulatorConfig,
    #[serde(default)]
    pub wim: super::wim::WimConfig,
    #[serde(default)]
    pub monitor: super::MonitorConfig,
    #[serde(default)]
    pub alert: super::alert::AlertConfig,
    #[serde(default)]
    pub daemon: super::daemon::DaemonConfig,
    /// How `bridgewatch import` reads the logger's text exports (`config::import`).
    #[serde(default)]
    pub import: Option<ImportSection>,
}

#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SiteSection {
    pub name: String,
    pub sample_rate_hz: u32,
    #[serde(default = "one_second")]
    pub block_length: Quantity,
}

fn one_second() -> Quantity {
    Quantity::Si(1.0)
}

#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct BridgeSection {
    pub spans: Vec<Quantity>,
    pub width: Quantity,
    #[serde(default = "thirty")]
    pub elements_per_span: usize,
    pub youngs_modulus: Quantity,
    #[serde(default = "twenty")]
    pub reference_temperature: Quantity,
    #[serde(default)]
    pub modulus_temperature_coefficient: Option<Quantity>,
    pub second_moment: Quantity,
    pub mass_per_length: Quantity,
    pub neutral_axis_depth: Quantity,
    pub damping_ratio: f64,
    #[serde(default = "modes_1_2")]
    pub damping_modes: [usize; 2],
    #[serde(default)]
    pub end_rotational_stiffness: Option<[Quantity; 2]>,
}

fn thirty() -> usize {
    30
}
fn twenty() -> Quantity {
    Quantity::Si(20.0)
}
fn modes_1_2() -> [usize; 2] {
    [1, 2]
}

#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LaneSection {
    pub id: u8,
    #[serde(default)]
    pub name: Option<String>,
    pub y: Quantity,
    pub direction: TravelDirection,
    /// Where the lane's axle detectors come from: `"own"` (default: its two FAD channels), a
    /// neighbouring lane's id (`fad = 2`: that lane's FAD pair), or `"none"` (two of its
    /// weighing gauges at different x detect the axles from their own peaks).
    #[serde(default)]
    pub fad: Option<FadSpec>,
}

/// The `fad` key of a lane as written: a lane id or a word.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(untagged)]
pub enum FadSpec {
    Lane(u8),
    Word(String),
}

#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ChannelSection {
    pub id: u16,
    #[serde(default)]
    pub name: Option<String>,
    pub kind: ChannelKind,
    pub role: ChannelRole,
    #[serde(default)]
    pub lane: Option<u8>,
    /// Every lane a weighing channel serves (`lanes = [1, 2]`: a mid-span gauge of a slab sees
    /// both); instead of `lane`.
    #[serde(default)]
    pub lanes: Option<Vec<u8>>,
    pub x: Quantity,
    pub y: Quantity,
    pub units: String,
    /// The column of this channel in the logger's text exports (`bridgewatch import`).
    #[serde(default)]
    pub column: Option<ColumnRef>,
    /// Logger unit in `units` for the text exports, or `"unknown"` (`bridgewatch import`).
    #[serde(default)]
    pub scale: Option<ScaleSpec>,
}

#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TemperatureSection {
    pub sensor: u16,
    #[serde(default)]
    pub name: Option<String>,
    #[serde(default = "two_minutes")]
    pub max_age: Quantity,
}

fn two_minutes() -> Quantity {
    Quantity::Si(120.0)
}

/// Collects problems with the path of the field they concern.
struct Problems(Vec<String>);

impl Problems {
    fn push(&mut self, path: &str, msg: impl std::fmt::Display) {
        self.0.push(format!("{path}: {msg}"));
    }

    fn si(&mut self, path: &str, q: &Quantity, dim: Dimension) -> f64 {
        match q.si(dim) {
            Ok(v) if v.is_finite() => v,
            Ok(v) => {
                self.push(path, format!("{v} is not a finite number"));
                f64::NAN
            }
            Err(e) => {
                self.push(path, e);
                f64::NAN
            }
        }
    }

    fn positive(&mut self, path: &str, q: &Quantity, dim: Dimension) -> f64 {
        let v = self.si(path, q, dim);
        if v.is_finite() && v <= 0.0 {
            self.push(path, format!("must be positive, got {q}"));
        }
        v
    }
}

/// Units a logger channel may deliver, by kind, with the factor to SI.
fn channel_units(kind: ChannelKind) -> Dimension {
    match kind {
        ChannelKind::Strain => Dimension::Strain,
        ChannelKind::Acceleration => Dimension::Acceleration,
        ChannelKind::Deflection => Dimension::Length,
    }
}

impl SiteFile {
    /// Validate into a [`Config`], or list every problem.
    pub fn validate(&self) -> Result<Config, Vec<String>> {
        let mut p = Problems(Vec::new());

        // site
        let rate = self.site.sample_rate_hz;
        if rate == 0 || !rate.is_power_of_two() {
            p.push(
                "site.sample_rate_hz",
                format!("must be a power of two (as in SiWIM, e.g. 512), got {rate}"),
            );
        }
        let block_s = p.positive(
            "site.block_length",
            &self.site.block_length,
            Dimension::Time,
        );
        let block_samples = (block_s * f64::from(rate)).round();
        if block_s.is_finite()
            && rate > 0
            && (block_samples < 1.0 || (block_samples - block_s * f64::from(rate)).abs() > 1e-9)
        {
            p.push("site.block_length", "must be a whole number of samples");
        }

        // bridge
        let b = &self.bridge;
        if b.spans.is_empty() {
            p.push("bridge.spans", "needs at least one span");
        }
        let spans_m: Vec<f64> = b
            .spans
            .iter()
            .enumerate()
            .map(|(i, q)| p.positive(&format!("bridge.spans[{i}]"), q, Dimension::Length))
            .collect();
        let width_m = p.positive("bridge.width", &b.width, Dimension::Length);
        if b.elements_per_span < 2 {
            p.push("bridge.elements_per_span", "must be at least 2");
        }
        let e = p.positive(
            "bridge.youngs_modulus",
            &b.youngs_modulus,
            Dimension::Pressure,
        );
        let t_ref = p.si(
            "bridge.reference_temperature",
            &b.reference_temperature,
            Dimension::Temperature,
        );
        let k_t = match &b.modulus_temperature_coefficient {
            Some(q) => p.si(
                "bridge.modulus_temperature_coefficient",
                q,
                Dimension::PerKelvin,
            ),
            None => 0.0,
        };
        if k_t.abs() > 0.05 {
            p.push(
                "bridge.modulus_temperature_coefficient",
                format!("{k_t} per °C is implausible (|k_T| must be below 0.05, i.e. 5 %/°C)"),
            );
        }
        let i = p.positive(
            "bridge.second_moment",
            &b.second_moment,
            Dimension::SecondMoment,
        );
        let mu = p.positive(
            "bridge.mass_per_length",
            &b.mass_per_length,
            Dimension::MassPerLength,
        );
        let c = p.positive(
            "bridge.neutral_axis_depth",
            &b.neutral_axis_depth,
            Dimension::Length,
        );
        if !(0.0..0.5).contains(&b.damping_ratio) {
            p.push(
                "bridge.damping_ratio",
                format!("must be in [0, 0.5), got {}", b.damping_ratio),
            );
        }
        let [m1, m2] = b.damping_modes;
        if m1 == 0 || m2 == 0 || m1 == m2 {
            p.push(
                "bridge.damping_modes",
                "must be two different modes numbered from 1",
            );
        }
        let springs = match &b.end_rotational_stiffness {
            Some([a, z]) => {
                let a = p.si(
                    "bridge.end_rotational_stiffness[0]",
                    a,
                    Dimension::RotationalStiffness,
                );
                let z = p.si(
                    "bridge.end_rotational_stiffness[1]",
                    z,
                    Dimension::RotationalStiffness,
                );
                for (k, v) in [a, z].iter().enumerate() {
                    if *v < 0.0 {
                        p.push(
                            &format!("bridge.end_rotational_stiffness[{k}]"),
                            "must not be negative",
                        );
                    }
                }
                [a, z]
            }
            None => [0.0, 0.0],
        };
        let length: f64 = spans_m.iter().sum();

        // channels
        let mut channels = Vec::new();
        for (k, ch) in self.channels.iter().enumerate() {
            let path = format!("channel[{k}] (id {})", ch.id);
            if ch.id == 0 {
                p.push(&path, "channel ids start at 1");
            }
            if self.channels[..k].iter().any(|o| o.id == ch.id) {
                p.push(&path, format!("duplicate channel id {}", ch.id));
            }
            let x = p.si(&format!("{path}.x"), &ch.x, Dimension::Length);
            let y = p.si(&format!("{path}.y"), &ch.y, Dimension::Length);
            if x.is_finite() && length.is_finite() && !(0.0..=length).contains(&x) {
                p.push(
                    &format!("{path}.x"),
                    format!("sensor off the bridge: x = {x} m is outside 0..{length} m"),
                );
            }
            if y.is_finite() && width_m.is_finite() && !(0.0..=width_m).contains(&y) {
                p.push(
                    &format!("{path}.y"),
                    format!("sensor off the bridge: y = {y} m is outside 0..{width_m} m"),
                );
            }
            let scale = match channel_units(ch.kind).to_si(1.0, &ch.units) {
                Ok(s) => s,
                Err(e) => {
                    p.push(
                        &format!("{path}.units"),
                        format!("bad units for a {:?} channel: {e}", ch.kind),
                    );
                    f64::NAN
                }
            };
            let served: Vec<u8> = match (ch.lane, &ch.lanes) {
                (Some(_), Some(_)) => {
                    p.push(
                        &format!("{path}.lanes"),
                        "`lane` and `lanes` both given: use `lanes = [..]` alone for a channel \
                         serving several lanes",
                    );
                    Vec::new()
                }
                (Some(l), None) => vec![l],
                (None, Some(ls)) => ls.clone(),
                (None, None) => Vec::new(),
            };
            let key = if ch.lanes.is_some() { "lanes" } else { "lane" };
            for (j, l) in served.iter().enumerate() {
                if !self.lanes.iter().any(|lane| lane.id == *l) {
                    p.push(&format!("{path}.{key}"), format!("unknown lane {l}"));
                }
                if served[..j].contains(l) {
                    p.push(&format!("{path}.lanes"), format!("lane {l} listed twice"));
                }
            }
            if ch.lanes.as_ref().is_some_and(|ls| ls.is_empty()) {
                p.push(
                    &format!("{path}.lanes"),
                    "an empty list: name at least one lane",
                );
            }
            if ch.role != ChannelRole::Monitor && ch.lane.is_none() && ch.lanes.is_none() {
                p.push(
                    &format!("{path}.lane"),
                    format!("a {:?} channel needs a lane", ch.role),
                );
            }
            if ch.role != ChannelRole::Weighing && served.len() > 1 {
                p.push(
                    &format!("{path}.lanes"),
                    format!(
                        "only a weighing channel may serve several lanes; a {:?} channel \
                         belongs to one (another lane uses a FAD pair with its `fad = <lane>`)",
                        ch.role
                    ),
                );
            }
            if ch.role == ChannelRole::Fad && ch.kind != ChannelKind::Strain {
                p.push(
                    &format!("{path}.kind"),
                    "FAD channels must be strain channels",
                );
            }
            channels.push(Channel {
                id: ch.id,
                name: ch.name.clone().unwrap_or_else(|| format!("ch{}", ch.id)),
                kind: ch.kind,
                role: ch.role,
                lane: served.first().copied(),
                lanes: served,
                x_m: x,
                y_m: y,
                scale_to_si: scale,
                units: ch.units.clone(),
            });
        }
        if channels.is_empty() {
            p.push("channel", "the site needs at least one channel");
        }

        // lanes
        let mut lanes = Vec::new();
        if self.lanes.is_empty() {
            p.push("lane", "the site needs at least one lane");
        }
        for (k, l) in self.lanes.iter().enumerate() {
            let path = format!("lane[{k}] (id {})", l.id);
            if self.lanes[..k].iter().any(|o| o.id == l.id) {
                p.push(&path, format!("duplicate lane id {}", l.id));
            }
            let y = p.si(&format!("{path}.y"), &l.y, Dimension::Length);
            if y.is_finite() && width_m.is_finite() && !(0.0..=width_m).contains(&y) {
                p.push(
                    &format!("{path}.y"),
                    format!("lane off the bridge: y = {y} m is outside 0..{width_m} m"),
                );
            }
            let weighing: Vec<u16> = channels
                .iter()
                .filter(|c| c.role == ChannelRole::Weighing && c.lanes.contains(&l.id))
                .map(|c| c.id)
                .collect();
            if weighing.is_empty() {
                p.push(&path, "needs at least one weighing channel");
            }
            let own_fads = |id: u8| -> Vec<&Channel> {
                channels
                    .iter()
                    .filter(|c| c.role == ChannelRole::Fad && c.lane == Some(id))
                    .collect()
            };
            let source = match &l.fad {
                None => FadSource::Own,
                Some(FadSpec::Word(w)) if w == "own" => FadSource::Own,
                Some(FadSpec::Word(w)) if w == "none" => FadSource::WeighingGauges,
                Some(FadSpec::Lane(n)) => FadSource::Lane(*n),
                Some(FadSpec::Word(w)) => {
                    p.push(
                        &format!("{path}.fad"),
                        format!("'{w}' is not \"own\", \"none\" or a lane id"),
                    );
                    FadSource::Own
                }
            };
            let mine = own_fads(l.id);
            let mut fad: Vec<&Channel> = match source {
                FadSource::Own => {
                    if mine.len() != 2 {
                        p.push(
                            &path,
                            format!(
                                "needs exactly two FAD channels, found {} (a lane without its \
                                 own may set `fad = <lane>` to use a neighbour's, or \
                                 `fad = \"none\"`)",
                                mine.len()
                            ),
                        );
                    }
                    mine
                }
                FadSource::Lane(n) => {
                    if !mine.is_empty() {
                        p.push(
                            &format!("{path}.fad"),
                            format!(
                                "fad = {n} conflicts with the lane's own FAD channels {:?}: \
                                 give one or the other",
                                mine.iter().map(|c| c.id).collect::<Vec<_>>()
                            ),
                        );
                    }
                    let theirs = own_fads(n);
                    if n == l.id {
                        p.push(&format!("{path}.fad"), "names the lane itself");
                    } else if !self.lanes.iter().any(|o| o.id == n) {
                        p.push(&format!("{path}.fad"), format!("unknown lane {n}"));
                    } else if theirs.len() != 2 {
                        p.push(
                            &format!("{path}.fad"),
                            format!(
                                "lane {n} has {} FAD channels of its own, not a pair to share",
                                theirs.len()
                            ),
                        );
                    }
                    theirs
                }
                FadSource::WeighingGauges => {
                    if !mine.is_empty() {
                        p.push(
                            &format!("{path}.fad"),
                            "\"none\" conflicts with the lane's own FAD channels",
                        );
                    }
                    // The two strain gauges furthest apart along the bridge.
                    let gauges: Vec<&Channel> = channels
                        .iter()
                        .filter(|c| weighing.contains(&c.id) && c.kind == ChannelKind::Strain)
                        .collect();
                    let lo = gauges.iter().min_by(|a, b| a.x_m.total_cmp(&b.x_m));
                    let hi = gauges.iter().max_by(|a, b| a.x_m.total_cmp(&b.x_m));
                    match (lo, hi) {
                        (Some(a), Some(b)) if (b.x_m - a.x_m).abs() >= 0.1 => vec![*a, *b],
                        _ => {
                            p.push(
                                &format!("{path}.fad"),
                                "\"none\" needs strain weighing gauges at two positions at \
                                 least 0.1 m apart along the bridge (their peaks give the axles \
                                 and the speed)",
                            );
                            Vec::new()
                        }
                    }
                }
            };
            fad.sort_by(|a, b| a.x_m.total_cmp(&b.x_m));
            if l.direction == TravelDirection::Decreasing {
                fad.reverse();
            }
            if fad.len() == 2 && (fad[0].x_m - fad[1].x_m).abs() < 0.1 {
                p.push(
                    &path,
                    "the two FAD channels must be at least 0.1 m apart along the bridge",
                );
            }
            lanes.push(Lane {
                id: l.id,
                name: l.name.clone().unwrap_or_else(|| format!("lane {}", l.id)),
                y_m: y,
                direction: l.direction,
                weighing_channels: weighing,
                fad_channels: [
                    fad.first().map_or(0, |c| c.id),
                    fad.get(1).map_or(0, |c| c.id),
                ],
                fad_source: source,
            });
        }

        // temperature
        let t = &self.temperature;
        if self.channels.iter().any(|c| c.id == t.sensor) {
            p.push(
                "temperature.sensor",
                format!("sensor {} clashes with a strain channel id", t.sensor),
            );
        }
        let max_age = p.positive("temperature.max_age", &t.max_age, Dimension::Time);

        // simulator: the lane shares default to the lane count (`default_lane_shares`).
        let mut simulator = self.simulator.clone();
        if simulator.traffic.lane_shares.is_empty() {
            simulator.traffic.lane_shares = super::simulator::default_lane_shares(self.lanes.len());
        }
        for msg in simulator.validate(&channels) {
            p.push("simulator", msg);
        }
        for msg in self.wim.validate(rate) {
            p.0.push(msg);
        }
        let wim = self.wim.for_site(&lanes, &channels, &mut p.0);
        for msg in self.alert.validate() {
            p.0.push(msg);
        }
        for msg in self.daemon.validate() {
            p.0.push(msg);
        }
        for msg in self.monitor.validate() {
            p.push("monitor", msg);
        }
        if !p.0.is_empty() {
            return Err(p.0);
        }
        let site = Site {
            name: self.site.name.clone(),
            sample_rate_hz: rate,
            block_samples: block_samples as usize,
            bridge: Bridge {
                spans_m,
                width_m,
                elements_per_span: b.elements_per_span,
                youngs_modulus_pa: e,
                reference_temperature_c: t_ref,
                modulus_temperature_coefficient_per_c: k_t,
                second_moment_m4: i,
                mass_per_length_kg_per_m: mu,
                neutral_axis_depth_m: c,
                damping_ratio: b.damping_ratio,
                damping_modes: b.damping_modes,
                end_rotational_stiffness_nm_per_rad: springs,
            },
            lanes,
            channels,
            temperature: TemperatureSensor {
                id: t.sensor,
                name: t.name.clone().unwrap_or_else(|| "deck temperature".into()),
                max_age_s: max_age,
            },
            wim,
        };
        Ok(Config {
            site,
            simulator,
            monitor: self.monitor.clone(),
            alert: self.alert.clone(),
            daemon: self.daemon.clone(),
        })
    }
}

/// A column of a text export: its 1-based position in the row, or its header name.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[serde(untagged)]
pub enum ColumnRef {
    /// 1-based position (the first column is 1).
    Index(usize),
    /// The name in the header line (exact, after trimming).
    Name(String),
}

impl std::fmt::Display for ColumnRef {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            ColumnRef::Index(i) => write!(f, "column {i}"),
            ColumnRef::Name(n) => write!(f, "column \"{n}\""),
        }
    }
}

/// A channel's `scale`: the logger unit in the channel's `units`, or `"unknown"`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(untagged)]
pub enum ScaleSpec {
    Factor(f64),
    Word(String),
}

/// `[import] header`: `true`, `false` or `"auto"`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(untagged)]
pub enum HeaderSpec {
    Flag(bool),
    Word(String),
}

/// The `[import]` section as written.
#[derive(Debug, Clone, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ImportSection {
    #[serde(default)]
    pub time_column: Option<ColumnRef>,
    #[serde(default)]
    pub time_format: Option<String>,
    #[serde(default)]
    pub file_time_format: Option<String>,
    #[serde(default)]
    pub separator: Option<String>,
    #[serde(default)]
    pub header: Option<HeaderSpec>,
    #[serde(default)]
    pub temperature_column: Option<ColumnRef>,
}
