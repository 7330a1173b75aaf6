//! Issue 14, item 6: sites the default layout is not — one lane, a lane without its own FAD
//! pair, weighing gauges shared by two lanes, a four-lane deck with two lanes each way.
//!
//! Each test plays the product's chain on REAL simulator output: `vbi::traffic::calibration_run`
//! → `vbi::sim::Simulator` → `harness::calibrate` (lines, FAD distances and, for shared gauges,
//! the transverse factors) → traffic → `harness::weigh` → `wim::evaluate::evaluate`. The
//! tolerances are the COST 323 classes measured on development seeds (stated at each assert);
//! the seeds the tests run are other ones. `cargo test -p bridgewatch-core --test site_layouts --
//! --nocapture` prints the reports quoted in docs/real-site.md.

use bridgewatch_core::config::{Config, FadSource};
use bridgewatch_core::harness::{self, Signals, match_truth};
use bridgewatch_core::model::{Block, NS_PER_S, VehicleTruth};
use bridgewatch_core::vbi::damage::DamageSchedule;
use bridgewatch_core::vbi::road::lane_profiles;
use bridgewatch_core::vbi::sensors::transverse_weight;
use bridgewatch_core::vbi::sim::Simulator;
use bridgewatch_core::vbi::traffic::{TrafficGenerator, calibration_run};
use bridgewatch_core::wim::Calibration;
use bridgewatch_core::wim::calibrate::CalibrationMethod;
use bridgewatch_core::wim::evaluate::{EvaluateOptions, EvaluationReport, evaluate};

const ROAD_SEED: u64 = 1;

fn site_file(name: &str) -> String {
    let path = format!("{}/../../config/{name}", env!("CARGO_MANIFEST_DIR"));
    std::fs::read_to_string(path).unwrap()
}

fn load(text: &str) -> Config {
    Config::from_toml(text, "test site").unwrap()
}

/// Blocks and truths of `traffic` on the site's fixed road for `duration_s`.
fn simulate(
    config: &Config,
    seed: u64,
    traffic: impl Iterator<Item = VehicleTruth>,
    duration_s: f64,
) -> (Vec<Block>, Vec<VehicleTruth>) {
    let start = config.simulator.environment.start_unix_s * NS_PER_S;
    let roads = lane_profiles(&config.site, &config.simulator, ROAD_SEED).unwrap();
    let sim = Simulator::with_roads(
        &config.site,
        &config.simulator,
        seed,
        traffic,
        DamageSchedule::new(&[]),
        roads,
    )
    .unwrap()
    .until_ns(start + (duration_s * NS_PER_S as f64) as i64);
    let rec = harness::record(sim);
    (rec.blocks, rec.truths)
}

/// The calibration from `n` simulated calibration trucks per lane (seed `seed`).
fn calibrated(config: &Config, n: usize, seed: u64) -> Calibration {
    let trucks = calibration_run(&config.site, &config.simulator, n, seed);
    let start = config.simulator.environment.start_unix_s * NS_PER_S;
    let dur = (trucks.last().unwrap().arrival_ns - start) as f64 / NS_PER_S as f64 + 6.0;
    let (blocks, truths) = simulate(config, seed, trucks.into_iter(), dur);
    harness::calibrate(
        &config.site,
        &blocks,
        &truths,
        CalibrationMethod::Matrix,
        "test",
    )
    .unwrap()
}

/// `blocks` weighed with `cal`, evaluated against `truths`.
fn evaluated(
    config: &Config,
    cal: &Calibration,
    blocks: &[Block],
    truths: &[VehicleTruth],
) -> EvaluationReport {
    let w = harness::weigh(&config.site, Some(cal.clone()), blocks, Signals::Drop).unwrap();
    let end = blocks.last().map_or(0, |b| b.start_ns + b.duration_ns()) - 2 * NS_PER_S;
    let opts = EvaluateOptions {
        truth_until_ns: Some(end),
        ..Default::default()
    };
    evaluate(&w.records, truths, &w.rejected, &opts)
}

/// `duration_s` of traffic at `vpd` vehicles a day (seed `seed`) weighed with `cal`.
fn traffic(config: &Config, cal: &Calibration, seed: u64, duration_s: f64) -> EvaluationReport {
    let generator = TrafficGenerator::new(&config.site, &config.simulator, seed).unwrap();
    let (blocks, truths) = simulate(config, seed, generator, duration_s);
    let r = evaluated(config, cal, &blocks, &truths);
    println!("{r}");
    r
}

