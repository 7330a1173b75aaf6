//! The population filter: which vehicle records may feed a statistic.
//!
//! Inferred weights depend strongly on speed and vehicle type (seed-000 §4, [46]), so the
//! indicators only compare like with like: one class, a narrow speed window, single presence,
//! a good fit. The statistic's value is extracted here too, so a record without it (no
//! acceleration B-WIM, no free-vibration frequency) is rejected with a reason.

use serde::{Deserialize, Serialize};

use crate::config::monitor::{PopulationFilter, Statistic};
use crate::model::{VehicleRecord, WarningFlags};

/// Why a record was not taken by a statistic.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ExclusionReason {
    Class,
    Speed,
    Gvw,
    MultiplePresence,
    PoorFit,
    /// The record lacks the statistic (no acceleration result, no frequency, no axles).
    MissingValue,
    /// The value or the speed is NaN or infinite.
    NonFinite,
}

impl ExclusionReason {
    pub fn name(self) -> &'static str {
        match self {
            ExclusionReason::Class => "class",
            ExclusionReason::Speed => "speed",
            ExclusionReason::Gvw => "gvw",
            ExclusionReason::MultiplePresence => "multiple_presence",
            ExclusionReason::PoorFit => "poor_fit",
            ExclusionReason::MissingValue => "missing_value",
            ExclusionReason::NonFinite => "non_finite",
        }
    }
}

/// The value of `stat` in `record`, if the record has it.
pub fn value_of(stat: Statistic, record: &VehicleRecord) -> Option<f64> {
    match stat {
        Statistic::AccelerationSteerAxle => record
            .acceleration
            .as_ref()
            .and_then(|a| a.axle_loads_n.first().copied()),
        Statistic::AccelerationGvw => record.acceleration.as_ref().map(|a| a.gvw_n),
        Statistic::StrainGvw => Some(record.strain.gvw_n),
        Statistic::FirstFrequency => record.free_vibration_hz,
    }
}

/// Apply `filter` and extract `stat`: the value, or why the record is not taken.
pub fn admit(
    filter: &PopulationFilter,
    stat: Statistic,
    record: &VehicleRecord,
) -> Result<f64, ExclusionReason> {
    if !filter.classes.is_empty() && !filter.classes.contains(&record.class) {
        return Err(ExclusionReason::Class);
    }
    if filter.speed_min_mps.is_some() || filter.speed_max_mps.is_some() {
        let v = record.speed_mps;
        if !v.is_finite() {
            return Err(ExclusionReason::NonFinite);
        }
        if filter.speed_min_mps.is_some_and(|lo| v < lo)
            || filter.speed_max_mps.is_some_and(|hi| v > hi)
        {
            return Err(ExclusionReason::Speed);
        }
    }
    if filter.gvw_min_n.is_some() || filter.gvw_max_n.is_some() {
        let g = record.strain.gvw_n;
        if !g.is_finite() {
            return Err(ExclusionReason::NonFinite);
        }
        if filter.gvw_min_n.is_some_and(|lo| g < lo) || filter.gvw_max_n.is_some_and(|hi| g > hi) {
            return Err(ExclusionReason::Gvw);
        }
    }
    if filter.single_presence && record.flags.has(WarningFlags::MULTIPLE_PRESENCE) {
        return Err(ExclusionReason::MultiplePresence);
    }
    if filter.reject_poor_fit && record.flags.has(WarningFlags::POOR_FIT) {
        return Err(ExclusionReason::PoorFit);
    }
    let x = value_of(stat, record).ok_or(ExclusionReason::MissingValue)?;
    if !x.is_finite() {
        return Err(ExclusionReason::NonFinite);
    }
    Ok(x)
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use crate::model::WeighResult;

    /// A healthy-looking 5-axle record for tests.
    pub(crate) fn record(
        time_ns: i64,
        temp: Option<f64>,
        steer_n: f64,
        gvw_n: f64,
    ) -> VehicleRecord {
        let w = |gvw: f64| WeighResult {
            axle_loads_n: vec![steer_n, gvw * 0.25, gvw * 0.15, gvw * 0.15, gvw * 0.15],
            gvw_n: gvw,
            reduced_chi2: 1.0,
            condition_number: 10.0,
            regularisation: 0.0,
        };
        VehicleRecord {
            time_ns,
            lane: 1,
            speed_mps: 24.5,
            spacings_m: vec![3.6, 5.5, 1.3, 1.3],
            class: "113".into(),
            temperature_c: temp,
            strain: w(gvw_n),
            acceleration: Some(w(gvw_n)),
            free_vibration_hz: Some(32.9),
            flags: WarningFlags::default(),
            truth_id: None,
        }
    }

    #[test]
    fn seed000_filter_takes_and_rejects_what_it_should() {
        let f = PopulationFilter::seed000_field();
        let r = record(0, Some(20.0), 60e3, 160e3);
        assert_eq!(admit(&f, Statistic::AccelerationSteerAxle, &r), Ok(60e3));
        assert_eq!(admit(&f, Statistic::AccelerationGvw, &r), Ok(160e3));
        let mut slow = r.clone();
        slow.speed_mps = 23.4;
        assert_eq!(
            admit(&f, Statistic::StrainGvw, &slow),
            Err(ExclusionReason::Speed)
        );
        let mut rigid = r.clone();
        rigid.class = "12".into();
        assert_eq!(
            admit(&f, Statistic::StrainGvw, &rigid),
            Err(ExclusionReason::Class)
        );
        let mut multi = r.clone();
        multi.flags.set(WarningFlags::MULTIPLE_PRESENCE);
        assert_eq!(
            admit(&f, Statistic::StrainGvw, &multi),
            Err(ExclusionReason::MultiplePresence)
        );
        let mut no_acc = r.clone();
        no_acc.acceleration = None;
        assert_eq!(
            admit(&f, Statistic::AccelerationGvw, &no_acc),
            Err(ExclusionReason::MissingValue)
        );
        // GVW window of seed-000: 15.75–16.75 t → 154.455–164.261 kN.
        let g = PopulationFilter::seed000_field_with_gvw();
        assert!(admit(&g, Statistic::StrainGvw, &r).is_ok()); // 160 kN inside
        let heavy = record(0, Some(20.0), 60e3, 165e3);
        assert_eq!(
            admit(&g, Statistic::StrainGvw, &heavy),
            Err(ExclusionReason::Gvw)
        );
    }
}
