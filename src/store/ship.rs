//! What the fleet shipper (`fleet::ship`) reads from the edge database: rows after a mark, in
//! local id order, and the marks themselves.
//!
//! The local SQLite is the durable buffer of a bridge; the central PostgreSQL is a copy. The
//! shipper needs four append-only streams read in commit order — vehicles, indicator snapshots,
//! alarm transitions (`alarm_events`) and calibration versions — plus the alarm rows themselves,
//! which change in place. Every write of the store runs in one `BEGIN IMMEDIATE` transaction
//! and SQLite assigns the `INTEGER PRIMARY KEY` inside it, so ascending id is commit order: a
//! mark "shipped up to id N" never skips a row that commits later. The marks live in
//! `ship_marks` (migration 0003) and survive any stop.

use super::alarms::{ALARM_COLUMNS, RawAlarm};
use super::vehicles::{VEHICLE_COLUMNS, VehicleSql};
use super::{
    AlarmEventRow, AlarmRow, CalibrationRow, IndicatorSnapshotRow, Store, StoreError, VehicleRow,
};
use crate::model::time::now_ns;

/// The streams the shipper keeps a mark for.
pub const SHIP_STREAMS: [&str; 4] = ["vehicles", "snapshots", "alarm_events", "calibrations"];

/// Rows not yet shipped, per stream (local rows with an id above the mark).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub struct ShipBacklog {
    pub vehicles: i64,
    pub snapshots: i64,
    pub alarm_events: i64,
    pub calibrations: i64,
}

impl ShipBacklog {
    pub fn total(&self) -> i64 {
        self.vehicles + self.snapshots + self.alarm_events + self.calibrations
    }
}

/// The shipped-up-to marks (local row ids; 0 = nothing shipped).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub struct ShipMarks {
    pub vehicles: i64,
    pub snapshots: i64,
    pub alarm_events: i64,
    pub calibrations: i64,
}

impl ShipMarks {
    /// The smaller of each pair (resume from whichever side knows less).
    pub fn min(self, o: ShipMarks) -> ShipMarks {
        ShipMarks {
            vehicles: self.vehicles.min(o.vehicles),
            snapshots: self.snapshots.min(o.snapshots),
            alarm_events: self.alarm_events.min(o.alarm_events),
            calibrations: self.calibrations.min(o.calibrations),
        }
    }
}

fn table_of(stream: &str) -> &'static str {
    match stream {
        "vehicles" => "vehicles",
        "snapshots" => "indicator_snapshots",
        "alarm_events" => "alarm_events",
        _ => "calibrations",
    }
}

impl Store {
    /// The marks as stored (0 for a stream never shipped).
    pub async fn ship_marks(&self) -> Result<ShipMarks, StoreError> {
        let rows: Vec<(String, i64)> = sqlx::query_as("SELECT stream, last_id FROM ship_marks")
            .fetch_all(&self.pool)
            .await?;
        let mut m = ShipMarks::default();
        for (s, id) in rows {
            match s.as_str() {
                "vehicles" => m.vehicles = id,
                "snapshots" => m.snapshots = id,
                "alarm_events" => m.alarm_events = id,
                "calibrations" => m.calibrations = id,
                _ => {}
            }
        }
        Ok(m)
    }

    /// Stores all four marks in one transaction.
    pub async fn save_ship_marks(&self, m: &ShipMarks) -> Result<(), StoreError> {
        let mut tx = self.write_tx().await?;
        let now = now_ns();
        for (stream, id) in [
            ("vehicles", m.vehicles),
            ("snapshots", m.snapshots),
            ("alarm_events", m.alarm_events),
            ("calibrations", m.calibrations),
        ] {
            sqlx::query(
                "INSERT INTO ship_marks (stream, last_id, updated_ns) VALUES (?, ?, ?) \
                 ON CONFLICT (stream) DO UPDATE SET last_id = excluded.last_id, \
                 updated_ns = excluded.updated_ns",
            )
            .bind(stream)
            .bind(id)
            .bind(now)
            .execute(&mut *tx)
            .await?;
        }
        tx.commit().await?;
        Ok(())
    }

    /// The edge's fleet instance id (migration 0004): made at the first call (128 random bits,
    /// hex), the same ever after. Sent with every shipment so that the central database can
    /// tell two edges shipping under one site id apart.
    pub async fn edge_instance(&self) -> Result<String, StoreError> {
        if let Some((id,)) = sqlx::query_as::<_, (String,)>("SELECT instance FROM edge_instance")
            .fetch_optional(&self.pool)
            .await?
        {
            return Ok(id);
        }
        let mut tx = self.write_tx().await?;
        sqlx::query(
            "INSERT OR IGNORE INTO edge_instance (id, instance, created_ns) VALUES (1, ?, ?)",
        )
        .bind(format!("{:032x}", rand::random::<u128>()))
        .bind(now_ns())
        .execute(&mut *tx)
        .await?;
        let (id,): (String,) = sqlx::query_as("SELECT instance FROM edge_instance")
            .fetch_one(&mut *tx)
            .await?;
        tx.commit().await?;
        Ok(id)
    }