/// The COST 323 class of the gross weight (empty when none).
fn gross_class(r: &EvaluationReport) -> String {
    r.strain
        .gross_weight
        .as_ref()
        .and_then(|c| c.class.clone())
        .unwrap_or_default()
}

/// `class` is `best` or better (COST 323's order A(5), B+(7), B(10), C(15), D+(20), D(25), E).
fn at_least(class: &str, best: &str) -> bool {
    const ORDER: [&str; 7] = ["A(5)", "B+(7)", "B(10)", "C(15)", "D+(20)", "D(25)", "E"];
    let rank = |c: &str| ORDER.iter().position(|o| c.starts_with(o)).unwrap_or(99);
    rank(class) <= rank(best)
}

/// The default site with lane 2's FAD channels made monitor channels and lane 2 given `fad`.
fn lane_2_without_fads(fad: &str) -> String {
    bridgewatch_core::config::DEFAULT_SITE_TOML
        .replacen("role = \"fad\"\nlane = 2", "role = \"monitor\"", 2)
        .replacen(
            "y = \"5.75 m\"\ndirection = \"increasing\"",
            &format!("y = \"5.75 m\"\ndirection = \"increasing\"\nfad = {fad}"),
            1,
        )
}

fn single_presence(mut c: Config, vpd: f64) -> Config {
    c.simulator.traffic.single_presence = true;
    c.simulator.traffic.vehicles_per_day = vpd;
    c
}

#[test]
fn a_one_lane_site_is_simulated_calibrated_and_weighed() {
    // config/one-lane.toml has no [simulator] or [wim] section. Developed on traffic seed 31:
    // 137 trucks, all detected, axle count 100 %, gross weight A(5) (δmin 3.5 %).
    let c = single_presence(load(&site_file("one-lane.toml")), 20_000.0);
    let cal = calibrated(&c, 8, 5);
    assert_eq!(cal.lanes.len(), 1);
    let r = traffic(&c, &cal, 32, 1800.0);
    let d = &r.detection;
    assert!(d.trucks_in_truth > 60, "{}", d.trucks_in_truth);
    assert_eq!(d.missed, 0);
    assert!(
        d.axle_count_correct_pct >= 99.0,
        "{}",
        d.axle_count_correct_pct
    );
    assert!(at_least(&gross_class(&r), "A(5)"), "{}", gross_class(&r));
}

#[test]
fn a_lane_weighed_with_its_neighbours_fad_pair() {
    // Lane 2 (y = 5.75 m) uses lane 1's FADs (y = 1.1 m): its wheels reach them through the
    // slab only faintly (vbi: exp(−d²/2b²) of the lanes' 3.75 m, b = 1.5 m: 4 % of a lane-1
    // wheel's local peak). Developed on seed 41: 128 trucks, 10 missed (no_axles, all lane 2's
    // — a fifth of the traffic), axle count 91.4 %, gross weight A(5) (δmin 3.6 %).
    let text = lane_2_without_fads("1");
    let c = single_presence(load(&text), 20_000.0);
    assert_eq!(c.site.lanes[1].fad_source, FadSource::Lane(1));
    let cal = calibrated(&c, 8, 5);
    let r = traffic(&c, &cal, 42, 1800.0);
    let d = &r.detection;
    assert!(d.trucks_in_truth > 60, "{}", d.trucks_in_truth);
    assert!(
        d.axle_count_correct_pct >= 85.0,
        "{}",
        d.axle_count_correct_pct
    );
    assert!(at_least(&gross_class(&r), "A(5)"), "{}", gross_class(&r));
}

