//! Evaluation of weighed vehicles against ground truth: detection statistics and COST 323.
//!
//! The engine's accuracy is a product figure (issue 3, "How good it must be"), so the harness
//! that measures it belongs to the room: [`evaluate`] takes the records (from a live engine or a
//! database), the truths (from the simulator or a recording) and the rejected events, matches
//! records to truths by lane and arrival time ([`pair_by_lane_and_time`], within
//! [`MATCH_TOLERANCE_NS`]), and reports
//!
//! * detection: trucks in the truth, detected, missed, unmatched records, rejects by reason,
//!   share with the right axle count, speed within 1 %, every spacing within 2 %;
//! * COST 323 (see [`super::cost323`]) for strain B-WIM on gross weight, groups of axles, single
//!   axles and axles of a group, with the error statistics of speed and spacing;
//! * acceleration B-WIM (seed-000 §3): bias (mean relative error) and spread (standard
//!   deviation) of the gross weight, and its COST 323 class for reference.
//!
//! A truth arriving after `truth_until_ns` (still on the bridge when the recording ended) is not
//! counted, and neither is the record matched to it: it is neither detected nor unmatched.
//!
//! The pairing is the room's one time-window matching of weighed events to known passes (a
//! COST 323 test knows its reference trucks only by lane and roughly when they passed); the
//! harness's truth matching (`harness::match_truth`) is the same function with the same
//! tolerance.
//!
//! Weight errors use only matched vehicles whose detected axle count equals the truth's (a
//! vehicle with a missed axle has no axle-by-axle reference; it counts against the detection
//! figure instead). Groups come from the truth's class code, not from the engine's grouping.
//! Pure: no I/O; [`EvaluationReport`] serialises with serde and prints as text.

use super::cost323::{
    self, Criterion, CriterionResult, EnvironmentalConditions, ErrorStats, TestPlan,
};
use crate::model::{G, NS_PER_S, RejectedEvent, VehicleRecord, VehicleTruth, WarningFlags};
use crate::signal::stats::rel_pct;
use serde::Serialize;
use std::collections::BTreeMap;
use std::fmt;

/// Largest |record time − truth arrival| for a record and a known pass to be the same vehicle:
/// 0.2 s, the one matching tolerance of the house (evaluation, calibration, the harness, the
/// daemon's truth ids).
pub const MATCH_TOLERANCE_NS: i64 = NS_PER_S / 5;

/// Pairs of (event index, pass index) of weighed events and known passes, each given as
/// (lane, time ns), matched by lane and time, nearest first within `tolerance_ns`; each event and
/// pass is used at most once. Sorted by event index.
pub fn pair_by_lane_and_time(
    events: &[(u8, i64)],
    passes: &[(u8, i64)],
    tolerance_ns: i64,
) -> Vec<(usize, usize)> {
    let mut cands: Vec<(i64, usize, usize)> = Vec::new();
    for (ri, &(r_lane, r_ns)) in events.iter().enumerate() {
        for (ti, &(t_lane, t_ns)) in passes.iter().enumerate() {
            let dt = (r_ns - t_ns).abs();
            if r_lane == t_lane && dt <= tolerance_ns {
                cands.push((dt, ri, ti));
            }
        }
    }
    cands.sort();
    let mut ru = vec![false; events.len()];
    let mut tu = vec![false; passes.len()];
    let mut out = Vec::new();
    for (_, ri, ti) in cands {
        if !ru[ri] && !tu[ti] {
            ru[ri] = true;
            tu[ti] = true;
            out.push((ri, ti));
        }
    }
    out.sort();
    out
}

/// How to evaluate.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct EvaluateOptions {
    /// Largest |record time − truth arrival| for a match, ns.
    pub match_tolerance_ns: i64,
    /// COST 323 test plan (traffic flow: RR2).
    pub plan: TestPlan,
    /// COST 323 environment (a few hours: I).
    pub environment: EnvironmentalConditions,
    /// Speed counts as right within this relative error (issue 3: 1 %).
    pub speed_tolerance: f64,
    /// Spacings count as right when every one is within this relative error (issue 3: 2 %).
    pub spacing_tolerance: f64,
    /// Truths arriving after this time are ignored, and so are the records matched to them (the
    /// recording ends before they cross).
    pub truth_until_ns: Option<i64>,
    /// The legal limits a "clean" truck keeps within, N (axle, gross): OVERLOAD on a truck
    /// truly over them is right, so only trucks within them count for the flag rates (the
    /// engine's defaults, 11.5 t and 44 t).
    pub legal_axle_n: f64,
    pub legal_gvw_n: f64,
}

