//! Whole-monitor tests: bin learning, baseline freezing, the end-to-end std-ratio alarm, the
//! frequency family, and exact resumption after a restore.

use rand::{SeedableRng, rngs::StdRng};
use rand_distr::{Distribution, Normal};

use super::population::tests::record;
use super::*;
use crate::config::monitor::{AlarmRule, BreachSide, IndicatorKind};

/// Synthetic traffic: temperatures uniform in 5–40 °C, steer axle N(60 kN, 3 kN), acceleration
/// GVW N(160 kN, 8 kN·acc_std_factor), strain GVW N(160 kN, 4 kN), f1 N(32.9 Hz·f_factor,
/// 0.15 Hz). Every 37th vehicle is a rigid truck the filter must drop.
struct Traffic {
    rng: StdRng,
    i: i64,
}

impl Traffic {
    fn new(seed: u64) -> Self {
        Self {
            rng: StdRng::seed_from_u64(seed),
            i: 0,
        }
    }

    fn next(&mut self, acc_std_factor: f64, f_factor: f64) -> VehicleRecord {
        use rand::RngExt;
        self.i += 1;
        let t: f64 = self.rng.random_range(5.0..40.0);
        let steer = Normal::new(60e3, 3e3).unwrap().sample(&mut self.rng);
        let acc = Normal::new(160e3, 8e3 * acc_std_factor)
            .unwrap()
            .sample(&mut self.rng);
        let strain = Normal::new(160e3, 4e3).unwrap().sample(&mut self.rng);
        let f = Normal::new(32.9 * f_factor, 0.15)
            .unwrap()
            .sample(&mut self.rng);
        let mut r = record(self.i * 60 * NS_PER_S, Some(t), steer, strain);
        if let Some(a) = r.acceleration.as_mut() {
            a.gvw_n = acc;
            a.axle_loads_n[0] = steer;
        }
        r.free_vibration_hz = Some(f);
        if self.i % 37 == 0 {
            r.class = "12".into();
        }
        r
    }
}

fn small_config() -> MonitorConfig {
    let mut c = MonitorConfig {
        bins: BinsConfig::EqualCount { bins: 4 },
        baseline: BaselineConfig::Vehicles { per_bin: 60 },
        window_vehicles: 40,
        snapshot_every: 1,
        ..MonitorConfig::default()
    };
    for r in &mut c.alarms {
        r.min_samples = 30;
        r.persistence = 3;
        r.max_p_value = None;
    }
    c
}

#[test]
fn equal_count_bins_are_learnt_then_the_baseline_freezes() {
    let c = small_config();
    let mut m = Monitor::new(c).unwrap();
    let mut tr = Traffic::new(1);
    let mut temps = Vec::new();
    while m.phase() == Phase::LearningBins {
        let r = tr.next(1.0, 1.0);
        if m.push(&r).accepted {
            temps.push(r.temperature_c.unwrap());
        }
    }
    // 4 bins × 60 → learnt after exactly 240 accepted records, 60 per bin, every baseline frozen.
    assert_eq!(temps.len(), 240);
    assert_eq!(m.phase(), Phase::Monitoring);
    temps.sort_by(f64::total_cmp);
    let edges = m.state().bins.as_ref().unwrap().edges_c.clone();
    for (i, e) in edges.iter().enumerate() {
        // Reference: type-7 quantile of the accepted temperatures, by index arithmetic.
        let h = 239.0 * i as f64 / 4.0;
        let (lo, frac) = (h.floor() as usize, h - h.floor());
        let q = temps[lo] + frac * (temps[(lo + 1).min(239)] - temps[lo]);
        assert!((e - q).abs() < 1e-12, "edge {i}");
    }
    let snap = m.snapshot();
    for s in &snap.statistics {
        for b in &s.bins {
            // Held records are split 60 per bin; the weight statistics lack the rigid trucks
            // that only the (any-class) frequency family takes.
            if s.statistic == Statistic::FirstFrequency {
                assert_eq!(b.baseline.n, 60, "bin {}", b.bin);
            } else {
                assert!(
                    b.baseline.n <= 60 && b.baseline.n >= 55,
                    "{:?} bin {}",
                    s.statistic,
                    b.bin
                );
            }
            assert!(b.baseline_frozen);
        }
    }
    // The rigid trucks were rejected by class, counted per statistic.
    let rejected = snap.statistics[0]
        .rejected
        .get(&ExclusionReason::Class)
        .copied();
    assert_eq!(rejected, Some(tr.i as u64 / 37));
}

