//! The steer-axle self-calibration in the real daemon (`bridgewatch run` as a child process on
//! the simulator at full speed, a real SQLite file, real signals), issue 14 item 4:
//! - `a_slow_drift_of_the_strain_per_tonne_is_followed_by_the_reported_weights`: a uniform 10 %
//!   loss of EI, ramped in over 300 s, raises the strain per tonne of the simply supported deck
//!   by 1/0.9 − 1 = 11.1 % (static closed form: strain = M·c/(EI), M fixed by statics). With a
//!   20 % bound the tracker follows: its drift is 11.1 % within 3 standard errors of the median
//!   of its window, and the *reported* steer loads (strain ÷ factor) against the simulator's
//!   static truth stay where they were before the drift, while the stored strain ones rise by
//!   11.1 %.
//! - `a_stiffness_loss_is_reported_and_the_damage_alarm_fires_as_without_self_calibration`: a
//!   30 % loss (+42.9 % strain) with self-calibration on and off, same seed: on, the correction
//!   stops at its 5 % bound, `drift_exceeded` is raised (API, metrics, a warning alarm); the
//!   stored strain weights are bit-identical in the two runs, and the monitor's mean-shift alarm
//!   fires at the same data time in both.
//! - `kill_minus_nine_leaves_the_tracker_consistent_with_the_committed_records`: after each of
//!   two `kill -9`s, the tracker state in the checkpoint equals a fresh tracker fed the stored
//!   records, and every stored `selfcal_factor` equals the factor that replay gives: no truck
//!   lost, none counted twice.
//!
//! - `a_new_calibration_resets_the_trackers_where_it_takes_over`: a calibration uploaded and
//!   activated through the API mid-run: the trackers start again on it (its id, windows and
//!   references learnt again), committed as such, and kept across a `kill -9`.
//!
//! The tolerances are the medians' own standard errors, 1.2533·σ/√n (the asymptotic standard
//! error of a sample median of a normal population), with σ measured on the run's records.

mod common;

use std::collections::HashMap;
use std::path::{Path, PathBuf};
use std::time::Duration;

use bridgewatch::daemon::SavedState;
use bridgewatch::model::VehicleTruth;
use bridgewatch::store::{Store, VehicleQuery, VehicleRow};
use bridgewatch::wim::selfcal::{SelfCalibration, SteerParams, is_tracked};
use common::daemon::Daemon;

const NS: i64 = 1_000_000_000;
/// The simulator's default clock origin (2014-01-01T00:00:00Z).
const ORIGIN_NS: i64 = 1_388_534_400 * NS;

/// 5-axle articulated trucks only, single presence, flat hourly profile; the e2e test's small
/// monitor (strain GVW, one bin, baseline 60, window 40).
fn site_file(dir: &Path, name: &str, per_day: u32, selfcal: &str) -> PathBuf {
    let mut text =
        std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/config/default.toml"))
            .unwrap();
    text.push_str(&format!(
        r#"
[simulator.traffic]
vehicles_per_day = {per_day}
only_class = "113"
single_presence = true
hourly_profile = [1,1,1,1,1,1,1,1,1,1,1,1,1,1,1,1,1,1,1,1,1,1,1,1]

[monitor]
statistics = ["strain_gvw"]
window_vehicles = 40
snapshot_every = 5

[monitor.population]
classes = ["113"]
single_presence = false
reject_poor_fit = false

[monitor.bins]
mode = "fixed"
edges_c = [-60.0, 80.0]

[monitor.baseline]
mode = "vehicles"
per_bin = 60

[[monitor.alarm]]
name = "strain_gvw_mean_shift"
statistic = "strain_gvw"
kind = "mean_shift"
threshold = 0.8
clear_threshold = 0.4
min_samples = 30
persistence = 3

[monitor.selfcal]
{selfcal}
"#
    ));
    let path = dir.join(name);
    std::fs::write(&path, text).unwrap();
    path
}