#[test]
fn a_lane_without_fads_detects_axles_on_its_weighing_gauges() {
    // Lane 2 with no FAD: its gauges 9–11 at x = 2 m and 12–14 at x = 4 m, so two of them
    // (9 and 14) give the axles and the delay. The simulator's weighing gauges read the deck's
    // global bending only (no wheel-local strain), so an axle is a kink, not a peak: the
    // detector separates few tandems and tridems. Developed on seed 51: 133 trucks, axle count
    // 40.6 % (lane 1's, with its FADs, all right: lane 2 loses most multi-axle groups), 21
    // missed; the trucks counted right weigh A(5) (δmin 5.0 %). The figures of the worst case
    // (docs/site-file.md): a real slab's gauges under the wheel track also show local peaks.
    let text = lane_2_without_fads("\"none\"")
        .replace(
            "x = \"3.0 m\"\ny = \"4.25 m\"",
            "x = \"2.0 m\"\ny = \"4.25 m\"",
        )
        .replace(
            "x = \"3.0 m\"\ny = \"4.85 m\"",
            "x = \"2.0 m\"\ny = \"4.85 m\"",
        )
        .replace(
            "x = \"3.0 m\"\ny = \"5.45 m\"",
            "x = \"2.0 m\"\ny = \"5.45 m\"",
        )
        .replace(
            "x = \"3.0 m\"\ny = \"6.05 m\"",
            "x = \"4.0 m\"\ny = \"6.05 m\"",
        )
        .replace(
            "x = \"3.0 m\"\ny = \"6.65 m\"",
            "x = \"4.0 m\"\ny = \"6.65 m\"",
        )
        .replace(
            "x = \"3.0 m\"\ny = \"7.25 m\"",
            "x = \"4.0 m\"\ny = \"7.25 m\"",
        );
    let c = single_presence(load(&text), 20_000.0);
    assert_eq!(c.site.lanes[1].fad_source, FadSource::WeighingGauges);
    assert_eq!(c.site.lanes[1].fad_channels, [9, 14]);
    let cal = calibrated(&c, 8, 5);
    let r = traffic(&c, &cal, 52, 1800.0);
    let d = &r.detection;
    assert!(d.trucks_in_truth > 60, "{}", d.trucks_in_truth);
    assert!(
        d.axle_count_correct_pct >= 30.0,
        "{}",
        d.axle_count_correct_pct
    );
    assert!(at_least(&gross_class(&r), "B+(7)"), "{}", gross_class(&r));
}

/// The default site with all twelve mid-span gauges serving both lanes.
fn shared_gauges() -> Config {
    load(
        &bridgewatch_core::config::DEFAULT_SITE_TOML
            .replace(
                "role = \"weighing\"\nlane = 1",
                "role = \"weighing\"\nlanes = [1, 2]",
            )
            .replace(
                "role = \"weighing\"\nlane = 2",
                "role = \"weighing\"\nlanes = [1, 2]",
            ),
    )
}

#[test]
fn shared_gauges_get_the_simulators_transverse_factors_from_calibration() {
    // Every gauge is at mid-span, so in the simulator gauge c reads lane k's beam strain × the
    // transverse weight η(y_c − y_k) (vbi::sensors::transverse_weight): its share of the
    // group's sum is η_kc / Σ_c η_kc, a closed form the calibration never sees. Fitted from
    // the passes' raw samples (noise, drift, dynamics): within 0.005 of it.
    let c = shared_gauges();
    let cal = calibrated(&c, 6, 7);
    assert_closed_form_factors(&c, &cal);
}

/// The simulator's transverse weight η(y_c − y_lane) of channel `channel` for a lane at
/// `lane_y_m` (`vbi::sensors::transverse_weight`): the closed forms the calibration is checked
/// against.
fn eta(c: &Config, channel: u16, lane_y_m: f64) -> f64 {
    transverse_weight(
        c.site.channel(channel).unwrap().y_m,
        lane_y_m,
        c.site.bridge.width_m,
        c.simulator.sensors.transverse_spread_m,
    )
}

/// Each lane's fitted transverse factors within 0.005 of the simulator's η_kc / Σ_c η_kc.
fn assert_closed_form_factors(c: &Config, cal: &Calibration) {
    for lane in &c.site.lanes {
        let fitted = &cal.lane(lane.id).unwrap().transverse;
        assert_eq!(fitted.len(), 12);
        let eta: Vec<f64> = fitted.iter().map(|g| eta(c, g.channel, lane.y_m)).collect();
        let total: f64 = eta.iter().sum();
        for (g, e) in fitted.iter().zip(&eta) {
            assert!(
                (g.share - e / total).abs() < 0.005,
                "lane {} channel {}: {} vs {}",
                lane.id,
                g.channel,
                g.share,
                e / total
            );
        }
    }
}

