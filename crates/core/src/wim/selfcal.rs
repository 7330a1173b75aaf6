//! Self-calibration between campaigns from traffic: the steer axle of 5-axle articulated trucks.
//!
//! The steer-axle load of 5-axle tractor-semitrailers (3S2, class code `113` here) varies little
//! across the traffic population, loaded or empty (the fifth wheel sits near the drive tandem),
//! so the median of their weighed steer loads over a window of trucks tracks the system's
//! calibration: the usual WIM self-calibration and calibration check (Dahlin 1992, "Proposed
//! method for calibrating weigh-in-motion systems and for monitoring that calibration over time",
//! Transportation Research Record 1364; the FHWA Traffic Monitoring Guide's class-9 front-axle
//! check). The reference is the median of the same trucks weighed right after the campaign (the
//! site's own population, not a foreign fleet's number).
//!
//! Kept apart from the damage indicators (docs/calibration.md): a stiffness loss raises the
//! strain per tonne, so every weight reads high — the steer axles too — and a self-calibration
//! that followed it would hide the damage. Therefore (1) the tracker only yields a correction for
//! *reported* weights; the monitor's statistics and indicators keep using the campaign's fixed
//! line and factor; (2) the correction is bounded (`max_correction`) and (3) its drift is itself
//! reported: a drift beyond the bound is `drift_exceeded`, a thing to look at, never absorbed.
//! Pure: records in, state and corrections out. [`SelfCalibration`] is what the daemon keeps
//! (one tracker per lane, serialisable with the checkpoint, reset when a calibration is
//! installed); the daemon's writer applies its factors to the stored records' `selfcal_factor`
//! and never to what the monitor sees (docs/calibration.md, "Between campaigns").

use crate::model::{VehicleRecord, WarningFlags};
use serde::{Deserialize, Serialize};
use std::collections::{BTreeMap, VecDeque};

/// How the tracker selects and bounds.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct SteerParams {
    /// Trucks in the running window (the median's sample).
    pub window: usize,
    /// Largest |correction − 1| applied; a larger drift is reported, not followed.
    pub max_correction: f64,
}

impl Default for SteerParams {
    fn default() -> Self {
        Self {
            window: 200,
            max_correction: 0.05,
        }
    }
}

/// Whether a record is a clean 5-axle articulated truck whose steer axle may be tracked: class
/// `113`, no flag that makes its loads doubtful.
pub fn is_tracked(r: &VehicleRecord) -> bool {
    let doubtful = WarningFlags::AXLES_UNCERTAIN
        | WarningFlags::MULTIPLE_PRESENCE
        | WarningFlags::SPLIT
        | WarningFlags::NEGATIVE_LOAD
        | WarningFlags::POOR_FIT
        | WarningFlags::DEAD_CHANNEL;
    r.class == "113" && r.axle_count() == 5 && r.flags.0 & doubtful == 0
}

/// The tracker's state after a record.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct SteerState {
    /// Median steer load of the window, N (`None` until the window is full).
    pub median_n: Option<f64>,
    /// Median ÷ reference − 1 (`None` until both exist).
    pub drift: Option<f64>,
    /// Factor to divide reported weights by: 1 + drift, clamped to 1 ± `max_correction`.
    pub correction: f64,
    /// |drift| exceeds `max_correction`: not followed; reported.
    pub drift_exceeded: bool,
}

/// Running median of the steer axle of tracked trucks against a reference.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SteerTracker {
    params: SteerParams,
    reference_n: Option<f64>,
    window: VecDeque<f64>,
}

fn median(v: &VecDeque<f64>) -> f64 {
    let (a, b) = v.as_slices();
    crate::signal::stats::median(&[a, b].concat())
}

impl SteerTracker {
    /// A tracker; `reference_n` the campaign's reference steer median (`None`: the first full
    /// window becomes the reference).
    pub fn new(params: SteerParams, reference_n: Option<f64>) -> Self {
        Self {
            params,
            reference_n,
            window: VecDeque::with_capacity(params.window.max(1)),
        }
    }

