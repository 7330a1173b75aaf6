//! The `[monitor]` section: which vehicles feed the damage indicators, how they are binned by deck
//! temperature, how long the baseline is, and the alarm rules.
//!
//! Plain numbers in SI units with the unit in the key name (N, m/s, °C, s); every field has a
//! default that reproduces seed-000's field study (§4), so the section may be left out. The
//! reasoning behind each default is in `docs/monitor.md`.

use std::collections::BTreeMap;

use serde::{Deserialize, Serialize};

/// A statistic the monitor tracks per temperature bin.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Statistic {
    /// Acceleration-B-WIM steer-axle (first axle) weight, N — seed-000's field statistic (§4).
    AccelerationSteerAxle,
    /// Acceleration-B-WIM gross weight, N — seed-000's simulation statistic (§3.5, Fig. 10a).
    AccelerationGvw,
    /// Classic strain-B-WIM gross weight, N.
    StrainGvw,
    /// First natural frequency from the free vibration after the vehicle left, Hz (Fig. 10b).
    FirstFrequency,
}

impl Statistic {
    /// Every statistic, in snapshot order.
    pub const ALL: [Statistic; 4] = [
        Statistic::AccelerationSteerAxle,
        Statistic::AccelerationGvw,
        Statistic::StrainGvw,
        Statistic::FirstFrequency,
    ];

    /// The snake-case name used in the config, alarm ids and the API.
    pub fn name(self) -> &'static str {
        match self {
            Statistic::AccelerationSteerAxle => "acceleration_steer_axle",
            Statistic::AccelerationGvw => "acceleration_gvw",
            Statistic::StrainGvw => "strain_gvw",
            Statistic::FirstFrequency => "first_frequency",
        }
    }

    /// Unit of the statistic's values.
    pub fn unit(self) -> &'static str {
        match self {
            Statistic::FirstFrequency => "Hz",
            _ => "N",
        }
    }
}

/// Which vehicles a statistic accepts.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct PopulationFilter {
    /// Accepted axle-group class codes; empty accepts every class.
    pub classes: Vec<String>,
    /// Speed window, m/s (inclusive); `None` leaves that side open.
    pub speed_min_mps: Option<f64>,
    pub speed_max_mps: Option<f64>,
    /// Window on the strain-B-WIM gross weight, N (inclusive); `None` leaves that side open.
    pub gvw_min_n: Option<f64>,
    pub gvw_max_n: Option<f64>,
    /// Reject records flagged MULTIPLE_PRESENCE.
    pub single_presence: bool,
    /// Reject records flagged POOR_FIT.
    pub reject_poor_fit: bool,
}

impl PopulationFilter {
    /// seed-000's field filter (§4): 5-axle `113` trucks at 23.5–25.5 m/s, single presence, good
    /// fit. The paper's SiWIM GVW window of 15.75–16.75 t is off (see `docs/monitor.md`).
    pub fn seed000_field() -> Self {
        Self {
            classes: vec!["113".into()],
            speed_min_mps: Some(23.5),
            speed_max_mps: Some(25.5),
            gvw_min_n: None,
            gvw_max_n: None,
            single_presence: true,
            reject_poor_fit: true,
        }
    }

    /// seed-000's field filter including its GVW window 15.75–16.75 t (in N, g = 9.80665).
    pub fn seed000_field_with_gvw() -> Self {
        Self {
            gvw_min_n: Some(15_750.0 * crate::model::G),
            gvw_max_n: Some(16_750.0 * crate::model::G),
            ..Self::seed000_field()
        }
    }

    /// Every single-presence vehicle with a good fit: the default for the frequency family, whose
    /// reading is taken after the vehicle has left and does not depend on its class or speed.
    pub fn any_single() -> Self {
        Self {
            classes: Vec::new(),
            speed_min_mps: None,
            speed_max_mps: None,
            gvw_min_n: None,
            gvw_max_n: None,
            single_presence: true,
            reject_poor_fit: true,
        }
    }