impl Default for EvaluateOptions {
    fn default() -> Self {
        Self {
            match_tolerance_ns: MATCH_TOLERANCE_NS,
            plan: TestPlan::RR2,
            environment: EnvironmentalConditions::I,
            speed_tolerance: 0.01,
            spacing_tolerance: 0.02,
            truth_until_ns: None,
            legal_axle_n: 11.5e3 * G,
            legal_gvw_n: 44.0e3 * G,
        }
    }
}

/// Detection statistics.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct DetectionStats {
    /// Vehicles in the truth (within `truth_until_ns`).
    pub trucks_in_truth: usize,
    /// Truths matched by a record.
    pub detected: usize,
    /// Truths no record matched.
    pub missed: usize,
    /// Records that matched no truth (false or mistimed detections).
    pub unmatched_records: usize,
    /// Rejected events by reason.
    pub rejects_by_reason: BTreeMap<String, usize>,
    /// Matched records with the truth's axle count.
    pub axle_count_correct: usize,
    /// Share of the truths with a matched record of the right axle count, %.
    pub axle_count_correct_pct: f64,
    /// Share of the matched records whose speed is within `speed_tolerance`, %.
    pub speed_within_pct: f64,
    /// Share of the matched records with the right axle count whose spacings are all within
    /// `spacing_tolerance`, %.
    pub spacings_within_pct: f64,
    /// Share of the matched records with the truth's class code, %.
    pub class_correct_pct: f64,
}

/// COST 323 results for one weighing method.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct WeightReport {
    pub gross_weight: Option<CriterionResult>,
    pub group_of_axles: Option<CriterionResult>,
    pub single_axle: Option<CriterionResult>,
    pub axle_of_group: Option<CriterionResult>,
}

/// Bias and spread of acceleration B-WIM (seed-000 reports the mean error per traffic seed).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct AccelerationReport {
    /// Records with an acceleration result among the weight-evaluable ones.
    pub n: usize,
    /// Mean relative gross-weight error, %.
    pub gvw_bias_pct: f64,
    /// Standard deviation of the relative gross-weight error, %.
    pub gvw_spread_pct: f64,
    /// COST 323 on the gross weight (for reference; seed-000 does not claim a class).
    pub gross_weight: Option<CriterionResult>,
}

/// The whole evaluation.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct EvaluationReport {
    pub options: EvaluateOptions,
    pub detection: DetectionStats,
    /// Strain B-WIM.
    pub strain: WeightReport,
    /// Relative speed error, %.
    pub speed_error: Option<ErrorStats>,
    /// Relative error of every axle spacing, %.
    pub spacing_error: Option<ErrorStats>,
    /// Acceleration B-WIM, when records carry it.
    pub acceleration: Option<AccelerationReport>,
    /// First natural frequency from the free vibration after each vehicle (all records).
    pub free_vibration: Option<FrequencyStats>,
    /// Each warning flag's rate on the clean trucks (issue 14's target: each < 1 %).
    pub flags_on_clean: FlagRates,
}

/// The warning flags judged on clean trucks: matched, the right axle count, no
/// `MULTIPLE_PRESENCE` (multiple presence and its `SPLIT` are by design), truly within the
/// legal limits of [`EvaluateOptions`] (`OVERLOAD` on an overloaded truck is right). Every
/// flag but those two and `UNCALIBRATED` (a state of the lane, not a judgement of the vehicle).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct FlagRates {
    /// Clean trucks.
    pub clean: usize,
    /// (flag name, clean trucks with it, % of the clean trucks), in the flags' bit order.
    pub rates: Vec<(&'static str, usize, f64)>,
}

/// The warning flags [`FlagRates`] counts.
pub const JUDGED_FLAGS: [u32; 9] = [
    WarningFlags::NEGATIVE_LOAD,
    WarningFlags::OVERLOAD,
    WarningFlags::POOR_FIT,
    WarningFlags::INVALID_SAMPLES,
    WarningFlags::MISSING_TEMPERATURE,
    WarningFlags::SPEED_MISMATCH,
    WarningFlags::REGULARISED,
    WarningFlags::DEAD_CHANNEL,
    WarningFlags::AXLES_UNCERTAIN,
];

