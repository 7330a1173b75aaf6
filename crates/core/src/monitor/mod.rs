//! The monitor room: statistical damage indicators and alarm rules from vehicle records.
//!
//! seed-000 (§3.5, §4) detects stiffness change from the *population statistics* of inferred
//! weights: each weight is biased, but a softer bridge spreads them more. This room reproduces
//! that pipeline as pure code. Each [`VehicleRecord`] passes a population filter per statistic
//! ([`population`]), lands in a deck-temperature bin ([`bins`]), feeds first the bin's baseline
//! (learnt over a configured period, then frozen) and afterwards the bin's rolling window
//! ([`stats`]); the window is compared with the baseline ([`indicators`]) and alarm rules step
//! their state machines ([`alarms`]). The daemon feeds records and persists [`MonitorState`];
//! time comes only from the records.

pub mod alarms;
pub(crate) mod bins;
pub mod indicators;
pub(crate) mod population;
pub mod stats;

use std::collections::BTreeMap;

use serde::{Deserialize, Serialize};

pub(crate) use alarms::{AlarmEvent, AlarmInstance, AlarmState};
pub(crate) use bins::TemperatureBins;
pub use indicators::{BinIndicators, Histogram, TemperatureRegression};
pub(crate) use population::ExclusionReason;
pub use stats::{RollingWindow, Summary, Welford};

use crate::config::monitor::{
    BaselineConfig, BinsConfig, IndicatorKind, MonitorConfig, Statistic, VarianceTestKind,
};
use crate::model::{NS_PER_S, VehicleRecord};

/// Errors of the monitor room.
#[derive(Debug, thiserror::Error)]
pub enum MonitorError {
    #[error("no alarm with id '{0}'")]
    UnknownAlarm(String),
    #[error("alarm '{alarm_id}' is {state:?}, only a firing alarm can be acknowledged")]
    NotFiring { alarm_id: String, state: AlarmState },
    #[error("the monitor configuration is invalid: {}", .0.join("; "))]
    InvalidConfig(Vec<String>),
    #[error("the saved state does not fit the configuration: {0}")]
    StateMismatch(String),
}

/// Version of the [`MonitorState`] layout.
pub const STATE_VERSION: u32 = 1;

/// The baseline of one (statistic, bin).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Baseline {
    pub acc: Welford,
    pub temp_sum_c: f64,
    /// The values, kept until the freeze to build the baseline histogram.
    pub values: Vec<f64>,
    pub frozen: bool,
    /// Σ (x − mean)⁴ of the frozen baseline, for the kurtosis-robust variance test (`None` in
    /// states saved before it was kept, or before the freeze).
    #[serde(default)]
    pub m4: Option<f64>,
    pub histogram_edges: Option<Vec<f64>>,
    pub histogram_counts: Vec<u64>,
    pub histogram_under_over: [u64; 2],
}

impl Baseline {
    fn new() -> Self {
        Self {
            acc: Welford::default(),
            temp_sum_c: 0.0,
            values: Vec::new(),
            frozen: false,
            m4: None,
            histogram_edges: None,
            histogram_counts: Vec::new(),
            histogram_under_over: [0, 0],
        }
    }

    fn add(&mut self, x: f64, t_c: f64) {
        self.acc.add(x);
        self.temp_sum_c += t_c;
        self.values.push(x);
    }

    fn freeze(&mut self, bars: usize) {
        if self.frozen {
            return;
        }
        self.frozen = true;
        // Exact two-pass statistics for the frozen reference.
        self.acc = Welford::from_values(self.values.iter());
        self.m4 = Some(stats::central_m4(self.values.iter(), self.acc.mean));
        if let Some(edges) = indicators::histogram_edges(&self.acc.summary(), bars) {
            let (c, u, o) = indicators::count_into(&edges, self.values.iter());
            self.histogram_edges = Some(edges);
            self.histogram_counts = c;
            self.histogram_under_over = [u, o];
        }
        self.values = Vec::new();
    }

