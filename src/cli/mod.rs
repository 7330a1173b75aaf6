//! The command line: one file per subcommand, each a thin layer over the rooms.

use clap::{Parser, Subcommand};
use std::io::Write;
use std::process::ExitCode;
use std::sync::atomic::{AtomicBool, Ordering};

/// Print a line on stdout like `println!`, but a closed pipe (`bridgewatch … | head -1`) is not
/// an error: printing stops quietly and the command goes on to its normal exit code (see
/// [`write_stdout`]). Evaluates to `std::io::Result<()>` for other write errors.
#[macro_export]
macro_rules! outln {
    ($($arg:tt)*) => {
        $crate::cli::write_stdout(format_args!("{}\n", format_args!($($arg)*)))
    };
}

pub(crate) mod analyze;
pub(crate) mod calibrate;
pub(crate) mod damage_spec;
pub(crate) mod evaluate;
pub(crate) mod fleet;
pub(crate) mod import;
pub(crate) mod replay;
pub(crate) mod run;
pub(crate) mod simulate;
pub(crate) mod study;

/// Exit code for a configuration error (bad site file, bad flags).
pub const EXIT_CONFIG: u8 = 2;
/// Exit code for a runtime failure.
pub const EXIT_RUNTIME: u8 = 1;
/// Exit code when another instance holds the database's lock (`store::lock`).
pub const EXIT_LOCKED: u8 = 4;

/// Where `--config` looks when it is not given.
pub const DEFAULT_CONFIG: &str = "config/default.toml";

/// The site file of `--config`. Without the option: `config/default.toml` when it exists in the
/// working directory (the repository), otherwise the default site built into the binary — so
/// `bridgewatch run` works from any folder of a fresh machine. Which one was used is logged.
pub fn load_config(
    config: Option<&std::path::Path>,
) -> Result<crate::config::Config, crate::config::ConfigError> {
    match config {
        Some(path) => crate::config::Config::load(path),
        None if std::path::Path::new(DEFAULT_CONFIG).is_file() => {
            tracing::info!("site file {DEFAULT_CONFIG} (no --config given)");
            crate::config::Config::load(DEFAULT_CONFIG)
        }
        None => {
            tracing::info!(
                "no --config given and no {DEFAULT_CONFIG} here: using the built-in default site"
            );
            Ok(crate::config::Config::default_config())
        }
    }
}

/// The error and its causes on one line, each cause once: a cause whose text the message
/// already holds (a `thiserror` message that embeds its `#[source]`) is not repeated.
pub fn error_line(e: &anyhow::Error) -> String {
    let mut line = String::new();
    for cause in e.chain() {
        let text = cause.to_string();
        if line.contains(&text) {
            continue;
        }
        if !line.is_empty() {
            line.push_str(": ");
        }
        line.push_str(&text);
    }
    line
}

#[derive(Debug, Parser)]
#[command(
    name = "bridgewatch",
    version,
    about = "Bridge weigh-in-motion and damage monitoring"
)]
pub(crate) struct Cli {
    #[command(subcommand)]
    pub command: Command,
}

#[derive(Debug, Subcommand)]
pub(crate) enum Command {
    /// Run the monitoring daemon (default: the built-in simulator, accelerated; the database in
    /// ./data/bridgewatch.db; the API on 127.0.0.1:8080).
    Run(run::RunArgs),
    /// Play synthetic traffic over a site with the built-in VBI simulator and record it to MCAP.
    Simulate(simulate::SimulateArgs),
    /// Influence lines from a recording of calibration trucks of known axle loads.
    Calibrate(calibrate::CalibrateArgs),
    /// A logger's text exports (per-event files, continuous CSV/TSV logs) into a recording.
    Import(import::ImportArgs),
    /// Weigh every vehicle of a recording and store the records in SQLite.
    Replay(replay::ReplayArgs),
    /// Compare the stored records of a replayed recording with its ground truth (COST 323).
    Evaluate(evaluate::EvaluateArgs),
    /// Time–frequency (CWT) and EMD analysis of one recorded event: JSON and SVG plots.
    Analyze(analyze::AnalyzeArgs),
    /// Run an experiment end to end (simulator → B-WIM → indicators → alarms) and write its
    /// report: Markdown, SVG figures and JSON. `bridgewatch study list` names them.
    Study(study::StudyArgs),
    /// Serve the fleet's API, overview page and metrics from the central PostgreSQL that every
    /// bridge's daemon ships to (docs/fleet.md).
    Fleet(fleet::FleetArgs),
}

