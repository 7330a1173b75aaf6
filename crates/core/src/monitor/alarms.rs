//! Alarm rules turned into a state machine per alarm instance (rule × bin).
//!
//! A rule breaches when its indicator is on the bad side of the threshold (and, if asked, its
//! p-value is small enough) with enough vehicles in the window. It fires after `persistence`
//! consecutive breaching evaluations (and `persistence_s` of record time), stays firing until the
//! value is back past the clear threshold (hysteresis), and can be acknowledged by an operator
//! while firing. Only transitions produce [`AlarmEvent`]s, which the alert room turns into
//! webhooks; the instances are plain data and persist with the monitor state.

use std::collections::BTreeMap;

use serde::{Deserialize, Serialize};

use crate::config::monitor::{AlarmRule, BreachSide, IndicatorKind, Statistic};
use crate::model::NS_PER_S;

/// The state of one alarm instance.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum AlarmState {
    /// Never breached, or breached and fell back before firing.
    #[default]
    Inactive,
    /// Breaching, but not yet for long enough.
    Pending,
    Firing,
    /// Firing and acknowledged by an operator.
    Acknowledged,
    /// Was firing, came back past the clear threshold.
    Resolved,
}

/// One alarm instance: a rule applied to one bin (or to all bins, for the slope).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct AlarmInstance {
    pub alarm_id: String,
    pub rule: String,
    pub bin: Option<usize>,
    pub state: AlarmState,
    /// Consecutive breaching evaluations so far.
    pub breaches: usize,
    /// Record time of the first breach of the current run.
    pub breach_since_ns: Option<i64>,
    /// When it last started firing.
    pub fired_at_ns: Option<i64>,
    pub acknowledged_by: Option<String>,
    pub acknowledged_at_ns: Option<i64>,
    pub last_value: Option<f64>,
    pub last_evaluated_ns: Option<i64>,
}

impl AlarmInstance {
    pub fn new(rule: &AlarmRule, bin: Option<usize>) -> Self {
        Self {
            alarm_id: alarm_id(&rule.name, bin),
            rule: rule.name.clone(),
            bin,
            state: AlarmState::Inactive,
            breaches: 0,
            breach_since_ns: None,
            fired_at_ns: None,
            acknowledged_by: None,
            acknowledged_at_ns: None,
            last_value: None,
            last_evaluated_ns: None,
        }
    }

    /// True while firing (acknowledged or not).
    pub fn is_active(&self) -> bool {
        matches!(self.state, AlarmState::Firing | AlarmState::Acknowledged)
    }
}

/// The stable id of a rule's instance: `rule/bin3` or `rule/all`.
pub fn alarm_id(rule: &str, bin: Option<usize>) -> String {
    match bin {
        Some(b) => format!("{rule}/bin{b}"),
        None => format!("{rule}/all"),
    }
}

/// A transition for the alert room.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct AlarmEvent {
    pub alarm_id: String,
    pub rule: String,
    pub statistic: Statistic,
    pub kind: IndicatorKind,
    pub bin: Option<usize>,
    /// The new state: firing, resolved or acknowledged.
    pub state: AlarmState,
    pub value: f64,
    pub threshold: f64,
    pub at_ns: i64,
    pub labels: BTreeMap<String, String>,
    pub annotations: BTreeMap<String, String>,
}

/// What one evaluation sees.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Evaluation {
    /// The indicator value, if it exists and enough vehicles back it.
    pub value: Option<f64>,
    /// Its p-value, where the indicator has one.
    pub p_value: Option<f64>,
    pub at_ns: i64,
}

fn beyond(v: f64, thr: f64, d: BreachSide) -> bool {
    match d {
        BreachSide::Above => v >= thr,
        BreachSide::Below => v <= thr,
    }
}

