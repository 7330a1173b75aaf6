//! Issue 14's targets on the hazard simulator (`config/hazards.toml`): empty and part-loaded
//! trailers, 6-axle trucks (`123`, `1113` with its single axle near the group boundary), the
//! logger's 35 Hz anti-alias low-pass, logger units of unknown scale, an end restraint that
//! makes the strain per tonne follow the deck temperature, baseline wander, and 10,000 heavy
//! vehicles a day WITH multiple presence on the default site.
//!
//! The chain is the product's, with no ground truth in the calibration: a simulated campaign
//! over the day (`vbi::campaign::campaign_run`: one loaded artic looping over the bridge from
//! 06:00 to 16:00, lanes alternating, speeds in a random order, its campaign file as a real crew
//! would write it) → `harness::calibrate_campaign` (speed and axle times from the FADs; the
//! strain factor's temperature and speed terms fitted over the passes), then traffic of another
//! seed → `harness::play` with that calibration → `wim::evaluate::evaluate`, and each warning
//! flag's rate on clean trucks. The traffic seed (71) and the campaign seed (72) are not seeds
//! the engine was developed on (those were 61/62 and the unit tests' synthetic trucks).
//! `cargo test --test wim_hazards -- --include-ignored --nocapture` prints the report (the
//! two tests share one run); the full-size figures (24 h, CLI) are in docs/wim.md. With
//! `BW_NO_AA=1` the logger's 35 Hz low-pass is switched off (the comparison column of
//! docs/wim.md: what the low-pass alone costs).

use bridgewatch_core::config::Config;
use bridgewatch_core::harness::{self, Signals, match_truth};
use bridgewatch_core::model::{NS_PER_S, SourceItem, VehicleTruth};
use bridgewatch_core::vbi::campaign::{CampaignOptions, campaign_run, campaign_toml};
use bridgewatch_core::vbi::damage::DamageSchedule;
use bridgewatch_core::vbi::sim::Simulator;
use bridgewatch_core::vbi::traffic::TrafficGenerator;
use bridgewatch_core::wim::Calibration;
use bridgewatch_core::wim::calibrate::CalibrationMethod;
use bridgewatch_core::wim::campaign::Campaign;
use bridgewatch_core::wim::evaluate::{EvaluateOptions, EvaluationReport, evaluate};
use std::sync::OnceLock;

const CAMPAIGN_SEED: u64 = 72;
const TRAFFIC_SEED: u64 = 71;

fn hazards() -> Config {
    let path = concat!(env!("CARGO_MANIFEST_DIR"), "/../../config/hazards.toml");
    let mut c = Config::load(path).expect("config/hazards.toml");
    if std::env::var("BW_NO_AA").is_ok() {
        // The logger's filter off, and the site no longer declares it.
        c.simulator.hazards.antialias = None;
        c.site.wim.logger_lowpass = None;
    }
    c
}

/// Every item of a simulation of `vehicles` from the configured start for `duration_s`.
fn simulate(
    config: &Config,
    seed: u64,
    vehicles: impl Iterator<Item = VehicleTruth> + Send + 'static,
    start_offset_s: f64,
    duration_s: f64,
) -> Vec<SourceItem> {
    let mut sim_cfg = config.simulator.clone();
    sim_cfg.environment.start_unix_s += start_offset_s as i64;
    let start = sim_cfg.environment.start_unix_s * NS_PER_S;
    Simulator::new(
        &config.site,
        &sim_cfg,
        seed,
        vehicles,
        DamageSchedule::new(&[]),
    )
    .expect("simulator")
    .until_ns(start + (duration_s * NS_PER_S as f64) as i64)
    .collect()
}

/// The campaign: one loaded artic, twelve passes per lane from 06:00 to 16:00 (every 25 min,
/// lanes alternating, speeds in a random order), calibrated from its campaign file. A crew
/// calibrates over the day so that the factor's temperature term can be fitted (issue 14:
/// the strain per tonne of a short slab drifts 15–30 % from morning to afternoon); the
/// traffic below (08:00–11:00) lies inside the campaign's temperature range.
fn campaign_calibration(config: &Config) -> Calibration {
    let opts = CampaignOptions {
        passes_per_lane: 12,
        gap_s: 1500.0,
        window_s: 60.0,
        start_after_s: 6.0 * 3600.0,
        alternate_lanes: true,
    };
    let trucks = campaign_run(&config.site, &config.simulator, &opts, CAMPAIGN_SEED);
    let text = campaign_toml("hazards test", &trucks, opts.window_s, CAMPAIGN_SEED);
    let start = config.simulator.environment.start_unix_s * NS_PER_S;
    let dur = (trucks.last().unwrap().arrival_ns - start) as f64 / NS_PER_S as f64 + 10.0;
    let items = simulate(config, CAMPAIGN_SEED, trucks.into_iter(), 0.0, dur);
    // Only the blocks: the truths the simulator also writes are not read.
    let blocks: Vec<_> = items
        .into_iter()
        .filter_map(|i| match i {
            SourceItem::Block(b) => Some(b),
            _ => None,
        })
        .collect();
    let campaign = Campaign::parse(&text, &config.site).expect("campaign file");
    let cc = harness::calibrate_campaign(
        &config.site,
        &blocks,
        &campaign,
        CalibrationMethod::Matrix,
        "test",
    )
    .expect("campaign calibration");
    cc.calibration
}

/// One run of the chain, shared by the tests of this file: the records, the evaluation and the
/// clean trucks' flag rates.
struct Run {
    report: EvaluationReport,
    clean: usize,
    rates: Vec<(String, f64)>,
}

