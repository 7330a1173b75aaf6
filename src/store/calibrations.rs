//! Calibration versions: every influence-line calibration the site has had, one active.

use serde::{Deserialize, Serialize};
use sqlx::FromRow;

use super::{Store, StoreError};
use crate::model::time::now_ns;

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

impl Store {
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
}
