//! The checkpoint: the monitor's state and where ingest stopped (with the resume point), one
//! row rewritten in place — in the same transaction as the records it covers.

use serde::{Deserialize, Serialize};
use sqlx::SqliteConnection;

use super::{Store, StoreError};
use crate::model::time::now_ns;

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
}