    fn validate(&self, path: &str, out: &mut Vec<String>) {
        for (name, lo, hi) in [
            ("speed", self.speed_min_mps, self.speed_max_mps),
            ("gvw", self.gvw_min_n, self.gvw_max_n),
        ] {
            for v in [lo, hi].into_iter().flatten() {
                if !v.is_finite() || v < 0.0 {
                    out.push(format!(
                        "{path}.{name} window bound must be finite and ≥ 0, got {v}"
                    ));
                }
            }
            if let (Some(lo), Some(hi)) = (lo, hi)
                && lo > hi
            {
                out.push(format!("{path}.{name} window is empty ({lo} > {hi})"));
            }
        }
    }
}

impl Default for PopulationFilter {
    fn default() -> Self {
        Self::seed000_field()
    }
}

/// How the temperature bins are made.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "mode", rename_all = "snake_case", deny_unknown_fields)]
pub enum BinsConfig {
    /// Fixed edges, °C, increasing; n edges make n − 1 bins.
    Fixed {
        edges_c: Vec<f64>,
        /// Put temperatures below the first / above the last edge into the end bins instead of
        /// counting them as out of range.
        #[serde(default)]
        open_ends: bool,
    },
    /// Equal-count edges learnt from the temperatures of the baseline period (seed-000 §4: six
    /// bins of 868 trucks). The outer bins are open-ended once learnt.
    EqualCount { bins: usize },
}

impl Default for BinsConfig {
    fn default() -> Self {
        BinsConfig::EqualCount { bins: 6 }
    }
}

impl BinsConfig {
    /// seed-000's six bins as fixed edges (6.5, 22, 25, 30, 33, 35, 44 °C).
    pub fn seed000_fixed() -> Self {
        BinsConfig::Fixed {
            edges_c: vec![6.5, 22.0, 25.0, 30.0, 33.0, 35.0, 44.0],
            open_ends: false,
        }
    }

    /// Fixed 2 °C bins from 4 to 46 °C with open ends: the default (tuned by the detection
    /// study; covers the default site's deck range of ≈ 6–44 °C).
    pub fn seasonal_fixed() -> Self {
        BinsConfig::Fixed {
            edges_c: (0..=21).map(|i| 4.0 + 2.0 * f64::from(i)).collect(),
            open_ends: true,
        }
    }

    /// Number of bins.
    pub fn count(&self) -> usize {
        match self {
            BinsConfig::Fixed { edges_c, .. } => edges_c.len().saturating_sub(1),
            BinsConfig::EqualCount { bins } => *bins,
        }
    }
}

/// How long the baseline is learnt before it is frozen.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "mode", rename_all = "snake_case", deny_unknown_fields)]
pub enum BaselineConfig {
    /// Until each bin holds this many vehicles (with equal-count bins: until bins × this many
    /// vehicles have been seen, which are then split equally).
    Vehicles { per_bin: usize },
    /// Everything within this span from the first accepted record.
    Duration { span_s: f64 },
}

impl Default for BaselineConfig {
    fn default() -> Self {
        BaselineConfig::Vehicles { per_bin: 500 }
    }
}

/// Which indicator an alarm rule watches.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum IndicatorKind {
    /// Current std / baseline std of the same bin.
    StdRatio,
    /// (current mean − baseline mean) / baseline std.
    MeanShift,
    /// (current mean − baseline mean) / baseline mean: the relative frequency change.
    FrequencyShift,
    /// Change of the relative slope of std against bin temperature, current − baseline, 1/°C.
    StdTemperatureSlope,
}

impl IndicatorKind {
    pub fn name(self) -> &'static str {
        match self {
            IndicatorKind::StdRatio => "std_ratio",
            IndicatorKind::MeanShift => "mean_shift",
            IndicatorKind::FrequencyShift => "frequency_shift",
            IndicatorKind::StdTemperatureSlope => "std_temperature_slope",
        }
    }
}