#[test]
fn a_campaign_without_ground_truth_fits_the_same_transverse_factors() {
    // The simulated campaign (one known 5-axle truck, six passes per lane, 20 s apart; the
    // campaign file knows its static loads, spacings and 10 s windows only): the factors come
    // from the passes' records, with the same closed-form tolerance as from simulator truth.
    use bridgewatch_core::vbi::campaign::{CampaignOptions, campaign_run, campaign_toml};
    use bridgewatch_core::wim::campaign::Campaign;
    let c = shared_gauges();
    let opts = CampaignOptions {
        passes_per_lane: 6,
        gap_s: 20.0,
        window_s: 10.0,
        ..CampaignOptions::default()
    };
    let passes = campaign_run(&c.site, &c.simulator, &opts, 13);
    let start = c.simulator.environment.start_unix_s * NS_PER_S;
    let dur = (passes.last().unwrap().arrival_ns - start) as f64 / NS_PER_S as f64 + 8.0;
    let text = campaign_toml("shared gauges", &passes, opts.window_s, 13);
    let (blocks, _) = simulate(&c, 13, passes.into_iter(), dur);
    let campaign = Campaign::parse(&text, &c.site).unwrap();
    let got = harness::calibrate_campaign(
        &c.site,
        &blocks,
        &campaign,
        CalibrationMethod::Matrix,
        "test",
    )
    .unwrap();
    assert_eq!(got.report.used, 12, "{:#?}", got.report);
    assert_closed_form_factors(&c, &got.calibration);
}

/// Side-by-side pairs of calibration-run trucks (seed `seed`): lane 2's truck arrives 0.15 s
/// after lane 1's, so both are on the 6 m deck together; pairs 8 s apart.
fn side_by_side(c: &Config, n_per_lane: usize, seed: u64) -> (Vec<Block>, Vec<VehicleTruth>) {
    let trucks = calibration_run(&c.site, &c.simulator, n_per_lane, seed);
    let (l1, l2): (Vec<VehicleTruth>, Vec<VehicleTruth>) =
        trucks.into_iter().partition(|t| t.lane == 1);
    let mut paired = Vec::new();
    let start = c.simulator.environment.start_unix_s * NS_PER_S + 10 * NS_PER_S;
    for (k, (mut a, mut b)) in l1.into_iter().zip(l2).enumerate() {
        a.arrival_ns = start + k as i64 * 8 * NS_PER_S;
        b.arrival_ns = a.arrival_ns + NS_PER_S * 15 / 100;
        paired.push(a);
        paired.push(b);
    }
    let n = paired.len();
    let dur = (paired[n - 1].arrival_ns - start) as f64 / NS_PER_S as f64 + 20.0;
    simulate(c, seed, paired.into_iter(), dur)
}

/// `blocks` weighed with `cal`: each truth's record and its relative GVW error, printed with
/// `label`; the records must match every truth.
fn side_by_side_errors<'a>(
    c: &Config,
    cal: Calibration,
    blocks: &[Block],
    truths: &'a [VehicleTruth],
    label: &str,
) -> Vec<(&'a VehicleTruth, usize, f64)> {
    let w = harness::weigh(&c.site, Some(cal), blocks, Signals::Drop).unwrap();
    let pairs = match_truth(&w.records, truths);
    assert_eq!(pairs.len(), truths.len(), "{label}: {:?}", w.rejected);
    pairs
        .into_iter()
        .map(|(r, t)| {
            let (r, t) = (&w.records[r], &truths[t]);
            let e = (r.strain.gvw_n - t.gvw_n) / t.gvw_n;
            println!(
                "{label}, lane {} class {}: GVW error {:+.2} %",
                t.lane,
                t.class,
                100.0 * e
            );
            (t, r.axle_count(), e)
        })
        .collect()
}

/// Each side-by-side truck with its right axle count and within 5 % (the COST 323 A(5)
/// tolerance for gross weight).
fn assert_each_weighed(errors: &[(&VehicleTruth, usize, f64)]) {
    for (t, axles, e) in errors {
        assert_eq!(*axles, t.axle_loads_n.len());
        assert!(e.abs() < 0.05, "lane {}: {:+.2} %", t.lane, 100.0 * e);
    }
}