fn flag_rates(
    records: &[VehicleRecord],
    truths: &[VehicleTruth],
    pairs: &[(usize, usize)],
    opts: &EvaluateOptions,
) -> FlagRates {
    let clean: Vec<&VehicleRecord> = pairs
        .iter()
        .map(|&(ri, ti)| (&records[ri], &truths[ti]))
        .filter(|(r, t)| {
            r.axle_count() == t.axle_loads_n.len()
                && !r.flags.has(WarningFlags::MULTIPLE_PRESENCE)
                && t.axle_loads_n.iter().all(|x| *x <= opts.legal_axle_n)
                && t.gvw_n <= opts.legal_gvw_n
        })
        .map(|(r, _)| r)
        .collect();
    let rates = JUDGED_FLAGS
        .iter()
        .map(|&bit| {
            let n = clean.iter().filter(|r| r.flags.has(bit)).count();
            let name = WarningFlags::NAMES
                .iter()
                .find(|(b, _)| *b == bit)
                .map_or("?", |(_, n)| *n);
            (name, n, pct(n, clean.len()))
        })
        .collect();
    FlagRates {
        clean: clean.len(),
        rates,
    }
}

/// Statistics of the records' `free_vibration_hz`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct FrequencyStats {
    /// Records with a frequency.
    pub n: usize,
    /// Records in all.
    pub of: usize,
    pub mean_hz: f64,
    pub std_hz: f64,
}

fn pct(a: usize, b: usize) -> f64 {
    if b == 0 {
        f64::NAN
    } else {
        100.0 * a as f64 / b as f64
    }
}

/// Per-axle relative errors (%) of `measured` against `reference` loads split by the groups of
/// `class` (one digit per group): [groups of ≥ 2 axles (their totals), single axles, axles of a
/// group]. `None` when the class does not cover the loads.
pub fn axle_errors_by_class(
    measured: &[f64],
    reference: &[f64],
    class: &str,
) -> Option<[Vec<f64>; 3]> {
    let mut out: [Vec<f64>; 3] = Default::default();
    let mut k = 0;
    for c in class.chars() {
        let n = c.to_digit(10).unwrap_or(1) as usize;
        if k + n > measured.len() || k + n > reference.len() {
            return None;
        }
        let (m, t) = (&measured[k..k + n], &reference[k..k + n]);
        if n == 1 {
            out[1].push(rel_pct(m[0], t[0]));
        } else {
            out[0].push(rel_pct(m.iter().sum(), t.iter().sum()));
            for (a, b) in m.iter().zip(t) {
                out[2].push(rel_pct(*a, *b));
            }
        }
        k += n;
    }
    Some(out)
}

/// Per-axle errors split by the truth's groups, appended to `out` (see [`axle_errors_by_class`]);
/// the groups the class covers before it runs out of axles.
fn axle_errors(loads: &[f64], truth: &VehicleTruth, out: &mut [Vec<f64>; 3]) {
    let mut k = 0;
    for c in truth.class.chars() {
        let n = c.to_digit(10).unwrap_or(1) as usize;
        if k + n > loads.len() || k + n > truth.axle_loads_n.len() {
            return;
        }
        if let Some(e) = axle_errors_by_class(
            &loads[k..k + n],
            &truth.axle_loads_n[k..k + n],
            &c.to_string(),
        ) {
            for (o, e) in out.iter_mut().zip(e) {
                o.extend(e);
            }
        }
        k += n;
    }
}

