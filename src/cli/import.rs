//! `bridgewatch import`: a logger's text exports (per-event files or continuous CSV/TSV logs)
//! into the documented MCAP recording, to be replayed, calibrated from and evaluated like any
//! other (`docs/real-site.md`).

use std::path::PathBuf;

use anyhow::Context;
use clap::Args;

use crate::config::import::ImportConfig;
use crate::ingest::import::import_to_mcap;

/// Exit code when some input files were skipped (each named with its line and column); the
/// others were imported.
pub const EXIT_PARTIAL: u8 = 3;

#[derive(Debug, Args)]
pub(crate) struct ImportArgs {
    /// Export files or folders (a folder: all its files, in name order; the files are put in
    /// time order by their first sample).
    #[arg(required = true)]
    pub inputs: Vec<PathBuf>,
    /// Site file with the column mapping (`[[channel]] column`, `scale`, `[import]`).
    /// Default: `config/default.toml` if that file exists here, else the built-in default site.
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Output MCAP file.
    #[arg(long, default_value = "import.mcap")]
    pub out: PathBuf,
    /// A separate temperature file: `time, celsius` rows (RFC 3339 or Unix seconds).
    #[arg(long, value_name = "FILE")]
    pub temperature: Option<PathBuf>,
    /// How the time column is written (overrides `[import] time_format`): `seconds` (since the
    /// file's start), `unix_s`, `unix_ms`, `rfc3339` or a pattern like "%Y-%m-%d %H:%M:%S.%f".
    #[arg(long, value_name = "FORMAT")]
    pub time_format: Option<String>,
    /// Print the summary as JSON on stdout.
    #[arg(long)]
    pub json: bool,
}

pub fn run(args: ImportArgs) -> anyhow::Result<Option<u8>> {
    let (config, mut cfg) = match &args.config {
        Some(p) => ImportConfig::load(p)?,
        None if std::path::Path::new(super::DEFAULT_CONFIG).is_file() => {
            ImportConfig::load(super::DEFAULT_CONFIG)?
        }
        None => ImportConfig::from_toml(
            crate::config::DEFAULT_SITE_TOML,
            "the built-in default site",
        )?,
    };
    if let Some(f) = &args.time_format {
        cfg.time_format = crate::config::import::parse_time_format(f).map_err(|e| {
            crate::config::ConfigError::Invalid {
                path: "--time-format".into(),
                problems: vec![e],
            }
        })?;
    }
    let summary = import_to_mcap(
        &config,
        &cfg,
        &args.inputs,
        args.temperature.as_deref(),
        &args.out,
    )
    .with_context(|| format!("importing into {}", args.out.display()))?;
    if args.json {
        crate::outln!("{}", serde_json::to_string_pretty(&summary)?)?;
    } else {
        crate::outln!(
            "wrote {}: {} files, {} runs, {} blocks ({} samples per channel, {} invalid), {} \
             temperature readings",
            args.out.display(),
            summary.files_imported,
            summary.runs,
            summary.blocks,
            summary.samples,
            summary.invalid_samples,
            summary.temperature_readings
        )?;
        if !summary.unknown_scale_channels.is_empty() {
            crate::outln!(
                "channels with an unknown scale (written as logger units × their `units`; \
                 calibrate before trusting weights): {:?}",
                summary.unknown_scale_channels
            )?;
        }
        for p in &summary.skipped {
            crate::outln!("skipped {p}")?;
        }
    }
    if summary.files_imported == 0 {
        anyhow::bail!(
            "nothing imported: every input file was skipped ({} problem(s), see above)",
            summary.skipped.len()
        );
    }
    if summary.partial() {
        eprintln!(
            "warning: {} input file(s) skipped, the other {} imported",
            summary.skipped.len(),
            summary.files_imported
        );
        return Ok(Some(EXIT_PARTIAL));
    }
    Ok(None)
}
