//! What a restarted source needs from the store to continue without reusing identities.
//!
//! The simulator numbers its ground-truth vehicles from 0 in every run; after seven restarts one
//! database held seven vehicles with truth id 0. The daemon now offsets each run's ids by
//! [`Store::next_truth_id`], one more than the largest id stored (truths commit in the same
//! transaction as the vehicles that reference them, so an id that was never stored may be
//! reused, but a stored one never is).

use super::{Store, StoreError};

impl Store {
    /// One more than the largest stored truth id (0 on an empty database).
    pub async fn next_truth_id(&self) -> Result<u64, StoreError> {
        let (max,): (Option<i64>,) = sqlx::query_as("SELECT max(truth_id) FROM truth_vehicles")
            .fetch_one(&self.pool)
            .await?;
        Ok(max.map_or(0, |m| (m + 1).max(0) as u64))
    }
}