    fn mean_temperature_c(&self) -> Option<f64> {
        (self.acc.n > 0).then(|| self.temp_sum_c / self.acc.n as f64)
    }
}

/// One bin of one statistic.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct BinState {
    pub baseline: Baseline,
    pub current: RollingWindow,
}

/// One statistic across bins.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct StatisticState {
    pub statistic: Statistic,
    /// Empty until the bin edges are known.
    pub bins: Vec<BinState>,
    pub accepted: u64,
    pub rejected: BTreeMap<ExclusionReason, u64>,
}

/// A record held while equal-count edges are being learnt.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct HeldRecord {
    pub time_ns: i64,
    pub temperature_c: f64,
    /// One entry per tracked statistic (config order): the admitted value.
    pub values: Vec<Option<f64>>,
}

/// Counters of what the monitor did with the records it was given.
#[derive(Debug, Clone, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct Counters {
    pub records: u64,
    /// Taken by at least one statistic.
    pub accepted: u64,
    /// Admitted by a filter, but without a (finite) temperature: no bin.
    pub no_temperature: u64,
    /// Temperature outside fixed edges.
    pub out_of_range: u64,
}

/// Where the monitor is in its life.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Phase {
    /// Learning equal-count bin edges (records are held).
    LearningBins,
    /// Baselines are being learnt (some not frozen yet).
    Baseline,
    /// Every baseline is frozen.
    Monitoring,
}

/// Everything the monitor knows: serialise it, and [`Monitor::from_state`] resumes exactly.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct MonitorState {
    pub version: u32,
    pub bins: Option<TemperatureBins>,
    pub held: Vec<HeldRecord>,
    pub first_time_ns: Option<i64>,
    pub last_time_ns: Option<i64>,
    pub statistics: Vec<StatisticState>,
    pub counters: Counters,
    pub alarms: BTreeMap<String, AlarmInstance>,
}

/// The indicators of one statistic over all bins.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct StatisticSnapshot {
    pub statistic: Statistic,
    pub unit: String,
    pub accepted: u64,
    pub rejected: BTreeMap<ExclusionReason, u64>,
    pub bins: Vec<BinIndicators>,
    /// Std against bin mean temperature of the current windows.
    pub current_regression: Option<TemperatureRegression>,
    /// The same for the baselines.
    pub baseline_regression: Option<TemperatureRegression>,
}

/// What the API shows and the daemon stores as indicator history.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct IndicatorSnapshot {
    /// Time of the latest record, ns since epoch.
    pub at_ns: Option<i64>,
    pub phase: Phase,
    pub bin_edges_c: Option<Vec<f64>>,
    /// Records held for bin learning.
    pub held: usize,
    pub counters: Counters,
    pub statistics: Vec<StatisticSnapshot>,
    pub alarms: Vec<AlarmInstance>,
}

/// What one [`Monitor::push`] did.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PushOutcome {
    /// The record fed at least one statistic (held, baseline or window).
    pub accepted: bool,
    pub snapshot: Option<IndicatorSnapshot>,
    pub alarms: Vec<AlarmEvent>,
}

/// The monitor: config plus state.
#[derive(Debug, Clone)]
pub struct Monitor {
    config: MonitorConfig,
    state: MonitorState,
}

impl Monitor {
    /// A fresh monitor.
    pub fn new(config: MonitorConfig) -> Result<Self, MonitorError> {
        let problems = config.validate();
        if !problems.is_empty() {
            return Err(MonitorError::InvalidConfig(problems));
        }
        let bins = match &config.bins {
            BinsConfig::Fixed { edges_c, open_ends } => Some(TemperatureBins {
                edges_c: edges_c.clone(),
                open_ends: *open_ends,
            }),
            BinsConfig::EqualCount { .. } => None,
        };
        let mut alarms = BTreeMap::new();
        for rule in &config.alarms {
            for bin in instance_bins(rule.kind, rule.bin, config.bins.count()) {
                let inst = AlarmInstance::new(rule, bin);
                alarms.insert(inst.alarm_id.clone(), inst);
            }
        }
        let mut m = Self {
            state: MonitorState {
                version: STATE_VERSION,
                bins: None,
                held: Vec::new(),
                first_time_ns: None,
                last_time_ns: None,
                statistics: config
                    .statistics
                    .iter()
                    .map(|&statistic| StatisticState {
                        statistic,
                        bins: Vec::new(),
                        accepted: 0,
                        rejected: BTreeMap::new(),
                    })
                    .collect(),
                counters: Counters::default(),
                alarms,
            },
            config,
        };
        if let Some(b) = bins {
            m.install_bins(b);
        }
        Ok(m)
    }