#[test]
fn records_without_temperature_go_to_no_bin_and_are_counted() {
    let mut m = Monitor::new(small_config()).unwrap();
    let r = record(0, None, 60e3, 160e3);
    let out = m.push(&r);
    assert!(!out.accepted);
    assert_eq!(m.state().counters.no_temperature, 1);
    assert!(m.state().held.is_empty());
}

#[test]
fn fixed_edges_count_out_of_range() {
    let c = MonitorConfig {
        bins: BinsConfig::seed000_fixed(),
        ..small_config()
    };
    let mut m = Monitor::new(c).unwrap();
    assert!(!m.push(&record(0, Some(50.0), 60e3, 160e3)).accepted);
    assert!(m.push(&record(1, Some(23.0), 60e3, 160e3)).accepted);
    assert_eq!(m.state().counters.out_of_range, 1);
    let snap = m.snapshot();
    assert_eq!(
        snap.statistics[1].bins[1].baseline.n, 1,
        "23 °C is in bin 1 (22–25 °C)"
    );
}

/// The default configuration end to end: 3000 baseline trucks (6 × 500), 3000 healthy, then the
/// acceleration-GVW std grows by 20 % (seed-000 Fig. 10a: ≈ 3.4 % stiffness loss).
///
/// False-alarm reasoning for the healthy part: with n = 300 against 500 the F-test gate p ≤ 0.001
/// needs an observed std ratio ≥ ≈ 1.17 (log F has sd ≈ 0.10), and the rule needs 20 consecutive
/// breaches; a window renews every ~300 vehicles per bin, so 3000 healthy vehicles give ~10
/// independent looks per statistic across the bins, ≈ 1 % chance of a false alarm over both
/// std-ratio rules. Whether the seed happens to produce one is not luck we rely on: the assertion
/// is exact for this seed and the reasoning says it holds for most.
#[test]
fn std_growth_of_20_percent_fires_the_std_ratio_alarm_and_nothing_before() {
    // The reasoning above is for six equal-count bins, 500-vehicle baselines, 300-vehicle
    // windows, min n 200 and persistence 20 — the defaults before the detection study moved
    // them (docs/studies.md); pinned here so the numbers in the comments stay true.
    let mut alarms = crate::config::monitor::default_rules();
    for r in &mut alarms {
        r.min_samples = 200;
        r.persistence = 20;
    }
    let c = MonitorConfig {
        snapshot_every: 0,
        bins: crate::config::monitor::BinsConfig::EqualCount { bins: 6 },
        baseline: crate::config::monitor::BaselineConfig::Vehicles { per_bin: 500 },
        window_vehicles: 300,
        alarms,
        ..MonitorConfig::default()
    };
    let mut m = Monitor::new(c).unwrap();
    let mut tr = Traffic::new(2024);
    let mut accepted = 0usize;
    let mut events = Vec::new();
    let damage_at = 6000usize;
    let mut damaged_per_bin = [0usize; 6];
    while accepted < 10_000 {
        let factor = if accepted >= damage_at { 1.2 } else { 1.0 };
        let r = tr.next(factor, 1.0);
        let out = m.push(&r);
        if out.accepted {
            if accepted >= damage_at {
                let b = m
                    .state()
                    .bins
                    .as_ref()
                    .unwrap()
                    .bin_of(r.temperature_c.unwrap())
                    .unwrap();
                damaged_per_bin[b] += 1;
            }
            accepted += 1;
        }
        for e in out.alarms {
            events.push((accepted, damaged_per_bin, e));
        }
    }
    assert_eq!(m.phase(), Phase::Monitoring);
    assert!(!events.is_empty(), "the std-ratio alarm must fire");
    for (at, damaged, e) in &events {
        assert!(
            *at > damage_at,
            "alarm {} at {at} before the damage",
            e.alarm_id
        );
        assert_eq!(
            e.rule, "acceleration_gvw_std_ratio",
            "only the damaged statistic alarms"
        );
        let bin = e.bin.unwrap();
        // The F-test gate cannot pass before most of the window holds damaged vehicles: with m
        // damaged of 300 the expected variance ratio is 1 + 0.44 m/300, and ≥ 1.17² needs m ≥ 200.
        assert!(
            damaged[bin] >= 150,
            "{} fired with {} damaged",
            e.alarm_id,
            damaged[bin]
        );
    }
    let first = &events[0].2;
    assert_eq!(first.state, AlarmState::Firing);
    assert!(first.value >= 1.15, "{}", first.value);
}

