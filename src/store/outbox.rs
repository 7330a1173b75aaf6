//! The durable webhook outbox: rows are written with the alarm change that caused them and
//! removed from the queue only when a receiver has accepted them.

use serde::{Deserialize, Serialize};
use sqlx::{FromRow, SqliteConnection};

use super::{Store, StoreError};
use crate::model::time::now_ns;

/// An outbox row to be written (one per receiver).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct NewOutbox {
    pub receiver: String,
    /// Alertmanager fingerprint of the alert (for receivers' deduplication).
    pub fingerprint: String,
    /// The exact JSON body to send.
    pub payload: String,
}

/// A stored outbox row.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, FromRow)]
pub struct OutboxRow {
    pub id: i64,
    pub receiver: String,
    pub alarm_id: Option<i64>,
    pub fingerprint: String,
    pub payload: String,
    /// Wall-clock time the row was queued.
    pub created_ns: i64,
    /// Data time of the alarm transition that queued it (`None` for rows not tied to one).
    pub data_ns: Option<i64>,
    pub attempts: i64,
    pub next_attempt_ns: i64,
    pub delivered_ns: Option<i64>,
    pub last_error: Option<String>,
    pub last_status: Option<i64>,
}

/// The delivery status of one webhook notification: the outbox row without its body.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, FromRow)]
pub struct Delivery {
    pub id: i64,
    pub receiver: String,
    pub created_ns: i64,
    pub attempts: i64,
    pub next_attempt_ns: i64,
    pub delivered_ns: Option<i64>,
    pub last_error: Option<String>,
    pub last_status: Option<i64>,
}

/// Queue statistics of one receiver.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, FromRow)]
pub struct OutboxStats {
    pub receiver: String,
    pub pending: i64,
    pub delivered: i64,
    /// Creation time of the oldest undelivered row.
    pub oldest_pending_ns: Option<i64>,
    /// Attempts made on the head of the queue.
    pub head_attempts: Option<i64>,
    pub last_error: Option<String>,
    pub last_status: Option<i64>,
}

/// Writes `rows`; `created_ns` and the first `next_attempt_ns` are the wall clock (as
/// `delivered_ns`), `data_ns` the data time of the transition (`None` when not from an alarm).
pub(crate) async fn insert_outbox_in(
    conn: &mut SqliteConnection,
    alarm_id: Option<i64>,
    rows: &[NewOutbox],
    data_ns: Option<i64>,
) -> Result<Vec<i64>, StoreError> {
    let mut ids = Vec::with_capacity(rows.len());
    let now = now_ns();
    for r in rows {
        let (id,): (i64,) = sqlx::query_as(
            "INSERT INTO webhook_outbox (receiver, alarm_id, fingerprint, payload, created_ns, \
             data_ns, next_attempt_ns) VALUES (?, ?, ?, ?, ?, ?, ?) RETURNING id",
        )
        .bind(&r.receiver)
        .bind(alarm_id)
        .bind(&r.fingerprint)
        .bind(&r.payload)
        .bind(now)
        .bind(data_ns)
        .bind(now)
        .fetch_one(&mut *conn)
        .await?;
        ids.push(id);
    }
    Ok(ids)
}

const OUTBOX_COLUMNS: &str = "id, receiver, alarm_id, fingerprint, payload, created_ns, data_ns, attempts, \
     next_attempt_ns, delivered_ns, last_error, last_status";

impl Store {
    /// Writes outbox rows not tied to an alarm (tests, manual re-sends).
    pub async fn enqueue_outbox(&self, rows: &[NewOutbox]) -> Result<Vec<i64>, StoreError> {
        let mut tx = self.write_tx().await?;
        let ids = insert_outbox_in(&mut tx, None, rows, None).await?;
        tx.commit().await?;
        Ok(ids)
    }

