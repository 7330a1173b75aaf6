//! Issue 3's acceptance figures for the B-WIM engine on REAL simulator output.
//!
//! The chain is the product's: `vbi::traffic::calibration_run` (ten known 5-axle trucks and one
//! 2-axle, in every lane) → `vbi::sim::Simulator` → `harness::calibrate` (influence lines), then
//! single-presence default-site traffic (ISO 8608 class A road, 2- to 5-axle trucks, sensor
//! noise, both lanes) → `WimEngine` with those lines (`harness::weigh`) → `wim::evaluate::evaluate`.
//! The wim room may not depend on vbi; the glue is the harness's, the fixed road is set up here. `cargo test --test wim_simulator -- --nocapture`
//! prints the reports quoted in docs/wim.md.

use bridgewatch_core::config::Config;
use bridgewatch_core::config::simulator::RoadProfileConfig;
use bridgewatch_core::harness::{self, Signals, match_truth};
use bridgewatch_core::model::{Block, NS_PER_S, RejectedEvent, VehicleRecord, VehicleTruth};
use bridgewatch_core::vbi::damage::DamageSchedule;
use bridgewatch_core::vbi::road::lane_profiles;
use bridgewatch_core::vbi::sim::Simulator;
use bridgewatch_core::vbi::traffic::{TrafficGenerator, calibration_run};
use bridgewatch_core::wim::Calibration;
use bridgewatch_core::wim::calibrate::CalibrationMethod;
use bridgewatch_core::wim::evaluate::{EvaluateOptions, EvaluationReport, evaluate};

/// The default site on an ISO 8608 class A road with single-presence traffic at `vpd` vehicles a
/// day (high, so that a short run holds a few hundred trucks).
fn config(vpd: f64) -> Config {
    let mut s = Config::default_config();
    s.simulator.road.profile = RoadProfileConfig::Iso8608 {
        class: "A".into(),
        seed: 1,
    };
    s.simulator.traffic.single_presence = true;
    s.simulator.traffic.vehicles_per_day = vpd;
    s
}

/// Seed of the road surface: one road for calibration and traffic, as on a real bridge
/// (`Simulator::new` would mix the run's seed into the road).
const ROAD_SEED: u64 = 1;

/// Blocks and truths of a simulation of `traffic` for `duration_s` on the fixed road.
fn simulate(
    config: &Config,
    seed: u64,
    traffic: impl Iterator<Item = VehicleTruth>,
    duration_s: f64,
) -> (Vec<Block>, Vec<VehicleTruth>) {
    let start = config.simulator.environment.start_unix_s * NS_PER_S;
    let roads = lane_profiles(&config.site, &config.simulator, ROAD_SEED).expect("road");
    let sim = Simulator::with_roads(
        &config.site,
        &config.simulator,
        seed,
        traffic,
        DamageSchedule::new(&[]),
        roads,
    )
    .expect("simulator")
    .until_ns(start + (duration_s * NS_PER_S as f64) as i64);
    let rec = harness::record(sim);
    (rec.blocks, rec.truths)
}

/// Calibrate the lines from `n` simulated calibration trucks (`vbi::traffic::calibration_run`:
/// n loaded 5-axle trucks and one 2-axle, each crossing alone, in every lane in turn, as a
/// calibration crew drives its trucks over each lane).
fn calibrated(config: &Config, n: usize, seed: u64) -> Calibration {
    let trucks = calibration_run(&config.site, &config.simulator, n, seed);
    let start = config.simulator.environment.start_unix_s * NS_PER_S;
    let last = trucks.last().unwrap().arrival_ns;
    let dur = (last - start) as f64 / NS_PER_S as f64 + 6.0;
    let (blocks, truths) = simulate(config, seed, trucks.into_iter(), dur);
    harness::calibrate(
        &config.site,
        &blocks,
        &truths,
        CalibrationMethod::Matrix,
        "test",
    )
    .expect("calibration")
}