/// The daemon on `config` at full speed, with the API token the calibration upload needs.
fn start(config: &Path, db: &Path, extra: &[&str]) -> Daemon {
    let mut args = vec![
        "--config",
        config.to_str().unwrap(),
        "--db",
        db.to_str().unwrap(),
        "--speed",
        "max",
    ];
    args.extend_from_slice(extra);
    Daemon::spawn(&args, &[("BRIDGEWATCH_TOKEN", "t0ken")])
}

/// Data time of the last weighed vehicle, s after the simulator's origin.
fn last_vehicle_s(status: &serde_json::Value) -> i64 {
    status["ingest"]["last_vehicle_ns"]
        .as_i64()
        .map_or(0, |t| (t - ORIGIN_NS) / NS)
}

/// What a stopped daemon left in its database: the vehicles per (lane, time) order, the truths
/// by id, and the checkpoint's state.
struct Stored {
    vehicles: Vec<VehicleRow>,
    truths: HashMap<u64, VehicleTruth>,
    saved: SavedState,
}

fn stored(db: &Path) -> Stored {
    let rt = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .unwrap();
    rt.block_on(async {
        let store = Store::open(db.to_str().unwrap()).await.unwrap();
        let vehicles = all_vehicles(&store).await;
        let truths = store
            .truths(i64::MIN, i64::MAX)
            .await
            .unwrap()
            .into_iter()
            .map(|t| (t.id, t))
            .collect();
        let cp = store
            .load_checkpoint()
            .await
            .unwrap()
            .expect("a checkpoint");
        let saved: SavedState = serde_json::from_value(cp.state).unwrap();
        store.close().await;
        Stored {
            vehicles,
            truths,
            saved,
        }
    })
}

/// Every stored vehicle, in the store's (lane, time) order.
async fn all_vehicles(store: &Store) -> Vec<VehicleRow> {
    let mut vehicles = Vec::new();
    let mut q = VehicleQuery {
        limit: 1000,
        ..VehicleQuery::default()
    };
    loop {
        let page = store.list_vehicles(&q).await.unwrap();
        vehicles.extend(page.items);
        match page.next {
            Some(c) => q.after = Some(c),
            None => break,
        }
    }
    vehicles
}

/// The rows of a list answer (`{"items": [...]}`).
fn items(v: &serde_json::Value) -> Vec<serde_json::Value> {
    v["items"]
        .as_array()
        .or(v.as_array())
        .cloned()
        .unwrap_or_default()
}

fn median(v: &[f64]) -> f64 {
    let mut s = v.to_vec();
    s.sort_by(f64::total_cmp);
    let n = s.len();
    assert!(n > 0);
    if n % 2 == 1 {
        s[n / 2]
    } else {
        0.5 * (s[n / 2 - 1] + s[n / 2])
    }
}

/// Relative standard deviation (std ÷ mean).
fn rel_std(v: &[f64]) -> f64 {
    let n = v.len() as f64;
    let m = v.iter().sum::<f64>() / n;
    (v.iter().map(|x| (x - m).powi(2)).sum::<f64>() / (n - 1.0)).sqrt() / m
}

/// The asymptotic standard error of a sample median, relative: 1.2533·σ/√n.
fn se_median(rel_sigma: f64, n: usize) -> f64 {
    1.2533 * rel_sigma / (n as f64).sqrt()
}

/// Replays the stored records, lane by lane in time order, through a fresh self-calibration:
/// its final state, and the factor it gives each record.
fn replay(
    rows: &[VehicleRow],
    params: SteerParams,
    calibration_id: Option<i64>,
) -> (SelfCalibration, Vec<f64>) {
    let mut sc = SelfCalibration::new(params, calibration_id);
    let factors = rows.iter().map(|r| sc.push(&r.record).factor).collect();
    (sc, factors)
}

