//! The chain simulate → calibrate → weigh → match-to-truth, written once.
//!
//! The daemon (first-start calibration, truth ids of simulated vehicles), the studies,
//! `calibrate`, `evaluate` and `analyze` all play traffic through the same steps; this room
//! holds them so that each is written, and each tolerance stated, in one place:
//!
//! * **simulate** — [`simulate_vehicles`]: a [`Simulator`] of a list of known vehicles that stops
//!   a stated tail after the last one; [`record`]: its items as blocks and truths;
//! * **weigh** — [`weigh_each`]: blocks through a [`WimEngine`] (push_block, then flush), every
//!   output handed on in order, with an early stop; [`weigh`] (blocks) and [`play`] (source
//!   items, truths collected on the way) gather the records, signals and rejects ([`Weighed`]);
//! * **match** — [`match_truth`]: records to truths by lane and time within
//!   [`MATCH_TOLERANCE_NS`] (0.2 s), nearest first, one to one; [`match_keys`] on bare
//!   (lane, time) keys. Both are `wim::evaluate::pair_by_lane_and_time`, the house's one pairing
//!   (the wim room needs it itself to score records against reference trucks);
//! * **calibrate** — [`calibrate`]: influence lines from blocks of trucks of known loads (the
//!   engine run twice, matched to the trucks, handed to `wim::calibrate`'s fit);
//!   [`calibrate_campaign`]: the same fit from a real campaign (static loads and pass windows,
//!   no ground truth), with each pass's residual and the leave-one-out COST 323 classes;
//!   [`calibrate_vehicles`] and [`simulated_calibration`] simulate the trucks first;
//! * **analyse** — [`analysis_for`]: one event's analysis with the empty bridge's first frequency
//!   from the simulator's beam ([`first_frequency_hz`]), so that `analysis` builds no model.
//!
//! Imports go one way: the harness uses `vbi`, `wim` and `analysis`; none of them uses it. It is
//! part of the numeric core: synchronous, deterministic for a seed, no I/O, and the clock is
//! passed in (a calibration's `created` stamp is the caller's wall time, never read here).

use std::borrow::Borrow;
use std::ops::ControlFlow;

use crate::analysis::{AnalysisError, EventAnalysis};
use crate::config::{SimulatorConfig, Site};
use crate::model::{
    Block, EventSignals, NS_PER_S, RejectedEvent, SourceItem, VehicleRecord, VehicleTruth,
};
use crate::vbi::VbiError;
use crate::vbi::beam::Beam;
use crate::vbi::damage::DamageSchedule;
use crate::vbi::sim::Simulator;
use crate::vbi::traffic::calibration_run;
use crate::wim::calibrate::{
    CalibrationMethod, PassSpan, TruckPass, cross_talk_ratios, fit_lines, speed_calibration,
    transverse_shares,
};
use crate::wim::campaign::{
    Campaign, CampaignClasses, CampaignReport, PassErrors, PassReport, Selected,
};
use crate::wim::cost323::{self, Criterion, EnvironmentalConditions, TestPlan};
use crate::wim::evaluate::pair_by_lane_and_time;
use crate::wim::{Calibration, WimEngine, WimError, WimOutput};

pub(crate) use crate::wim::evaluate::MATCH_TOLERANCE_NS;

#[cfg(test)]
mod tests;

