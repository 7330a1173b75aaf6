//! The SQLite repository: everything bridgewatch must keep across a restart.
//!
//! The store exists so that the daemon and `replay` can hand their results to one durable place
//! and the API can read them back. It owns the schema (plain SQL in `migrations/`, embedded with
//! `sqlx::migrate!()`), the natural keys that make replays idempotent (`UNIQUE(lane, time_ns)` on
//! vehicles, `UNIQUE(start_ns, lane)` on rejected events), the ingest checkpoint that lets a
//! restart continue where it stopped, the alarm history and the webhook outbox that the `alert`
//! room drains.
//!
//! Durability: WAL journal with `synchronous = FULL`. A `kill -9` of the process never loses a
//! committed transaction in WAL mode (the WAL frames are in the OS page cache); FULL additionally
//! makes every commit survive a power cut, at the cost of one fsync per commit, which is cheap
//! because writers batch (one transaction per batch of vehicles). See `docs/storage.md`.
//!
//! All queries are runtime `sqlx::query`/`query_as` with `FromRow`, so no `DATABASE_URL` is
//! needed to build.

mod alarms;
mod calibrations;
mod checkpoint;
mod codec;
pub(crate) mod lock;
mod outbox;
mod resume;
mod retention;
mod ship;
mod snapshots;
mod truths;
mod vehicles;

use std::path::{Path, PathBuf};
use std::str::FromStr;
use std::time::Duration;

use sqlx::SqlitePool;
use sqlx::sqlite::{SqliteConnectOptions, SqliteJournalMode, SqlitePoolOptions, SqliteSynchronous};

pub use alarms::{AlarmEventRow, AlarmFilter, AlarmRow, AlarmStatus, AlarmTransition, AlertNotice};
pub use calibrations::{CalibrationMeta, CalibrationRow};
pub use checkpoint::Checkpoint;
pub use codec::{SIGNALS_FORMAT, decode_signals, encode_signals};
pub use lock::{DbLock, LockError};
pub use outbox::{Delivery, NewOutbox, OutboxRow, OutboxStats};
pub use ship::{SHIP_STREAMS, ShipBacklog, ShipMarks};
pub(crate) use snapshots::IndicatorSnapshotRow;
pub use vehicles::{
    BatchCounts, Cursor, DayCount, IngestBatch, InsertCounts, Page, VehicleQuery, VehicleRow,
};