    pub fn reference_n(&self) -> Option<f64> {
        self.reference_n
    }

    pub fn params(&self) -> SteerParams {
        self.params
    }

    /// The steer loads in the window, oldest first, N.
    pub fn window(&self) -> impl Iterator<Item = f64> + '_ {
        self.window.iter().copied()
    }

    /// Forget the window and the reference (a new calibration: the reference is learnt again
    /// from the first full window weighed with it).
    pub fn reset(&mut self) {
        self.window.clear();
        self.reference_n = None;
    }

    /// Take a record and return the state; whether it entered the window (a tracked record
    /// with a finite, positive steer load).
    pub fn push(&mut self, r: &VehicleRecord) -> (SteerState, bool) {
        let mut taken = false;
        if is_tracked(r) {
            let w = r.strain.axle_loads_n[0];
            if w.is_finite() && w > 0.0 {
                if self.window.len() == self.params.window.max(1) {
                    self.window.pop_front();
                }
                self.window.push_back(w);
                taken = true;
            }
        }
        if self.reference_n.is_none() && self.window.len() == self.params.window.max(1) {
            self.reference_n = Some(median(&self.window));
        }
        (self.state(), taken)
    }

    /// The current state.
    pub fn state(&self) -> SteerState {
        let full = self.window.len() == self.params.window.max(1);
        let median_n = full.then(|| median(&self.window));
        let drift = match (median_n, self.reference_n) {
            (Some(m), Some(r)) if r > 0.0 => Some(m / r - 1.0),
            _ => None,
        };
        let b = self.params.max_correction.abs();
        let d = drift.unwrap_or(0.0);
        SteerState {
            median_n,
            drift,
            correction: 1.0 + d.clamp(-b, b),
            drift_exceeded: d.abs() > b,
        }
    }
}

/// One lane's tracker as the daemon keeps it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct LaneSelfCal {
    pub tracker: SteerTracker,
    /// Tracked trucks taken since the last reset (every one, not only those still in the window).
    pub trucks: u64,
    /// Whether `drift_exceeded` was last reported as raised (the alarm's state).
    pub exceeded: bool,
}

/// A change of a lane's `drift_exceeded`: the alarm to raise or to resolve.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DriftTransition {
    pub lane: u8,
    /// Now exceeded (raise) or back within the bound (resolve).
    pub exceeded: bool,
    /// The drift at the transition (median ÷ reference − 1).
    pub drift: f64,
}

/// What [`SelfCalibration::push`] made of one record.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Applied {
    /// The correction in force when the record was weighed (the state *before* it), by which its
    /// reported weights are divided; 1 until the lane has a reference and a full window.
    pub factor: f64,
    pub transition: Option<DriftTransition>,
}

/// The steer-axle self-calibration of a site: one [`SteerTracker`] per lane (each lane has its
/// own line and factor, so its own drift), with the calibration it refers to.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SelfCalibration {
    params: SteerParams,
    /// The stored calibration whose weights the trackers follow (`None`: not known, e.g. the
    /// theoretical lines).
    calibration_id: Option<i64>,
    lanes: BTreeMap<u8, LaneSelfCal>,
}

/// One lane's state as the API and the metrics show it.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct LaneStatus {
    pub lane: u8,
    /// The factor reported weights are divided by now.
    pub correction: f64,
    /// Median ÷ reference − 1 (`None` until the window is full and a reference exists).
    pub drift: Option<f64>,
    pub drift_exceeded: bool,
    /// Median steer load of the window, N.
    pub median_n: Option<f64>,
    /// The reference steer median, N (the first full window after the calibration).
    pub reference_n: Option<f64>,
    /// Trucks in the window now, and the window's length.
    pub trucks_in_window: usize,
    pub window: usize,
    /// Tracked trucks since the calibration (or the last reset).
    pub trucks_since_reset: u64,
}

impl SelfCalibration {
    pub fn new(params: SteerParams, calibration_id: Option<i64>) -> Self {
        Self {
            params,
            calibration_id,
            lanes: BTreeMap::new(),
        }
    }