/// What can stop a harness run.
#[derive(Debug, thiserror::Error)]
pub enum HarnessError {
    #[error("simulator: {0}")]
    Vbi(#[from] VbiError),
    #[error("weighing: {0}")]
    Wim(#[from] WimError),
}

/// A simulator of `vehicles` (in arrival order, each in its lane) with sensor noise seeded by
/// `seed` under `damage`, on the site's road, stopping `tail_ns` after the last arrival (after
/// the start, with no vehicle).
pub fn simulate_vehicles(
    site: &Site,
    sim: &SimulatorConfig,
    seed: u64,
    vehicles: Vec<VehicleTruth>,
    damage: DamageSchedule,
    tail_ns: i64,
) -> Result<Simulator<std::vec::IntoIter<VehicleTruth>>, VbiError> {
    let start_ns = sim.environment.start_unix_s * NS_PER_S;
    let last = vehicles.last().map_or(start_ns, |t| t.arrival_ns);
    Ok(Simulator::new(site, sim, seed, vehicles.into_iter(), damage)?.until_ns(last + tail_ns))
}

/// A played stream kept in memory: its blocks and truths (temperatures dropped).
#[derive(Debug, Clone, Default)]
pub struct Recording {
    pub blocks: Vec<Block>,
    pub truths: Vec<VehicleTruth>,
}

/// Collect `items` (a simulator's, a recording's) into blocks and truths.
pub fn record(items: impl IntoIterator<Item = SourceItem>) -> Recording {
    let mut out = Recording::default();
    for item in items {
        match item {
            SourceItem::Block(b) => out.blocks.push(b),
            SourceItem::Truth(t) => out.truths.push(t),
            SourceItem::Temperature(_) => {}
        }
    }
    out
}

/// Whether a weighing run keeps each record's event signals (a calibration and an analysis need
/// them; a long run that only counts records would hold megabytes per hour).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Signals {
    Keep,
    Drop,
}

/// What a weighing run made.
#[derive(Debug, Clone, Default)]
pub struct Weighed {
    /// The weighed vehicles, in the engine's output order.
    pub records: Vec<VehicleRecord>,
    /// Each record's event signals (same index) with [`Signals::Keep`]; empty with `Drop`.
    pub signals: Vec<EventSignals>,
    /// The events the engine rejected.
    pub rejected: Vec<RejectedEvent>,
    /// The truths the stream carried ([`play`]; empty for [`weigh`]).
    pub truths: Vec<VehicleTruth>,
    /// Blocks weighed.
    pub blocks: u64,
}

impl Weighed {
    fn absorb(&mut self, output: WimOutput, keep: Signals) {
        match output {
            WimOutput::Vehicle { record, signals } => {
                self.records.push(*record);
                if keep == Signals::Keep {
                    self.signals.push(*signals);
                }
            }
            WimOutput::Rejected(r) => self.rejected.push(r),
        }
    }
}

/// Push `blocks` in order through `engine`, then flush it, handing every output to `each` in
/// order. Stops at once (without flushing) when `each` breaks, and says so.
pub fn weigh_each<B: Borrow<Block>>(
    engine: &mut WimEngine,
    blocks: impl IntoIterator<Item = B>,
    mut each: impl FnMut(WimOutput) -> ControlFlow<()>,
) -> ControlFlow<()> {
    for b in blocks {
        for o in engine.push_block(b.borrow()) {
            each(o)?;
        }
    }
    for o in engine.flush() {
        each(o)?;
    }
    ControlFlow::Continue(())
}

/// `blocks` weighed by an engine for `site` with `calibration` (`None`: theoretical lines).
pub fn weigh(
    site: &Site,
    calibration: Option<Calibration>,
    blocks: &[Block],
    keep: Signals,
) -> Result<Weighed, WimError> {
    let mut engine = WimEngine::new(site, calibration)?;
    let mut out = Weighed {
        blocks: blocks.len() as u64,
        ..Weighed::default()
    };
    let _ = weigh_each(&mut engine, blocks, |o| {
        out.absorb(o, keep);
        ControlFlow::Continue(())
    });
    Ok(out)
}

/// `items` (a simulator's, a recording's) played through an engine for `site` with
/// `calibration`: every item handed to [`WimEngine::push_item`] as it comes (blocks weighed,
/// temperature readings kept for the blocks after them), truths collected, then the flush.
pub fn play(
    site: &Site,
    calibration: Option<Calibration>,
    items: impl IntoIterator<Item = SourceItem>,
    keep: Signals,
) -> Result<Weighed, WimError> {
    let mut engine = WimEngine::new(site, calibration)?;
    let mut out = Weighed::default();
    for item in items {
        for o in engine.push_item(&item) {
            out.absorb(o, keep);
        }
        match item {
            SourceItem::Block(_) => out.blocks += 1,
            SourceItem::Truth(t) => out.truths.push(t),
            SourceItem::Temperature(_) => {}
        }
    }
    for o in engine.flush() {
        out.absorb(o, keep);
    }
    Ok(out)
}

/// Pairs of (record index, truth index): the same vehicle by lane and time, within
/// [`MATCH_TOLERANCE_NS`] of its arrival, nearest first; each record and truth is used at most
/// once. Sorted by record index.
pub fn match_truth(records: &[VehicleRecord], truths: &[VehicleTruth]) -> Vec<(usize, usize)> {
    let r: Vec<(u8, i64)> = records.iter().map(|r| (r.lane, r.time_ns)).collect();
    let t: Vec<(u8, i64)> = truths.iter().map(|t| (t.lane, t.arrival_ns)).collect();
    match_keys(&r, &t)
}

/// [`match_truth`] on bare (lane, time ns) keys, for callers that keep only those.
pub fn match_keys(records: &[(u8, i64)], truths: &[(u8, i64)]) -> Vec<(usize, usize)> {
    pair_by_lane_and_time(records, truths, MATCH_TOLERANCE_NS)
}

/// Influence lines for every lane that has trucks, from `blocks` of trucks whose loads and
/// spacings are `truths`. Pass 1 weighs the blocks with the theoretical lines, matches the
/// records to the trucks and fixes each lane's effective FAD distance
/// (`wim::calibrate::speed_calibration`); pass 2 weighs them again with those distances,
/// matches again and fits the lines (`wim::calibrate::fit_lines`).
pub fn calibrate(
    site: &Site,
    blocks: &[Block],
    truths: &[VehicleTruth],
    method: CalibrationMethod,
    created: &str,
) -> Result<Calibration, WimError> {
    let first = weigh(site, None, blocks, Signals::Drop)?;
    let usable: Vec<&VehicleRecord> = match_truth(&first.records, truths)
        .into_iter()
        .map(|(r, t)| (&first.records[r], &truths[t]))
        .filter(|(r, t)| r.axle_count() == t.axle_loads_n.len())
        .map(|(r, _)| r)
        .collect();
    let ratios: Vec<(u8, f64)> = match_truth(&first.records, truths)
        .into_iter()
        .map(|(r, t)| (&first.records[r], &truths[t]))
        .filter(|(r, t)| r.axle_count() == t.axle_loads_n.len())
        .map(|(r, t)| (r.lane, t.speed_mps / r.speed_mps))
        .collect();
    let mut speed = speed_calibration(site, &ratios, method, created)?;
    with_transverse(site, blocks, &usable, &mut speed);
    let second = weigh(site, Some(speed.clone()), blocks, Signals::Keep)?;
    let passes: Vec<TruckPass> = match_truth(&second.records, truths)
        .into_iter()
        .map(|(r, t)| TruckPass::of_truth(&second.records[r], &second.signals[r], &truths[t]))
        .collect();
    fit_lines(site, &passes, &speed, method, created)
}

/// Pass 1's transverse factors (`wim::calibrate::transverse_shares`) over the spans of the
/// `usable` records, into the lanes of `speed` that share weighing gauges: pass 2 then weighs
/// each lane on its separated response and fits its line to it. Likewise the cross-talk
/// ratios between lanes with disjoint gauges (`wim::calibrate::cross_talk_ratios`), which the
/// engine uses to take another lane's vehicle out of a lane's sum.
fn with_transverse(
    site: &Site,
    blocks: &[Block],
    usable: &[&VehicleRecord],
    speed: &mut Calibration,
) {
    let spans: Vec<PassSpan> = usable.iter().map(|r| PassSpan::of(site, r)).collect();
    for (lane, shares) in transverse_shares(site, blocks, &spans) {
        if let Some(l) = speed.lanes.iter_mut().find(|l| l.lane == lane) {
            l.transverse = shares;
        }
    }
    for (lane, ratios) in cross_talk_ratios(site, blocks, &spans) {
        if let Some(l) = speed.lanes.iter_mut().find(|l| l.lane == lane) {
            l.cross_talk = ratios;
        }
    }
}

/// A campaign calibration: the calibration and its report.
#[derive(Debug, Clone, PartialEq)]
pub struct CampaignCalibration {
    pub calibration: Calibration,
    pub report: CampaignReport,
}

/// Blocks up to `until_ns` (the recording is in time order): what an engine needs to weigh the
/// vehicles that arrived before then.
fn blocks_until(blocks: &[Block], until_ns: i64) -> &[Block] {
    &blocks[..blocks.partition_point(|b| b.start_ns <= until_ns)]
}

/// The record of `weighed` that is the vehicle at (`lane`, `time_ns`), within
/// [`MATCH_TOLERANCE_NS`].
fn same_vehicle(records: &[VehicleRecord], lane: u8, time_ns: i64) -> Option<&VehicleRecord> {
    let keys: Vec<(u8, i64)> = records.iter().map(|r| (r.lane, r.time_ns)).collect();
    match_keys(&keys, &[(lane, time_ns)])
        .first()
        .map(|&(r, _)| &records[r])
}

/// Calibration from a real campaign (docs/calibration.md): `blocks` of the campaign's
/// recordings, `campaign` its trucks and pass windows. No ground truth: each pass is the
/// engine's record in the window (its arrival, speed and temperature measured), checked against
/// the truck ([`Campaign::select`]). Pass 1 (theoretical lines) → the lanes' FAD distances from
/// the trucks' static over measured wheelbases (`wim::calibrate::speed_calibration`); pass 2 →
/// the lines and the speed/temperature factor (`wim::calibrate::fit_lines`, the simulator's fit);
/// then every used pass weighed with that calibration (residuals) and with one fitted without it
/// (leave-one-out, its lane only, the FAD distances kept), both classified by COST 323.
pub fn calibrate_campaign(
    site: &Site,
    blocks: &[Block],
    campaign: &Campaign,
    method: CalibrationMethod,
    created: &str,
) -> Result<CampaignCalibration, WimError> {
    let first = weigh(site, None, blocks, Signals::Drop)?;
    let (sel1, left1) = campaign.select(&first.records);
    let ratios: Vec<(u8, f64)> = sel1
        .iter()
        .map(|s| {
            let r = &first.records[s.record];
            let t = campaign.truck_of(s.window);
            (
                r.lane,
                t.spacings_m.iter().sum::<f64>() / r.spacings_m.iter().sum::<f64>(),
            )
        })
        .filter(|(_, x)| x.is_finite())
        .collect();
    if ratios.is_empty() {
        let why: Vec<String> = left1
            .iter()
            .map(|l| format!("{}: {}", campaign.windows[l.window].entry, l.reason))
            .collect();
        return Err(WimError::Campaign(format!(
            "no pass of the campaign was found in the recordings: {}",
            why.join("; ")
        )));
    }
    let mut speed = speed_calibration(site, &ratios, method, created)?;
    let usable: Vec<&VehicleRecord> = sel1.iter().map(|s| &first.records[s.record]).collect();
    with_transverse(site, blocks, &usable, &mut speed);
    let second = weigh(site, Some(speed.clone()), blocks, Signals::Keep)?;
    let (sel, left) = campaign.select(&second.records);
    let pass_of = |s: &Selected| {
        let t = campaign.truck_of(s.window);
        TruckPass {
            record: &second.records[s.record],
            signals: &second.signals[s.record],
            axle_loads_n: &t.axle_loads_n,
            spacings_m: &t.spacings_m,
        }
    };
    let passes: Vec<TruckPass> = sel.iter().map(pass_of).collect();
    let cal = fit_lines(site, &passes, &speed, method, created)?;
    // Residuals: every used pass weighed with the calibration.
    let third = weigh(site, Some(cal.clone()), blocks, Signals::Drop)?;
    let tail_ns = ((site.wim.max_event_s + 2.0) * NS_PER_S as f64) as i64;
    let mut reports = Vec::new();
    let (mut loo_err, mut in_err): (Vec<PassErrors>, Vec<PassErrors>) = (Vec::new(), Vec::new());
    for (k, s) in sel.iter().enumerate() {
        let w = &campaign.windows[s.window];
        let truck = campaign.truck_of(s.window);
        let r = &second.records[s.record];
        let residual = same_vehicle(&third.records, r.lane, r.time_ns)
            .and_then(|x| PassErrors::of(&x.strain.axle_loads_n, truck));
        // Leave-one-out: the lane's other passes.
        let others: Vec<TruckPass> = passes
            .iter()
            .enumerate()
            .filter(|(j, p)| *j != k && p.record.lane == r.lane)
            .map(|(_, p)| *p)
            .collect();
        let (loo, note) = if others.is_empty() {
            (
                None,
                Some("no other pass in the lane to fit without it".to_string()),
            )
        } else {
            match fit_lines(site, &others, &speed, method, created) {
                Err(e) => (None, Some(format!("the fit without it failed: {e}"))),
                Ok(c) => {
                    let part = blocks_until(blocks, r.time_ns + tail_ns);
                    let wd = weigh(site, Some(c), part, Signals::Drop)?;
                    match same_vehicle(&wd.records, r.lane, r.time_ns) {
                        None => (None, Some("not weighed again without it".to_string())),
                        Some(x) => match PassErrors::of(&x.strain.axle_loads_n, truck) {
                            None => (
                                None,
                                Some(format!("weighed with {} axles without it", x.axle_count())),
                            ),
                            e => (e, None),
                        },
                    }
                }
            }
        };
        if let Some(e) = &residual {
            in_err.push(e.clone());
        }
        if let Some(e) = &loo {
            loo_err.push(e.clone());
        }
        reports.push(PassReport {
            entry: w.entry.clone(),
            truck: truck.name.clone(),
            lane: r.lane,
            time: Some(crate::model::time::rfc3339(r.time_ns)),
            used: true,
            reason: None,
            speed_mps: Some(r.speed_mps),
            temperature_c: r.temperature_c,
            axles: Some(r.axle_count()),
            residual,
            leave_one_out: loo,
            leave_one_out_note: note,
        });
    }
    for l in &left {
        let w = &campaign.windows[l.window];
        let r = l.record.map(|i| &second.records[i]);
        reports.push(PassReport {
            entry: w.entry.clone(),
            truck: campaign.truck_of(l.window).name.clone(),
            lane: w.lane,
            time: r.map(|r| crate::model::time::rfc3339(r.time_ns)),
            used: false,
            reason: Some(l.reason.clone()),
            speed_mps: r.map(|r| r.speed_mps),
            temperature_c: r.and_then(|r| r.temperature_c),
            axles: r.map(|r| r.axle_count()),
            residual: None,
            leave_one_out: None,
            leave_one_out_note: None,
        });
    }
    let mut trucks: Vec<usize> = sel
        .iter()
        .map(|s| campaign.windows[s.window].truck)
        .collect();
    trucks.sort();
    trucks.dedup();
    let times: Vec<i64> = sel
        .iter()
        .map(|s| second.records[s.record].time_ns)
        .collect();
    let plan = campaign.plan_for(trucks.len());
    let environment = campaign.environment_for(&times);
    let report = CampaignReport {
        campaign: campaign.name.clone(),
        plan,
        environment,
        used: sel.len(),
        left_out: left.len(),
        passes: reports,
        leave_one_out: classes(&loo_err, plan, environment),
        in_sample: classes(&in_err, plan, environment),
    };
    Ok(CampaignCalibration {
        calibration: cal,
        report,
    })
}

/// COST 323 classes of pass errors (gross weight, groups, single axles).
pub fn classes(
    errors: &[PassErrors],
    plan: TestPlan,
    env: EnvironmentalConditions,
) -> CampaignClasses {
    let gross: Vec<f64> = errors.iter().map(|e| e.gross_pct).collect();
    let groups: Vec<f64> = errors.iter().flat_map(|e| e.groups_pct.clone()).collect();
    let singles: Vec<f64> = errors
        .iter()
        .flat_map(|e| e.single_axles_pct.clone())
        .collect();
    let c = |k: Criterion, e: &[f64]| cost323::classify(k, e, plan, env).ok();
    CampaignClasses {
        gross_weight: c(Criterion::GrossWeight, &gross),
        group_of_axles: c(Criterion::GroupOfAxles, &groups),
        single_axle: c(Criterion::SingleAxle, &singles),
    }
}

/// Influence lines (matrix method) from `vehicles` of known loads crossing the site's road on the
/// healthy bridge, simulated with noise seed `seed` until `tail_ns` after the last one. Lanes
/// without a vehicle stay uncalibrated.
pub fn calibrate_vehicles(
    site: &Site,
    sim: &SimulatorConfig,
    seed: u64,
    vehicles: Vec<VehicleTruth>,
    tail_ns: i64,
    created: &str,
) -> Result<Calibration, HarnessError> {
    let played = simulate_vehicles(site, sim, seed, vehicles, DamageSchedule::new(&[]), tail_ns)?;
    let rec = record(played);
    Ok(calibrate(
        site,
        &rec.blocks,
        &rec.truths,
        CalibrationMethod::Matrix,
        created,
    )?)
}

/// Influence lines from a simulated calibration run of `n` known trucks on a healthy bridge
/// (what `bridgewatch simulate --calibration N` followed by `bridgewatch calibrate` does, in
/// memory). `created_ns` stamps the calibration (the caller's clock).
pub fn simulated_calibration(
    site: &Site,
    sim: &SimulatorConfig,
    n: usize,
    seed: u64,
    created_ns: i64,
) -> Result<Calibration, HarnessError> {
    let trucks = calibration_run(site, sim, n, seed);
    let created = crate::model::time::rfc3339(created_ns);
    calibrate_vehicles(site, sim, seed, trucks, 10 * NS_PER_S, &created)
}

/// The first natural frequency of the site's empty bridge, Hz: the first mode of the
/// simulator's beam model (FE, the site's damping).
pub fn first_frequency_hz(site: &Site) -> Result<f64, AnalysisError> {
    let model = |reason: String| AnalysisError::Site(format!("bridge model: {reason}"));
    let beam = Beam::new(&site.bridge, None).map_err(|e| model(e.to_string()))?;
    let modal = beam
        .modal(1.0, site.bridge.damping_ratio, site.bridge.damping_modes)
        .map_err(|e| model(e.to_string()))?;
    modal
        .frequencies_hz()
        .first()
        .copied()
        .ok_or_else(|| model("no mode".into()))
}

/// The analysis of one event of `site` (`analysis::site::analysis_for` around the model's
/// [`first_frequency_hz`]): the one call of `bridgewatch analyze` and the API.
pub fn analysis_for(
    site: &Site,
    record: &VehicleRecord,
    signals: &EventSignals,
) -> Result<EventAnalysis, AnalysisError> {
    let f1 = first_frequency_hz(site)?;
    crate::analysis::site::analysis_for(site, f1, record, signals)
}