    /// Resume from a saved state.
    pub fn from_state(config: MonitorConfig, state: MonitorState) -> Result<Self, MonitorError> {
        let fresh = Self::new(config)?;
        if state.version != STATE_VERSION {
            return Err(MonitorError::StateMismatch(format!(
                "state version {} (this build reads {STATE_VERSION})",
                state.version
            )));
        }
        let want: Vec<Statistic> = fresh.config.statistics.clone();
        let have: Vec<Statistic> = state.statistics.iter().map(|s| s.statistic).collect();
        if want != have {
            return Err(MonitorError::StateMismatch(format!(
                "statistics {have:?} saved, {want:?} configured"
            )));
        }
        if let Some(b) = &state.bins
            && b.count() != fresh.config.bins.count()
        {
            return Err(MonitorError::StateMismatch(format!(
                "{} bins saved, {} configured",
                b.count(),
                fresh.config.bins.count()
            )));
        }
        if state.bins.is_none() && matches!(fresh.config.bins, BinsConfig::Fixed { .. }) {
            return Err(MonitorError::StateMismatch(
                "state is still learning equal-count bins, config has fixed edges".into(),
            ));
        }
        let n_bins = state.bins.as_ref().map_or(0, TemperatureBins::count);
        if state.statistics.iter().any(|s| s.bins.len() != n_bins) {
            return Err(MonitorError::StateMismatch(
                "per-statistic bins do not match the edges".into(),
            ));
        }
        let mut state = state;
        // Rules added since the save start fresh; rules removed are dropped.
        let mut alarms = fresh.state.alarms;
        for (id, inst) in alarms.iter_mut() {
            if let Some(saved) = state.alarms.remove(id) {
                *inst = saved;
            }
        }
        state.alarms = alarms;
        Ok(Self {
            config: fresh.config,
            state,
        })
    }

    pub fn config(&self) -> &MonitorConfig {
        &self.config
    }

    /// The state to persist.
    pub fn state(&self) -> &MonitorState {
        &self.state
    }

    pub fn phase(&self) -> Phase {
        if self.state.bins.is_none() {
            Phase::LearningBins
        } else if self
            .state
            .statistics
            .iter()
            .all(|s| s.bins.iter().all(|b| b.baseline.frozen))
        {
            Phase::Monitoring
        } else {
            Phase::Baseline
        }
    }

    fn install_bins(&mut self, bins: TemperatureBins) {
        let n = bins.count();
        for s in &mut self.state.statistics {
            s.bins = (0..n)
                .map(|_| BinState {
                    baseline: Baseline::new(),
                    current: RollingWindow::new(self.config.window_vehicles),
                })
                .collect();
        }
        self.state.bins = Some(bins);
    }

