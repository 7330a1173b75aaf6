//! `bridgewatch simulate`: play synthetic traffic over a site and record it.

use clap::Args;

#[derive(Debug, Args)]
pub struct SimulateArgs {
    /// Site file.
    #[arg(long, default_value = "config/default.toml")]
    pub config: std::path::PathBuf,
    /// How long to simulate (e.g. 2h, 30min, 7d).
    #[arg(long, default_value = "1h")]
    pub duration: String,
    /// Random seed for traffic, noise and environment.
    #[arg(long, default_value_t = 7)]
    pub seed: u64,
    /// Output MCAP file.
    #[arg(long, default_value = "traffic.mcap")]
    pub out: std::path::PathBuf,
}

pub fn run(args: SimulateArgs) -> anyhow::Result<()> {
    let site = crate::config::Site::load(&args.config)?;
    let duration = super::parse_duration_s(&args.duration).map_err(anyhow::Error::msg)?;
    tracing::info!(site = %site.name, duration_s = duration, seed = args.seed, "simulate: not yet wired");
    anyhow::bail!("simulate is not implemented yet")
}