static STDOUT_CLOSED: AtomicBool = AtomicBool::new(false);

/// Write to stdout. When the reader has gone away (EPIPE: `| head -1`), the rest of the output is
/// dropped without an error or a panic, and the command's exit code is unchanged; any other
/// write error is returned. Rust ignores SIGPIPE, so the write fails with `BrokenPipe` instead of
/// killing the process.
pub fn write_stdout(args: std::fmt::Arguments<'_>) -> std::io::Result<()> {
    if STDOUT_CLOSED.load(Ordering::Relaxed) {
        return Ok(());
    }
    let mut out = std::io::stdout().lock();
    match out.write_fmt(args).and_then(|()| out.flush()) {
        Err(e) if e.kind() == std::io::ErrorKind::BrokenPipe => {
            STDOUT_CLOSED.store(true, Ordering::Relaxed);
            Ok(())
        }
        r => r,
    }
}

/// True once stdout was found closed.
pub fn stdout_closed() -> bool {
    STDOUT_CLOSED.load(Ordering::Relaxed)
}

/// Parse the command line and run it.
pub fn main() -> ExitCode {
    let cli = Cli::parse();
    init_tracing();
    let result = match cli.command {
        Command::Run(args) => run::run(args).map(|()| None),
        Command::Simulate(args) => simulate::run(args).map(|()| None),
        Command::Calibrate(args) => calibrate::run(args).map(|()| None),
        Command::Import(args) => import::run(args),
        Command::Replay(args) => replay::run(args),
        Command::Evaluate(args) => evaluate::run(args).map(|()| None),
        Command::Analyze(args) => analyze::run(args).map(|()| None),
        Command::Study(args) => study::run(args).map(|()| None),
        Command::Fleet(args) => fleet::run(args).map(|()| None),
    };
    match result {
        Ok(None) => ExitCode::SUCCESS,
        Ok(Some(code)) => ExitCode::from(code),
        Err(e) => {
            eprintln!("error: {}", error_line(&e));
            if e.downcast_ref::<crate::config::ConfigError>().is_some() {
                ExitCode::from(EXIT_CONFIG)
            } else if e.downcast_ref::<crate::store::LockError>().is_some() {
                ExitCode::from(EXIT_LOCKED)
            } else {
                ExitCode::from(EXIT_RUNTIME)
            }
        }
    }
}

fn init_tracing() {
    let filter = tracing_subscriber::EnvFilter::try_from_default_env()
        .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("info"));
    let _ = tracing_subscriber::fmt()
        .with_env_filter(filter)
        .with_writer(std::io::stderr)
        // Colour only for a person at a terminal: journald and log files get plain text.
        .with_ansi(
            std::io::IsTerminal::is_terminal(&std::io::stderr())
                && std::env::var_os("NO_COLOR").is_none(),
        )
        .try_init();
}

/// Parse a duration such as `2h`, `90s`, `15min`, `1d`, `1y` into seconds.
pub fn parse_duration_s(s: &str) -> Result<f64, String> {
    let s = s.trim();
    let split = s
        .find(|c: char| !(c.is_ascii_digit() || c == '.'))
        .unwrap_or(s.len());
    let (num, unit) = s.split_at(split);
    let v: f64 = num
        .parse()
        .map_err(|_| format!("'{s}' is not a duration like 2h, 90s, 7d"))?;
    let f = match unit.trim() {
        "" | "s" => 1.0,
        "ms" => 1e-3,
        "m" | "min" => 60.0,
        "h" => 3600.0,
        "d" => 86400.0,
        "w" => 7.0 * 86400.0,
        "y" => 365.0 * 86400.0,
        u => {
            return Err(format!(
                "unknown duration unit '{u}' in '{s}' (use s, min, h, d, w, y)"
            ));
        }
    };
    Ok(v * f)
}

#[cfg(test)]
mod tests {
    #[test]
    fn durations() {
        assert_eq!(super::parse_duration_s("2h").unwrap(), 7200.0);
        assert_eq!(super::parse_duration_s("90s").unwrap(), 90.0);
        assert_eq!(super::parse_duration_s("1.5d").unwrap(), 129600.0);
        assert!(super::parse_duration_s("2 parsecs").is_err());
    }
}