#[test]
fn kill_minus_nine_leaves_the_tracker_consistent_with_the_committed_records() {
    let dir = tempfile::tempdir().unwrap();
    let cfg = site_file(
        dir.path(),
        "site.toml",
        20_000,
        "window = 15\nmax_correction = 0.05",
    );
    let db = dir.path().join("bw.db");
    let params = SteerParams {
        window: 15,
        max_correction: 0.05,
    };
    let mut trucks_before = 0;
    for (round, want) in [(0, 60u64), (1, 40)] {
        let mut d = start(&cfg, &db, &[]);
        d.wait_on("trucks", "/api/v1/status", Duration::from_secs(600), |s| {
            s["ingest"]["vehicles"].as_u64().unwrap_or(0) >= want
        });
        let (code, _) = d.stop("-KILL");
        assert_eq!(code, None, "killed by a signal");

        let s = stored(&db);
        let saved = s.saved.selfcal.expect("the checkpoint holds the tracker");
        assert_eq!(saved.params(), params);
        assert_eq!(
            saved.calibration_id(),
            Some(1),
            "the simulated calibration is the store's first"
        );
        let (fresh, factors) = replay(&s.vehicles, params, Some(1));
        assert_eq!(
            fresh, saved,
            "round {round}: the committed tracker is not the one the committed records give"
        );
        for (row, f) in s.vehicles.iter().zip(&factors) {
            assert_eq!(
                row.selfcal_factor,
                Some(*f),
                "round {round}: vehicle {} (lane {}, {})",
                row.id,
                row.record.lane,
                row.record.time_ns
            );
        }
        let trucks: u64 = [1u8, 2]
            .iter()
            .filter_map(|&l| fresh.lane(l))
            .map(|l| l.trucks)
            .sum();
        let tracked = s.vehicles.iter().filter(|r| is_tracked(&r.record)).count() as u64;
        assert_eq!(trucks, tracked, "round {round}: every tracked truck once");
        assert!(
            trucks > trucks_before,
            "round {round}: the restart continued"
        );
        trucks_before = trucks;
        // At least one lane reached a full window (a reference) by the second round.
        if round == 1 {
            assert!(
                fresh.status().iter().any(|l| l.reference_n.is_some()),
                "{:?}",
                fresh.status()
            );
        }
    }
}

/// A lane's tracked records (the tracker's selection: tracked class and flags, a finite positive
/// steer load), in time order.
fn tracked(s: &Stored, lane: u8) -> Vec<&VehicleRow> {
    s.vehicles
        .iter()
        .filter(|r| {
            let w = r.record.strain.axle_loads_n[0];
            r.record.lane == lane && is_tracked(&r.record) && w.is_finite() && w > 0.0
        })
        .collect()
}

/// The drift the tracker should show once its window holds only trucks weighed at `scale`
/// times the strain per tonne of its reference window: `scale` times the change of the static
/// truth's steer median between the reference window (the first `window` tracked trucks) and
/// the current one (the last `window`) — the population's own sampling drift taken out — and its
/// tolerance: 3 standard errors of the two medians of the weighing error (steer ÷ truth, σ
/// measured on the reference window) and 1 % for what the static closed form leaves out (the
/// dynamic amplification moves with the lower frequency).
fn expected_drift(s: &Stored, rows: &[&VehicleRow], window: usize, scale: f64) -> (f64, f64) {
    assert!(rows.len() >= 2 * window, "{} tracked trucks", rows.len());
    let truth = |r: &VehicleRow| s.truths[&r.record.truth_id.expect("matched")].axle_loads_n[0];
    let (first, last) = (&rows[..window], &rows[rows.len() - window..]);
    let mt = |w: &[&VehicleRow]| median(&w.iter().map(|r| truth(r)).collect::<Vec<_>>());
    let err: Vec<f64> = first
        .iter()
        .map(|r| r.record.strain.axle_loads_n[0] / truth(r))
        .collect();
    let tol = 3.0 * std::f64::consts::SQRT_2 * se_median(rel_std(&err), window) + 0.01;
    (scale * mt(last) / mt(first) - 1.0, tol)
}

