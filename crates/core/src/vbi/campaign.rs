//! A simulated calibration campaign, and the description a real campaign would have.
//!
//! A real campaign knows one thing about each pass of its calibration truck: roughly when it
//! passed and in which lane. It knows the truck's static axle loads (from a static scale, to
//! 0.1 kN) and spacings, nothing else: no exact arrival time, no speed, no vehicle model. So that
//! `calibrate --campaign FILE` (docs/calibration.md, the format is defined there) can be tested
//! without ground truth, [`campaign_run`] plays one known truck `n` times per lane, a few
//! minutes apart as a truck turning round between passes is, and [`campaign_toml`] writes the
//! campaign file for it: the truck's rounded static loads and spacings and, per pass, a window
//! of `window_s` seconds that holds the arrival at a random, unrecorded position (whole seconds).

use rand::rngs::Xoshiro256PlusPlus;
use rand::{RngExt, SeedableRng};

use crate::config::{SimulatorConfig, Site};
use crate::model::{NS_PER_S, VehicleKind, VehicleTruth, time::rfc3339};
use crate::vbi::road::mix_seed;
use crate::vbi::traffic::ClassModel;

/// How a simulated campaign is played and described.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CampaignOptions {
    /// Passes of the truck in each lane.
    pub passes_per_lane: usize,
    /// Time between two passes' arrivals, s.
    pub gap_s: f64,
    /// Width of each pass's window in the description, s (less than `gap_s`, so windows of one
    /// lane do not overlap).
    pub window_s: f64,
    /// Time from the simulation start to the first pass, s (besides the approach lead time): a
    /// crew that starts at 06:00 of a simulation that starts at midnight has 21,600.
    pub start_after_s: f64,
    /// Passes alternate between the lanes (lane 1, lane 2, lane 1, …, as a truck looping over
    /// the bridge does) and the speeds are played in a seeded random order, so that over a
    /// campaign spread across the day neither the lane nor the speed follows the time of day
    /// (and with it the deck temperature): the speed and temperature terms of the strain
    /// factor can be told apart. `false`: every lane's passes in turn, speeds increasing.
    pub alternate_lanes: bool,
}

impl Default for CampaignOptions {
    fn default() -> Self {
        Self {
            passes_per_lane: 6,
            gap_s: 180.0,
            window_s: 60.0,
            start_after_s: 0.0,
            alternate_lanes: false,
        }
    }
}

/// One loaded 5-axle `113` truck (drawn once from the class model's loaded component), played
/// `passes_per_lane` times in every lane, speeds spread evenly over the traffic's mean ± 2σ
/// (within its range) in each lane, arrivals `gap_s` apart from the simulation start plus
/// `start_after_s` plus the approach lead time. By default every lane's passes come in turn
/// (first lane first) at increasing speeds; with `alternate_lanes` the lanes alternate and each
/// lane's speeds come in a random order drawn from `seed`.
pub fn campaign_run(
    site: &Site,
    sim: &SimulatorConfig,
    opts: &CampaignOptions,
    seed: u64,
) -> Vec<VehicleTruth> {
    let t = &sim.traffic;
    let mut rng = Xoshiro256PlusPlus::seed_from_u64(mix_seed(seed, 0xCA3F));
    let (loads, spacings) =
        ClassModel::default_for(VehicleKind::Artic5).sample(&mut rng, Some(true));
    let lanes: Vec<u8> = site.lanes.iter().map(|l| l.id).collect();
    let lo = (t.speed_mean_mps - 2.0 * t.speed_std_mps).max(t.speed_range_mps[0]);
    let hi = (t.speed_mean_mps + 2.0 * t.speed_std_mps).min(t.speed_range_mps[1]);
    let lead_s = sim.road.approach_m / t.speed_range_mps[0].max(0.1);
    let start_s = sim.environment.start_unix_s as f64 + opts.start_after_s + lead_s + 1.0;
    let n = opts.passes_per_lane;
    let nl = lanes.len().max(1);
    // Each lane's speed order: increasing, or a Fisher–Yates shuffle of it per lane.
    let orders: Vec<Vec<usize>> = (0..nl)
        .map(|_| {
            let mut o: Vec<usize> = (0..n).collect();
            if opts.alternate_lanes {
                for j in (1..o.len()).rev() {
                    o.swap(j, rng.random_range(0..=j));
                }
            }
            o
        })
        .collect();
    let mut out = Vec::with_capacity(n * lanes.len());
    for i in 0..n * lanes.len() {
        let (li, k) = if opts.alternate_lanes {
            (i % nl, orders[i % nl][i / nl])
        } else {
            (i / n.max(1), i % n.max(1))
        };
        let lane = lanes[li];
        let speed = if n > 1 {
            lo + (hi - lo) * k as f64 / (n - 1) as f64
        } else {
            0.5 * (lo + hi)
        };
        let arrival_s = start_s + i as f64 * opts.gap_s;
        let whole = arrival_s.floor();
        out.push(VehicleTruth {
            id: i as u64,
            arrival_ns: whole as i64 * NS_PER_S + ((arrival_s - whole) * 1e9).round() as i64,
            lane,
            speed_mps: speed,
            kind: VehicleKind::Artic5,
            class: VehicleKind::Artic5.class_code().to_string(),
            gvw_n: loads.iter().sum(),
            axle_loads_n: loads.clone(),
            spacings_m: spacings.clone(),
            temperature_c: 0.0,
            stiffness_factor: 1.0,
        });
    }
    out
}