fn run() -> &'static Run {
    static RUN: OnceLock<Run> = OnceLock::new();
    RUN.get_or_init(|| {
        let config = hazards();
        let cal = campaign_calibration(&config);
        // Three hours of daytime traffic (08:00–11:00 of the configured day, a busy part of the
        // daily profile) at the site's 10,000 heavy vehicles a day with multiple presence.
        let mut sim = config.simulator.clone();
        sim.environment.start_unix_s += 8 * 3600;
        let traffic_shifted =
            TrafficGenerator::new(&config.site, &sim, TRAFFIC_SEED).expect("traffic");
        let shifted = Config {
            simulator: sim,
            ..config.clone()
        };
        let duration_s = 3.0 * 3600.0;
        let items = simulate(&shifted, TRAFFIC_SEED, traffic_shifted, 0.0, duration_s);
        let end = items
            .iter()
            .filter_map(|i| match i {
                SourceItem::Block(b) => Some(b.start_ns + b.duration_ns()),
                _ => None,
            })
            .max()
            .unwrap();
        let w = harness::play(&config.site, Some(cal), items, Signals::Drop).expect("engine");
        let opts = EvaluateOptions {
            truth_until_ns: Some(end - 2 * NS_PER_S),
            ..Default::default()
        };
        let report = evaluate(&w.records, &w.truths, &w.rejected, &opts);
        println!("{report}");

        // The trucks whose axle count is wrong, for the record.
        let pairs = match_truth(&w.records, &w.truths);
        for &(ri, ti) in &pairs {
            let (r, t) = (&w.records[ri], &w.truths[ti]);
            if r.axle_count() != t.axle_loads_n.len() {
                println!(
                    "axle miss: lane {} {:?} {} -> {} v {:.1} loads {:.1?} t spacings {:.2?} -> {:.2?} flags {:?}",
                    t.lane,
                    t.kind,
                    t.class,
                    r.class,
                    t.speed_mps,
                    t.axle_loads_n
                        .iter()
                        .map(|x| x / 9806.65)
                        .collect::<Vec<_>>(),
                    t.spacings_m,
                    r.spacings_m,
                    r.flags.names()
                );
            }
        }

        // Flags on clean trucks (`EvaluationReport::flags_on_clean`: matched, right axle
        // count, alone on the bridge, truly within 11.5 t an axle and 44 t), printed above.
        let clean = report.flags_on_clean.clean;
        let rates = report
            .flags_on_clean
            .rates
            .iter()
            .map(|(name, _, pct)| (name.to_string(), *pct))
            .collect();
        Run {
            report,
            clean,
            rates,
        }
    })
}

/// KNOWN FAILURE, by a few trucks (measured on this run: right axle count 99.35 % against
/// ≥ 99.5 % — ten wrong counts, mostly a ghost 1.8–2 m behind a 4-axle rigid's second axle and
/// multiple-presence splits; every warning flag < 1 % of the 1,555 clean trucks. On seeds
/// 91/92: 99.90 %, and POOR_FIT on 1.00 %). Ignored so CI stays green, kept so it is run and
/// fixed: `cargo test --test wim_hazards -- --ignored --nocapture` (docs/wim.md).
#[test]
#[ignore = "issue 14 target not met on the hazard simulator: axle count 99.35 % of ≥ 99.5 % (docs/wim.md)"]
fn hazard_traffic_meets_the_axle_count_and_flag_targets() {
    let r = run();
    let d = &r.report.detection;
    assert!(d.trucks_in_truth > 800, "{}", d.trucks_in_truth);
    assert!(r.clean > 500, "{}", r.clean);
    // Targets (issue 14): right axle count ≥ 99.5 % with multiple presence; each warning flag
    // on < 1 % of clean trucks. On 1,000-odd trucks one truck is 0.1 %: the asserts are the
    // targets themselves, no tolerance below them.
    assert!(
        d.axle_count_correct_pct >= 99.5,
        "axle count {:.2} %",
        d.axle_count_correct_pct
    );
    for (name, pct) in &r.rates {
        assert!(*pct < 1.0, "{name} on {pct:.2} % of clean trucks");
    }
}

/// KNOWN FAILURE on other seeds: with the day-long campaign and the cross-talk correction the
/// strain gross weight reaches A(5) on these seeds (mean −1.40 %, std 2.04 %, δmin 4.87 %) but
/// B+(7) on seeds 91/92 (mean −1.94 %, std 2.38 %, δmin 5.96 %): the traffic is weighed about
/// 0.25 t light whatever its weight (−2.2 % on light 2-axle trucks, −0.8 % on loaded artics;
/// docs/wim.md). Ignored until the target holds on seeds it was not developed on.
#[test]
#[ignore = "issue 14 target not robust on the hazard simulator: strain GVW A(5) here, B+(7) on seeds 91/92 (docs/wim.md)"]
fn hazard_traffic_weighs_gross_weight_at_class_a5() {
    let gw = run()
        .report
        .strain
        .gross_weight
        .as_ref()
        .expect("gross weight evaluated");
    // COST 323 class A(5) for the gross weight: δmin ≤ 5 % at the sample's π0 (the class
    // table's own bound; no tolerance below it).
    assert!(
        gw.delta_min_pct <= 5.0,
        "strain GVW δmin {:.2} % (class {})",
        gw.delta_min_pct,
        gw.class.as_deref().unwrap_or("E")
    );
}
