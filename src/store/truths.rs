//! Simulator ground truth read back (the records' `truth_id` points here), for `evaluate`.

use super::{Store, StoreError, floats_from_json};
use crate::model::{VehicleKind, VehicleTruth};

impl Store {
    /// Ground-truth vehicles arriving within `[from_ns, to_ns)`, by arrival time.
    pub async fn truths(&self, from_ns: i64, to_ns: i64) -> Result<Vec<VehicleTruth>, StoreError> {
        #[allow(clippy::type_complexity)]
        let rows: Vec<(
            i64,
            i64,
            i64,
            f64,
            String,
            String,
            String,
            String,
            f64,
            f64,
            f64,
        )> = sqlx::query_as(
            "SELECT truth_id, arrival_ns, lane, speed_mps, kind, class, axle_loads_n, \
                 spacings_m, gvw_n, temperature_c, stiffness_factor FROM truth_vehicles \
                 WHERE arrival_ns >= ? AND arrival_ns < ? ORDER BY arrival_ns, lane",
        )
        .bind(from_ns)
        .bind(to_ns)
        .fetch_all(&self.pool)
        .await?;
        rows.into_iter()
            .map(
                |(id, arrival_ns, lane, speed, kind, class, loads, sp, gvw, temp, k)| {
                    let kind: VehicleKind =
                        serde_json::from_value(serde_json::Value::String(kind))?;
                    Ok(VehicleTruth {
                        id: id as u64,
                        arrival_ns,
                        lane: u8::try_from(lane).unwrap_or(u8::MAX),
                        speed_mps: speed,
                        kind,
                        class,
                        axle_loads_n: floats_from_json(&loads)?,
                        spacings_m: floats_from_json(&sp)?,
                        gvw_n: gvw,
                        temperature_c: temp,
                        stiffness_factor: k,
                    })
                },
            )
            .collect()
    }
}