#[test]
fn frequency_drop_fires_the_frequency_alarm() {
    // A 2 % drop of f1 (≈ 4 % stiffness loss, f ∝ √E) against the −1 % rule.
    let mut m = Monitor::new(small_config()).unwrap();
    let mut tr = Traffic::new(5);
    let mut fired = Vec::new();
    for i in 0..1200 {
        let f = if i >= 600 { 0.98 } else { 1.0 };
        let out = m.push(&tr.next(1.0, f));
        for e in out.alarms {
            fired.push((i, e));
        }
    }
    let freq: Vec<_> = fired
        .iter()
        .filter(|(_, e)| e.rule == "first_frequency_drop")
        .collect();
    assert!(!freq.is_empty());
    assert!(freq.iter().all(|(i, _)| *i >= 600));
    assert!(
        freq[0].1.value <= -0.01,
        "fires at the threshold or beyond: {}",
        freq[0].1.value
    );
    // At the end every window holds only dropped values: relative shift −2 % ± 0.3 pp (3 sd of
    // the difference of a 40-mean and a 60-mean: 0.15/32.9·√(1/40 + 1/60) ≈ 0.09 pp).
    let snap = m.snapshot();
    let f = snap
        .statistics
        .iter()
        .find(|s| s.statistic == Statistic::FirstFrequency)
        .unwrap();
    for b in &f.bins {
        let shift = b.relative_mean_shift.unwrap();
        assert!((shift + 0.02).abs() < 0.003, "bin {}: {shift}", b.bin);
    }
}

#[test]
fn restore_mid_run_gives_the_same_snapshots_and_alarms() {
    // Reference: an uninterrupted run. Every 97 records the monitor is serialised to JSON,
    // dropped and rebuilt with `from_state`; snapshots and alarm events must be identical.
    let mut c = small_config();
    c.alarms.push(AlarmRule {
        name: "steer_slope".into(),
        statistic: Statistic::AccelerationSteerAxle,
        kind: IndicatorKind::StdTemperatureSlope,
        bin: None,
        threshold: 0.05,
        clear_threshold: None,
        direction: BreachSide::Above,
        min_samples: 10,
        persistence: 1,
        persistence_s: None,
        max_p_value: None,
        variance_test: Default::default(),
        severity: "info".into(),
        labels: Default::default(),
        annotations: Default::default(),
    });
    let records: Vec<VehicleRecord> = {
        let mut tr = Traffic::new(99);
        (0..900)
            .map(|i| tr.next(if i > 400 { 1.5 } else { 1.0 }, 1.0))
            .collect()
    };
    let run = |cut_every: Option<usize>| {
        let mut m = Monitor::new(c.clone()).unwrap();
        let mut out = Vec::new();
        for (i, r) in records.iter().enumerate() {
            if let Some(k) = cut_every
                && i % k == 0
            {
                let json = serde_json::to_string(m.state()).unwrap();
                let state: MonitorState = serde_json::from_str(&json).unwrap();
                m = Monitor::from_state(c.clone(), state).unwrap();
            }
            let o = m.push(r);
            out.push((o.snapshot, o.alarms));
            let firing = m
                .alarms()
                .find(|a| a.state == AlarmState::Firing)
                .map(|a| a.alarm_id.clone());
            if i == 700
                && let Some(id) = firing
            {
                out.push((None, vec![m.acknowledge(&id, "ops", r.time_ns).unwrap()]));
            }
        }
        out
    };
    let whole = run(None);
    assert!(
        whole.iter().any(|(_, a)| !a.is_empty()),
        "the sequence must contain alarms"
    );
    assert!(
        whole
            .iter()
            .flat_map(|(_, a)| a)
            .any(|e| e.state == AlarmState::Acknowledged),
        "and an acknowledgement"
    );
    let restored = run(Some(97));
    assert_eq!(whole.len(), restored.len());
    for (k, (a, b)) in whole.iter().zip(&restored).enumerate() {
        assert_eq!(a, b, "step {k}");
    }
}