    /// Feed one vehicle record.
    pub fn push(&mut self, record: &VehicleRecord) -> PushOutcome {
        self.state.counters.records += 1;
        let mut values: Vec<Option<f64>> = Vec::with_capacity(self.state.statistics.len());
        for s in &mut self.state.statistics {
            match population::admit(self.config.filter_for(s.statistic), s.statistic, record) {
                Ok(x) => values.push(Some(x)),
                Err(r) => {
                    *s.rejected.entry(r).or_insert(0) += 1;
                    values.push(None);
                }
            }
        }
        let none = PushOutcome {
            accepted: false,
            snapshot: None,
            alarms: Vec::new(),
        };
        if values.iter().all(Option::is_none) {
            return none;
        }
        let Some(t_c) = record.temperature_c.filter(|t| t.is_finite()) else {
            self.state.counters.no_temperature += 1;
            return none;
        };
        let t = record.time_ns;
        let first = *self.state.first_time_ns.get_or_insert(t);
        self.state.last_time_ns = Some(self.state.last_time_ns.map_or(t, |l| l.max(t)));

        let mut events = Vec::new();
        if self.state.bins.is_none() {
            // Learning equal-count edges: hold the record, unless it is the first after the
            // baseline span and the edges can be learnt now.
            let BinsConfig::EqualCount { bins: k } = self.config.bins else {
                unreachable!("fixed edges are installed at construction")
            };
            let span_over = matches!(self.config.baseline, BaselineConfig::Duration { span_s }
                if (t - first) as f64 >= span_s * NS_PER_S as f64);
            if !(span_over && self.learn_bins(k)) {
                self.state.held.push(HeldRecord {
                    time_ns: t,
                    temperature_c: t_c,
                    values: values.clone(),
                });
                if let BaselineConfig::Vehicles { per_bin } = self.config.baseline
                    && self.state.held.len() >= k * per_bin
                {
                    self.learn_bins(k);
                }
                self.state.counters.accepted += 1;
                for (s, v) in self.state.statistics.iter_mut().zip(&values) {
                    s.accepted += u64::from(v.is_some());
                }
                return self.outcome(true, events);
            }
        }

        let bins = self.state.bins.as_ref().expect("bins are known here");
        let Some(bin) = bins.bin_of(t_c) else {
            self.state.counters.out_of_range += 1;
            return none;
        };
        if let BaselineConfig::Duration { span_s } = self.config.baseline
            && (t - first) as f64 >= span_s * NS_PER_S as f64
        {
            self.freeze_all();
        }
        self.state.counters.accepted += 1;
        for (si, value) in values.iter().enumerate().take(self.state.statistics.len()) {
            let Some(x) = *value else { continue };
            self.add_value(si, bin, x, t_c);
            self.state.statistics[si].accepted += 1;
            events.extend(self.evaluate(si, bin, t));
        }
        self.outcome(true, events)
    }

    fn outcome(&self, accepted: bool, alarms: Vec<AlarmEvent>) -> PushOutcome {
        let every = self.config.snapshot_every;
        let snapshot = (every > 0 && self.state.counters.accepted.is_multiple_of(every))
            .then(|| self.snapshot());
        PushOutcome {
            accepted,
            snapshot,
            alarms,
        }
    }

    /// Learn equal-count edges from the held records and replay them as baseline; false when
    /// the held temperatures cannot be split (too few or too many ties).
    fn learn_bins(&mut self, k: usize) -> bool {
        let temps: Vec<f64> = self.state.held.iter().map(|h| h.temperature_c).collect();
        let Some(bins) = TemperatureBins::learn_equal_count(&temps, k) else {
            tracing::warn!(
                held = temps.len(),
                "cannot learn equal-count bins yet; holding more"
            );
            return false;
        };
        tracing::info!(edges = ?bins.edges_c, vehicles = temps.len(), "learnt temperature bins");
        self.install_bins(bins);
        let held = std::mem::take(&mut self.state.held);
        let b = self.state.bins.clone().expect("just installed");
        for h in &held {
            let Some(bin) = b.bin_of(h.temperature_c) else {
                continue;
            };
            for (si, v) in h.values.iter().enumerate() {
                if let Some(x) = v {
                    self.state.statistics[si].bins[bin]
                        .baseline
                        .add(*x, h.temperature_c);
                }
            }
        }
        // The held period is the baseline: freeze it whole.
        self.freeze_all();
        true
    }

    fn freeze_all(&mut self) {
        let bars = self.config.histogram_bars;
        for s in &mut self.state.statistics {
            for b in &mut s.bins {
                b.baseline.freeze(bars);
            }
        }
    }

