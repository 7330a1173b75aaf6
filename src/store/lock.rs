//! One instance per database: an advisory lock on `<database>.lock`, held for the process's life.
//!
//! Two daemons (or a daemon and a `replay`) on one SQLite file each kept their own checkpoint and
//! overwrote the other's; SQLite's own locking serialises transactions but cannot tell that two
//! writers are one too many. `bridgewatch run` and `bridgewatch replay` therefore take an
//! exclusive `flock` on a file next to the database before opening it (std's
//! `File::try_lock`), write their PID into it, and keep it until they exit; the kernel releases
//! the lock when the process ends, even after `kill -9`, so a stale file never blocks a restart.
//! A second instance fails at once with [`LockError::Locked`], naming the lock file and the PID
//! of the holder (exit code 4, `docs/daemon.md`). Readers that do not write (`evaluate`, the
//! API of the running daemon) do not take the lock.

use std::fs::{File, OpenOptions, TryLockError};
use std::io::{Read, Seek, SeekFrom, Write};
use std::path::{Path, PathBuf};
use std::str::FromStr;

use sqlx::sqlite::SqliteConnectOptions;

/// Why the lock could not be taken.
#[derive(Debug, thiserror::Error)]
pub enum LockError {
    #[error(
        "the database {database} is in use by another bridgewatch instance{} (lock file {}); stop it first, or use another --db",
        .pid.map(|p| format!(" (pid {p})")).unwrap_or_default(),
        .lock.display()
    )]
    Locked {
        database: String,
        lock: PathBuf,
        pid: Option<u32>,
    },
    #[error("cannot lock {}: {source}", .lock.display())]
    Io {
        lock: PathBuf,
        source: std::io::Error,
    },
}

/// The held lock; dropping it (or the process ending) releases it. The file itself stays.
#[derive(Debug)]
pub struct DbLock {
    _file: File,
    path: PathBuf,
}

impl DbLock {
    /// The lock file of a database location (a path or a `sqlite:` URL): `<file>.lock`.
    /// `None` for an in-memory database, which no other process can open.
    pub fn path_for(location: &str) -> Option<PathBuf> {
        if location.contains(":memory:") || location.contains("mode=memory") {
            return None;
        }
        let file = if location.starts_with("sqlite:") {
            SqliteConnectOptions::from_str(location)
                .ok()?
                .get_filename()
                .to_path_buf()
        } else {
            PathBuf::from(location)
        };
        let mut name = file.file_name()?.to_os_string();
        name.push(".lock");
        Some(file.with_file_name(name))
    }

    /// Takes the exclusive lock for database `location` without waiting (creating the
    /// directory and the lock file if needed) and writes this process's PID into it.
    /// `Ok(None)` for an in-memory database.
    pub fn acquire(location: &str) -> Result<Option<DbLock>, LockError> {
        let Some(path) = Self::path_for(location) else {
            return Ok(None);
        };
        let io = |source| LockError::Io {
            lock: path.clone(),
            source,
        };
        if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
            std::fs::create_dir_all(dir).map_err(io)?;
        }
        // No truncation before the lock is ours: the file holds the holder's PID.
        let mut file = OpenOptions::new()
            .read(true)
            .write(true)
            .create(true)
            .truncate(false)
            .open(&path)
            .map_err(io)?;
        match file.try_lock() {
            Ok(()) => {}
            Err(TryLockError::WouldBlock) => {
                let mut text = String::new();
                let _ = file.read_to_string(&mut text);
                return Err(LockError::Locked {
                    database: location.to_string(),
                    lock: path,
                    pid: text.trim().parse().ok(),
                });
            }
            Err(TryLockError::Error(e)) => return Err(io(e)),
        }
        file.set_len(0).map_err(io)?;
        file.seek(SeekFrom::Start(0)).map_err(io)?;
        writeln!(file, "{}", std::process::id()).map_err(io)?;
        file.sync_all().map_err(io)?;
        tracing::debug!(lock = %path.display(), "database lock taken");
        Ok(Some(DbLock { _file: file, path }))
    }

    /// The lock file.
    pub fn path(&self) -> &Path {
        &self.path
    }
}