#[test]
fn a_slow_drift_of_the_strain_per_tonne_is_followed_by_the_reported_weights() {
    let dir = tempfile::tempdir().unwrap();
    let window = 150;
    let cfg = site_file(
        dir.path(),
        "site.toml",
        40_000,
        &format!("window = {window}\nmax_correction = 0.2"),
    );
    let db = dir.path().join("bw.db");
    // About 0.16 tracked trucks per lane and second: the reference window is full by ~950 s,
    // and the window holds only drifted trucks ~950 s after the ramp ends.
    let (onset_s, ramp_s) = (1500, 300);
    let mut d = start(&cfg, &db, &["--damage", "global:10%@1500s+300s"]);
    d.wait_on(
        "3900 s of data",
        "/api/v1/status",
        Duration::from_secs(1200),
        |s| last_vehicle_s(s) >= 3900,
    );
    let api = d.get("/api/v1/calibration/selfcal").unwrap();
    // kill -9: the checkpoint's tracker is then exactly the stored records' (the third test).
    let (code, _) = d.stop("-KILL");
    assert_eq!(code, None);
    assert_eq!(api["enabled"], true);

    let s = stored(&db);
    let sc = s
        .saved
        .selfcal
        .as_ref()
        .expect("the tracker in the checkpoint");
    let scale = 1.0 / 0.9;
    // Lane 1 (the slow lane) carries most of the trucks; lane 2 too few for a window of 150 in
    // an hour: it is checked to be tracked on its own, not for the drift.
    let l2 = sc.status().into_iter().find(|l| l.lane == 2).unwrap();
    assert_eq!(l2.trucks_since_reset as usize, tracked(&s, 2).len());
    {
        let lane = 1u8;
        let rows = tracked(&s, lane);
        let t = |r: &VehicleRow| (r.record.time_ns - ORIGIN_NS) / NS;
        // Before: after the lane's reference window, before the onset. After: once the window
        // holds only trucks weighed after the ramp.
        let before: Vec<&VehicleRow> = rows
            .iter()
            .skip(window)
            .filter(|r| t(r) < onset_s)
            .copied()
            .collect();
        let settled = rows
            .iter()
            .filter(|r| t(r) >= onset_s + ramp_s)
            .nth(window)
            .map(|r| r.record.time_ns)
            .expect("a full window after the ramp");
        let after: Vec<&VehicleRow> = rows
            .iter()
            .filter(|r| r.record.time_ns > settled)
            .copied()
            .collect();
        assert!(
            before.len() >= 40 && after.len() >= 40,
            "lane {lane}: {} before, {} after",
            before.len(),
            after.len()
        );
        // Steer load weighed ÷ static truth, stored (the campaign's calibration) and reported.
        let ratio = |r: &VehicleRow, reported: bool| {
            let truth = &s.truths[&r.record.truth_id.expect("matched to its truth")];
            let f = if reported {
                r.selfcal_factor.expect("a factor")
            } else {
                1.0
            };
            r.record.strain.axle_loads_n[0] / f / truth.axle_loads_n[0]
        };
        let raw_b: Vec<f64> = before.iter().map(|r| ratio(r, false)).collect();
        let raw_a: Vec<f64> = after.iter().map(|r| ratio(r, false)).collect();
        let rep_b: Vec<f64> = before.iter().map(|r| ratio(r, true)).collect();
        let rep_a: Vec<f64> = after.iter().map(|r| ratio(r, true)).collect();
        let sigma = rel_std(&raw_b);
        let se_shift =
            (se_median(sigma, raw_b.len()).powi(2) + se_median(sigma, raw_a.len()).powi(2)).sqrt();
        // The factor divides by the tracker's drift, which holds the population's sampling
        // drift between its two windows (the spread of the steer loads themselves).
        let steer_b: Vec<f64> = before
            .iter()
            .map(|r| r.record.strain.axle_loads_n[0])
            .collect();
        let se_drift = std::f64::consts::SQRT_2 * se_median(rel_std(&steer_b), window);
        let raw_shift = median(&raw_a) / median(&raw_b) - 1.0;
        let rep_shift = median(&rep_a) / median(&rep_b) - 1.0;
        // 1 % beyond 3 standard errors for the dynamics the static closed form leaves out; the
        // reported shift needs no such allowance: the tracker measures the same weights.
        let tol_raw = 3.0 * se_shift + 0.01;
        let tol_rep = 3.0 * (se_shift.powi(2) + se_drift.powi(2)).sqrt();
        eprintln!(
            "lane {lane}: {} before, {} after; stored steer ÷ truth {raw_shift:+.4} (± {tol_raw:.4}), reported {rep_shift:+.4} (± {tol_rep:.4})",
            before.len(),
            after.len()
        );
        assert!(
            (raw_shift - (scale - 1.0)).abs() < tol_raw,
            "lane {lane}: stored steer loads moved {raw_shift:+.4}, expected {:+.4} ± {tol_raw:.4}",
            scale - 1.0
        );
        assert!(
            rep_shift.abs() < tol_rep && rep_shift.abs() < 0.5 * (scale - 1.0),
            "lane {lane}: reported steer loads moved {rep_shift:+.4}, expected 0 ± {tol_rep:.4}"
        );
        // The tracker: followed, within its bound, not exceeded.
        let l = sc.status().into_iter().find(|l| l.lane == lane).unwrap();
        let (want, tol) = expected_drift(&s, &rows, window, scale);
        let drift = l.drift.unwrap();
        eprintln!("lane {lane}: tracker drift {drift:+.4}, expected {want:+.4} ± {tol:.4}");
        assert!(
            (drift - want).abs() < tol,
            "lane {lane}: drift {drift:+.4}, expected {want:+.4} ± {tol:.4}"
        );
        assert!(!l.drift_exceeded);
        assert!((l.correction - (1.0 + drift)).abs() < 1e-12);
        assert_eq!(l.trucks_in_window, window);
    }
}