/// Errors of the store room.
#[derive(Debug, thiserror::Error)]
pub enum StoreError {
    #[error("cannot create the database directory {path}: {source}")]
    CreateDir {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("invalid database location {0:?}")]
    BadLocation(String),
    #[error("database error: {0}")]
    Sqlx(#[from] sqlx::Error),
    #[error("migration failed: {0}")]
    Migrate(#[from] sqlx::migrate::MigrateError),
    #[error("JSON encoding failed: {0}")]
    Json(#[from] serde_json::Error),
    #[error("stored event signals are corrupt: {0}")]
    CorruptSignals(String),
    #[error("stored row is corrupt: {0}")]
    Corrupt(String),
    #[error("invalid cursor {0:?} (expected \"<time_ns>:<lane>\")")]
    BadCursor(String),
    #[error("{what} {id} not found")]
    NotFound { what: &'static str, id: i64 },
    #[error("invalid request: {0}")]
    Invalid(String),
}

/// A handle on the database; cheap to clone (a connection pool inside).
#[derive(Debug, Clone)]
pub struct Store {
    pool: SqlitePool,
}

/// Largest number of bound parameters per statement we generate (SQLite's default limit is
/// 32 766 since 3.32; we stay well below it).
pub(crate) const MAX_BINDS: usize = 30_000;

impl Store {
    /// Opens (creating if needed) the database at `location` — a file path or a `sqlite:` URL —
    /// sets WAL + `synchronous=FULL`, and runs the embedded migrations.
    ///
    /// `sqlite::memory:` gives a private in-memory database (one connection), for tests.
    pub async fn open(location: impl AsRef<str>) -> Result<Store, StoreError> {
        let location = location.as_ref();
        let memory = location.contains(":memory:") || location.contains("mode=memory");
        let opts = if location.starts_with("sqlite:") {
            SqliteConnectOptions::from_str(location)
                .map_err(|_| StoreError::BadLocation(location.to_string()))?
        } else {
            if location.is_empty() {
                return Err(StoreError::BadLocation(location.to_string()));
            }
            SqliteConnectOptions::new().filename(location)
        };
        if !memory {
            let path = opts.get_filename().to_path_buf();
            if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
                std::fs::create_dir_all(dir).map_err(|source| StoreError::CreateDir {
                    path: dir.to_path_buf(),
                    source,
                })?;
            }
        }
        let opts = opts
            .create_if_missing(true)
            .journal_mode(if memory {
                SqliteJournalMode::Memory
            } else {
                SqliteJournalMode::Wal
            })
            .synchronous(SqliteSynchronous::Full)
            .foreign_keys(true)
            .busy_timeout(Duration::from_secs(10));
        let pool = SqlitePoolOptions::new()
            .max_connections(if memory { 1 } else { 4 })
            // An in-memory database lives as long as its connection: never let it idle out.
            .idle_timeout(if memory {
                None
            } else {
                Some(Duration::from_secs(600))
            })
            .max_lifetime(if memory {
                None
            } else {
                Some(Duration::from_secs(3600))
            })
            .connect_with(opts)
            .await?;
        sqlx::migrate!("./migrations").run(&pool).await?;
        tracing::debug!(location, "store opened");
        Ok(Store { pool })
    }

    /// Opens the database file at `path`.
    pub async fn open_path(path: &Path) -> Result<Store, StoreError> {
        Store::open(path.to_string_lossy()).await
    }

    /// Starts a write transaction with `BEGIN IMMEDIATE`.
    ///
    /// A deferred `BEGIN` takes the write lock only at the first write; in WAL mode, if another
    /// connection committed in between, SQLite returns `SQLITE_BUSY` at once (the busy timeout
    /// cannot help: the snapshot is stale). Taking the lock up front makes writers queue on the
    /// busy timeout instead. Every transaction of the store writes, so every one uses this.
    pub(crate) async fn write_tx(
        &self,
    ) -> Result<sqlx::Transaction<'static, sqlx::Sqlite>, sqlx::Error> {
        self.pool.begin_with("BEGIN IMMEDIATE").await
    }

    /// The underlying pool, for rooms that need a query the store does not offer yet.
    pub fn pool(&self) -> &SqlitePool {
        &self.pool
    }

    /// Runs SQLite's `PRAGMA integrity_check`; `Ok(true)` when the database is sound.
    pub async fn integrity_ok(&self) -> Result<bool, StoreError> {
        let rows: Vec<(String,)> = sqlx::query_as("PRAGMA integrity_check")
            .fetch_all(&self.pool)
            .await?;
        Ok(rows.len() == 1 && rows[0].0 == "ok")
    }

    /// Closes every connection (checkpointing the WAL).
    pub async fn close(&self) {
        self.pool.close().await;
    }
}

/// SQLite stores NaN as NULL; read a nullable REAL back as NaN.
pub(crate) fn nan_if_null(v: Option<f64>) -> f64 {
    v.unwrap_or(f64::NAN)
}

/// Encodes a float array as JSON with non-finite values as `null`.
pub(crate) fn floats_to_json(v: &[f64]) -> String {
    let items: Vec<Option<f64>> = v.iter().map(|x| x.is_finite().then_some(*x)).collect();
    serde_json::to_string(&items).unwrap_or_else(|_| "[]".to_string())
}

/// Decodes a float array written by [`floats_to_json`] (`null` → NaN).
pub(crate) fn floats_from_json(s: &str) -> Result<Vec<f64>, StoreError> {
    let items: Vec<Option<f64>> = serde_json::from_str(s)?;
    Ok(items.into_iter().map(nan_if_null).collect())
}