    fn add_value(&mut self, si: usize, bin: usize, x: f64, t_c: f64) {
        let bars = self.config.histogram_bars;
        let b = &mut self.state.statistics[si].bins[bin];
        if b.baseline.frozen {
            b.current.push(x, t_c);
            return;
        }
        b.baseline.add(x, t_c);
        if let BaselineConfig::Vehicles { per_bin } = self.config.baseline
            && b.baseline.acc.n >= per_bin
        {
            b.baseline.freeze(bars);
        }
    }

    fn bin_indicators(&self, si: usize, bin: usize, histogram: bool) -> Option<BinIndicators> {
        let bins = self.state.bins.as_ref()?;
        let b = self.state.statistics[si].bins.get(bin)?;
        let base = b.baseline.acc.summary();
        let cur = b.current.summary();
        let cur_m4 = stats::central_m4(b.current.values(), cur.mean);
        let hist = if histogram {
            b.baseline.histogram_edges.as_ref().map(|edges| {
                let (c, u, o) = indicators::count_into(edges, b.current.values());
                Histogram {
                    edges: edges.clone(),
                    baseline: b.baseline.histogram_counts.clone(),
                    current: c,
                    underflow: [b.baseline.histogram_under_over[0], u],
                    overflow: [b.baseline.histogram_under_over[1], o],
                }
            })
        } else {
            None
        };
        Some(BinIndicators::compute(
            bin,
            bins.bounds(bin),
            cur,
            b.current.mean_temperature_c(),
            base,
            b.baseline.mean_temperature_c(),
            b.baseline.frozen,
            (cur_m4, b.baseline.m4),
            hist,
            histogram,
        ))
    }

    /// (current, baseline) regressions of std on bin mean temperature; bins with fewer than
    /// `min_n` current vehicles are left out of the current fit.
    fn regressions(
        &self,
        si: usize,
        min_n: usize,
    ) -> (Option<TemperatureRegression>, Option<TemperatureRegression>) {
        let s = &self.state.statistics[si];
        let cur: Vec<(f64, f64)> = s
            .bins
            .iter()
            .filter(|b| b.current.len() >= min_n.max(2))
            .filter_map(|b| Some((b.current.mean_temperature_c()?, b.current.summary().std)))
            .collect();
        let base: Vec<(f64, f64)> = s
            .bins
            .iter()
            .filter(|b| b.baseline.frozen && b.baseline.acc.n >= 2)
            .filter_map(|b| {
                Some((
                    b.baseline.mean_temperature_c()?,
                    b.baseline.acc.summary().std,
                ))
            })
            .collect();
        (
            indicators::std_temperature_regression(&cur),
            indicators::std_temperature_regression(&base),
        )
    }