/// Step one instance with one evaluation; a transition event if the state changed to firing or
/// resolved.
pub fn step(rule: &AlarmRule, inst: &mut AlarmInstance, ev: Evaluation) -> Option<AlarmEvent> {
    inst.last_evaluated_ns = Some(ev.at_ns);
    let v = ev.value?;
    inst.last_value = Some(v);
    let p_ok = match (rule.max_p_value, ev.p_value) {
        (Some(max), Some(p)) => p <= max,
        (Some(_), None) => rule.kind == IndicatorKind::StdTemperatureSlope,
        (None, _) => true,
    };
    let breach = beyond(v, rule.threshold, rule.direction) && p_ok;
    match inst.state {
        AlarmState::Firing | AlarmState::Acknowledged => {
            if !beyond(v, rule.clear(), rule.direction) {
                inst.state = AlarmState::Resolved;
                inst.breaches = 0;
                inst.breach_since_ns = None;
                inst.acknowledged_by = None;
                inst.acknowledged_at_ns = None;
                return Some(event(rule, inst, v, ev.at_ns));
            }
            None
        }
        AlarmState::Inactive | AlarmState::Pending | AlarmState::Resolved => {
            if !breach {
                inst.breaches = 0;
                inst.breach_since_ns = None;
                if inst.state == AlarmState::Pending {
                    inst.state = AlarmState::Inactive;
                }
                return None;
            }
            inst.breaches += 1;
            let since = *inst.breach_since_ns.get_or_insert(ev.at_ns);
            let long_enough = rule
                .persistence_s
                .is_none_or(|s| (ev.at_ns - since) as f64 >= s * NS_PER_S as f64);
            if inst.breaches >= rule.persistence && long_enough {
                inst.state = AlarmState::Firing;
                inst.fired_at_ns = Some(ev.at_ns);
                Some(event(rule, inst, v, ev.at_ns))
            } else {
                inst.state = AlarmState::Pending;
                None
            }
        }
    }
}

/// Acknowledge a firing instance; the event, or why not.
pub fn acknowledge(
    rule: &AlarmRule,
    inst: &mut AlarmInstance,
    by: &str,
    at_ns: i64,
) -> Result<AlarmEvent, super::MonitorError> {
    if inst.state != AlarmState::Firing {
        return Err(super::MonitorError::NotFiring {
            alarm_id: inst.alarm_id.clone(),
            state: inst.state,
        });
    }
    inst.state = AlarmState::Acknowledged;
    inst.acknowledged_by = Some(by.to_string());
    inst.acknowledged_at_ns = Some(at_ns);
    let v = inst.last_value.unwrap_or(f64::NAN);
    Ok(event(rule, inst, v, at_ns))
}