#[test]
fn from_state_rejects_a_state_of_another_shape() {
    let m = Monitor::new(small_config()).unwrap();
    let mut other = small_config();
    other.statistics = vec![Statistic::StrainGvw];
    other.alarms.clear();
    assert!(matches!(
        Monitor::from_state(other, m.state().clone()),
        Err(MonitorError::StateMismatch(_))
    ));
}

#[test]
fn acknowledge_unknown_alarm_is_an_error() {
    let mut m = Monitor::new(small_config()).unwrap();
    assert!(matches!(
        m.acknowledge("nope/bin0", "ops", 0),
        Err(MonitorError::UnknownAlarm(_))
    ));
    assert!(matches!(
        m.acknowledge("acceleration_gvw_std_ratio/bin0", "ops", 0),
        Err(MonitorError::NotFiring { .. })
    ));
}

#[test]
fn monitor_section_parses_from_toml_with_defaults() {
    let text = r#"
        window_vehicles = 250
        [population]
        classes = ["113"]
        speed_min_mps = 23.5
        speed_max_mps = 25.5
        gvw_min_n = 154455.0
        gvw_max_n = 164261.0
        [bins]
        mode = "fixed"
        edges_c = [6.5, 22, 25, 30, 33, 35, 44]
        [baseline]
        mode = "duration"
        span_s = 2592000
        [[alarm]]
        name = "gvw_std"
        statistic = "acceleration_gvw"
        kind = "std_ratio"
        threshold = 1.15
        clear_threshold = 1.07
        min_samples = 200
        persistence = 20
        max_p_value = 0.001
        labels = { team = "bridges" }
    "#;
    let c: MonitorConfig = toml::from_str(text).unwrap();
    assert!(c.validate().is_empty(), "{:?}", c.validate());
    assert_eq!(c.window_vehicles, 250);
    assert_eq!(c.bins.count(), 6);
    assert_eq!(c.alarms.len(), 1);
    assert_eq!(c.alarms[0].direction, BreachSide::Above);
    assert_eq!(c.statistics.len(), 4, "unset fields keep their defaults");
    let m = Monitor::new(c).unwrap();
    assert_eq!(
        m.alarms().count(),
        6,
        "one instance per bin when `bin` is left out"
    );
    // A broken rule is reported, not panicked on.
    let bad: MonitorConfig = toml::from_str(
        r#"[[alarm]]
        name = "x"
        statistic = "strain_gvw"
        kind = "frequency_shift"
        threshold = 1.0
        clear_threshold = 2.0"#,
    )
    .unwrap();
    assert_eq!(bad.validate().len(), 2, "{:?}", bad.validate());
}

#[test]
fn default_site_carries_the_default_monitor() {
    let config = crate::config::Config::default_config();
    assert_eq!(config.monitor, MonitorConfig::default());
}

#[test]
fn duration_baseline_freezes_at_the_end_of_the_span() {
    // Records one minute apart; a 2-hour span holds 120 records (t = 60 s … 7200 s from the
    // first at 60 s: the first 120 are inside), then the bins are learnt and frozen.
    let c = MonitorConfig {
        baseline: BaselineConfig::Duration { span_s: 7200.0 },
        ..small_config()
    };
    let mut m = Monitor::new(c).unwrap();
    let mut tr = Traffic::new(3);
    let mut n = 0;
    while m.phase() == Phase::LearningBins {
        if m.push(&tr.next(1.0, 1.0)).accepted {
            n += 1;
        }
    }
    let snap = m.snapshot();
    // The frequency family takes every class (the rigid trucks too), so it sees every record.
    let base: usize = snap.statistics[3].bins.iter().map(|b| b.baseline.n).sum();
    let cur: usize = snap.statistics[3].bins.iter().map(|b| b.current.n).sum();
    assert_eq!(base + cur, n);
    assert_eq!(
        cur, 1,
        "the record that closed the span is the first of the window"
    );
    // Records at i·60 s for i = 1.. minus every 37th (rigid); inside the span: i ≤ 120.
    let inside = 120;
    assert_eq!(base, inside);
}