/// Which side of the threshold is bad.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum BreachSide {
    /// Fire when the value rises to the threshold or above.
    #[default]
    Above,
    /// Fire when the value falls to the threshold or below.
    Below,
}

/// Which significance test gives a `std_ratio` rule its p-value (`max_p_value` gate).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum VarianceTestKind {
    /// Layard's kurtosis-robust large-sample test (the default): the acceleration-B-WIM weights
    /// are heavy-tailed, and on such data the F-test's p-values are far too small.
    #[default]
    Robust,
    /// The classical F-test (exact for normal data only).
    F,
}

/// One alarm rule.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct AlarmRule {
    /// Unique name; with the bin it makes the alarm id (`name/bin3`, `name/all`).
    pub name: String,
    pub statistic: Statistic,
    pub kind: IndicatorKind,
    /// One bin (0-based), or every bin as its own alarm when left out. Ignored by
    /// `std_temperature_slope`, which spans all bins.
    #[serde(default)]
    pub bin: Option<usize>,
    pub threshold: f64,
    /// The value must come back past this to resolve (hysteresis); defaults to the threshold.
    #[serde(default)]
    pub clear_threshold: Option<f64>,
    #[serde(default)]
    pub direction: BreachSide,
    /// Vehicles needed in the current window (each bin, for the slope) before the rule evaluates.
    #[serde(default = "default_min_samples")]
    pub min_samples: usize,
    /// Consecutive breaching evaluations needed to fire.
    #[serde(default = "one")]
    pub persistence: usize,
    /// And/or: the breach must have lasted this long (record time), s.
    #[serde(default)]
    pub persistence_s: Option<f64>,
    /// Also require the indicator's p-value to be at most this (None: no significance gate).
    #[serde(default)]
    pub max_p_value: Option<f64>,
    /// The test behind a `std_ratio` rule's p-value (ignored by the other kinds).
    #[serde(default)]
    pub variance_test: VarianceTestKind,
    #[serde(default = "warning")]
    pub severity: String,
    #[serde(default)]
    pub labels: BTreeMap<String, String>,
    #[serde(default)]
    pub annotations: BTreeMap<String, String>,
}

fn default_min_samples() -> usize {
    100
}
fn one() -> usize {
    1
}
fn warning() -> String {
    "warning".into()
}

impl AlarmRule {
    /// The clear threshold, defaulting to the threshold.
    pub fn clear(&self) -> f64 {
        self.clear_threshold.unwrap_or(self.threshold)
    }
}

/// The `[monitor]` section.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct MonitorConfig {
    /// Statistics tracked (default: all four).
    pub statistics: Vec<Statistic>,
    /// Population filter of the weight statistics.
    pub population: PopulationFilter,
    /// Population filter of the frequency family.
    pub frequency_population: PopulationFilter,
    /// Per-statistic overrides of the two filters above.
    pub population_by_statistic: BTreeMap<Statistic, PopulationFilter>,
    pub bins: BinsConfig,
    pub baseline: BaselineConfig,
    /// Length of the rolling current window per bin, vehicles.
    pub window_vehicles: usize,
    /// Histogram bars for the dashboard, spread over baseline mean ± 4 baseline std.
    pub histogram_bars: usize,
    /// `push` returns a snapshot every this many accepted records (0: never).
    pub snapshot_every: u64,
    /// Alarm rules; `[[monitor.alarm]]` in TOML.
    #[serde(rename = "alarm")]
    pub alarms: Vec<AlarmRule>,
    /// The steer-axle self-calibration of the *reported* weights (`[monitor.selfcal]`); the
    /// monitor's statistics never see it (docs/calibration.md, "Between campaigns").
    pub selfcal: SelfCalConfig,
}