/// Run the engine over `blocks`.
fn weigh(
    config: &Config,
    cal: Option<Calibration>,
    blocks: &[Block],
) -> (Vec<VehicleRecord>, Vec<RejectedEvent>) {
    let w = harness::weigh(&config.site, cal, blocks, Signals::Drop).expect("engine");
    (w.records, w.rejected)
}

/// The whole chain: calibration from `calib_trucks` trucks (seed `calib_seed`), then
/// `duration_s` of traffic (seed `traffic_seed`), evaluated.
fn run_simulated(
    config: &Config,
    calib_trucks: usize,
    calib_seed: u64,
    traffic_seed: u64,
    duration_s: f64,
) -> (Calibration, EvaluationReport) {
    let cal = calibrated(config, calib_trucks, calib_seed);
    let r = run_traffic(config, &cal, traffic_seed, duration_s);
    (cal, r)
}

/// `duration_s` of traffic (seed `traffic_seed`) weighed with `cal`, evaluated.
fn run_traffic(
    config: &Config,
    cal: &Calibration,
    traffic_seed: u64,
    duration_s: f64,
) -> EvaluationReport {
    let traffic =
        TrafficGenerator::new(&config.site, &config.simulator, traffic_seed).expect("traffic");
    let (blocks, truths) = simulate(config, traffic_seed, traffic, duration_s);
    weigh_and_evaluate(config, cal, &blocks, &truths)
}

/// `blocks` weighed with `cal`, evaluated against `truths`.
fn weigh_and_evaluate(
    config: &Config,
    cal: &Calibration,
    blocks: &[Block],
    truths: &[VehicleTruth],
) -> EvaluationReport {
    let (recs, rej) = weigh(config, Some(cal.clone()), blocks);
    print_axle_count_misses(&recs, truths);
    // Truths still on (or short of) the bridge when the recording ends are not counted.
    let end = blocks.last().map_or(0, |b| b.start_ns + b.duration_ns()) - 2 * NS_PER_S;
    let opts = EvaluateOptions {
        truth_until_ns: Some(end),
        ..Default::default()
    };
    evaluate(&recs, truths, &rej, &opts)
}

/// Print every matched truck whose detected axle count differs from its truth (class, speed,
/// GVW, detected vs true spacings): the failure modes behind the axle-count figure.
fn print_axle_count_misses(recs: &[VehicleRecord], truths: &[VehicleTruth]) {
    for (ri, ti) in match_truth(recs, truths) {
        let (r, t) = (&recs[ri], &truths[ti]);
        if r.axle_count() != t.axle_loads_n.len() {
            println!(
                "axle miss: lane {} class {} -> {} v {:.1} m/s GVW {:.0} kN loads {:.0?} kN spacings {:.2?} -> {:.2?} flags {:?}",
                t.lane,
                t.class,
                r.class,
                t.speed_mps,
                t.gvw_n / 1e3,
                t.axle_loads_n.iter().map(|w| w / 1e3).collect::<Vec<_>>(),
                t.spacings_m,
                r.spacings_m,
                r.flags
            );
        }
    }
}

/// The default test site: calibration from 10 trucks per lane (seed 3), traffic seed 9.
const CALIB_TRUCKS: usize = 10;
const CALIB_SEED: u64 = 3;