    /// Step the alarm instances that watch statistic `si` after bin `bin` changed.
    fn evaluate(&mut self, si: usize, bin: usize, at_ns: i64) -> Vec<AlarmEvent> {
        let stat = self.state.statistics[si].statistic;
        let mut out = Vec::new();
        let mut ind: Option<Option<BinIndicators>> = None;
        for rule in self.config.alarms.iter().filter(|r| r.statistic == stat) {
            let (id, ev) = if rule.kind == IndicatorKind::StdTemperatureSlope {
                let (cur, base) = self.regressions(si, rule.min_samples);
                let all_bins_ready = self.state.statistics[si]
                    .bins
                    .iter()
                    .all(|b| b.current.len() >= rule.min_samples);
                let value = match (cur, base) {
                    (Some(c), Some(b)) if all_bins_ready => {
                        Some(c.relative_slope_per_c - b.relative_slope_per_c)
                    }
                    _ => None,
                };
                (
                    alarms::alarm_id(&rule.name, None),
                    alarms::Evaluation {
                        value,
                        p_value: None,
                        at_ns,
                    },
                )
            } else {
                if rule.bin.is_some_and(|b| b != bin) {
                    continue;
                }
                let ind = ind.get_or_insert_with(|| self.bin_indicators(si, bin, false));
                let Some(ind) = ind.as_ref() else { continue };
                let enough = ind.current.n >= rule.min_samples;
                let (value, p_value) = match rule.kind {
                    IndicatorKind::StdRatio => {
                        let p_increase = match rule.variance_test {
                            VarianceTestKind::Robust => {
                                ind.robust_variance_test.map(|v| v.p_increase)
                            }
                            VarianceTestKind::F => ind.variance_test.map(|v| v.p_increase),
                        };
                        (
                            ind.std_ratio,
                            p_increase.map(|p| match rule.direction {
                                crate::config::monitor::BreachSide::Above => p,
                                crate::config::monitor::BreachSide::Below => 1.0 - p,
                            }),
                        )
                    }
                    IndicatorKind::MeanShift => {
                        (ind.mean_shift_sigma, ind.mean_test.map(|m| m.p_two_sided))
                    }
                    IndicatorKind::FrequencyShift => (
                        ind.relative_mean_shift,
                        ind.mean_test.map(|m| m.p_two_sided),
                    ),
                    IndicatorKind::StdTemperatureSlope => unreachable!(),
                };
                (
                    alarms::alarm_id(&rule.name, Some(bin)),
                    alarms::Evaluation {
                        value: value.filter(|_| enough),
                        p_value,
                        at_ns,
                    },
                )
            };
            if let Some(inst) = self.state.alarms.get_mut(&id)
                && let Some(e) = alarms::step(rule, inst, ev)
            {
                tracing::info!(alarm = %e.alarm_id, state = ?e.state, value = e.value, "alarm transition");
                out.push(e);
            }
        }
        out
    }

    /// An operator acknowledges a firing alarm.
    pub fn acknowledge(
        &mut self,
        alarm_id: &str,
        by: &str,
        at_ns: i64,
    ) -> Result<AlarmEvent, MonitorError> {
        let inst = self
            .state
            .alarms
            .get_mut(alarm_id)
            .ok_or_else(|| MonitorError::UnknownAlarm(alarm_id.to_string()))?;
        let rule = self
            .config
            .alarms
            .iter()
            .find(|r| r.name == inst.rule)
            .ok_or_else(|| MonitorError::UnknownAlarm(alarm_id.to_string()))?;
        alarms::acknowledge(rule, inst, by, at_ns)
    }

    /// The alarm instances, by id.
    pub fn alarms(&self) -> impl Iterator<Item = &AlarmInstance> {
        self.state.alarms.values()
    }

    /// Everything the API shows.
    pub fn snapshot(&self) -> IndicatorSnapshot {
        let statistics = (0..self.state.statistics.len())
            .map(|si| {
                let s = &self.state.statistics[si];
                let bins = (0..s.bins.len())
                    .filter_map(|b| self.bin_indicators(si, b, true))
                    .collect();
                let (current_regression, baseline_regression) = self.regressions(si, 2);
                StatisticSnapshot {
                    statistic: s.statistic,
                    unit: s.statistic.unit().to_string(),
                    accepted: s.accepted,
                    rejected: s.rejected.clone(),
                    bins,
                    current_regression,
                    baseline_regression,
                }
            })
            .collect();
        IndicatorSnapshot {
            at_ns: self.state.last_time_ns,
            phase: self.phase(),
            bin_edges_c: self.state.bins.as_ref().map(|b| b.edges_c.clone()),
            held: self.state.held.len(),
            counters: self.state.counters.clone(),
            statistics,
            alarms: self.state.alarms.values().cloned().collect(),
        }
    }
}

/// The bins a rule makes instances for: its one bin, every bin, or `None` (all) for the slope.
fn instance_bins(kind: IndicatorKind, bin: Option<usize>, n: usize) -> Vec<Option<usize>> {
    match (kind, bin) {
        (IndicatorKind::StdTemperatureSlope, _) => vec![None],
        (_, Some(b)) => vec![Some(b)],
        (_, None) => (0..n).map(Some).collect(),
    }
}

#[cfg(test)]
mod tests;