/// The `[monitor.selfcal]` section: the daemon's steer-axle self-calibration (`wim::selfcal`).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SelfCalConfig {
    /// Track and correct (default true).
    pub enabled: bool,
    /// Tracked 5-axle articulated trucks per lane in the running median (default 200).
    pub window: usize,
    /// Largest |correction − 1| applied; a larger drift raises `drift_exceeded` (default 0.05).
    pub max_correction: f64,
}

impl Default for SelfCalConfig {
    fn default() -> Self {
        Self {
            enabled: true,
            window: 200,
            max_correction: 0.05,
        }
    }
}

impl Default for MonitorConfig {
    fn default() -> Self {
        Self {
            statistics: Statistic::ALL.to_vec(),
            population: PopulationFilter::seed000_field(),
            frequency_population: PopulationFilter::any_single(),
            population_by_statistic: BTreeMap::new(),
            // Tuned by `bridgewatch study detection` (docs/studies.md): 2 °C fixed bins over the
            // deck's whole annual range compensate the temperature within ±1 °C; equal-count
            // bins learnt from the first (winter) weeks put every summer record into one
            // open-ended bin and raised false alarms in a healthy July.
            bins: BinsConfig::seasonal_fixed(),
            baseline: BaselineConfig::Vehicles { per_bin: 300 },
            window_vehicles: 200,
            histogram_bars: 32,
            snapshot_every: 10,
            alarms: default_rules(),
            selfcal: SelfCalConfig::default(),
        }
    }
}

/// The default rules; their reasoning (false-alarm rate, seed-000 sensitivities) is in
/// `docs/monitor.md`.
pub fn default_rules() -> Vec<AlarmRule> {
    let base = |name: &str, statistic, kind, threshold, clear, direction| AlarmRule {
        name: name.into(),
        statistic,
        kind,
        bin: None,
        threshold,
        clear_threshold: Some(clear),
        direction,
        min_samples: 150,
        // One whole window (200 vehicles of the bin) of consecutive breaches: the alarm needs
        // two disjoint windows on the bad side, not one unlucky window scanned record by record
        // (the healthy year of `study detection` raised false alarms with 10).
        persistence: 200,
        persistence_s: None,
        max_p_value: Some(0.001),
        variance_test: VarianceTestKind::Robust,
        severity: "warning".into(),
        labels: BTreeMap::new(),
        annotations: BTreeMap::new(),
    };
    vec![
        base(
            "acceleration_gvw_std_ratio",
            Statistic::AccelerationGvw,
            IndicatorKind::StdRatio,
            1.15,
            1.07,
            BreachSide::Above,
        ),
        base(
            "steer_axle_std_ratio",
            Statistic::AccelerationSteerAxle,
            IndicatorKind::StdRatio,
            1.15,
            1.07,
            BreachSide::Above,
        ),
        base(
            "first_frequency_drop",
            Statistic::FirstFrequency,
            IndicatorKind::FrequencyShift,
            -0.01,
            -0.005,
            BreachSide::Below,
        ),
    ]
}

impl MonitorConfig {
    /// The filter a statistic uses.
    pub fn filter_for(&self, s: Statistic) -> &PopulationFilter {
        self.population_by_statistic.get(&s).unwrap_or(match s {
            Statistic::FirstFrequency => &self.frequency_population,
            _ => &self.population,
        })
    }