    /// Rows above the marks, per stream.
    pub async fn ship_backlog(&self, m: &ShipMarks) -> Result<ShipBacklog, StoreError> {
        let mut out = [0i64; 4];
        for (i, (stream, mark)) in SHIP_STREAMS
            .iter()
            .zip([m.vehicles, m.snapshots, m.alarm_events, m.calibrations])
            .enumerate()
        {
            let (n,): (i64,) = sqlx::query_as(sqlx::AssertSqlSafe(format!(
                "SELECT count(*) FROM {} WHERE id > ?",
                table_of(stream)
            )))
            .bind(mark)
            .fetch_one(&self.pool)
            .await?;
            out[i] = n;
        }
        Ok(ShipBacklog {
            vehicles: out[0],
            snapshots: out[1],
            alarm_events: out[2],
            calibrations: out[3],
        })
    }

    /// Up to `limit` vehicles with `id > after_id`, ascending id (their signals stay local).
    pub async fn vehicles_after_id(
        &self,
        after_id: i64,
        limit: u32,
    ) -> Result<Vec<VehicleRow>, StoreError> {
        let rows: Vec<VehicleSql> = sqlx::query_as(sqlx::AssertSqlSafe(format!(
            "SELECT {VEHICLE_COLUMNS} FROM vehicles WHERE id > ? ORDER BY id LIMIT ?"
        )))
        .bind(after_id)
        .bind(i64::from(limit.max(1)))
        .fetch_all(&self.pool)
        .await?;
        rows.into_iter().map(VehicleSql::into_row).collect()
    }

    /// Up to `limit` snapshots with `id > after_id`, ascending id.
    pub async fn snapshots_after_id(
        &self,
        after_id: i64,
        limit: u32,
    ) -> Result<Vec<IndicatorSnapshotRow>, StoreError> {
        let rows: Vec<super::snapshots::SnapshotSql> = sqlx::query_as(
            "SELECT id, time_ns, data FROM indicator_snapshots WHERE id > ? ORDER BY id LIMIT ?",
        )
        .bind(after_id)
        .bind(i64::from(limit.max(1)))
        .fetch_all(&self.pool)
        .await?;
        rows.into_iter()
            .map(IndicatorSnapshotRow::from_sql)
            .collect()
    }

    /// Up to `limit` alarm transitions with `id > after_id`, ascending id.
    pub async fn alarm_events_after_id(
        &self,
        after_id: i64,
        limit: u32,
    ) -> Result<Vec<AlarmEventRow>, StoreError> {
        Ok(sqlx::query_as(
            "SELECT id, alarm_id, state, at_ns, value, by FROM alarm_events WHERE id > ? \
             ORDER BY id LIMIT ?",
        )
        .bind(after_id)
        .bind(i64::from(limit.max(1)))
        .fetch_all(&self.pool)
        .await?)
    }

    /// The alarms with these ids (any state), ascending id.
    pub async fn alarms_by_ids(&self, ids: &[i64]) -> Result<Vec<AlarmRow>, StoreError> {
        let mut out = Vec::with_capacity(ids.len());
        for part in ids.chunks(500) {
            let marks = vec!["?"; part.len()].join(", ");
            let sql =
                format!("SELECT {ALARM_COLUMNS} FROM alarms WHERE id IN ({marks}) ORDER BY id");
            let mut q = sqlx::query_as::<_, RawAlarm>(sqlx::AssertSqlSafe(sql));
            for id in part {
                q = q.bind(id);
            }
            for r in q.fetch_all(&self.pool).await? {
                out.push(r.into_row()?);
            }
        }
        Ok(out)
    }

    /// Calibration versions with `id > after_id`, ascending, with their data.
    pub async fn calibrations_after_id(
        &self,
        after_id: i64,
    ) -> Result<Vec<CalibrationRow>, StoreError> {
        let mut out = Vec::new();
        let ids: Vec<(i64,)> =
            sqlx::query_as("SELECT id FROM calibrations WHERE id > ? ORDER BY id")
                .bind(after_id)
                .fetch_all(&self.pool)
                .await?;
        for (id,) in ids {
            if let Some(c) = self.calibration(id).await? {
                out.push(c);
            }
        }
        Ok(out)
    }
}

impl Store {
    /// The id of the active calibration, without its data.
    pub async fn active_calibration_id(&self) -> Result<Option<i64>, StoreError> {
        let row: Option<(i64,)> = sqlx::query_as("SELECT id FROM calibrations WHERE active = 1")
            .fetch_optional(&self.pool)
            .await?;
        Ok(row.map(|(id,)| id))
    }
}
