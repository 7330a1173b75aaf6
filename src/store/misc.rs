//! The small tables: monitor state + ingest checkpoint, calibrations, indicator snapshots and
//! simulator truth read-back.

use serde::{Deserialize, Serialize};
use sqlx::{FromRow, SqliteConnection};

use super::{Store, StoreError, floats_from_json, now_ns};
use crate::model::{VehicleKind, VehicleTruth};

/// The monitor's serialisable state and where ingest stopped; one row, rewritten in place.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Checkpoint {
    /// The monitor's state as JSON (whatever the monitor serialises).
    pub state: serde_json::Value,
    /// Sequence number of the last block fully processed.
    pub last_seq: Option<u64>,
    /// Start time of that block, ns since epoch.
    pub last_block_ns: Option<i64>,
}

pub(crate) async fn write_checkpoint(
    conn: &mut SqliteConnection,
    cp: &Checkpoint,
) -> Result<(), StoreError> {
    sqlx::query(
        "INSERT INTO monitor_state (id, state, last_seq, last_block_ns, updated_ns) \
         VALUES (1, ?, ?, ?, ?) ON CONFLICT (id) DO UPDATE SET state = excluded.state, \
         last_seq = excluded.last_seq, last_block_ns = excluded.last_block_ns, \
         updated_ns = excluded.updated_ns",
    )
    .bind(serde_json::to_string(&cp.state)?)
    .bind(cp.last_seq.map(|s| s as i64))
    .bind(cp.last_block_ns)
    .bind(now_ns())
    .execute(&mut *conn)
    .await?;
    Ok(())
}

/// Metadata of a calibration (free-form JSON, plus what the API lists).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CalibrationMeta {
    /// Short human label (`"10 trucks, 2026-12-01"`).
    pub label: String,
    /// Site, sensors, temperature and speed range of the calibration trucks, … as JSON.
    pub metadata: serde_json::Value,
}

/// A stored calibration version.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CalibrationRow {
    /// Version number (monotonic).
    pub id: i64,
    pub created_ns: i64,
    pub label: String,
    pub metadata: serde_json::Value,
    pub data: serde_json::Value,
    pub active: bool,
}

/// The calibration row as SQLite holds it (JSON as text, the flag as an integer).
#[derive(FromRow)]
struct CalibrationSql {
    id: i64,
    created_ns: i64,
    label: String,
    metadata: String,
    data: String,
    active: i64,
}

impl CalibrationSql {
    fn into_row(self) -> Result<CalibrationRow, StoreError> {
        Ok(CalibrationRow {
            id: self.id,
            created_ns: self.created_ns,
            label: self.label,
            metadata: serde_json::from_str(&self.metadata)?,
            data: serde_json::from_str(&self.data)?,
            active: self.active != 0,
        })
    }
}

/// One indicator snapshot.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct IndicatorSnapshotRow {
    pub id: i64,
    pub time_ns: i64,
    pub data: serde_json::Value,
}

impl Store {
    /// Saves the monitor state and ingest checkpoint (replacing the previous one).
    pub async fn save_checkpoint(&self, cp: &Checkpoint) -> Result<(), StoreError> {
        let mut conn = self.pool.acquire().await?;
        write_checkpoint(&mut conn, cp).await
    }

    /// The last saved checkpoint, if any.
    pub async fn load_checkpoint(&self) -> Result<Option<Checkpoint>, StoreError> {
        let row: Option<(String, Option<i64>, Option<i64>)> =
            sqlx::query_as("SELECT state, last_seq, last_block_ns FROM monitor_state WHERE id = 1")
                .fetch_optional(&self.pool)
                .await?;
        row.map(|(state, seq, ns)| {
            Ok(Checkpoint {
                state: serde_json::from_str(&state)?,
                last_seq: seq.map(|s| s as u64),
                last_block_ns: ns,
            })
        })
        .transpose()
    }

    /// Stores a new calibration version; with `activate` it becomes the active one atomically.
    pub async fn insert_calibration(
        &self,
        meta: &CalibrationMeta,
        data: &serde_json::Value,
        activate: bool,
    ) -> Result<i64, StoreError> {
        let mut tx = self.write_tx().await?;
        if activate {
            sqlx::query("UPDATE calibrations SET active = 0 WHERE active = 1")
                .execute(&mut *tx)
                .await?;
        }
        let (id,): (i64,) = sqlx::query_as(
            "INSERT INTO calibrations (created_ns, label, metadata, data, active) \
             VALUES (?, ?, ?, ?, ?) RETURNING id",
        )
        .bind(now_ns())
        .bind(&meta.label)
        .bind(serde_json::to_string(&meta.metadata)?)
        .bind(serde_json::to_string(data)?)
        .bind(i64::from(activate))
        .fetch_one(&mut *tx)
        .await?;
        tx.commit().await?;
        Ok(id)
    }

