//! Issue 3's acceptance figures for the B-WIM engine on REAL simulator output.
//!
//! The chain is the product's: `vbi::traffic::calibration_run` (ten known 5-axle trucks and one
//! 2-axle, lane 1) → `vbi::sim::Simulator` → `wim::calibrate::calibrate` (influence lines), then
//! single-presence default-site traffic (ISO 8608 class A road, 2- to 5-axle trucks, sensor
//! noise, both lanes) → `WimEngine` with those lines → `wim::evaluate::evaluate`. The wim room may
//! not depend on vbi, so the glue lives here. `cargo test --test wim_simulator -- --nocapture`
//! prints the reports quoted in docs/wim.md.

use bridgewatch::config::Site;
use bridgewatch::config::simulator::RoadProfileConfig;
use bridgewatch::model::{Block, NS_PER_S, RejectedEvent, SourceItem, VehicleRecord, VehicleTruth};
use bridgewatch::vbi::damage::DamageSchedule;
use bridgewatch::vbi::road::lane_profiles;
use bridgewatch::vbi::sim::Simulator;
use bridgewatch::vbi::traffic::{TrafficGenerator, calibration_run};
use bridgewatch::wim::calibrate::{self, CalibrationMethod};
use bridgewatch::wim::evaluate::{EvaluateOptions, EvaluationReport, evaluate};
use bridgewatch::wim::{Calibration, WimEngine, WimOutput};

/// The default site on an ISO 8608 class A road with single-presence traffic at `vpd` vehicles a
/// day (high, so that a short run holds a few hundred trucks).
fn site(vpd: f64) -> Site {
    let mut s = Site::default_site();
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
    site: &Site,
    seed: u64,
    traffic: impl Iterator<Item = VehicleTruth>,
    duration_s: f64,
) -> (Vec<Block>, Vec<VehicleTruth>) {
    let start = site.simulator.environment.start_unix_s * NS_PER_S;
    let roads = lane_profiles(site, ROAD_SEED).expect("road");
    let sim = Simulator::with_roads(site, seed, traffic, DamageSchedule::new(&[]), roads)
        .expect("simulator")
        .until_ns(start + (duration_s * NS_PER_S as f64) as i64);
    let mut blocks = Vec::new();
    let mut truths = Vec::new();
    for item in sim {
        match item {
            SourceItem::Block(b) => blocks.push(b),
            SourceItem::Truth(t) => truths.push(t),
            SourceItem::Temperature(_) => {}
        }
    }
    (blocks, truths)
}

/// Calibrate the lines from `n` simulated calibration trucks (`vbi::traffic::calibration_run`:
/// n loaded 5-axle trucks and one 2-axle, lane 1), each passing once in every lane, as a
/// calibration crew drives its trucks over each lane: the run is repeated in lane 2 after it
/// ends in lane 1.
fn calibrated(site: &Site, n: usize, seed: u64) -> Calibration {
    let lane1 = calibration_run(site, n, seed);
    let first = lane1.first().unwrap().arrival_ns;
    let shift = lane1.last().unwrap().arrival_ns - first + 8 * NS_PER_S;
    let mut trucks = lane1.clone();
    for lane in site.lanes.iter().skip(1) {
        let base = trucks.last().unwrap().arrival_ns - first + shift
            - (lane1.last().unwrap().arrival_ns - first);
        for t in &lane1 {
            let mut c = t.clone();
            c.lane = lane.id;
            c.id = trucks.len() as u64;
            c.arrival_ns = t.arrival_ns + base;
            trucks.push(c);
        }
    }
    let start = site.simulator.environment.start_unix_s * NS_PER_S;
    let last = trucks.last().unwrap().arrival_ns;
    let dur = (last - start) as f64 / NS_PER_S as f64 + 6.0;
    let (blocks, truths) = simulate(site, seed, trucks.into_iter(), dur);
    calibrate::calibrate(site, &blocks, &truths, CalibrationMethod::Matrix, "test")
        .expect("calibration")
}

/// Run the engine over `blocks`.
fn weigh(
    site: &Site,
    cal: Option<Calibration>,
    blocks: &[Block],
) -> (Vec<VehicleRecord>, Vec<RejectedEvent>) {
    let mut e = WimEngine::new(site, cal).expect("engine");
    let mut out = Vec::new();
    for b in blocks {
        out.extend(e.push_block(b));
    }
    out.extend(e.flush());
    let mut recs = Vec::new();
    let mut rej = Vec::new();
    for o in out {
        match o {
            WimOutput::Vehicle { record, .. } => recs.push(*record),
            WimOutput::Rejected(r) => rej.push(r),
        }
    }
    (recs, rej)
}