/// Evaluate `records` against `truths`; `rejected` only feeds the reject counts.
pub fn evaluate(
    records: &[VehicleRecord],
    truths: &[VehicleTruth],
    rejected: &[RejectedEvent],
    opts: &EvaluateOptions,
) -> EvaluationReport {
    // Match against every truth, then set aside the late truths and the records matched to
    // them: such a record is the vehicle the recording cut off, not a false detection.
    let counted = |t: &VehicleTruth| opts.truth_until_ns.is_none_or(|u| t.arrival_ns <= u);
    let keys_r: Vec<(u8, i64)> = records.iter().map(|r| (r.lane, r.time_ns)).collect();
    let keys_t: Vec<(u8, i64)> = truths.iter().map(|t| (t.lane, t.arrival_ns)).collect();
    let all_pairs = pair_by_lane_and_time(&keys_r, &keys_t, opts.match_tolerance_ns);
    let (pairs, late): (Vec<_>, Vec<_>) = all_pairs
        .into_iter()
        .partition(|&(_, ti)| counted(&truths[ti]));
    let n_truths = truths.iter().filter(|t| counted(t)).count();
    let mut rejects_by_reason = BTreeMap::new();
    for r in rejected {
        *rejects_by_reason.entry(r.reason.to_string()).or_insert(0) += 1;
    }
    let (mut axles_ok, mut speed_ok, mut spacing_ok, mut class_ok) = (0, 0, 0, 0);
    let mut gvw = Vec::new();
    let mut acc_gvw = Vec::new();
    let mut speed = Vec::new();
    let mut spacing = Vec::new();
    let mut axle: [Vec<f64>; 3] = Default::default();
    for &(ri, ti) in &pairs {
        let (r, t) = (&records[ri], &truths[ti]);
        let e_v = rel_pct(r.speed_mps, t.speed_mps);
        speed.push(e_v);
        if e_v.abs() <= 100.0 * opts.speed_tolerance {
            speed_ok += 1;
        }
        if r.class == t.class {
            class_ok += 1;
        }
        if r.axle_count() != t.axle_loads_n.len() {
            continue;
        }
        axles_ok += 1;
        let mut all = true;
        for (a, b) in r.spacings_m.iter().zip(&t.spacings_m) {
            let e = rel_pct(*a, *b);
            spacing.push(e);
            all &= e.abs() <= 100.0 * opts.spacing_tolerance;
        }
        if all {
            spacing_ok += 1;
        }
        gvw.push(rel_pct(r.strain.gvw_n, t.gvw_n));
        axle_errors(&r.strain.axle_loads_n, t, &mut axle);
        if let Some(a) = &r.acceleration {
            acc_gvw.push(rel_pct(a.gvw_n, t.gvw_n));
        }
    }
    let classify =
        |c: Criterion, e: &[f64]| cost323::classify(c, e, opts.plan, opts.environment).ok();
    let [groups, singles, of_group] = &axle;
    let acceleration = ErrorStats::of(&acc_gvw).map(|st| AccelerationReport {
        n: st.n,
        gvw_bias_pct: st.mean_pct,
        gvw_spread_pct: st.std_pct,
        gross_weight: classify(Criterion::GrossWeight, &acc_gvw),
    });
    let matched = pairs.len();
    let fv: Vec<f64> = records.iter().filter_map(|r| r.free_vibration_hz).collect();
    let free_vibration = (fv.len() >= 2).then(|| {
        let m = fv.iter().sum::<f64>() / fv.len() as f64;
        let v = fv.iter().map(|f| (f - m) * (f - m)).sum::<f64>() / (fv.len() - 1) as f64;
        FrequencyStats {
            n: fv.len(),
            of: records.len(),
            mean_hz: m,
            std_hz: v.sqrt(),
        }
    });
    EvaluationReport {
        options: *opts,
        detection: DetectionStats {
            trucks_in_truth: n_truths,
            detected: matched,
            missed: n_truths - matched,
            unmatched_records: records.len() - matched - late.len(),
            rejects_by_reason,
            axle_count_correct: axles_ok,
            axle_count_correct_pct: pct(axles_ok, n_truths),
            speed_within_pct: pct(speed_ok, matched),
            spacings_within_pct: pct(spacing_ok, axles_ok),
            class_correct_pct: pct(class_ok, matched),
        },
        strain: WeightReport {
            gross_weight: classify(Criterion::GrossWeight, &gvw),
            group_of_axles: classify(Criterion::GroupOfAxles, groups),
            single_axle: classify(Criterion::SingleAxle, singles),
            axle_of_group: classify(Criterion::AxleOfGroup, of_group),
        },
        speed_error: ErrorStats::of(&speed),
        spacing_error: ErrorStats::of(&spacing),
        acceleration,
        free_vibration,
        flags_on_clean: flag_rates(records, truths, &pairs, opts),
    }
}

impl EvaluationReport {
    /// The human-readable report (the same as `Display`).
    pub fn to_text(&self) -> String {
        self.to_string()
    }
}

fn criterion_line(
    f: &mut fmt::Formatter<'_>,
    name: &str,
    c: &Option<CriterionResult>,
) -> fmt::Result {
    match c {
        Some(c) => writeln!(
            f,
            "  {name:<16} n={:<5} mean {:+6.2} %  std {:5.2} %  π0 {:.3}  δmin {:5.2} %  class {}",
            c.stats.n,
            c.stats.mean_pct,
            c.stats.std_pct,
            c.pi0,
            c.delta_min_pct,
            c.class.as_deref().unwrap_or("E")
        ),
        None => writeln!(f, "  {name:<16} (too few values)"),
    }
}

