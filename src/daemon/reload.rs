//! SIGHUP: never a silent kill.
//!
//! `systemctl reload`, a terminal closing, or a careless `kill -HUP` send SIGHUP, whose default
//! action ends the process without a clean shutdown and without a log line. The daemon installs
//! a handler before its slow setup. Reloading the site file in place (webhook receivers, alarm
//! thresholds) is not implemented yet: the receivers live in the dispatcher's tasks and the
//! thresholds inside the monitor's state, and swapping either mid-stream needs its own
//! messages to the writer. Until then SIGHUP is ignored with a WARN that says so, and the
//! operator restarts the service to apply a changed site file (`docs/daemon.md`).

/// Installs the SIGHUP handler on the current tokio runtime: each SIGHUP logs a warning and
/// changes nothing. Call inside the runtime, as early as possible.
pub fn handle_sighup() -> std::io::Result<()> {
    #[cfg(unix)]
    {
        use tokio::signal::unix::{SignalKind, signal};
        let mut hup = signal(SignalKind::hangup())?;
        tokio::spawn(async move {
            while hup.recv().await.is_some() {
                tracing::warn!(
                    "SIGHUP received and ignored: reloading the site file is not supported; restart the service to apply a changed configuration"
                );
            }
        });
    }
    Ok(())
}