/// The campaign file (docs/calibration.md) for `passes`: one `[[truck]]` per distinct truck
/// (static loads rounded to 0.1 kN, spacings to 1 cm, as a static scale and a tape give them),
/// one `[[pass]]` per vehicle with its lane and a `window_s` window around its arrival whose
/// offset is drawn from `seed` (the arrival lies 10–90 % into the window) and rounded to whole
/// seconds. Nothing else of the truth is written: no arrival time, no speed, no model.
pub fn campaign_toml(name: &str, passes: &[VehicleTruth], window_s: f64, seed: u64) -> String {
    let mut rng = Xoshiro256PlusPlus::seed_from_u64(mix_seed(seed, 0x3A1D));
    let mut out = String::new();
    out.push_str(
        "# A simulated calibration campaign (bridgewatch simulate --campaign): what a real \
         campaign knows.\n# Static axle loads and spacings of the truck; per pass, its lane and a \
         time window (no exact\n# arrival time, no speed). Format: docs/calibration.md.\n\n",
    );
    out.push_str(&format!("[campaign]\nname = {}\n", toml_string(name)));
    let mut trucks: Vec<(Vec<i64>, Vec<i64>)> = Vec::new();
    let mut pass_truck = Vec::with_capacity(passes.len());
    for v in passes {
        let key = (
            v.axle_loads_n
                .iter()
                .map(|w| (w / 100.0).round() as i64)
                .collect::<Vec<_>>(),
            v.spacings_m
                .iter()
                .map(|s| (s * 100.0).round() as i64)
                .collect::<Vec<_>>(),
        );
        let idx = match trucks.iter().position(|t| *t == key) {
            Some(i) => i,
            None => {
                trucks.push(key);
                trucks.len() - 1
            }
        };
        pass_truck.push(idx);
    }
    for (i, (loads, spacings)) in trucks.iter().enumerate() {
        let class = passes[pass_truck.iter().position(|p| *p == i).unwrap_or(0)]
            .class
            .clone();
        out.push_str(&format!(
            "\n[[truck]]\nname = \"T{}\"\naxle_loads_kn = [{}]\naxle_spacings_m = [{}]\nclass = {}\n",
            i + 1,
            loads
                .iter()
                .map(|d| format!("{:.1}", *d as f64 / 10.0))
                .collect::<Vec<_>>()
                .join(", "),
            spacings
                .iter()
                .map(|c| format!("{:.2}", *c as f64 / 100.0))
                .collect::<Vec<_>>()
                .join(", "),
            toml_string(&class)
        ));
    }
    for (v, t) in passes.iter().zip(&pass_truck) {
        let u: f64 = rng.random();
        let lead = window_s * (0.1 + 0.8 * u);
        let from_s = (v.arrival_ns as f64 / NS_PER_S as f64 - lead).floor() as i64;
        let to_s = from_s + window_s.ceil() as i64;
        out.push_str(&format!(
            "\n[[pass]]\ntruck = \"T{}\"\nlane = {}\nfrom = \"{}\"\nto = \"{}\"\n",
            t + 1,
            v.lane,
            rfc3339(from_s * NS_PER_S),
            rfc3339(to_s * NS_PER_S)
        ));
    }
    out
}