/// The whole chain: calibration from `calib_trucks` trucks (seed `calib_seed`), then
/// `duration_s` of traffic (seed `traffic_seed`), evaluated.
fn run_simulated(
    site: &Site,
    calib_trucks: usize,
    calib_seed: u64,
    traffic_seed: u64,
    duration_s: f64,
) -> (Calibration, EvaluationReport) {
    let cal = calibrated(site, calib_trucks, calib_seed);
    let traffic = TrafficGenerator::new(site, traffic_seed).expect("traffic");
    let (blocks, truths) = simulate(site, traffic_seed, traffic, duration_s);
    let (recs, rej) = weigh(site, Some(cal.clone()), &blocks);
    // Truths still on (or short of) the bridge when the recording ends are not counted.
    let end = blocks.last().map_or(0, |b| b.start_ns + b.duration_ns()) - 2 * NS_PER_S;
    let opts = EvaluateOptions {
        truth_until_ns: Some(end),
        ..Default::default()
    };
    (cal, evaluate(&recs, &truths, &rej, &opts))
}

#[test]
fn acceptance_figures_on_simulated_traffic() {
    let s = site(20_000.0);
    let (_, r) = run_simulated(&s, 10, 3, 9, 600.0);
    println!("{r}");
}

#[test]
#[ignore]
fn scratch_dump() {
    use bridgewatch::wim::evaluate::match_truth;
    let s = site(20_000.0);
    let cal = calibrated(&s, 10, 3);
    eprintln!(
        "cal lanes {} trucks {:?} dist {:?}",
        cal.lanes.len(),
        cal.lanes.iter().map(|l| l.trucks).collect::<Vec<_>>(),
        cal.lanes
            .iter()
            .map(|l| l.fad_distance_m)
            .collect::<Vec<_>>()
    );
    let il = &cal.lanes[0].strain;
    let th = bridgewatch::wim::il::theoretical_strain(
        &s,
        s.lanes[0].direction,
        &s.lanes[0].weighing_channels,
        0.01,
    );
    for x in [0.0, 1.0, 2.0, 3.0, 4.0, 5.0, 6.0] {
        eprintln!("IL {x}: cal {:.4e} th {:.4e}", il.at(x), th.at(x));
    }
    let traffic = TrafficGenerator::new(&s, 9).unwrap();
    let (blocks, truths) = simulate(&s, 9, traffic, 3600.0);
    let (recs, rej) = weigh(&s, Some(cal), &blocks);
    let pairs = match_truth(&recs, &truths, NS_PER_S / 5);
    let fv: Vec<f64> = recs.iter().filter_map(|r| r.free_vibration_hz).collect();
    eprintln!(
        "free vib {} of {}: mean {:.2} min {:.2} max {:.2}",
        fv.len(),
        recs.len(),
        fv.iter().sum::<f64>() / fv.len() as f64,
        fv.iter().fold(1e9f64, |a, b| a.min(*b)),
        fv.iter().fold(0f64, |a, b| a.max(*b))
    );
    for (ri, ti) in pairs {
        let (r, t) = (&recs[ri], &truths[ti]);
        if r.axle_count() == t.axle_loads_n.len()
            && (r.speed_mps / t.speed_mps - 1.0).abs() < 0.01
            && r.spacings_m
                .iter()
                .zip(&t.spacings_m)
                .all(|(a, b)| (a / b - 1.0).abs() < 0.02)
        {
            continue;
        }
        eprintln!(
            "L{} {:>4}/{:<4} v {:.2}/{:.2} ({:+.2}%) gvw {:+6.1}% acc {:+6.1}% w {:?} vs {:?} sp {:?} vs {:?} flags {:?}",
            t.lane,
            t.class,
            r.class,
            r.speed_mps,
            t.speed_mps,
            100.0 * (r.speed_mps / t.speed_mps - 1.0),
            100.0 * (r.strain.gvw_n / t.gvw_n - 1.0),
            r.acceleration
                .as_ref()
                .map_or(f64::NAN, |a| 100.0 * (a.gvw_n / t.gvw_n - 1.0)),
            r.strain
                .axle_loads_n
                .iter()
                .map(|x| (x / 1e3).round())
                .collect::<Vec<_>>(),
            t.axle_loads_n
                .iter()
                .map(|x| (x / 1e3).round())
                .collect::<Vec<_>>(),
            r.spacings_m
                .iter()
                .map(|x| (x * 100.0).round() / 100.0)
                .collect::<Vec<_>>(),
            t.spacings_m
                .iter()
                .map(|x| (x * 100.0).round() / 100.0)
                .collect::<Vec<_>>(),
            r.flags.names()
        );
    }
    for r in rej.iter().take(30) {
        eprintln!(
            "rej {:?} {} {} {}",
            r.lane,
            r.reason,
            r.detail,
            (r.start_ns - truths[0].arrival_ns) as f64 / 1e9
        );
    }
}