#[test]
fn acceptance_figures_on_simulated_traffic() {
    // Three hours of single-presence traffic at 20,000 vehicles a day (the night hours of the
    // default daily profile, so ~650 trucks, 80 % in lane 1). Issue 3's targets and what the
    // engine reaches on this run (figures in docs/wim.md; the asserts leave a small margin below
    // the measured values, and say where a target is not met).
    let s = config(20_000.0);
    let (cal, r) = run_simulated(&s, CALIB_TRUCKS, CALIB_SEED, 9, 3.0 * 3600.0);
    println!("{r}");
    assert_eq!(cal.lanes.len(), 2, "both lanes calibrated");
    let d = &r.detection;
    assert!(d.trucks_in_truth > 400, "{}", d.trucks_in_truth);
    // Every truck detected, (almost) no false records, no rejects (the lane-2 echoes of lane-1
    // trucks are recognised as cross-talk and dropped). Measured: 0 missed, 1 unmatched of 651.
    assert_eq!(d.missed, 0);
    assert!(
        d.unmatched_records * 100 <= d.trucks_in_truth,
        "{}",
        d.unmatched_records
    );
    assert!(d.rejects_by_reason.is_empty(), "{:?}", d.rejects_by_reason);
    // Axle count ≥ 99 %: 100 % here (650 of 650), 99.2–99.6 % on the three 1 h seeds. Light
    // tridem axles lost on the gauge nearer the entry (where the next axle's entry kink cancels
    // the wheel's peak) are kept when the other gauge's vibration-cancelled signal confirms them.
    assert!(
        d.axle_count_correct_pct >= 99.0,
        "{}",
        d.axle_count_correct_pct
    );
    // Speed within 1 % for ≥ 95 %: 99.85 % here, 100 % on the 1 h seeds, with the axle times
    // and the FAD delay fitted jointly on both gauges (wim::fadfit; 95.4 % with per-peak
    // parabolas) — asserted at the target.
    assert!(d.speed_within_pct >= 95.0, "{}", d.speed_within_pct);
    // Spacings within 2 % for ≥ 95 %: 97.0 % (83.2 % with per-peak parabolas: a 1.3 m tridem
    // spacing allows 2.6 cm, half a sample at 24 m/s, and the neighbour wheel dragged each
    // parabola by about that) — asserted at the target.
    assert!(d.spacings_within_pct >= 95.0, "{}", d.spacings_within_pct);
    // Strain B-WIM: gross weight A(5), groups and single axles at least B+(7).
    let class = |c: &Option<bridgewatch_core::wim::cost323::CriterionResult>| {
        c.as_ref().and_then(|c| c.class.clone()).unwrap_or_default()
    };
    assert_eq!(class(&r.strain.gross_weight), "A(5)");
    assert!(["A(5)", "B+(7)"].contains(&class(&r.strain.group_of_axles).as_str()));
    assert!(["A(5)", "B+(7)"].contains(&class(&r.strain.single_axle).as_str()));
    // Free vibration: the first natural frequency of a simply supported span is
    // π/(2L²)·√(EI/m) = π/72·√(35e9·0.114/7000) = 32.94 Hz at 20 °C (site file); the night of
    // 1 January is colder, the deck stiffer (−0.17 %/°C on E, so f rises ~0.09 %/°C). Found in
    // 97 % of records, mean 33.22 Hz, std 0.10 Hz.
    let fv = r.free_vibration.expect("free vibration");
    assert!(fv.n * 10 >= fv.of * 9, "{fv:?}");
    assert!(fv.mean_hz > 32.94 && fv.mean_hz < 32.94 * 1.02, "{fv:?}");
    assert!(fv.std_hz < 0.3, "{fv:?}");
    // Acceleration B-WIM is reported for every weighed truck.
    let acc = r.acceleration.as_ref().expect("acceleration results");
    assert!(acc.n + 20 >= r.strain.gross_weight.as_ref().unwrap().stats.n);
}