#[test]
fn a_stiffness_loss_is_reported_and_the_damage_alarm_fires_as_without_self_calibration() {
    let dir = tempfile::tempdir().unwrap();
    let window = 25;
    let on_cfg = site_file(
        dir.path(),
        "on.toml",
        20_000,
        &format!("window = {window}\nmax_correction = 0.05"),
    );
    let off_cfg = site_file(dir.path(), "off.toml", 20_000, "enabled = false");
    let (on_db, off_db) = (dir.path().join("on.db"), dir.path().join("off.db"));
    let damage = ["--damage", "global:30%@900s"];
    let mut on = start(&on_cfg, &on_db, &damage);
    let mut off = start(&off_cfg, &off_db, &damage);
    let fired = |rule: &'static str| {
        move |v: &serde_json::Value| items(v).iter().any(|x| x["rule"] == rule)
    };
    let limit = Duration::from_secs(900);
    // Lane 1's window full of damaged trucks (25 at ~0.08 tracked trucks per second take
    // ~300 s): 1500 s of data in both runs.
    for d in [&mut on, &mut off] {
        d.wait_on("1500 s of data", "/api/v1/status", limit, |s| {
            last_vehicle_s(s) >= 1500
        });
    }
    let off_alarms = off.wait_on(
        "the damage alarm without self-calibration",
        "/api/v1/alarms?state=all",
        limit,
        fired("strain_gvw_mean_shift"),
    );
    let on_alarms = on.wait_on(
        "the damage alarm with self-calibration",
        "/api/v1/alarms?state=all",
        limit,
        fired("strain_gvw_mean_shift"),
    );
    let api = on.get("/api/v1/calibration/selfcal").unwrap();
    let metrics = on.get_text("/metrics").unwrap();
    let off_api = off.get("/api/v1/calibration/selfcal").unwrap();
    for d in [on, off] {
        let (code, _) = d.stop("-KILL");
        assert_eq!(code, None);
    }
    assert_eq!(off_api["enabled"], false);
    assert_eq!(api["lanes"].as_array().unwrap().len(), 2, "{api}");

    // The correction stops at the bound; the drift is the stiffness loss's.
    let on_s = stored(&on_db);
    let sc = on_s
        .saved
        .selfcal
        .as_ref()
        .expect("the tracker in the checkpoint");
    // Lane 1 (the slow lane) carries most of the trucks; lane 2 may not have filled a window.
    {
        let lane = 1u8;
        let l = sc.status().into_iter().find(|l| l.lane == lane).unwrap();
        assert!(l.drift_exceeded, "lane {lane}: {l:?}");
        assert!((l.correction - 1.05).abs() < 1e-12, "{l:?}");
        let (want, tol) = expected_drift(&on_s, &tracked(&on_s, lane), window, 1.0 / 0.7);
        let drift = l.drift.unwrap();
        eprintln!(
            "30 % loss, lane {lane}: tracker drift {drift:+.4}, expected {want:+.4} ± {tol:.4}"
        );
        assert!(
            (drift - want).abs() < tol,
            "lane {lane}: drift {drift:+.4}, expected {want:+.4} ± {tol:.4}"
        );
        assert!(
            metrics.contains(&format!(
                "bridgewatch_selfcal_drift_exceeded{{lane=\"{lane}\"}} 1"
            )),
            "{metrics}"
        );
        // A warning alarm per lane, through the alarm machinery.
        let a = items(&on_alarms)
            .into_iter()
            .find(|a| a["rule"] == format!("selfcal_drift_lane{lane}"))
            .unwrap_or_else(|| panic!("no drift alarm for lane {lane}: {on_alarms}"));
        assert_eq!(a["labels"]["severity"], "warning");
        assert!(a["value"].as_f64().unwrap() > 0.05);
    }
    assert!(
        !items(&off_alarms)
            .iter()
            .any(|a| a["rule"].as_str().unwrap().starts_with("selfcal")),
        "{off_alarms}"
    );

    // The monitor saw the same weights in both runs and alarmed at the same data time.
    let off_s = stored(&off_db);
    let key = |r: &VehicleRow| (r.record.lane, r.record.time_ns);
    let off_by_key: HashMap<_, _> = off_s.vehicles.iter().map(|r| (key(r), r)).collect();
    let mut common = 0;
    for r in &on_s.vehicles {
        if let Some(o) = off_by_key.get(&key(r)) {
            common += 1;
            assert_eq!(r.record.strain, o.record.strain, "vehicle {:?}", key(r));
            assert_eq!(o.selfcal_factor, None);
            assert!(r.selfcal_factor.is_some());
        }
    }
    assert!(common >= 100, "{common} vehicles in both runs");
    let started = |alarms: &serde_json::Value| {
        items(alarms)
            .iter()
            .find(|a| a["rule"] == "strain_gvw_mean_shift")
            .map(|a| a["started_ns"].as_i64().unwrap())
            .unwrap()
    };
    let (t_on, t_off) = (started(&on_alarms), started(&off_alarms));
    assert_eq!(
        t_on, t_off,
        "the damage alarm moved with self-calibration on"
    );
    eprintln!(
        "30 % loss: the damage alarm at {} s in both runs; {common} vehicles bit-identical",
        (t_on - ORIGIN_NS) / NS
    );
    assert!(t_on > ORIGIN_NS + 900 * NS);
    // Reported weights of the damaged trucks once the correction is at its bound: still high by
    // (1/0.7)/1.05 − 1 = 36 % against the healthy trucks (the bound is all that is taken off),
    // the stored ones by the whole 42.9 %. Weighed ÷ static truth; the healthy level is the
    // stored one before the onset; 3 standard errors of the medians and 1 % for the dynamics.
    let onset = ORIGIN_NS + 900 * NS;
    let gvw = |after: bool, reported: bool| {
        let v: Vec<f64> = on_s
            .vehicles
            .iter()
            .filter(|r| is_tracked(&r.record))
            .filter(|r| {
                if after {
                    r.record.time_ns > onset
                        && r.selfcal_factor.is_some_and(|f| (f - 1.05).abs() < 1e-12)
                } else {
                    r.record.time_ns < onset
                }
            })
            .filter_map(|r| {
                let t = on_s.truths.get(&r.record.truth_id?)?;
                let f = if reported { r.selfcal_factor? } else { 1.0 };
                Some(r.record.strain.gvw_n / f / t.gvw_n)
            })
            .collect();
        (median(&v), rel_std(&v), v.len())
    };
    let (b, sb, nb) = gvw(false, false);
    let (a, sa, na) = gvw(true, true);
    let (a_raw, _, _) = gvw(true, false);
    assert!(
        nb >= 30 && na >= 30,
        "{nb} healthy, {na} damaged at the bound"
    );
    let tol = 3.0 * (se_median(sb, nb).powi(2) + se_median(sa, na).powi(2)).sqrt() + 0.01;
    for (got, want, what) in [
        (a / b - 1.0, (1.0 / 0.7) / 1.05 - 1.0, "reported"),
        (a_raw / b - 1.0, 1.0 / 0.7 - 1.0, "stored"),
    ] {
        eprintln!(
            "30 % loss: {what} GVW ÷ truth moved {got:+.4}, expected {want:+.4} ± {tol:.4} ({nb} healthy, {na} damaged at the bound)"
        );
        assert!(
            (got - want).abs() < tol,
            "{what} GVW moved {got:+.4}, expected {want:+.4} ± {tol:.4}"
        );
    }
}