    /// The oldest undelivered row of `receiver` (head of its queue).
    pub async fn outbox_head(&self, receiver: &str) -> Result<Option<OutboxRow>, StoreError> {
        Ok(sqlx::query_as(sqlx::AssertSqlSafe(format!(
            "SELECT {OUTBOX_COLUMNS} FROM webhook_outbox WHERE receiver = ? AND delivered_ns IS \
             NULL ORDER BY id LIMIT 1"
        )))
        .bind(receiver)
        .fetch_optional(&self.pool)
        .await?)
    }

    /// Every row of `receiver`, oldest first (for tests and inspection).
    pub async fn outbox_rows(&self, receiver: &str) -> Result<Vec<OutboxRow>, StoreError> {
        Ok(sqlx::query_as(sqlx::AssertSqlSafe(format!(
            "SELECT {OUTBOX_COLUMNS} FROM webhook_outbox WHERE receiver = ? ORDER BY id"
        )))
        .bind(receiver)
        .fetch_all(&self.pool)
        .await?)
    }

    /// The webhook notifications of alarm `id`, one per receiver and transition, oldest first.
    pub(crate) async fn deliveries_for_alarm(&self, id: i64) -> Result<Vec<Delivery>, StoreError> {
        Ok(sqlx::query_as(
            "SELECT id, receiver, created_ns, attempts, next_attempt_ns, delivered_ns, \
             last_error, last_status FROM webhook_outbox WHERE alarm_id = ? ORDER BY id",
        )
        .bind(id)
        .fetch_all(&self.pool)
        .await?)
    }

    /// Marks row `id` delivered with the receiver's HTTP status.
    pub async fn mark_delivered(&self, id: i64, status: u16, at_ns: i64) -> Result<(), StoreError> {
        sqlx::query(
            "UPDATE webhook_outbox SET delivered_ns = ?, attempts = attempts + 1, \
             last_status = ?, last_error = NULL WHERE id = ?",
        )
        .bind(at_ns)
        .bind(i64::from(status))
        .bind(id)
        .execute(&self.pool)
        .await?;
        Ok(())
    }

    /// Records a failed attempt on row `id` and when the next one is due.
    pub async fn mark_failed(
        &self,
        id: i64,
        status: Option<u16>,
        error: &str,
        next_attempt_ns: i64,
    ) -> Result<(), StoreError> {
        sqlx::query(
            "UPDATE webhook_outbox SET attempts = attempts + 1, last_status = ?, last_error = ?, \
             next_attempt_ns = ? WHERE id = ?",
        )
        .bind(status.map(i64::from))
        .bind(error)
        .bind(next_attempt_ns)
        .bind(id)
        .execute(&self.pool)
        .await?;
        Ok(())
    }

    /// Queue statistics per receiver.
    pub async fn outbox_stats(&self) -> Result<Vec<OutboxStats>, StoreError> {
        Ok(sqlx::query_as(
            "SELECT o.receiver AS receiver, \
               sum(o.delivered_ns IS NULL) AS pending, \
               sum(o.delivered_ns IS NOT NULL) AS delivered, \
               min(CASE WHEN o.delivered_ns IS NULL THEN o.created_ns END) AS oldest_pending_ns, \
               (SELECT h.attempts FROM webhook_outbox h WHERE h.receiver = o.receiver \
                  AND h.delivered_ns IS NULL ORDER BY h.id LIMIT 1) AS head_attempts, \
               (SELECT l.last_error FROM webhook_outbox l WHERE l.receiver = o.receiver \
                  AND l.attempts > 0 ORDER BY l.id DESC LIMIT 1) AS last_error, \
               (SELECT l.last_status FROM webhook_outbox l WHERE l.receiver = o.receiver \
                  AND l.attempts > 0 ORDER BY l.id DESC LIMIT 1) AS last_status \
             FROM webhook_outbox o GROUP BY o.receiver ORDER BY o.receiver",
        )
        .fetch_all(&self.pool)
        .await?)
    }
}