fn stats_line(f: &mut fmt::Formatter<'_>, name: &str, s: &Option<ErrorStats>) -> fmt::Result {
    match s {
        Some(s) => writeln!(
            f,
            "  {name:<16} n={:<5} mean {:+6.2} %  std {:5.2} %",
            s.n, s.mean_pct, s.std_pct
        ),
        None => writeln!(f, "  {name:<16} (too few values)"),
    }
}

impl fmt::Display for EvaluationReport {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let d = &self.detection;
        writeln!(f, "Detection")?;
        writeln!(
            f,
            "  trucks in truth {}  detected {}  missed {}  unmatched records {}",
            d.trucks_in_truth, d.detected, d.missed, d.unmatched_records
        )?;
        let rejects: Vec<String> = d
            .rejects_by_reason
            .iter()
            .map(|(k, v)| format!("{k} {v}"))
            .collect();
        writeln!(
            f,
            "  rejects: {}",
            if rejects.is_empty() {
                "none".to_string()
            } else {
                rejects.join(", ")
            }
        )?;
        writeln!(
            f,
            "  axle count right {:.2} % ({})  class right {:.2} %  speed within {} % {:.2} %  spacings within {} % {:.2} %",
            d.axle_count_correct_pct,
            d.axle_count_correct,
            d.class_correct_pct,
            100.0 * self.options.speed_tolerance,
            d.speed_within_pct,
            100.0 * self.options.spacing_tolerance,
            d.spacings_within_pct
        )?;
        writeln!(
            f,
            "Strain B-WIM (COST 323, plan {:?}, environment {:?})",
            self.options.plan, self.options.environment
        )?;
        criterion_line(f, "gross weight", &self.strain.gross_weight)?;
        criterion_line(f, "group of axles", &self.strain.group_of_axles)?;
        criterion_line(f, "single axle", &self.strain.single_axle)?;
        criterion_line(f, "axle of group", &self.strain.axle_of_group)?;
        stats_line(f, "speed", &self.speed_error)?;
        stats_line(f, "spacing", &self.spacing_error)?;
        match &self.acceleration {
            Some(a) => {
                writeln!(
                    f,
                    "Acceleration B-WIM: n={}  GVW bias {:+.2} %  spread {:.2} %",
                    a.n, a.gvw_bias_pct, a.gvw_spread_pct
                )?;
                criterion_line(f, "gross weight", &a.gross_weight)?;
            }
            None => writeln!(f, "Acceleration B-WIM: no results")?,
        }
        if let Some(v) = &self.free_vibration {
            writeln!(
                f,
                "Free vibration: first frequency in {} of {} records, mean {:.2} Hz, std {:.2} Hz",
                v.n, v.of, v.mean_hz, v.std_hz
            )?;
        }
        let fr = &self.flags_on_clean;
        let list: Vec<String> = fr
            .rates
            .iter()
            .map(|(name, n, p)| format!("{name} {n} ({p:.2} %)"))
            .collect();
        writeln!(
            f,
            "Warning flags on {} clean trucks (right axle count, alone, within the legal limits): {}",
            fr.clean,
            list.join(", ")
        )?;
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::{RejectReason, VehicleKind, WarningFlags, WeighResult};

    fn truth(id: u64, t_ns: i64, loads: Vec<f64>, spacings: Vec<f64>, class: &str) -> VehicleTruth {
        VehicleTruth {
            id,
            arrival_ns: t_ns,
            lane: 1,
            speed_mps: 20.0,
            kind: VehicleKind::Artic5,
            class: class.into(),
            gvw_n: loads.iter().sum(),
            axle_loads_n: loads,
            spacings_m: spacings,
            temperature_c: 20.0,
            stiffness_factor: 1.0,
        }
    }