#[test]
fn a_new_calibration_resets_the_trackers_where_it_takes_over() {
    let dir = tempfile::tempdir().unwrap();
    let cfg = site_file(
        dir.path(),
        "site.toml",
        20_000,
        "window = 15\nmax_correction = 0.05",
    );
    let db = dir.path().join("bw.db");
    let params = SteerParams {
        window: 15,
        max_correction: 0.05,
    };
    let vehicles = |s: &serde_json::Value| s["ingest"]["vehicles"].as_u64().unwrap_or(0);
    let mut d = start(&cfg, &db, &[]);
    let limit = Duration::from_secs(600);
    // Lane 1 has a reference on calibration 1.
    d.wait_on(
        "a reference on lane 1",
        "/api/v1/calibration/selfcal",
        limit,
        |v| {
            v["lanes"].as_array().is_some_and(|a| {
                a.iter()
                    .any(|l| l["lane"] == 1 && !l["reference_n"].is_null())
            })
        },
    );
    // The same lines uploaded again as calibration 2 and activated.
    let lines = d.get("/api/v1/calibrations/1").unwrap()["data"].clone();
    let rt = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .unwrap();
    let url = format!(
        "http://127.0.0.1:{}/api/v1/calibrations?activate=true&label=again",
        d.port
    );
    let (status, up) = rt.block_on(async {
        let r = reqwest::Client::new()
            .post(&url)
            .bearer_auth("t0ken")
            .json(&lines)
            .send()
            .await
            .unwrap();
        (
            r.status().as_u16(),
            r.json::<serde_json::Value>().await.unwrap(),
        )
    });
    assert!(status == 200 || status == 201, "{status} {up}");
    assert_eq!(up["id"], 2, "{up}");
    let n0 = vehicles(&d.get("/api/v1/status").unwrap());
    let v = d.wait_on(
        "the trackers on calibration 2",
        "/api/v1/calibration/selfcal",
        limit,
        |v| v["calibration_id"] == 2,
    );
    // Right after the swap no lane has a reference yet, or only one learnt since.
    for l in v["lanes"].as_array().unwrap() {
        let n = l["trucks_since_reset"].as_u64().unwrap();
        assert!(l["reference_n"].is_null() == (n < 15), "{l}");
    }
    d.wait_on("40 trucks more", "/api/v1/status", limit, |s| {
        vehicles(s) >= n0 + 40
    });
    let (code, _) = d.stop("-KILL");
    assert_eq!(code, None);

    // Committed: the trackers follow calibration 2 and have seen exactly the tracked trucks of
    // their lane since the swap — the last `trucks` of them — as a fresh tracker fed those.
    let check = |s: &Stored| {
        let saved = s
            .saved
            .selfcal
            .clone()
            .expect("the tracker in the checkpoint");
        assert_eq!(saved.calibration_id(), Some(2));
        for lane in [1u8, 2] {
            let rows = tracked(s, lane);
            let Some(l) = saved.lane(lane) else { continue };
            let since = &rows[rows.len() - l.trucks as usize..];
            let mut fresh = SelfCalibration::new(params, Some(2));
            for r in since {
                let a = fresh.push(&r.record);
                assert_eq!(
                    r.selfcal_factor,
                    Some(a.factor),
                    "lane {lane}, vehicle {}",
                    r.id
                );
            }
            if let Some(f) = fresh.lane(lane) {
                assert_eq!(f, l, "lane {lane}");
            } else {
                assert_eq!(l.trucks, 0);
            }
        }
        saved
    };
    let s = stored(&db);
    let first = check(&s);
    let lane1 = first.lane(1).unwrap().trucks;
    assert!(
        (lane1 as usize) < tracked(&s, 1).len(),
        "lane 1 was reset: {lane1} of {} tracked trucks since the swap",
        tracked(&s, 1).len()
    );
    // A restart keeps calibration 2's trackers (the active calibration is the one they follow).
    let mut d = start(&cfg, &db, &[]);
    d.wait_on("20 trucks", "/api/v1/status", limit, |s| vehicles(s) >= 20);
    let (code, _) = d.stop("-KILL");
    assert_eq!(code, None);
    let s = stored(&db);
    let second = check(&s);
    assert!(
        second.lane(1).unwrap().trucks > lane1,
        "continued, not reset"
    );
}