    pub fn params(&self) -> SteerParams {
        self.params
    }

    pub fn calibration_id(&self) -> Option<i64> {
        self.calibration_id
    }

    /// A new calibration is in use: every lane starts again (window and reference), and a
    /// raised `drift_exceeded` is returned as resolved (it referred to the old calibration).
    pub fn reset(&mut self, calibration_id: Option<i64>, at_drift: f64) -> Vec<DriftTransition> {
        self.calibration_id = calibration_id;
        let mut out = Vec::new();
        for (&lane, l) in &mut self.lanes {
            if l.exceeded {
                out.push(DriftTransition {
                    lane,
                    exceeded: false,
                    drift: at_drift,
                });
            }
            l.tracker.reset();
            l.trucks = 0;
            l.exceeded = false;
        }
        out
    }

    /// Take one record: its factor (the correction before it) and a drift transition, if any.
    pub fn push(&mut self, r: &VehicleRecord) -> Applied {
        let params = self.params;
        let l = self.lanes.entry(r.lane).or_insert_with(|| LaneSelfCal {
            tracker: SteerTracker::new(params, None),
            trucks: 0,
            exceeded: false,
        });
        let factor = l.tracker.state().correction;
        let (state, taken) = l.tracker.push(r);
        l.trucks += u64::from(taken);
        let transition = (state.drift_exceeded != l.exceeded).then(|| {
            l.exceeded = state.drift_exceeded;
            DriftTransition {
                lane: r.lane,
                exceeded: state.drift_exceeded,
                drift: state.drift.unwrap_or(0.0),
            }
        });
        Applied { factor, transition }
    }

    /// The lane's tracker, if a record of it was seen since the start.
    pub fn lane(&self, lane: u8) -> Option<&LaneSelfCal> {
        self.lanes.get(&lane)
    }

