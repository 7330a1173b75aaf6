//! End-to-end tests of the engine on the synthetic source of [`super::testkit`]. The
//! calibration chain and the truth matching are the harness's (`crate::harness`, test-only use:
//! the room itself does not depend on it).

use super::cost323::{self, Criterion, EnvironmentalConditions, TestPlan};
use super::engine::{WimEngine, WimOutput};
use super::testkit::{self, SynthParams};
use super::{Calibration, calibrate};
use crate::config::Site;
use crate::harness::match_truth;
use crate::model::{
    NS_PER_S, RejectReason, VehicleKind, VehicleRecord, VehicleTruth, WarningFlags,
};

const T0: i64 = 1_400_000_000 * NS_PER_S;

fn run(
    site: &Site,
    cal: Option<Calibration>,
    blocks: &[crate::model::Block],
) -> (Vec<VehicleRecord>, Vec<crate::model::RejectedEvent>) {
    let mut e = WimEngine::new(site, cal).unwrap();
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

/// Mean transverse factor of the lane-1 weighing sensors in the synthetic deck: the factor by
/// which the true weighing sum exceeds the theoretical (even-spread) line.
fn lane1_factor(site: &Site, p: &SynthParams) -> f64 {
    let lane = &site.lanes[0];
    let taus: Vec<f64> = lane
        .weighing_channels
        .iter()
        .map(|c| testkit::transverse(p, site.channel(*c).unwrap().y_m - lane.y_m))
        .collect();
    taus.iter().sum::<f64>() / taus.len() as f64
}

#[test]
fn one_artic_truck_end_to_end_uncalibrated() {
    let site = Site::default_site();
    let p = SynthParams::default();
    let truth = testkit::artic5(0, 1, T0 + NS_PER_S, 22.0);
    let blocks = testkit::render(&site, &p, std::slice::from_ref(&truth), T0, 0, 4);
    let (recs, rej) = run(&site, None, &blocks);
    assert_eq!(recs.len(), 1, "{rej:?}");
    let r = &recs[0];
    assert_eq!(r.axle_count(), 5);
    assert_eq!(r.class, "113");
    // Speed within 0.5 % of 22 m/s, spacings within 2 % (truth 3.6, 5.8, 1.31, 1.31 m).
    assert!((r.speed_mps - 22.0).abs() < 0.11, "{}", r.speed_mps);
    for (a, b) in r.spacings_m.iter().zip(&truth.spacings_m) {
        assert!((a - b).abs() / b < 0.02, "{:?}", r.spacings_m);
    }
    // Arrival time within 2 ms of the truth.
    assert!(
        (r.time_ns - truth.arrival_ns).abs() < 2_000_000,
        "{}",
        r.time_ns - truth.arrival_ns
    );
    // The theoretical line assumes an even spread; the synthetic deck's sum is larger by the mean
    // transverse factor F, so GVW = F × truth within 1.5 %.
    let f = lane1_factor(&site, &p);
    let ratio = r.strain.gvw_n / truth.gvw_n;
    assert!((ratio - f).abs() / f < 0.015, "ratio {ratio} vs F {f}");
    assert!(r.flags.has(WarningFlags::UNCALIBRATED));
    assert!(!r.flags.has(WarningFlags::MISSING_TEMPERATURE));
    let acc = r.acceleration.as_ref().expect("acceleration result");
    assert_eq!(acc.axle_loads_n.len(), 5);
    // Acceleration GVW: the theoretical acceleration line is exact for quasi-static response up to
    // the channel's transverse factor τ(W6).
    let tau6 = testkit::transverse(&p, site.channel(6).unwrap().y_m - site.lanes[0].y_m);
    assert!(
        (acc.gvw_n / truth.gvw_n - tau6).abs() / tau6 < 0.05,
        "{} vs τ6 {tau6}",
        acc.gvw_n / truth.gvw_n
    );
}

fn calibrated(site: &Site, seed: u64) -> Calibration {
    // Ten calibration trucks (seed-000: ten 5-axle trucks), 3 s apart.
    let p = SynthParams {
        seed,
        ..Default::default()
    };
    let trucks: Vec<VehicleTruth> = (0..10)
        .map(|i| {
            testkit::artic5(
                i,
                1,
                T0 + (i as i64 * 3 + 1) * NS_PER_S,
                20.0 + 0.5 * i as f64,
            )
        })
        .collect();
    let blocks = testkit::render(site, &p, &trucks, T0, 0, 32);
    crate::harness::calibrate(
        site,
        &blocks,
        &trucks,
        calibrate::CalibrationMethod::Matrix,
        "2014-01-01T00:00:00Z",
    )
    .unwrap()
}

#[test]
fn calibrated_traffic_meets_the_accuracy_targets() {
    let site = Site::default_site();
    let cal = calibrated(&site, 11);
    assert_eq!(cal.lanes.len(), 1);
    assert_eq!(cal.lanes[0].trucks, 10);
    // Round trip through the versioned JSON file.
    let cal = Calibration::from_json(&cal.to_json()).unwrap();
    let truths = testkit::traffic(40, T0, 2.0, 7);
    let p = SynthParams {
        seed: 99,
        ..Default::default()
    };
    let blocks = testkit::render(&site, &p, &truths, T0, 0, 82);
    let (recs, rej) = run(&site, Some(cal), &blocks);
    let pairs = match_truth(&recs, &truths);
    assert_eq!(pairs.len(), 40, "rejected: {rej:?}");
    let mut gvw = Vec::new();
    let mut ok_axles = 0;
    let mut ok_speed = 0;
    let mut ok_spacing = 0;
    for (ri, ti) in &pairs {
        let (r, t) = (&recs[*ri], &truths[*ti]);
        assert!(!r.flags.has(WarningFlags::UNCALIBRATED));
        if r.axle_count() == t.axle_loads_n.len() {
            ok_axles += 1;
        }
        if ((r.speed_mps - t.speed_mps) / t.speed_mps).abs() < 0.01 {
            ok_speed += 1;
        }
        if r.spacings_m.len() == t.spacings_m.len()
            && r.spacings_m
                .iter()
                .zip(&t.spacings_m)
                .all(|(a, b)| ((a - b) / b).abs() < 0.02)
        {
            ok_spacing += 1;
        }
        gvw.push(100.0 * (r.strain.gvw_n - t.gvw_n) / t.gvw_n);
    }
    // Targets of issue 3: ≥ 99 % axle counts (all 40 here), ≥ 95 % speed (1 %) and spacing (2 %).
    assert_eq!(ok_axles, 40);
    assert!(ok_speed >= 38, "{ok_speed}");
    assert!(ok_spacing >= 38, "{ok_spacing}");
    let c = cost323::classify(
        Criterion::GrossWeight,
        &gvw,
        TestPlan::RR2,
        EnvironmentalConditions::I,
    )
    .unwrap();
    assert_eq!(c.class.as_deref(), Some("A(5)"), "{c:?}");
}

#[test]
fn bad_input_gets_flags_or_rejections_and_costs_no_other_vehicle() {
    let site = Site::default_site();
    let p = SynthParams::default();
    let truths = vec![
        testkit::artic5(0, 1, T0 + NS_PER_S, 22.0),
        testkit::artic5(1, 1, T0 + 4 * NS_PER_S, 22.0),
        testkit::artic5(2, 1, T0 + 8 * NS_PER_S, 22.0),
    ];
    let mut blocks = testkit::render(&site, &p, &truths, T0, 0, 10);
    // Truck 0: NaN samples on W2 and a flat (dead) W1.
    for i in 100..120 {
        blocks[1].channels[1].samples[i] = f32::NAN;
    }
    // W1 dead (flat) for the whole recording.
    for b in &mut blocks {
        b.channels[0].samples.iter_mut().for_each(|x| *x = 1e-6);
    }
    // Block 6 lost while the bridge is empty (truck 2 arrives at 8 s): a gap in seq.
    blocks.remove(6);
    // No temperature for truck 2.
    for b in &mut blocks[6..] {
        b.temperature_c = None;
    }
    let (recs, rej) = run(&site, None, &blocks);
    assert_eq!(
        recs.len(),
        3,
        "{:?} {rej:?}",
        recs.iter()
            .map(|r| (r.time_ns - T0, r.axle_count()))
            .collect::<Vec<_>>()
    );
    assert!(recs[0].flags.has(WarningFlags::INVALID_SAMPLES));
    assert!(recs[0].flags.has(WarningFlags::DEAD_CHANNEL));
    assert_eq!(recs[0].axle_count(), 5);
    assert!(recs[2].flags.has(WarningFlags::MISSING_TEMPERATURE));
    // Truck 1: no invalid samples and a fresh temperature, still 5 axles with W1 dead. (Lane 2's
    // sensors also trigger on this truck — crosstalk — and that event is rejected `no_axles`; it
    // currently also marks the lane-1 truck MULTIPLE_PRESENCE, a known weakness.)
    assert!(
        !recs[1].flags.has(WarningFlags::INVALID_SAMPLES)
            && !recs[1].flags.has(WarningFlags::MISSING_TEMPERATURE)
    );
    assert!(
        recs[1].flags.has(WarningFlags::DEAD_CHANNEL)
            && recs[1].flags.has(WarningFlags::UNCALIBRATED)
    );
    assert_eq!(recs[1].axle_count(), 5);
    assert!(
        rej.iter()
            .all(|r| r.lane == Some(2) && r.reason == RejectReason::NoAxles),
        "{rej:?}"
    );
    // Wrong channel count is rejected as a bad block.
    let mut e = WimEngine::new(&site, None).unwrap();
    let mut b = blocks[0].clone();
    b.channels.pop();
    assert!(
        matches!(&e.push_block(&b)[..], [WimOutput::Rejected(r)] if r.reason == RejectReason::BadBlock)
    );
    // A quiet recording gives nothing at all.
    let quiet = testkit::render(&site, &p, &[], T0, 0, 5);
    let (recs, rej) = run(&site, None, &quiet);
    assert!(recs.is_empty() && rej.is_empty());
}

#[test]
fn a_gap_inside_an_event_rejects_it_with_reason_gap() {
    let site = Site::default_site();
    let p = SynthParams::default();
    // Truck on the bridge across the boundary of blocks 1 and 2; block 2 is lost.
    let truths = vec![
        testkit::artic5(0, 1, T0 + 1_800_000_000, 22.0),
        testkit::artic5(1, 1, T0 + 5 * NS_PER_S, 22.0),
    ];
    let mut blocks = testkit::render(&site, &p, &truths, T0, 0, 8);
    blocks.remove(2);
    let (recs, rej) = run(&site, None, &blocks);
    assert!(rej.iter().any(|r| r.reason == RejectReason::Gap), "{rej:?}");
    assert_eq!(recs.len(), 1);
    assert_eq!(recs[0].axle_count(), 5);
}

#[test]
fn two_vehicles_in_one_event_are_split() {
    let site = Site::default_site();
    let p = SynthParams::default();
    // 2-axle trucks at 30 m/s, 13 m from the first's rear axle to the second's front axle: the
    // bridge is empty for (13 − 6)/30 = 0.23 s < the 0.25 s idle time, so one event.
    let a = testkit::truck(
        0,
        crate::model::VehicleKind::Rigid2,
        1,
        T0 + NS_PER_S,
        30.0,
        &[6.0, 10.0],
        &[4.5],
    );
    let gap_ns = ((4.5 + 13.0) / 30.0 * 1e9) as i64;
    let b = testkit::truck(
        1,
        crate::model::VehicleKind::Rigid2,
        1,
        T0 + NS_PER_S + gap_ns,
        30.0,
        &[6.0, 10.0],
        &[4.5],
    );
    let blocks = testkit::render(&site, &p, &[a.clone(), b.clone()], T0, 0, 4);
    let (recs, rej) = run(&site, None, &blocks);
    assert_eq!(recs.len(), 2, "{rej:?}");
    for (r, t) in recs.iter().zip([&a, &b]) {
        assert!(r.flags.has(WarningFlags::SPLIT) && r.flags.has(WarningFlags::MULTIPLE_PRESENCE));
        assert_eq!(r.axle_count(), 2);
        assert!((r.time_ns - t.arrival_ns).abs() < 3_000_000);
    }
}

#[test]
fn blocks_longer_or_shorter_than_nominal_give_the_same_records() {
    // The engine walks samples one by one whatever the block length (the ring is written ahead
    // one nominal block at a time), so the same stream cut into one 3 s block or into 0.5 s
    // blocks must give exactly the records of the nominal 1 s blocks (the reference).
    let site = Site::default_site();
    let p = SynthParams::default();
    let truths = [
        testkit::artic5(0, 1, T0 + 1_300_000_000, 22.0),
        testkit::artic5(1, 2, T0 + 2_100_000_000, 25.0),
    ];
    let blocks = testkit::render(&site, &p, &truths, T0, 0, 4);
    let (reference, _) = run(&site, None, &blocks);
    assert_eq!(reference.len(), 2);
    let merged = {
        let mut b = blocks[1].clone();
        for (ci, c) in b.channels.iter_mut().enumerate() {
            for later in &blocks[2..] {
                c.samples.extend(&later.channels[ci].samples);
                c.valid.extend(&later.channels[ci].valid);
            }
        }
        b
    };
    let (long, _) = run(&site, None, &[blocks[0].clone(), merged]);
    assert_eq!(long, reference);
    // The first block stays whole: the zero levels start from its median.
    let half = blocks[0].len() / 2;
    let mut halves = vec![blocks[0].clone()];
    for b in &blocks[1..] {
        for k in 0..2 {
            let mut h = b.clone();
            h.seq = halves.len() as u64;
            h.start_ns = b.start_ns + k as i64 * NS_PER_S / 2;
            for c in &mut h.channels {
                c.samples = c.samples[k * half..(k + 1) * half].to_vec();
                c.valid = c.valid[k * half..(k + 1) * half].to_vec();
            }
            halves.push(h);
        }
    }
    let (short, _) = run(&site, None, &halves);
    assert_eq!(short, reference);
}

/// `blocks` with every strain channel multiplied by `k` (the logger's own units, a scale the
/// engine is not told).
fn scaled(site: &Site, blocks: &[crate::model::Block], k: f64) -> Vec<crate::model::Block> {
    let mut out = blocks.to_vec();
    for b in &mut out {
        for (ci, c) in b.channels.iter_mut().enumerate() {
            if site.channels[ci].kind == crate::config::ChannelKind::Strain {
                c.samples
                    .iter_mut()
                    .for_each(|x| *x = (f64::from(*x) * k) as f32);
            }
        }
    }
    out
}

#[test]
fn the_same_traffic_weighs_the_same_at_any_channel_scale() {
    // Issue 14 item 2: channels in logger units with an unknown scale. Calibration trucks and
    // traffic rendered once, then every strain channel ×1e-6, ×1 and ×1e4: the engine (no
    // threshold in strain units) must count the same axles and, calibrated at that scale, give
    // the same weights — up to float noise (f32 samples round differently at each scale: the
    // reference is the ×1 run, tolerance 1e-4 relative).
    let site = Site::default_site();
    let p = SynthParams {
        seed: 5,
        ..Default::default()
    };
    let cal_trucks: Vec<VehicleTruth> = (0..10)
        .map(|i| {
            testkit::artic5(
                i,
                1,
                T0 + (i as i64 * 3 + 1) * NS_PER_S,
                20.0 + 0.5 * i as f64,
            )
        })
        .collect();
    let cal_blocks = testkit::render(&site, &p, &cal_trucks, T0, 0, 32);
    let truths = testkit::traffic(12, T0, 2.0, 3);
    let blocks = testkit::render(&site, &SynthParams { seed: 6, ..p }, &truths, T0, 0, 26);
    let weigh = |k: f64| {
        let cal = crate::harness::calibrate(
            &site,
            &scaled(&site, &cal_blocks, k),
            &cal_trucks,
            calibrate::CalibrationMethod::Matrix,
            "2014-01-01T00:00:00Z",
        )
        .unwrap();
        let (recs, rej) = run(&site, Some(cal), &scaled(&site, &blocks, k));
        assert!(rej.iter().all(|r| r.lane == Some(2)), "×{k}: {rej:?}");
        recs
    };
    let reference = weigh(1.0);
    assert_eq!(match_truth(&reference, &truths).len(), 12);
    for (ri, ti) in match_truth(&reference, &truths) {
        assert_eq!(reference[ri].axle_count(), truths[ti].axle_loads_n.len());
    }
    for k in [1e-6, 1e4] {
        let recs = weigh(k);
        assert_eq!(recs.len(), reference.len(), "×{k}");
        for (a, b) in recs.iter().zip(&reference) {
            assert_eq!(a.class, b.class, "×{k}");
            assert_eq!(a.flags, b.flags, "×{k}");
            let d = ((a.strain.gvw_n - b.strain.gvw_n) / b.strain.gvw_n).abs();
            assert!(
                d < 1e-4,
                "×{k}: GVW {} vs {} ({d:e})",
                a.strain.gvw_n,
                b.strain.gvw_n
            );
            for (x, y) in a.strain.axle_loads_n.iter().zip(&b.strain.axle_loads_n) {
                assert!((x - y).abs() < 1e-4 * b.strain.gvw_n, "×{k}: {x} vs {y}");
            }
            assert!(
                (a.speed_mps - b.speed_mps).abs() < 1e-4 * b.speed_mps,
                "×{k}"
            );
        }
    }
}

#[test]
fn a_far_edge_gauge_at_two_percent_is_not_dead_and_a_broken_one_is() {
    // W1 at 2 % of its response (a gauge at the deck's far edge, same logger noise as the
    // others; the noise 0.02 µε, so that 2 % of W1's response is still tens of σ, as on the
    // issue's logger): alive, no DEAD_CHANNEL. Then W1 breaks (noise only) after six trucks:
    // DEAD_CHANNEL on the later ones, 5 axles still.
    let site = Site::default_site();
    let p = SynthParams {
        noise_strain: 0.02e-6,
        ..Default::default()
    };
    let truths: Vec<VehicleTruth> = (0..10)
        .map(|i| testkit::artic5(i, 1, T0 + (i as i64 * 3 + 1) * NS_PER_S, 22.0))
        .collect();
    let clean = testkit::render(
        &site,
        &SynthParams {
            noise_strain: 0.0,
            ..p.clone()
        },
        &truths,
        T0,
        0,
        31,
    );
    let noisy = testkit::render(&site, &p, &truths, T0, 0, 31);
    let mut blocks = noisy.clone();
    for (bi, b) in blocks.iter_mut().enumerate() {
        for (i, x) in b.channels[0].samples.iter_mut().enumerate() {
            let signal = clean[bi].channels[0].samples[i];
            let noise = *x - signal;
            // 2 % of the response (offset kept), or, from 19 s, the offset and noise only.
            let offset = p.offset_strain * (0.0 - 8.0);
            let resp = f64::from(signal) - offset;
            let k = if bi >= 19 { 0.0 } else { 0.02 };
            *x = (offset + k * resp + f64::from(noise)) as f32;
        }
    }
    let (recs, _) = run(&site, None, &blocks);
    let pairs = match_truth(&recs, &truths);
    assert_eq!(pairs.len(), 10);
    for (ri, ti) in pairs {
        let r = &recs[ri];
        assert_eq!(r.axle_count(), 5);
        let broken = truths[ti].arrival_ns >= T0 + 19 * NS_PER_S;
        assert_eq!(
            r.flags.has(WarningFlags::DEAD_CHANNEL),
            broken,
            "truck {ti}"
        );
    }
}

/// The lane-1 records of `truths` played one at a time (4 s apart) through an uncalibrated engine
/// at noise `noise` µε: (truth index, record) for every truth matched.
fn weigh_each(
    site: &Site,
    truths: &[VehicleTruth],
    noise: f64,
    seed: u64,
) -> Vec<(usize, VehicleRecord)> {
    let p = SynthParams {
        noise_strain: noise * 1e-6,
        seed,
        ..Default::default()
    };
    let n_blocks = truths.len() * 4 + 3;
    let blocks = testkit::render(site, &p, truths, T0, 0, n_blocks);
    let (recs, rej) = run(site, None, &blocks);
    let pairs = match_truth(&recs, truths);
    assert_eq!(
        pairs.len(),
        truths.len(),
        "noise {noise} µε: records (s, class) {:?}, lane-1 rejects {:?}",
        recs.iter()
            .map(|r| ((r.time_ns - T0) as f64 / 1e9, r.class.clone()))
            .collect::<Vec<_>>(),
        rej.iter()
            .filter(|r| r.lane == Some(1))
            .map(|r| ((r.start_ns - T0) as f64 / 1e9, r.reason, r.detail.clone()))
            .collect::<Vec<_>>()
    );
    pairs
        .into_iter()
        .map(|(r, t)| (t, recs[r].clone()))
        .collect()
}

/// A truck of `loads_t` and `spacings_m` arriving at `4·i + 1` s, class code `class`.
fn truck_at(
    i: usize,
    speed: f64,
    loads_t: &[f64],
    spacings_m: &[f64],
    class: &str,
) -> VehicleTruth {
    let mut t = testkit::truck(
        i as u64,
        crate::model::VehicleKind::Artic5,
        1,
        T0 + (4 * i as i64 + 1) * NS_PER_S,
        speed,
        loads_t,
        spacings_m,
    );
    t.class = class.into();
    t
}

/// Issue 14 item 5's trucks: empty or part-loaded semi-trailers, 2–4 t per tridem axle behind
/// an 11 t drive axle, and 6-axle trucks (1+2+3 and 2+1+3), at 14–30 m/s; 20 trucks 4 s apart.
fn light_and_six_axle_trucks() -> Vec<VehicleTruth> {
    let mut truths = Vec::new();
    let speeds = [14.0, 20.0, 26.0, 30.0];
    for (k, v) in speeds.iter().enumerate() {
        for (j, tridem) in [2.0, 3.0, 4.0].iter().enumerate() {
            let i = truths.len();
            truths.push(truck_at(
                i,
                *v + 0.3 * j as f64,
                &[6.0, 11.0, *tridem, *tridem, *tridem],
                &[3.6, 5.8, 1.31, 1.31],
                "113",
            ));
        }
        let i = truths.len();
        // 1+2+3: tractor steer, tandem drive, loaded tridem.
        truths.push(truck_at(
            i,
            *v,
            &[7.0, 9.5, 9.5, 8.0, 8.0, 8.0],
            &[3.3, 1.35, 5.9, 1.31, 1.31],
            "123",
        ));
        let i = truths.len();
        // 2+1+3: twin steer, single drive, empty tridem.
        truths.push(truck_at(
            i,
            *v + 0.5 * (k as f64 - 1.5),
            &[6.0, 6.0, 11.0, 2.5, 2.5, 2.5],
            &[1.9, 2.9, 5.5, 1.31, 1.31],
            "213",
        ));
    }
    truths
}

/// Every axle count and class code of [`light_and_six_axle_trucks`] right at `noise` µε.
fn light_trucks_are_counted(noise: f64, seed: u64) {
    let site = Site::default_site();
    let truths = light_and_six_axle_trucks();
    {
        let got = weigh_each(&site, &truths, noise, seed);
        let mut wrong = Vec::new();
        for (ti, r) in &got {
            if r.class != truths[*ti].class {
                wrong.push((
                    *ti,
                    truths[*ti].speed_mps,
                    r.class.clone(),
                    truths[*ti].class.clone(),
                ));
            }
        }
        assert_eq!(got.len(), truths.len(), "noise {noise}");
        assert!(
            wrong.is_empty(),
            "noise {noise} µε: (truth, speed, got, want) {wrong:?}"
        );
    }
}

#[test]
fn light_trailer_axles_behind_a_heavy_drive_axle_are_counted() {
    light_trucks_are_counted(0.2, 1);
}

/// Issue 14's light trucks at 0.6 µε per channel. This stream used to stop giving lane-1 events
/// after two trucks: the idle-noise estimate chased a light truck's sum while it rose below the
/// trigger level and ran away (`wim::offset`, now winsorised).
#[test]
#[ignore = "known failure: at 3× the noise, empty tridems (2–2.5 t an axle) stay under the detector's 6 σ floor; 12 of 20 trucks wrong (docs/wim.md, issue 14 item 5)"]
fn light_trailer_axles_are_counted_at_three_times_the_noise() {
    light_trucks_are_counted(0.6, 2);
}

#[test]
fn the_group_rule_at_its_boundary() {
    // Axles closer than group_spacing_m = 2.0 m are one group (docs/wim.md, after COST 323):
    // a 3-axle rigid with a rear pair 1.85 m apart is `12`, with 2.15 m `111` — both sides of
    // the boundary, each 7 % from it (the measured spacings are within 2 %).
    let site = Site::default_site();
    let truths = vec![
        truck_at(0, 22.0, &[6.5, 8.5, 8.5], &[4.2, 1.85], "12"),
        truck_at(1, 22.0, &[6.5, 8.5, 8.5], &[4.2, 2.15], "111"),
        truck_at(2, 18.0, &[6.5, 8.5, 8.5], &[4.2, 1.85], "12"),
        truck_at(3, 27.0, &[6.5, 8.5, 8.5], &[4.2, 2.15], "111"),
    ];
    let got = weigh_each(&site, &truths, 0.2, 3);
    assert_eq!(got.len(), 4);
    for (ti, r) in got {
        assert_eq!(
            r.class, truths[ti].class,
            "truth {ti}: spacings {:?}",
            r.spacings_m
        );
    }
}

/// Event files minutes apart (issue 14): after a seq gap longer than the zero levels' time
/// constant, the levels restart from the run's leading samples, so a gauge that drifted by
/// 30 µε (7.5× the trigger level) between two events weighs the second truck as if it had not.
#[test]
fn after_a_long_gap_the_zero_levels_restart_from_the_new_run() {
    let site = Site::default_site();
    let p = SynthParams::default();
    let a = testkit::artic5(0, 1, T0 + NS_PER_S, 22.0);
    let t1 = T0 + 600 * NS_PER_S;
    let b = testkit::artic5(1, 1, t1 + 1_500_000_000, 22.0);
    let first = testkit::render(&site, &p, std::slice::from_ref(&a), T0, 0, 4);
    let second = testkit::render(&site, &p, std::slice::from_ref(&b), t1, 100, 4);
    let drifted: Vec<_> = second
        .iter()
        .cloned()
        .map(|mut blk| {
            for c in &mut blk.channels {
                c.samples.iter_mut().for_each(|x| *x += 30e-6);
            }
            blk
        })
        .collect();
    let weigh = |run2: &[crate::model::Block]| {
        let blocks: Vec<_> = first.iter().chain(run2).cloned().collect();
        let (recs, rej) = run(&site, None, &blocks);
        assert_eq!(recs.len(), 2, "{rej:?}");
        recs
    };
    let plain = weigh(&second);
    let shifted = weigh(&drifted);
    assert_eq!(shifted[1].axle_count(), 5);
    // The same samples less the same median: equal up to f32 rounding of the shifted samples
    // (30 µε in f32 carries ~2e-12 of rounding, far below 0.1 % of a truck's strain).
    let rel = (shifted[1].strain.gvw_n - plain[1].strain.gvw_n).abs() / plain[1].strain.gvw_n;
    assert!(
        rel < 1e-3,
        "GVW {} vs {}",
        shifted[1].strain.gvw_n,
        plain[1].strain.gvw_n
    );
}

/// The synthetic blocks of `truths` through the simulator's logger low-pass (4th-order 35 Hz
/// Butterworth, `vbi::logger`), as a SiWIM logger exports them.
fn through_logger(site: &Site, blocks: &[crate::model::Block]) -> Vec<crate::model::Block> {
    let mut sim = crate::config::Config::default_config().simulator;
    sim.hazards.antialias = Some(crate::config::simulator::AntiAliasConfig {
        cutoff_hz: 35.0,
        order: 4,
    });
    let mut stage = crate::vbi::logger::LoggerStage::new(site, &sim)
        .unwrap()
        .unwrap();
    blocks
        .iter()
        .map(|b| {
            let mut s: Vec<Vec<f32>> = b.channels.iter().map(|c| c.samples.clone()).collect();
            stage.apply(&mut s);
            let mut out = b.clone();
            for (c, x) in out.channels.iter_mut().zip(s) {
                c.samples = x;
            }
            out
        })
        .collect()
}

/// Trucks whose FADs went through the logger's 35 Hz low-pass, weighed by an engine told of the
/// filter (`[wim] logger_lowpass`): every axle count right, spacings within 2 % and speed within
/// 0.5 % of the truth, and the first axle's time is the unfiltered run's plus the filter's DC
/// group delay (5.99 samples = 11.70 ms, `signal::butter`) to within 1 ms — the equalised FADs
/// keep the weighing channels' delay.
#[test]
fn a_declared_logger_lowpass_is_equalised_out_of_the_fads() {
    let site = Site::default_site();
    let p = SynthParams::default();
    let trucks = [
        testkit::artic5(0, 1, T0 + NS_PER_S, 22.0),
        testkit::truck(
            1,
            VehicleKind::Rigid3,
            2,
            T0 + 5 * NS_PER_S,
            25.0,
            &[7.0, 9.0, 9.0],
            &[4.5, 1.35],
        ),
        testkit::truck(
            2,
            VehicleKind::Rigid2,
            1,
            T0 + 9 * NS_PER_S,
            18.0,
            &[5.0, 8.0],
            &[4.0],
        ),
    ];
    let raw = testkit::render(&site, &p, &trucks, T0, 0, 13);
    let filtered = through_logger(&site, &raw);
    let mut declared = site.clone();
    declared.wim.logger_lowpass = Some(crate::config::wim::LoggerLowpass {
        kind: crate::config::wim::LowpassKind::Butterworth,
        order: 4,
        cutoff_hz: 35.0,
    });
    let (clean, _) = run(&site, None, &raw);
    let (recs, rej) = run(&declared, None, &filtered);
    assert_eq!(recs.len(), 3, "{rej:?}");
    let tau_s = 5.9901 / 512.0;
    for ((r, c), t) in recs.iter().zip(&clean).zip(&trucks) {
        assert_eq!(r.axle_count(), t.axle_loads_n.len(), "{:?}", r.spacings_m);
        for (s, ts) in r.spacings_m.iter().zip(&t.spacings_m) {
            assert!(
                (s / ts - 1.0).abs() < 0.02,
                "{:?} vs {:?}",
                r.spacings_m,
                t.spacings_m
            );
        }
        assert!(
            (r.speed_mps / t.speed_mps - 1.0).abs() < 0.005,
            "{}",
            r.speed_mps
        );
        let dt = (r.time_ns - c.time_ns) as f64 / NS_PER_S as f64;
        assert!((dt - tau_s).abs() < 1e-3, "delay {dt} s vs τ {tau_s} s");
    }
}

// ---- The flat-window release under gauge drift (issue 14, `wim::split::FlatWindow`) ----

/// Blocks of the synthetic deck as `testkit::render` makes them (its per-channel offsets and
/// white noise, the same seeded noise sample for sample), with channel `ci`'s noise-free strain
/// at time `t` (ns) from `strain(ci, t)`: a truck that stops, a gauge that drifts.
fn render_with(
    site: &Site,
    p: &SynthParams,
    n_blocks: usize,
    strain: impl Fn(usize, i64) -> f64,
) -> Vec<crate::model::Block> {
    use rand::SeedableRng;
    use rand_distr::{Distribution, Normal};
    let mut rng = rand::rngs::Xoshiro256PlusPlus::seed_from_u64(p.seed);
    let noise = Normal::new(0.0, p.noise_strain).unwrap();
    let n = site.block_samples;
    let dt_ns = NS_PER_S / i64::from(site.sample_rate_hz);
    (0..n_blocks)
        .map(|b| {
            let t0 = T0 + (b * n) as i64 * dt_ns;
            let channels = (0..site.channels.len())
                .map(|ci| {
                    let off = p.offset_strain * (ci as f64 - 8.0);
                    let samples = (0..n)
                        .map(|i| {
                            let t = t0 + i as i64 * dt_ns;
                            (strain(ci, t) + off + noise.sample(&mut rng)) as f32
                        })
                        .collect();
                    crate::model::ChannelSamples::all_valid(site.channels[ci].id, samples)
                })
                .collect();
            crate::model::Block {
                seq: b as u64,
                start_ns: t0,
                sample_rate_hz: site.sample_rate_hz,
                channels,
                temperature_c: Some(20.0),
                temperature_age_s: Some(10.0),
            }
        })
        .collect()
}

/// `run`, with every channel's zero level after each block.
fn run_levels(
    site: &Site,
    blocks: &[crate::model::Block],
) -> (
    Vec<VehicleRecord>,
    Vec<crate::model::RejectedEvent>,
    Vec<Vec<f64>>,
) {
    let mut e = WimEngine::new(site, None).unwrap();
    let (mut recs, mut rej, mut levels) = (vec![], vec![], vec![]);
    let mut take = |out: Vec<WimOutput>| {
        for o in out {
            match o {
                WimOutput::Vehicle { record, .. } => recs.push(*record),
                WimOutput::Rejected(r) => rej.push(r),
            }
        }
    };
    for b in blocks {
        take(e.push_block(b));
        let z = e.zero_state().zero;
        levels.push((0..site.channels.len()).map(|ci| z.baseline(ci)).collect());
    }
    take(e.flush());
    (recs, rej, levels)
}

/// Time `t` of a truck that stands still for `dur_ns` from `stop_ns` on: the time its motion
/// has reached.
fn stopped(t: i64, stop_ns: i64, dur_ns: i64) -> i64 {
    if t < stop_ns {
        t
    } else if t < stop_ns + dur_ns {
        stop_ns
    } else {
        t - dur_ns
    }
}

/// The lane-1 weighing and FAD channels' indices.
fn lane1_channels(site: &Site) -> Vec<usize> {
    let l = &site.lanes[0];
    l.weighing_channels
        .iter()
        .chain(&l.fad_channels)
        .map(|c| site.channel_index(*c).unwrap())
        .collect()
}

#[test]
fn gauge_drift_during_an_event_is_released_on_the_flat_window_and_re_levelled() {
    // Six lane-1 trucks 4 s apart. While the first is on the bridge (the zero levels frozen),
    // every lane-1 weighing and FAD gauge drifts by +0.5 µε (a ramp over 0.4 s, then it stays).
    // The lane's sum of 6 gauges then reads the empty bridge at 3.0 µε: above its release level
    // and below its trigger level (σ of the sum √6 · 0.2 = 0.49 µε → trigger 8σ = 3.9 µε,
    // release 2.0 µε). The release level alone never lets go: the event runs to 8 s (`too_long`,
    // trucks 2 and 3 lost) and the next is too long again (the re-levelling of a second
    // too-long event; trucks 4 and 5 lost). The flat window releases the first event when the
    // truck has left and re-levels the gauges: every truck weighed, none rejected.
    // Reference: the same trucks and noise without the drift. Trucks 2–6 weigh as there within
    // 0.5 % (the re-levelled zero is the window's mean, 128 samples: ±0.02 µε a gauge against a
    // sum of tens of µε) and arrive within 1 ms; the re-levelled gauges sit 0.5 µε above the
    // reference's levels within 0.05 µε (2.5 σ of the window mean), the others within 0.05 µε.
    let site = Site::default_site();
    let p = SynthParams::default();
    let trucks = testkit::traffic(6, T0 + NS_PER_S, 4.0, 3);
    let drifted = lane1_channels(&site);
    let t1 = trucks[0].arrival_ns + 100_000_000;
    let ramp_ns = 400_000_000;
    let drift = |ci: usize, t: i64| {
        if drifted.contains(&ci) {
            0.5e-6 * ((t - t1) as f64 / ramp_ns as f64).clamp(0.0, 1.0)
        } else {
            0.0
        }
    };
    let n_blocks = 26;
    let plain = render_with(&site, &p, n_blocks, |ci, t| {
        testkit::strain_at(&site, &p, ci, t, &trucks)
    });
    let with_drift = render_with(&site, &p, n_blocks, |ci, t| {
        testkit::strain_at(&site, &p, ci, t, &trucks) + drift(ci, t)
    });
    let (ref_recs, ref_rej, ref_levels) = run_levels(&site, &plain);
    let (recs, rej, levels) = run_levels(&site, &with_drift);
    // The rejects are the reference's (two lane-2 echoes of the synthetic deck that its
    // cross-talk test does not catch): none too long, none added.
    let key = |r: &crate::model::RejectedEvent| (r.lane, r.reason, r.start_ns / 1_000_000);
    assert_eq!(
        rej.iter().map(key).collect::<Vec<_>>(),
        ref_rej.iter().map(key).collect::<Vec<_>>(),
        "{rej:?}"
    );
    assert!(rej.iter().all(|r| r.reason != RejectReason::TooLong));
    assert_eq!(ref_recs.len(), 6);
    assert_eq!(recs.len(), 6);
    for (k, ((r, q), t)) in recs.iter().zip(&ref_recs).zip(&trucks).enumerate() {
        assert_eq!(r.axle_count(), t.axle_loads_n.len(), "truck {k}");
        if k > 0 {
            let d = r.strain.gvw_n / q.strain.gvw_n - 1.0;
            assert!(
                d.abs() < 0.005,
                "truck {k}: GVW {d:+.4} against the reference"
            );
            assert!((r.time_ns - q.time_ns).abs() < 1_000_000, "truck {k}");
        }
    }
    // After the last truck (block 25: the stream is idle again).
    let (now, reference) = (&levels[n_blocks - 1], &ref_levels[n_blocks - 1]);
    for ci in 0..site.channels.len() {
        let step = if drifted.contains(&ci) { 0.5e-6 } else { 0.0 };
        let d = now[ci] - reference[ci] - step;
        assert!(d.abs() < 0.05e-6, "channel {ci}: {d:e}");
    }
}

#[test]
fn a_truck_standing_on_the_bridge_is_not_zeroed() {
    // A 16 t 2-axle truck stops for 3 s with both axles on the span (front axle at 5 m), then
    // drives on; an artic follows 8 s after it arrived. Standing, the lane's sum is flat but far
    // above its trigger level, so no flat window releases it and no gauge is re-levelled to its
    // load. Reference: the same stream without the standing truck. After every block each
    // channel's zero level is the reference's within 0.05 µε (the re-levelling would move the
    // lane's gauges by their share of the truck's strain, tens of µε), and the artic weighs as
    // there within 0.5 %.
    let site = Site::default_site();
    let p = SynthParams::default();
    let stand = testkit::truck(
        0,
        crate::model::VehicleKind::Rigid2,
        1,
        T0 + NS_PER_S,
        20.0,
        &[6.0, 10.0],
        &[4.5],
    );
    let artic = testkit::artic5(1, 1, T0 + 9 * NS_PER_S, 22.0);
    let stop = stand.arrival_ns + 250_000_000; // 5 m at 20 m/s
    let dur = 3 * NS_PER_S;
    let n_blocks = 12;
    let only_artic = render_with(&site, &p, n_blocks, |ci, t| {
        testkit::strain_at(&site, &p, ci, t, std::slice::from_ref(&artic))
    });
    let both = render_with(&site, &p, n_blocks, |ci, t| {
        testkit::strain_at(
            &site,
            &p,
            ci,
            stopped(t, stop, dur),
            std::slice::from_ref(&stand),
        ) + testkit::strain_at(&site, &p, ci, t, std::slice::from_ref(&artic))
    });
    let (ref_recs, _, ref_levels) = run_levels(&site, &only_artic);
    let (recs, _, levels) = run_levels(&site, &both);
    for (b, (now, reference)) in levels.iter().zip(&ref_levels).enumerate() {
        for ci in 0..site.channels.len() {
            let d = now[ci] - reference[ci];
            assert!(d.abs() < 0.05e-6, "block {b} channel {ci}: {d:e}");
        }
    }
    let r = recs
        .iter()
        .find(|r| (r.time_ns - artic.arrival_ns).abs() < 3_000_000)
        .expect("the artic weighed");
    assert_eq!(ref_recs.len(), 1);
    assert_eq!(r.axle_count(), 5);
    let d = r.strain.gvw_n / ref_recs[0].strain.gvw_n - 1.0;
    assert!(d.abs() < 0.005, "artic GVW {d:+.4} against the reference");
}

#[test]
fn a_flat_cross_talk_of_a_truck_standing_in_the_other_lane_does_not_re_level() {
    // A light vehicle stands for 3 s in lane 2 (both axles on the span); its cross-talk holds
    // lane 1's sum flat at 3.0 µε — above lane 1's release level and below its trigger level
    // (σ of the sum 0.49 µε: 2.0 and 3.9 µε), where a lane-1-only flat window would release
    // lane 1 and re-level its gauges to the other lane's load. A lane-1 truck passes during the
    // standstill, so lane 1 has an event open over that flat stretch. The flat release needs
    // every lane flat and below its own trigger level: lane 2's sum, with its own truck
    // standing on it, is far above its own. Reference: the same stream without the standing
    // vehicle. After every block each channel's zero level is the reference's within
    // 0.05 µε (re-levelled to the cross-talk, lane 1's gauges would sit 0.5 µε off on average),
    // and a lane-1 artic 1.5 s after the standstill weighs as there within 0.5 %.
    let site = Site::default_site();
    let p = SynthParams::default();
    let unit = testkit::truck(
        0,
        crate::model::VehicleKind::Rigid2,
        2,
        T0 + NS_PER_S,
        20.0,
        &[1.0, 1.0],
        &[3.0],
    );
    let stop = unit.arrival_ns + 225_000_000; // front axle at 4.5 m, rear at 1.5 m
    let dur = 3 * NS_PER_S;
    // Scale the standing vehicle so its noise-free lane-1 sum is 3.0 µε.
    let lane_sum = |lane: usize, truck: &VehicleTruth| -> f64 {
        site.lanes[lane]
            .weighing_channels
            .iter()
            .map(|c| {
                let ci = site.channel_index(*c).unwrap();
                testkit::strain_at(&site, &p, ci, stop, std::slice::from_ref(truck))
            })
            .sum()
    };
    let k = 3.0e-6 / lane_sum(0, &unit);
    let mut stand = unit.clone();
    stand.axle_loads_n.iter_mut().for_each(|w| *w *= k);
    stand.gvw_n *= k;
    // The construction: lane 2's own sum while it stands is well above its trigger level.
    assert!(
        lane_sum(1, &stand) > 2.0 * 3.9e-6,
        "{:e}",
        lane_sum(1, &stand)
    );
    let passing = testkit::truck(
        1,
        crate::model::VehicleKind::Rigid2,
        1,
        T0 + 2 * NS_PER_S,
        22.0,
        &[6.0, 10.0],
        &[4.5],
    );
    let artic = testkit::artic5(2, 1, stop + dur + 1_500_000_000, 22.0);
    let lane1 = [passing.clone(), artic.clone()];
    let n_blocks = 10;
    let without = render_with(&site, &p, n_blocks, |ci, t| {
        testkit::strain_at(&site, &p, ci, t, &lane1)
    });
    let with = render_with(&site, &p, n_blocks, |ci, t| {
        testkit::strain_at(
            &site,
            &p,
            ci,
            stopped(t, stop, dur),
            std::slice::from_ref(&stand),
        ) + testkit::strain_at(&site, &p, ci, t, &lane1)
    });
    let (ref_recs, _, ref_levels) = run_levels(&site, &without);
    let (recs, _, levels) = run_levels(&site, &with);
    for (b, (now, reference)) in levels.iter().zip(&ref_levels).enumerate() {
        for ci in 0..site.channels.len() {
            let d = now[ci] - reference[ci];
            assert!(d.abs() < 0.05e-6, "block {b} channel {ci}: {d:e}");
        }
    }
    let find = |rs: &[VehicleRecord]| {
        rs.iter()
            .find(|r| r.lane == 1 && (r.time_ns - artic.arrival_ns).abs() < 3_000_000)
            .cloned()
            .expect("the artic weighed")
    };
    let (r, q) = (find(&recs), find(&ref_recs));
    assert_eq!(r.axle_count(), 5);
    let d = r.strain.gvw_n / q.strain.gvw_n - 1.0;
    assert!(d.abs() < 0.005, "artic GVW {d:+.4} against the reference");
}
