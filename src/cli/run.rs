//! `bridgewatch run`: the daemon. With no arguments it runs the built-in simulator accelerated on
//! the default site, keeps everything in `./data/bridgewatch.db` and serves the API on
//! 127.0.0.1:8080.

use std::path::PathBuf;

use anyhow::Context;
use clap::Args;

use crate::config::Config;
use crate::config::daemon::Source;

#[derive(Debug, Args)]
pub(crate) struct RunArgs {
    /// Site file (its `[daemon]` section holds the defaults of the flags below).
    /// Default: `config/default.toml` if that file exists here, else the built-in default site.
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Replay this MCAP recording instead of the simulator.
    #[arg(long, value_name = "FILE", conflicts_with = "tcp")]
    pub replay: Option<String>,
    /// Read a live logger's TCP feed at HOST:PORT (docs/tcp-feed.md) instead of the simulator.
    #[arg(long, value_name = "HOST:PORT")]
    pub tcp: Option<String>,
    /// Simulator/replay pace: a factor (60 = an hour per minute), `realtime` or `max`.
    #[arg(long, value_parser = parse_speed)]
    pub speed: Option<f64>,
    /// SQLite database file.
    #[arg(long)]
    pub db: Option<String>,
    /// Address for the HTTP API.
    #[arg(long)]
    pub listen: Option<String>,
    /// Record every block to hourly MCAP files in this directory.
    #[arg(long, value_name = "DIR")]
    pub record: Option<String>,
    /// Simulator seed.
    #[arg(long)]
    pub seed: Option<u64>,
    /// Simulator damage scenario, repeatable (as for `simulate`): `global:3%@1h`, …
    #[arg(long = "damage", value_name = "SPEC")]
    pub damage: Vec<String>,
    /// Simulator mean vehicles per day over all lanes.
    #[arg(long, value_name = "N")]
    pub vehicles_per_day: Option<f64>,
}

fn parse_speed(s: &str) -> Result<f64, String> {
    match s {
        "realtime" | "real-time" => Ok(1.0),
        "max" => Ok(0.0),
        _ => s
            .trim_end_matches('x')
            .parse::<f64>()
            .ok()
            .filter(|v| v.is_finite() && *v >= 0.0)
            .ok_or_else(|| {
                format!("'{s}' is not a speed: use a factor like 60, `realtime` or `max`")
            }),
    }
}

fn config_with_overrides(args: &RunArgs) -> anyhow::Result<Config> {
    let mut config = super::load_config(args.config.as_deref())?;
    let d = &mut config.daemon;
    if let Some(p) = &args.replay {
        d.source = Source::Replay { path: p.clone() };
    }
    if let Some(a) = &args.tcp {
        d.source = Source::Tcp { address: a.clone() };
    }
    if let Some(s) = args.speed {
        d.speed = s;
    }
    if let Some(db) = &args.db {
        d.database = db.clone();
    }
    if let Some(l) = &args.listen {
        d.listen = l.clone();
    }
    if let Some(r) = &args.record {
        d.record_dir = Some(r.clone());
    }
    if let Some(s) = args.seed {
        d.seed = s;
    }
    if let Some(v) = args.vehicles_per_day {
        config.simulator.traffic.vehicles_per_day = v;
    }
    for spec in &args.damage {
        config
            .simulator
            .damage
            .push(super::damage_spec::parse(spec).map_err(anyhow::Error::msg)?);
    }
    let mut problems = config.daemon.validate();
    problems.extend(config.simulator.validate(&config.site.channels));
    if !problems.is_empty() {
        return Err(crate::config::ConfigError::Invalid {
            path: "command-line overrides".into(),
            problems,
        }
        .into());
    }
    Ok(config)
}

pub fn run(args: RunArgs) -> anyhow::Result<()> {
    let config = config_with_overrides(&args)?;
    let token = std::env::var(&config.daemon.token_env)
        .ok()
        .filter(|t| !t.trim().is_empty());
    if token.is_none() {
        tracing::info!(
            "no API token in ${}: the API is read-only (acknowledging alarms needs a token)",
            config.daemon.token_env
        );
    }
    // One instance per database: held until this function returns (store::lock).
    let _lock = crate::store::DbLock::acquire(&config.daemon.database)?;
    let rt = tokio::runtime::Runtime::new().context("starting the async runtime")?;
    rt.block_on(async move {
        // Before the slow setup: SIGHUP's default action would kill the daemon.
        crate::daemon::reload::handle_sighup()?;
        crate::daemon::run::run(config, token, shutdown_signal()).await?;
        Ok(())
    })
}

/// Completes on SIGINT (Ctrl-C) or SIGTERM.
pub(crate) async fn shutdown_signal() {
    let ctrl_c = async {
        let _ = tokio::signal::ctrl_c().await;
    };
    #[cfg(unix)]
    let term = async {
        match tokio::signal::unix::signal(tokio::signal::unix::SignalKind::terminate()) {
            Ok(mut s) => {
                s.recv().await;
            }
            Err(_) => std::future::pending::<()>().await,
        }
    };
    #[cfg(not(unix))]
    let term = std::future::pending::<()>();
    tokio::select! {
        () = ctrl_c => {},
        () = term => {},
    }
}