    fn record(t_ns: i64, loads: Vec<f64>, spacings: Vec<f64>, speed: f64) -> VehicleRecord {
        let w = WeighResult {
            gvw_n: loads.iter().sum(),
            axle_loads_n: loads,
            reduced_chi2: 1.0,
            condition_number: 1.0,
            regularisation: 0.0,
        };
        VehicleRecord {
            time_ns: t_ns,
            lane: 1,
            speed_mps: speed,
            spacings_m: spacings,
            class: "113".into(),
            temperature_c: None,
            strain: w.clone(),
            acceleration: Some(WeighResult {
                gvw_n: 0.9 * w.gvw_n,
                ..w
            }),
            free_vibration_hz: None,
            flags: WarningFlags::default(),
            truth_id: None,
        }
    }

    #[test]
    fn flag_rates_count_only_clean_trucks() {
        // Five truths and their records, 10 s apart: (0) clean with AXLES_UNCERTAIN, (1) clean,
        // (2) with MULTIPLE_PRESENCE (not clean), (3) truly overloaded, a 12 t axle, flagged
        // OVERLOAD (not clean: the flag is right), (4) a wrong axle count (not clean). By hand:
        // 2 clean trucks, AXLES_UNCERTAIN on 1 (50 %), OVERLOAD on none, every other flag 0.
        let g = G;
        let loads = vec![6e3 * g, 10e3 * g, 7e3 * g, 7e3 * g, 7e3 * g];
        let heavy = vec![6e3 * g, 12e3 * g, 7e3 * g, 7e3 * g, 7e3 * g];
        let sp = vec![3.6, 5.8, 1.3, 1.3];
        let at = |k: i64| k * 10 * NS_PER_S;
        let truths: Vec<VehicleTruth> = (0..5)
            .map(|k| {
                let l = if k == 3 { heavy.clone() } else { loads.clone() };
                truth(k as u64, at(k), l, sp.clone(), "113")
            })
            .collect();
        let mut recs: Vec<VehicleRecord> = (0..5)
            .map(|k| {
                let l = if k == 3 { heavy.clone() } else { loads.clone() };
                record(at(k), l, sp.clone(), 20.0)
            })
            .collect();
        recs[0].flags.set(WarningFlags::AXLES_UNCERTAIN);
        recs[2]
            .flags
            .set(WarningFlags::MULTIPLE_PRESENCE | WarningFlags::AXLES_UNCERTAIN);
        recs[3].flags.set(WarningFlags::OVERLOAD);
        recs[4].strain.axle_loads_n.pop();
        recs[4].spacings_m.pop();
        let r = evaluate(&recs, &truths, &[], &EvaluateOptions::default());
        let fr = &r.flags_on_clean;
        assert_eq!(fr.clean, 2);
        assert_eq!(fr.rates.len(), JUDGED_FLAGS.len());
        for (name, n, p) in &fr.rates {
            let (want_n, want_p) = if *name == "axles_uncertain" {
                (1, 50.0)
            } else {
                (0, 0.0)
            };
            assert_eq!((*n, *p), (want_n, want_p), "{name}");
        }
        assert!(
            r.to_text().contains("Warning flags on 2 clean trucks")
                && r.to_text().contains("axles_uncertain 1 (50.00 %)"),
            "{}",
            r.to_text()
        );
    }