/// A TOML basic string.
fn toml_string(s: &str) -> String {
    let mut o = String::from("\"");
    for c in s.chars() {
        match c {
            '"' => o.push_str("\\\""),
            '\\' => o.push_str("\\\\"),
            c if c.is_control() => o.push_str(&format!("\\u{:04X}", c as u32)),
            c => o.push(c),
        }
    }
    o.push('"');
    o
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::G;
    use crate::model::time::parse_rfc3339;

    /// The campaign: one truck, n passes per lane, lanes in turn, `gap_s` apart; the file is
    /// valid TOML with one truck whose loads are the truth's to 0.05 kN and spacings to 5 mm,
    /// and one pass per crossing whose window holds the arrival (10–90 % in), is `window_s`
    /// long, does not overlap the lane's next window, and whose bounds are whole seconds; the
    /// text holds no speed and no arrival time.
    #[test]
    fn campaign_file_describes_the_passes_without_truth() {
        let site = Site::default_site();
        let opts = CampaignOptions::default();
        for seed in [1u64, 2, 3] {
            let run = campaign_run(
                &site,
                &crate::config::Config::default_config().simulator,
                &opts,
                seed,
            );
            assert_eq!(run.len(), 12);
            assert!(run[..6].iter().all(|v| v.lane == 1) && run[6..].iter().all(|v| v.lane == 2));
            assert!(run.windows(2).all(|w| {
                let d = (w[1].arrival_ns - w[0].arrival_ns) as f64 / 1e9;
                (d - opts.gap_s).abs() < 1e-6 && w[1].axle_loads_n == w[0].axle_loads_n
            }));
            assert!(run[0].gvw_n / (1000.0 * G) > 30.0, "a loaded truck");
            let text = campaign_toml("sim", &run, opts.window_s, seed);
            let doc: toml::Table = toml::from_str(&text).unwrap();
            let trucks = doc["truck"].as_array().unwrap();
            assert_eq!(trucks.len(), 1);
            let loads: Vec<f64> = trucks[0]["axle_loads_kn"]
                .as_array()
                .unwrap()
                .iter()
                .map(|v| v.as_float().unwrap())
                .collect();
            for (a, b) in loads.iter().zip(&run[0].axle_loads_n) {
                assert!((a * 1e3 - b).abs() <= 50.0 + 1e-6, "{a} kN vs {b} N");
            }
            let sp: Vec<f64> = trucks[0]["axle_spacings_m"]
                .as_array()
                .unwrap()
                .iter()
                .map(|v| v.as_float().unwrap())
                .collect();
            for (a, b) in sp.iter().zip(&run[0].spacings_m) {
                assert!((a - b).abs() <= 0.005 + 1e-9);
            }
            assert_eq!(trucks[0]["class"].as_str(), Some("113"));
            let passes = doc["pass"].as_array().unwrap();
            assert_eq!(passes.len(), run.len());
            let mut windows = Vec::new();
            for (p, v) in passes.iter().zip(&run) {
                assert_eq!(p["truck"].as_str(), Some("T1"));
                assert_eq!(p["lane"].as_integer(), Some(i64::from(v.lane)));
                let from = parse_rfc3339(p["from"].as_str().unwrap()).unwrap();
                let to = parse_rfc3339(p["to"].as_str().unwrap()).unwrap();
                assert_eq!(from % NS_PER_S, 0);
                assert_eq!(to - from, 60 * NS_PER_S);
                let into = (v.arrival_ns - from) as f64 / (to - from) as f64;
                assert!((0.05..=0.95).contains(&into), "{into}");
                windows.push((v.lane, from, to));
            }
            for w in windows.windows(2) {
                assert!(w[0].0 != w[1].0 || w[1].1 > w[0].2, "windows overlap");
            }
            // Only what a real campaign knows: these keys and no others.
            let keys = |t: &toml::Value| {
                let mut k: Vec<String> = t.as_table().unwrap().keys().cloned().collect();
                k.sort();
                k
            };
            assert_eq!(
                keys(&trucks[0]),
                ["axle_loads_kn", "axle_spacings_m", "class", "name"]
            );
            assert!(
                passes
                    .iter()
                    .all(|p| keys(p) == ["from", "lane", "to", "truck"])
            );
            assert_eq!(keys(&doc["campaign"]), ["name"]);
        }
    }

    /// A campaign over the day: the first pass `start_after_s` after the configured start plus
    /// the approach lead (the slowest speed over the approach, + 1 s, as above), passes
    /// `gap_s` apart with the lanes alternating, and each lane's speeds the same evenly spread
    /// set as in order (a permutation of it), not in increasing order for every seed; the
    /// truck and its loads are the ones the default order draws (the shuffle draws after them).
    #[test]
    fn a_day_long_campaign_alternates_lanes_and_shuffles_speeds() {
        let site = Site::default_site();
        let sim = crate::config::Config::default_config().simulator;
        let t = &sim.traffic;
        let lead_s = sim.road.approach_m / t.speed_range_mps[0];
        let day = CampaignOptions {
            passes_per_lane: 12,
            gap_s: 1500.0,
            window_s: 60.0,
            start_after_s: 6.0 * 3600.0,
            alternate_lanes: true,
        };
        let mut shuffled = 0;
        for seed in [1u64, 2, 3, 4] {
            let run = campaign_run(&site, &sim, &day, seed);
            let plain = campaign_run(&site, &sim, &CampaignOptions::default(), seed);
            assert_eq!(run.len(), 24);
            let first_s = (run[0].arrival_ns as f64) / 1e9 - sim.environment.start_unix_s as f64;
            assert!(
                (first_s - (21_600.0 + lead_s + 1.0)).abs() < 1e-6,
                "{first_s}"
            );
            for (i, v) in run.iter().enumerate() {
                assert_eq!(v.lane, [1, 2][i % 2]);
                assert_eq!(v.axle_loads_n, plain[0].axle_loads_n);
                let d = (v.arrival_ns - run[0].arrival_ns) as f64 / 1e9;
                assert!((d - 1500.0 * i as f64).abs() < 1e-6);
            }
            for lane in [1u8, 2] {
                let got: Vec<f64> = run
                    .iter()
                    .filter(|v| v.lane == lane)
                    .map(|v| v.speed_mps)
                    .collect();
                let mut sorted = got.clone();
                sorted.sort_by(f64::total_cmp);
                // The default campaign's speeds for this lane (six passes) are every other one of
                // twelve evenly spread: compare with the evenly spread set directly.
                let (lo, hi) = (sorted[0], sorted[11]);
                for (k, s) in sorted.iter().enumerate() {
                    assert!((s - (lo + (hi - lo) * k as f64 / 11.0)).abs() < 1e-9);
                }
                let lo_expected =
                    (t.speed_mean_mps - 2.0 * t.speed_std_mps).max(t.speed_range_mps[0]);
                assert!((lo - lo_expected).abs() < 1e-9);
                if got != sorted {
                    shuffled += 1;
                }
            }
        }
        // 8 lane orders of 12 speeds: the chance that one shuffle comes out sorted is 1/12!.
        assert_eq!(shuffled, 8);
    }
}