    /// Every lane seen, in lane order.
    pub fn status(&self) -> Vec<LaneStatus> {
        self.lanes
            .iter()
            .map(|(&lane, l)| {
                let s = l.tracker.state();
                LaneStatus {
                    lane,
                    correction: s.correction,
                    drift: s.drift,
                    drift_exceeded: s.drift_exceeded,
                    median_n: s.median_n,
                    reference_n: l.tracker.reference_n(),
                    trucks_in_window: l.tracker.window.len(),
                    window: self.params.window.max(1),
                    trucks_since_reset: l.trucks,
                }
            })
            .collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::WeighResult;

    fn truck(steer_kn: f64, class: &str) -> VehicleRecord {
        let loads = vec![steer_kn * 1e3, 100e3, 60e3, 60e3, 60e3];
        VehicleRecord {
            time_ns: 0,
            lane: 1,
            speed_mps: 22.0,
            spacings_m: vec![3.6, 5.8, 1.3, 1.3],
            class: class.into(),
            temperature_c: Some(15.0),
            strain: WeighResult {
                gvw_n: loads.iter().sum(),
                axle_loads_n: loads,
                reduced_chi2: 1.0,
                condition_number: 1.0,
                regularisation: 0.0,
            },
            acceleration: None,
            free_vibration_hz: None,
            flags: WarningFlags::default(),
            truth_id: None,
        }
    }

    /// A deterministic population of steer loads, 60 kN ± 6 % (a fixed pattern, median 60).
    fn steer(i: usize) -> f64 {
        60.0 * (1.0 + 0.06 * (((i * 37) % 11) as f64 - 5.0) / 5.0)
    }

    #[test]
    fn a_small_drift_is_followed_and_a_stiffness_loss_is_reported_not_absorbed() {
        let p = SteerParams {
            window: 11,
            max_correction: 0.05,
        };
        let mut t = SteerTracker::new(p, None);
        // Other classes and doubtful records are not tracked.
        assert_eq!(t.push(&truck(90.0, "12")).0.median_n, None);
        let mut flagged = truck(90.0, "113");
        flagged.flags.set(WarningFlags::MULTIPLE_PRESENCE);
        t.push(&flagged);
        let mut s = t.state();
        for i in 0..11 {
            s = t.push(&truck(steer(i), "113")).0;
        }
        // The first full window is the reference: median 60 kN, no drift.
        assert!((t.reference_n().unwrap() - 60e3).abs() < 1e-6);
        assert_eq!(
            (s.drift, s.correction, s.drift_exceeded),
            (Some(0.0), 1.0, false)
        );
        // A 3 % drift of the system (e.g. the surfacing's season): followed.
        for i in 0..11 {
            s = t.push(&truck(1.03 * steer(i), "113")).0;
        }
        assert!((s.drift.unwrap() - 0.03).abs() < 1e-12 && (s.correction - 1.03).abs() < 1e-12);
        assert!(!s.drift_exceeded);
        // A 12 % stiffness loss makes every weight read 1/0.88 high: the drift (+13.6 %) is
        // reported, the correction stops at the bound (+5 %): reported weights stay 8 % high,
        // and the monitor (which never sees the correction) sees all of it.
        for i in 0..11 {
            s = t.push(&truck(steer(i) / 0.88, "113")).0;
        }
        assert!((s.drift.unwrap() - (1.0 / 0.88 - 1.0)).abs() < 1e-12);
        assert!(s.drift_exceeded && (s.correction - 1.05).abs() < 1e-12);
    }

    #[test]
    fn per_lane_factors_transitions_reset_and_a_round_trip_through_json() {
        let p = SteerParams {
            window: 11,
            max_correction: 0.05,
        };
        let mut sc = SelfCalibration::new(p, Some(3));
        let lane2 = |steer_kn: f64| {
            let mut r = truck(steer_kn, "113");
            r.lane = 2;
            r
        };
        // Lane 1 learns its reference (60 kN); lane 2 sees 10 % heavier steer axles and learns
        // its own (66 kN): no drift on either.
        for i in 0..11 {
            assert_eq!(sc.push(&truck(steer(i), "113")).factor, 1.0);
            assert_eq!(sc.push(&lane2(1.1 * steer(i))).factor, 1.0);
        }
        let st = sc.status();
        assert_eq!(st.len(), 2);
        assert!((st[0].reference_n.unwrap() - 60e3).abs() < 1e-6);
        assert!((st[1].reference_n.unwrap() - 66e3).abs() < 1e-6);
        assert_eq!((st[0].drift, st[1].drift), (Some(0.0), Some(0.0)));
        // Lane 1 drifts +20 %: after 6 of 11 new trucks the median is a drifted one
        // (1.2 × the 6th smallest of the pattern), the bound is exceeded once, the factor stops
        // at 1.05; the record's own factor is the state before it.
        let mut raised = Vec::new();
        let mut factors = Vec::new();
        for i in 0..11 {
            let a = sc.push(&truck(1.2 * steer(i), "113"));
            factors.push(a.factor);
            raised.extend(a.transition);
        }
        assert_eq!(raised.len(), 1, "{raised:?}");
        assert!(raised[0].exceeded && raised[0].lane == 1);
        assert!((factors[10] - 1.05).abs() < 1e-12 && factors[0] == 1.0);
        let st = sc.status();
        assert!((st[0].drift.unwrap() - 0.2).abs() < 1e-12 && st[0].drift_exceeded);
        assert_eq!(
            (st[0].trucks_since_reset, st[1].drift_exceeded),
            (22, false)
        );
        // The state survives JSON (the checkpoint) unchanged.
        let back: SelfCalibration =
            serde_json::from_str(&serde_json::to_string(&sc).unwrap()).unwrap();
        assert_eq!(back, sc);
        // A new calibration: the raised drift is resolved, windows and references learnt again.
        let resolved = sc.reset(Some(4), 0.0);
        assert_eq!(resolved.len(), 1);
        assert!(!resolved[0].exceeded && resolved[0].lane == 1);
        assert_eq!(sc.calibration_id(), Some(4));
        let st = sc.status();
        assert!(st.iter().all(|l| l.reference_n.is_none()
            && l.trucks_in_window == 0
            && l.correction == 1.0
            && l.trucks_since_reset == 0));
    }
}