    #[test]
    fn hand_counted_detection_and_errors() {
        // Three truths; record A matches truth 0 exactly but 2 % fast; record B matches truth 1
        // with a tridem axle 10 % heavy (group +10/3 %, that axle +10 %); truth 2 is missed;
        // record C at 50 s matches nothing. Acceleration reads 0.9 × strain: −10 % and
        // (1.1·... ) hand values below.
        let loads = vec![50e3, 100e3, 70e3, 70e3, 70e3];
        let sp = vec![3.6, 5.8, 1.3, 1.3];
        let truths = vec![
            truth(0, 0, loads.clone(), sp.clone(), "113"),
            truth(1, 10 * NS_PER_S, loads.clone(), sp.clone(), "113"),
            truth(2, 20 * NS_PER_S, loads.clone(), sp.clone(), "113"),
        ];
        let mut heavy = loads.clone();
        heavy[2] *= 1.1;
        let recs = vec![
            record(1_000_000, loads.clone(), sp.clone(), 20.4),
            record(10 * NS_PER_S, heavy, vec![3.6, 5.8, 1.3, 1.33], 20.0),
            record(50 * NS_PER_S, loads.clone(), sp.clone(), 20.0),
        ];
        let rej = vec![RejectedEvent {
            start_ns: 0,
            end_ns: 1,
            lane: Some(2),
            reason: RejectReason::NoAxles,
            detail: String::new(),
        }];
        let r = evaluate(&recs, &truths, &rej, &EvaluateOptions::default());
        let d = &r.detection;
        assert_eq!(
            (d.trucks_in_truth, d.detected, d.missed, d.unmatched_records),
            (3, 2, 1, 1)
        );
        assert_eq!(d.rejects_by_reason.get("no_axles"), Some(&1));
        assert_eq!(d.axle_count_correct, 2);
        assert!((d.axle_count_correct_pct - 200.0 / 3.0).abs() < 1e-9);
        // Speed: record A is +2 % (out of 1 %), B exact → 50 %.
        assert!((d.speed_within_pct - 50.0).abs() < 1e-9);
        // Spacing 1.33 vs 1.3 = +2.31 % → B fails, A passes → 50 %.
        assert!((d.spacings_within_pct - 50.0).abs() < 1e-9);
        // GVW errors: 0 and +7/360 = +1.944 %; mean 0.972 %.
        let g = r.strain.gross_weight.as_ref().unwrap();
        assert_eq!(g.stats.n, 2);
        assert!((g.stats.mean_pct - 0.5 * 700.0 / 360.0).abs() < 1e-9);
        // Groups: tridem totals 0 and +7/210 = +3.333 %; singles: 4 values all 0.
        let grp = r.strain.group_of_axles.as_ref().unwrap();
        assert!((grp.stats.mean_pct - 0.5 * 700.0 / 210.0).abs() < 1e-9);
        let s = r.strain.single_axle.as_ref().unwrap();
        assert_eq!(s.stats.n, 4);
        assert!(s.stats.mean_pct.abs() < 1e-12);
        // Axles of a group: six values, one of them +10 % → mean 10/6 %.
        let a = r.strain.axle_of_group.as_ref().unwrap();
        assert_eq!(a.stats.n, 6);
        assert!((a.stats.mean_pct - 10.0 / 6.0).abs() < 1e-9);
        // Acceleration = 0.9 × strain: errors −10 % and 0.9·1.01944 − 1 = −8.25 %.
        let acc = r.acceleration.as_ref().unwrap();
        let e2 = 100.0 * (0.9 * (1.0 + 7.0 / 360.0) - 1.0);
        assert!((acc.gvw_bias_pct - 0.5 * (-10.0 + e2)).abs() < 1e-9);
        // No record carries a frequency here.
        assert!(r.free_vibration.is_none());
        let text = r.to_text();
        assert!(
            text.contains("trucks in truth 3") && text.contains("no_axles 1"),
            "{text}"
        );
        assert!(
            serde_json::to_string(&r)
                .unwrap()
                .contains("\"detected\":2")
        );
    }

    #[test]
    fn empty_inputs_give_an_empty_report_not_a_panic() {
        let r = evaluate(&[], &[], &[], &EvaluateOptions::default());
        assert_eq!(r.detection.trucks_in_truth, 0);
        assert!(r.strain.gross_weight.is_none() && r.acceleration.is_none());
        assert!(r.free_vibration.is_none());
        assert!(r.detection.axle_count_correct_pct.is_nan());
        let _ = r.to_text();
    }
    #[test]
    fn a_record_of_a_truth_cut_off_at_the_end_is_not_unmatched() {
        // Truth 0 at 0 s is counted; truth 1 at 10 s arrives after `truth_until_ns` (5 s), so
        // it is not counted, and neither is the record that weighed it: one truth, one
        // detection, no unmatched record (by hand).
        let loads = vec![50e3, 100e3, 70e3, 70e3, 70e3];
        let sp = vec![3.6, 5.8, 1.3, 1.3];
        let truths = vec![
            truth(0, 0, loads.clone(), sp.clone(), "113"),
            truth(1, 10 * NS_PER_S, loads.clone(), sp.clone(), "113"),
        ];
        let recs = vec![
            record(0, loads.clone(), sp.clone(), 20.0),
            record(10 * NS_PER_S, loads.clone(), sp.clone(), 20.0),
        ];
        let opts = EvaluateOptions {
            truth_until_ns: Some(5 * NS_PER_S),
            ..EvaluateOptions::default()
        };
        let d = evaluate(&recs, &truths, &[], &opts).detection;
        assert_eq!(
            (d.trucks_in_truth, d.detected, d.missed, d.unmatched_records),
            (1, 1, 0, 0)
        );
        assert!((d.axle_count_correct_pct - 100.0).abs() < 1e-12);
    }
}
