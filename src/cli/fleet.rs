//! `bridgewatch fleet`: the fleet's API, overview page and metrics over the central PostgreSQL
//! that every bridge's daemon ships to (docs/fleet.md).

use std::time::Duration;

use anyhow::Context;
use clap::Args;

use crate::fleet::Central;
use crate::fleet::api::FleetState;

#[derive(Debug, Args)]
pub(crate) struct FleetArgs {
    /// Environment variable holding the central PostgreSQL connection string (never the string
    /// itself on the command line, where `ps` shows it).
    #[arg(long, value_name = "VAR", default_value = "BRIDGEWATCH_CENTRAL_URL")]
    pub database_url_env: String,
    /// Address for the fleet API.
    #[arg(long, default_value = "127.0.0.1:8090")]
    pub listen: String,
    /// A bridge whose last shipment is older than this many wall-clock seconds is stale.
    #[arg(long, default_value_t = 300.0)]
    pub stale_after_s: f64,
}

pub fn run(args: FleetArgs) -> anyhow::Result<()> {
    let url = std::env::var(&args.database_url_env).unwrap_or_default();
    if url.trim().is_empty() {
        anyhow::bail!(
            "--database-url-env names {}, which is not set (or empty): export the central PostgreSQL connection string in it",
            args.database_url_env
        );
    }
    if !(args.stale_after_s.is_finite() && args.stale_after_s > 0.0) {
        anyhow::bail!("--stale-after-s must be a positive number of seconds");
    }
    let rt = tokio::runtime::Runtime::new().context("starting the async runtime")?;
    rt.block_on(async move {
        let listener = tokio::net::TcpListener::bind(&args.listen)
            .await
            .with_context(|| format!("cannot listen on {}", args.listen))?;
        let central = Central::connect(&url, 8)
            .await
            .context("connecting to the central database")?;
        let state = FleetState {
            central: central.clone(),
            stale_after: Duration::from_secs_f64(args.stale_after_s),
        };
        crate::fleet::api::serve(listener, state, super::run::shutdown_signal()).await?;
        central.close().await;
        Ok(())
    })
}