fn event(rule: &AlarmRule, inst: &AlarmInstance, value: f64, at_ns: i64) -> AlarmEvent {
    let mut labels = rule.labels.clone();
    labels.insert("alertname".into(), rule.name.clone());
    labels.insert("statistic".into(), rule.statistic.name().into());
    labels.insert("indicator".into(), rule.kind.name().into());
    labels.insert(
        "bin".into(),
        inst.bin
            .map_or_else(|| "all".to_string(), |b| b.to_string()),
    );
    labels.insert("severity".into(), rule.severity.clone());
    let mut annotations = rule.annotations.clone();
    let side = match rule.direction {
        BreachSide::Above => "≥",
        BreachSide::Below => "≤",
    };
    annotations.entry("summary".into()).or_insert_with(|| {
        format!(
            "{} of {} {} {} (bin {})",
            rule.kind.name(),
            rule.statistic.name(),
            side,
            rule.threshold,
            inst.bin
                .map_or_else(|| "all".to_string(), |b| b.to_string())
        )
    });
    annotations.insert("value".into(), format!("{value}"));
    if let Some(by) = &inst.acknowledged_by {
        annotations.insert("acknowledged_by".into(), by.clone());
    }
    AlarmEvent {
        alarm_id: inst.alarm_id.clone(),
        rule: rule.name.clone(),
        statistic: rule.statistic,
        kind: rule.kind,
        bin: inst.bin,
        state: inst.state,
        value,
        threshold: rule.threshold,
        at_ns,
        labels,
        annotations,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn rule() -> AlarmRule {
        AlarmRule {
            name: "r".into(),
            statistic: Statistic::AccelerationGvw,
            kind: IndicatorKind::StdRatio,
            bin: Some(2),
            threshold: 1.2,
            clear_threshold: Some(1.1),
            direction: BreachSide::Above,
            min_samples: 10,
            persistence: 3,
            persistence_s: None,
            max_p_value: None,
            variance_test: Default::default(),
            severity: "critical".into(),
            labels: BTreeMap::new(),
            annotations: BTreeMap::new(),
        }
    }

    /// Run a scripted sequence, returning (index, state) of every transition.
    fn run(
        rule: &AlarmRule,
        inst: &mut AlarmInstance,
        seq: &[f64],
        t0: usize,
    ) -> Vec<(usize, AlarmState)> {
        seq.iter()
            .enumerate()
            .filter_map(|(i, &v)| {
                let ev = Evaluation {
                    value: Some(v),
                    p_value: None,
                    at_ns: (t0 + i) as i64 * NS_PER_S,
                };
                step(rule, inst, ev).map(|e| (t0 + i, e.state))
            })
            .collect()
    }

    // Scripted: two breaches then a dip (no fire), three breaches (fire at index 6), values
    // between clear and threshold (stay firing: hysteresis), below clear (resolve at 10),
    // then a new run of three (fire again at 13).
    const SEQ: [f64; 14] = [
        1.0, 1.25, 1.3, 1.0, 1.2, 1.21, 1.4, 1.15, 1.19, 1.11, 1.05, 1.3, 1.3, 1.3,
    ];

    #[test]
    fn threshold_persistence_hysteresis() {
        let r = rule();
        let mut inst = AlarmInstance::new(&r, Some(2));
        assert_eq!(inst.alarm_id, "r/bin2");
        let tr = run(&r, &mut inst, &SEQ, 0);
        assert_eq!(
            tr,
            vec![
                (6, AlarmState::Firing),
                (10, AlarmState::Resolved),
                (13, AlarmState::Firing)
            ]
        );
    }

    #[test]
    fn acknowledge_only_when_firing_and_cleared_on_resolve() {
        let r = rule();
        let mut inst = AlarmInstance::new(&r, Some(2));
        assert!(acknowledge(&r, &mut inst, "ops", 0).is_err());
        run(&r, &mut inst, &SEQ[..7], 0);
        let e = acknowledge(&r, &mut inst, "ops", 99).unwrap();
        assert_eq!(e.state, AlarmState::Acknowledged);
        assert_eq!(
            e.annotations.get("acknowledged_by").map(String::as_str),
            Some("ops")
        );
        assert_eq!(
            e.labels.get("severity").map(String::as_str),
            Some("critical")
        );
        assert!(acknowledge(&r, &mut inst, "ops", 100).is_err(), "twice");
        // Acknowledged alarms still resolve, and the next firing needs a new acknowledgement.
        let tr = run(&r, &mut inst, &SEQ[7..], 7);
        assert_eq!(
            tr,
            vec![(10, AlarmState::Resolved), (13, AlarmState::Firing)]
        );
        assert_eq!(inst.acknowledged_by, None);
    }

    #[test]
    fn restore_mid_sequence_gives_the_same_transitions() {
        let r = rule();
        let mut a = AlarmInstance::new(&r, Some(2));
        let whole = run(&r, &mut a, &SEQ, 0);
        for cut in 0..SEQ.len() {
            let mut b = AlarmInstance::new(&r, Some(2));
            let mut got = run(&r, &mut b, &SEQ[..cut], 0);
            let json = serde_json::to_string(&b).unwrap();
            let mut c: AlarmInstance = serde_json::from_str(&json).unwrap();
            got.extend(run(&r, &mut c, &SEQ[cut..], cut));
            assert_eq!(got, whole, "cut at {cut}");
        }
    }

    #[test]
    fn duration_persistence_and_significance_gate() {
        // Evaluations 1 s apart; persistence_s = 4 → a breach starting at t = 0 fires at t = 4.
        let mut r = rule();
        r.persistence = 1;
        r.persistence_s = Some(4.0);
        let mut inst = AlarmInstance::new(&r, Some(2));
        let tr = run(&r, &mut inst, &[1.3; 6], 0);
        assert_eq!(tr, vec![(4, AlarmState::Firing)]);
        // A p-value gate of 0.01 blocks a breach with p = 0.2.
        r.persistence_s = None;
        r.max_p_value = Some(0.01);
        let mut inst = AlarmInstance::new(&r, Some(2));
        let ev = |p| Evaluation {
            value: Some(1.5),
            p_value: Some(p),
            at_ns: 0,
        };
        assert!(step(&r, &mut inst, ev(0.2)).is_none());
        assert_eq!(inst.state, AlarmState::Inactive);
        assert_eq!(
            step(&r, &mut inst, ev(0.001)).map(|e| e.state),
            Some(AlarmState::Firing)
        );
    }
}