    /// Makes version `id` the active calibration.
    pub async fn activate_calibration(&self, id: i64) -> Result<(), StoreError> {
        let mut tx = self.write_tx().await?;
        sqlx::query("UPDATE calibrations SET active = 0 WHERE active = 1")
            .execute(&mut *tx)
            .await?;
        let n = sqlx::query("UPDATE calibrations SET active = 1 WHERE id = ?")
            .bind(id)
            .execute(&mut *tx)
            .await?
            .rows_affected();
        if n == 0 {
            return Err(StoreError::NotFound {
                what: "calibration",
                id,
            });
        }
        tx.commit().await?;
        Ok(())
    }

    /// The active calibration, if one is set.
    pub async fn active_calibration(&self) -> Result<Option<CalibrationRow>, StoreError> {
        let row: Option<CalibrationSql> = sqlx::query_as(
            "SELECT id, created_ns, label, metadata, data, active FROM calibrations \
             WHERE active = 1",
        )
        .fetch_optional(&self.pool)
        .await?;
        row.map(CalibrationSql::into_row).transpose()
    }

    /// One calibration version.
    pub async fn calibration(&self, id: i64) -> Result<Option<CalibrationRow>, StoreError> {
        let row: Option<CalibrationSql> = sqlx::query_as(
            "SELECT id, created_ns, label, metadata, data, active FROM calibrations WHERE id = ?",
        )
        .bind(id)
        .fetch_optional(&self.pool)
        .await?;
        row.map(CalibrationSql::into_row).transpose()
    }

    /// Every calibration version, newest first, without their data (`data` is `null`).
    pub async fn list_calibrations(&self) -> Result<Vec<CalibrationRow>, StoreError> {
        let rows: Vec<CalibrationSql> = sqlx::query_as(
            "SELECT id, created_ns, label, metadata, 'null' AS data, active FROM calibrations \
             ORDER BY id DESC",
        )
        .fetch_all(&self.pool)
        .await?;
        rows.into_iter().map(CalibrationSql::into_row).collect()
    }

    /// Stores an indicator snapshot; returns its id.
    pub async fn insert_snapshot(
        &self,
        time_ns: i64,
        data: &serde_json::Value,
    ) -> Result<i64, StoreError> {
        let (id,): (i64,) = sqlx::query_as(
            "INSERT INTO indicator_snapshots (time_ns, data) VALUES (?, ?) RETURNING id",
        )
        .bind(time_ns)
        .bind(serde_json::to_string(data)?)
        .fetch_one(&self.pool)
        .await?;
        Ok(id)
    }

    /// The newest snapshot by time.
    pub async fn latest_snapshot(&self) -> Result<Option<IndicatorSnapshotRow>, StoreError> {
        let row: Option<(i64, i64, String)> = sqlx::query_as(
            "SELECT id, time_ns, data FROM indicator_snapshots ORDER BY time_ns DESC, id DESC \
             LIMIT 1",
        )
        .fetch_optional(&self.pool)
        .await?;
        row.map(|(id, time_ns, data)| {
            Ok(IndicatorSnapshotRow {
                id,
                time_ns,
                data: serde_json::from_str(&data)?,
            })
        })
        .transpose()
    }

    /// Snapshots within `[from_ns, to_ns)`, oldest first, at most `limit` (≤ 10,000).
    pub async fn snapshot_history(
        &self,
        from_ns: i64,
        to_ns: i64,
        limit: u32,
    ) -> Result<Vec<IndicatorSnapshotRow>, StoreError> {
        let rows: Vec<(i64, i64, String)> = sqlx::query_as(
            "SELECT id, time_ns, data FROM indicator_snapshots WHERE time_ns >= ? AND time_ns < ? \
             ORDER BY time_ns, id LIMIT ?",
        )
        .bind(from_ns)
        .bind(to_ns)
        .bind(i64::from(limit.clamp(1, 10_000)))
        .fetch_all(&self.pool)
        .await?;
        rows.into_iter()
            .map(|(id, time_ns, data)| {
                Ok(IndicatorSnapshotRow {
                    id,
                    time_ns,
                    data: serde_json::from_str(&data)?,
                })
            })
            .collect()
    }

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