#[test]
fn the_default_sites_cross_talk_is_calibrated_and_taken_out_of_side_by_side_trucks() {
    // The default site: each lane weighs with its own six mid-span gauges, but on a slab each
    // gauge also reads the other lane's truck. In the simulator gauge c reads a truck in lane j
    // as lane j's beam strain × η(y_c − y_j) (vbi::sensors::transverse_weight), so the ratio of
    // lane k's sum to lane j's for a lane-j truck alone is Σ_{c∈k} η(y_c − y_j) / Σ_{c∈j}
    // η(y_c − y_j), a closed form the calibration never sees: fitted from the passes' raw
    // samples (noise, drift, dynamics), within 0.005 of it.
    let c = load(bridgewatch_core::config::DEFAULT_SITE_TOML);
    let cal = calibrated(&c, 6, 7);
    let eta_sum = |lane: u8, truck_lane_y: f64| -> f64 {
        let gauges = &c.site.lane(lane).unwrap().weighing_channels;
        gauges.iter().map(|id| eta(&c, *id, truck_lane_y)).sum()
    };
    for lane in &c.site.lanes {
        let fitted = &cal.lane(lane.id).unwrap().cross_talk;
        assert_eq!(fitted.len(), 1, "lane {}: {fitted:?}", lane.id);
        let other = c.site.lane(fitted[0].lane).unwrap();
        let expected = eta_sum(lane.id, other.y_m) / eta_sum(other.id, other.y_m);
        println!(
            "lane {} from lane {}: cross-talk {:.4} (closed form {expected:.4})",
            lane.id, other.id, fitted[0].ratio
        );
        assert!(
            (fitted[0].ratio - expected).abs() < 0.005,
            "lane {}: {} vs {expected}",
            lane.id,
            fitted[0].ratio
        );
    }
    // Side-by-side pairs (another seed): each truck weighed within 5 % (the COST 323 A(5)
    // tolerance for gross weight). Measured on seed 12 before the correction: +5.1 … +10.2 %
    // (each lane's sum held the other truck's cross-talk); with it, on seed 12: see the print.
    let (blocks, truths) = side_by_side(&c, 4, 12);
    let mut plain = cal.clone();
    plain.lanes.iter_mut().for_each(|l| l.cross_talk.clear());
    side_by_side_errors(
        &c,
        plain,
        &blocks,
        &truths,
        "default site without the correction",
    );
    assert_each_weighed(&side_by_side_errors(
        &c,
        cal,
        &blocks,
        &truths,
        "default site",
    ));
}

#[test]
fn trucks_side_by_side_on_lanes_sharing_every_gauge_are_each_weighed() {
    // Pairs of calibration-run trucks (another seed) put side by side: lane 2's truck arrives
    // 0.15 s after lane 1's, so both are on the 6 m deck together and every gauge reads both.
    // The transverse separation gives each lane its own response. Measured on seed 11: every
    // truck's axle count right, GVW errors −1.3 … +2.7 % (the largest a 2-axle); asserted
    // within 5 % (the COST 323 A(5) tolerance for gross weight). The same pairs on the default
    // site, whose gauges are each declared for one lane, weigh +5.1 … +10.2 % without the
    // cross-talk correction (each lane's sum holds the other truck's; the test above).
    let c = shared_gauges();
    let cal = calibrated(&c, 6, 7);
    let (blocks, truths) = side_by_side(&c, 4, 12);
    let n = truths.len();
    assert_each_weighed(&side_by_side_errors(
        &c,
        cal,
        &blocks,
        &truths,
        "shared gauges",
    ));
    // Gauges that cannot tell the lanes apart (a prior spread far wider than the deck, no
    // calibration): the side-by-side events are refused, saying why.
    let mut blind = c.site.clone();
    blind.wim.transverse_spread_m = 1e3;
    let w = harness::weigh(&blind, None, &blocks, Signals::Drop).unwrap();
    let refused = w
        .rejected
        .iter()
        .filter(|r| r.detail.contains("cannot separate them"))
        .count();
    assert!(refused >= n / 2, "{refused} of {n}: {:?}", w.rejected);
}

#[test]
fn a_four_lane_deck_two_lanes_each_way_is_weighed() {
    // config/four-lane.toml: lanes 1–2 increasing, 3–4 decreasing, traffic in all four with
    // multiple presence (10,000 vehicles a day for one hour of the night profile). Developed on
    // traffic seed 61: 127 trucks, all detected, axle count 100 %, speed within 1 % 99.2 %,
    // gross weight A(5) (δmin 4.3 %); the test runs seed 62.
    let mut c = load(&site_file("four-lane.toml"));
    c.simulator.traffic.vehicles_per_day = 10_000.0;
    let cal = calibrated(&c, 6, 5);
    assert_eq!(cal.lanes.len(), 4);
    let r = traffic(&c, &cal, 62, 3600.0);
    let d = &r.detection;
    assert!(d.trucks_in_truth > 100, "{}", d.trucks_in_truth);
    assert!(
        d.axle_count_correct_pct >= 99.0,
        "{}",
        d.axle_count_correct_pct
    );
    assert!(d.speed_within_pct >= 95.0, "{}", d.speed_within_pct);
    assert!(at_least(&gross_class(&r), "A(5)"), "{}", gross_class(&r));
}