#[test]
fn replay_with_selfcal_stores_the_factors_the_daemon_would() {
    // One recording (`simulate`, a 10 % EI loss ramped in at 300 s: the steer loads rise by
    // 1/0.9 − 1 = 11.1 %, so the correction moves off 1), replayed into two databases. With
    // `--selfcal` every stored factor is the one a fresh tracker fed the stored records in
    // order gives (the rule the daemon's writer follows, checked in the kill test above), and
    // some reach past 1.05; without it no factor is stored (reported = strain).
    let dir = tempfile::tempdir().unwrap();
    let cfg = site_file(
        dir.path(),
        "site.toml",
        40_000,
        "window = 15\nmax_correction = 0.2",
    );
    let rec = dir.path().join("rec.mcap");
    let bw = |args: &[&str]| common::cli::ok(&common::cli::bw(args));
    let c = cfg.to_str().unwrap();
    bw(&[
        "simulate",
        "--config",
        c,
        "--duration",
        "15min",
        "--seed",
        "4",
        "--damage",
        "global:10%@300s+60s",
        "--out",
        rec.to_str().unwrap(),
    ]);
    let (on, off) = (dir.path().join("on.db"), dir.path().join("off.db"));
    for (db, extra) in [(&on, Some("--selfcal")), (&off, None)] {
        let mut args = vec!["replay", "--config", c, rec.to_str().unwrap()];
        args.extend(["--db", db.to_str().unwrap()]);
        args.extend(extra);
        bw(&args);
    }
    let rows = |db: &Path| {
        let rt = tokio::runtime::Builder::new_current_thread()
            .enable_all()
            .build()
            .unwrap();
        rt.block_on(async {
            let store = Store::open(db.to_str().unwrap()).await.unwrap();
            let v = all_vehicles(&store).await;
            store.close().await;
            v
        })
    };
    let (with, without) = (rows(&on), rows(&off));
    assert!(with.len() > 200, "{} vehicles", with.len());
    assert_eq!(with.len(), without.len());
    // One tracker per lane: fed lane by lane in time order (the store's order), each sees its
    // lane's records in the order weighed, as the writer's do.
    let params = SteerParams {
        window: 15,
        max_correction: 0.2,
    };
    let (_, factors) = replay(&with, params, None);
    for (r, f) in with.iter().zip(&factors) {
        assert_eq!(r.selfcal_factor, Some(*f), "vehicle {}", r.id);
    }
    let moved = factors.iter().filter(|f| **f > 1.05).count();
    assert!(moved > 20, "only {moved} records with a factor past 1.05");
    assert!(without.iter().all(|r| r.selfcal_factor.is_none()));
    // The strain weights are the same in both: the factor is applied to reported weights only.
    for (a, b) in with.iter().zip(&without) {
        assert_eq!(a.record.strain.axle_loads_n, b.record.strain.axle_loads_n);
    }
}