    /// Problems with the section, each a sentence naming the field.
    pub fn validate(&self) -> Vec<String> {
        let mut out = Vec::new();
        if self.statistics.is_empty() {
            out.push("statistics must name at least one statistic".into());
        }
        if self.selfcal.window == 0 {
            out.push("selfcal.window must be at least 1 truck".into());
        }
        if !(0.0..1.0).contains(&self.selfcal.max_correction) {
            out.push(format!(
                "selfcal.max_correction must be in [0, 1), got {}",
                self.selfcal.max_correction
            ));
        }
        self.population.validate("population", &mut out);
        self.frequency_population
            .validate("frequency_population", &mut out);
        for (s, f) in &self.population_by_statistic {
            f.validate(&format!("population_by_statistic.{}", s.name()), &mut out);
        }
        match &self.bins {
            BinsConfig::Fixed { edges_c, .. } => {
                if edges_c.len() < 2 {
                    out.push("bins.edges_c needs at least two edges".into());
                }
                if edges_c.iter().any(|e| !e.is_finite())
                    || edges_c.windows(2).any(|w| w[0] >= w[1])
                {
                    out.push(format!(
                        "bins.edges_c must be finite and increasing, got {edges_c:?}"
                    ));
                }
            }
            BinsConfig::EqualCount { bins } => {
                if *bins == 0 || *bins > 64 {
                    out.push(format!("bins.bins must be 1..=64, got {bins}"));
                }
            }
        }
        match &self.baseline {
            BaselineConfig::Vehicles { per_bin } => {
                if *per_bin < 2 {
                    out.push(format!(
                        "baseline.per_bin must be at least 2, got {per_bin}"
                    ));
                }
            }
            BaselineConfig::Duration { span_s } => {
                if !(span_s.is_finite() && *span_s > 0.0) {
                    out.push(format!("baseline.span_s must be positive, got {span_s}"));
                }
            }
        }
        if self.window_vehicles < 2 {
            out.push(format!(
                "window_vehicles must be at least 2, got {}",
                self.window_vehicles
            ));
        }
        if self.histogram_bars == 0 || self.histogram_bars > 1000 {
            out.push(format!(
                "histogram_bars must be 1..=1000, got {}",
                self.histogram_bars
            ));
        }
        let mut names = std::collections::BTreeSet::new();
        for (k, r) in self.alarms.iter().enumerate() {
            let p = format!("alarm[{k}] ({})", r.name);
            if r.name.is_empty() || r.name.contains('/') {
                out.push(format!("{p}.name must be non-empty and without '/'"));
            }
            if !names.insert(r.name.clone()) {
                out.push(format!("{p}.name is used twice"));
            }
            if !self.statistics.contains(&r.statistic) {
                out.push(format!(
                    "{p}.statistic {} is not tracked",
                    r.statistic.name()
                ));
            }
            if r.kind == IndicatorKind::FrequencyShift && r.statistic != Statistic::FirstFrequency {
                out.push(format!(
                    "{p}.kind frequency_shift needs statistic first_frequency"
                ));
            }
            if let Some(b) = r.bin
                && b >= self.bins.count()
            {
                out.push(format!(
                    "{p}.bin {b} is beyond the {} bins",
                    self.bins.count()
                ));
            }
            if !r.threshold.is_finite() || !r.clear().is_finite() {
                out.push(format!("{p}.threshold and clear_threshold must be finite"));
            }
            let wrong_side = match r.direction {
                BreachSide::Above => r.clear() > r.threshold,
                BreachSide::Below => r.clear() < r.threshold,
            };
            if wrong_side {
                out.push(format!(
                    "{p}.clear_threshold {} is on the firing side of threshold {}",
                    r.clear(),
                    r.threshold
                ));
            }
            if r.min_samples < 2 {
                out.push(format!("{p}.min_samples must be at least 2"));
            }
            if r.min_samples > self.window_vehicles {
                out.push(format!(
                    "{p}.min_samples {} exceeds window_vehicles {}: the rule could never evaluate",
                    r.min_samples, self.window_vehicles
                ));
            }
            if r.persistence == 0 {
                out.push(format!("{p}.persistence must be at least 1"));
            }
            if let Some(s) = r.persistence_s
                && !(s.is_finite() && s >= 0.0)
            {
                out.push(format!("{p}.persistence_s must be ≥ 0, got {s}"));
            }
            if let Some(pv) = r.max_p_value
                && !(pv > 0.0 && pv <= 1.0)
            {
                out.push(format!("{p}.max_p_value must be in (0, 1], got {pv}"));
            }
        }
        out
    }
}