#[test]
fn acceleration_bwim_spread_is_repeatable_across_traffic_seeds() {
    // seed-000 §3.4: acceleration B-WIM is inaccurate per vehicle but its statistics repeat from
    // one traffic sample to the next (mean error −5.9/−5.8/−6.0 % on a smooth road,
    // −61.5/−61.8/−61.7 % on class A, three sets each). Three independent one-hour traffic
    // seeds on the same road and calibration, weighed twice: with the acceleration lines per
    // speed band (the engine's default when the calibration has enough trucks) and with one line
    // for all speeds (the bands removed from the file). For each, the spreads must agree within
    // 25 % of their mean and the biases within a third of the spread. Figures in docs/wim.md.
    let s = config(20_000.0);
    let cal = calibrated(&s, CALIB_TRUCKS, CALIB_SEED);
    assert!(
        cal.lanes.iter().all(|l| l.acceleration_bands.len() >= 2),
        "speed bands calibrated"
    );
    let mut single = cal.clone();
    for l in &mut single.lanes {
        l.acceleration_bands.clear();
    }
    let mut stats = [Vec::new(), Vec::new()];
    let mut axles_ok = 0;
    for seed in [21, 22, 23] {
        let traffic = TrafficGenerator::new(&s.site, &s.simulator, seed).expect("traffic");
        let (blocks, truths) = simulate(&s, seed, traffic, 3600.0);
        for (k, (name, c)) in [("speed bands", &cal), ("one line", &single)]
            .into_iter()
            .enumerate()
        {
            let r = weigh_and_evaluate(&s, c, &blocks, &truths);
            let a = r.acceleration.expect("acceleration results");
            println!(
                "seed {seed} ({name}): n {} bias {:+.2} % spread {:.2} % (axle count right {:.2} %, speed within 1 % {:.2} %, spacings within 2 % {:.2} %)",
                a.n,
                a.gvw_bias_pct,
                a.gvw_spread_pct,
                r.detection.axle_count_correct_pct,
                r.detection.speed_within_pct,
                r.detection.spacings_within_pct
            );
            stats[k].push((a.gvw_bias_pct, a.gvw_spread_pct));
            if k == 0 {
                // Issue 3: speed within 1 % and spacings within 2 % for ≥ 95 % on every seed.
                assert!(r.detection.speed_within_pct >= 95.0, "seed {seed}");
                assert!(r.detection.spacings_within_pct >= 95.0, "seed {seed}");
                assert!(r.detection.axle_count_correct_pct >= 96.0, "seed {seed}");
                if r.detection.axle_count_correct_pct >= 99.0 {
                    axles_ok += 1;
                }
            }
        }
    }
    println!("axle count ≥ 99 % on {axles_ok} of 3 seeds");
    // Issue 3: axle count ≥ 99 % — on at least two of the three independent seeds (measured:
    // all three, 99.2–99.6 %; one or two misses of ~250 trucks decide it).
    assert!(axles_ok >= 2, "{axles_ok}");
    for st in &stats {
        let mean_spread = st.iter().map(|s| s.1).sum::<f64>() / 3.0;
        let mean_bias = st.iter().map(|s| s.0).sum::<f64>() / 3.0;
        for (bias, spread) in st {
            assert!((spread - mean_spread).abs() < 0.25 * mean_spread, "{st:?}");
            assert!((bias - mean_bias).abs() < mean_spread / 3.0, "{st:?}");
        }
    }
}

#[test]
fn one_heavy_truck_in_lane_1_gives_one_record_and_no_lane_2_event() {
    // The heaviest case for cross-talk: one loaded 5-axle truck alone in lane 1. Lane 2's
    // weighing sensors see a third of its load and trigger; the engine must recognise that event
    // as lane 1's echo: exactly one record, in lane 1, without MULTIPLE_PRESENCE, and no reject.
    let s = config(20_000.0);
    let truck = calibration_run(&s.site, &s.simulator, 1, 5)
        .into_iter()
        .take(1);
    let (blocks, truths) = simulate(&s, 5, truck, 8.0);
    assert_eq!(truths.len(), 1);
    let (recs, rej) = weigh(&s, None, &blocks);
    assert_eq!(recs.len(), 1, "{recs:?}");
    assert!(rej.is_empty(), "{rej:?}");
    assert_eq!(recs[0].lane, 1);
    assert_eq!(recs[0].axle_count(), 5);
    assert!(
        !recs[0]
            .flags
            .has(bridgewatch_core::model::WarningFlags::MULTIPLE_PRESENCE)
    );
}
