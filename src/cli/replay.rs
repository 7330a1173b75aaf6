//! `bridgewatch replay`: weigh every vehicle of an MCAP recording and store the records, the
//! rejected events and the ground truth in SQLite, as fast as the machine allows.

use std::io::IsTerminal;
use std::path::PathBuf;

use anyhow::Context;
use clap::Args;
use indicatif::{ProgressBar, ProgressStyle};

use crate::config::Site;
use crate::daemon::replay::replay_to_store;
use crate::store::Store;

/// Exit code when the recording was damaged: truncated or corrupt (processed up to the damage,
/// everything before it stored), or with corrupt chunks, bad messages or refused blocks (each
/// skipped alone, everything else stored).
pub const EXIT_PARTIAL: u8 = 3;

#[derive(Debug, Args)]
pub(crate) struct ReplayArgs {
    /// The recording (`bridgewatch simulate` or the daemon's hourly files).
    pub recording: PathBuf,
    /// Site file.
    /// Default: `config/default.toml` if that file exists here, else the built-in default site.
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Influence-line calibration file (`bridgewatch calibrate`). Without it the database's
    /// active calibration is used, and without that the theoretical lines (records flagged
    /// UNCALIBRATED).
    #[arg(long)]
    pub calibration: Option<PathBuf>,
    /// SQLite database (created if missing).
    #[arg(long, default_value = "data/bridgewatch.db")]
    pub db: String,
    /// Print the summary as JSON on stdout.
    #[arg(long)]
    pub json: bool,
    /// Track the traffic self-calibration over the recording as the daemon does
    /// (`[monitor.selfcal]` of the configuration: window, bound; docs/calibration.md) and store
    /// each vehicle's factor, so the API's reported weights are the daemon's. Without it the
    /// records keep the campaign's weights as reported ones (factor 1).
    #[arg(long)]
    pub selfcal: bool,
}

/// Load the calibration named on the command line, or the store's active one.
pub(crate) async fn load_calibration(
    site: &Site,
    file: Option<&std::path::Path>,
    store: Option<&Store>,
) -> anyhow::Result<Option<crate::wim::Calibration>> {
    let cal = if let Some(path) = file {
        let text = std::fs::read_to_string(path)
            .with_context(|| format!("cannot read calibration {}", path.display()))?;
        Some(
            crate::wim::Calibration::from_json(&text)
                .with_context(|| format!("calibration {}", path.display()))?,
        )
    } else if let Some(store) = store {
        match store.active_calibration().await? {
            Some(c) => Some(
                serde_json::from_value::<crate::wim::Calibration>(c.data.clone())
                    .with_context(|| format!("stored calibration {} is unreadable", c.id))?,
            ),
            None => None,
        }
    } else {
        None
    };
    if let Some(c) = &cal {
        c.check_site(site)
            .context("the calibration does not fit the site")?;
    }
    Ok(cal)
}

pub fn run(args: ReplayArgs) -> anyhow::Result<Option<u8>> {
    let config = super::load_config(args.config.as_deref())?;
    let site = config.site;
    let selfcal = args.selfcal.then(|| {
        let c = config.monitor.selfcal;
        crate::wim::selfcal::SelfCalibration::new(
            crate::wim::selfcal::SteerParams {
                window: c.window,
                max_correction: c.max_correction,
            },
            None,
        )
    });
    // One writer per database (store::lock): held until the replay returns.
    let _lock = crate::store::DbLock::acquire(&args.db)?;
    let rt = tokio::runtime::Runtime::new().context("starting the async runtime")?;
    rt.block_on(async move {
        let store = Store::open(&args.db)
            .await
            .with_context(|| format!("opening the database {}", args.db))?;
        let calibration = load_calibration(&site, args.calibration.as_deref(), Some(&store)).await?;
        if calibration.is_none() {
            tracing::warn!(
                "no calibration: weighing with the theoretical influence lines (records flagged UNCALIBRATED)"
            );
        }
        let total = std::fs::metadata(&args.recording).map(|m| m.len()).unwrap_or(0);
        let bar = bytes_bar(total);
        let b2 = bar.clone();
        let summary = replay_to_store(
            &site,
            &args.recording,
            calibration,
            &store,
            selfcal,
            move |n| b2.set_position(n),
        )
        .await?;
        bar.finish_and_clear();
        store.close().await;
        if args.json {
            crate::outln!("{}", serde_json::to_string_pretty(&summary)?)?;
        } else {
            crate::outln!(
                "{}: {} blocks in {:.1} s ({}× real time)",
                args.recording.display(),
                summary.blocks,
                summary.elapsed_s,
                summary
                    .speed_factor()
                    .map_or("–".to_string(), |f| format!("{f:.0}"))
            )?;
            crate::outln!(
                "vehicles: {} new, {} already stored; rejected events: {} new, {} already stored; truths: {} new",
                summary.vehicles.inserted,
                summary.vehicles.duplicates,
                summary.rejected.inserted,
                summary.rejected.duplicates,
                summary.truths.inserted
            )?;
            if summary.bad_items > 0 {
                crate::outln!("{} bad items skipped (see the log)", summary.bad_items)?;
            }
            if !summary.refused_blocks.is_empty() {
                let list: Vec<String> = summary
                    .refused_blocks
                    .iter()
                    .map(|(k, n)| format!("{n} {k}"))
                    .collect();
                crate::outln!("blocks refused at the edge: {}", list.join(", "))?;
            }
            crate::outln!("recording: {}", summary.end)?;
        }
        if summary.partial {
            eprintln!(
                "warning: the recording was processed only up to the damage: {}",
                summary.end
            );
            return Ok(Some(EXIT_PARTIAL));
        }
        if summary.damaged() {
            eprintln!(
                "warning: the recording is damaged: {} bad items and {} refused blocks were \
                 skipped, everything else was processed",
                summary.bad_items,
                summary.refused_blocks.values().sum::<u64>()
            );
            return Ok(Some(EXIT_PARTIAL));
        }
        Ok(None)
    })
}

fn bytes_bar(total: u64) -> ProgressBar {
    if !std::io::stderr().is_terminal() {
        return ProgressBar::hidden();
    }
    let bar = ProgressBar::new(total);
    bar.set_style(
        ProgressStyle::with_template(
            "{spinner} [{elapsed_precise}] {wide_bar} {bytes}/{total_bytes} ({bytes_per_sec}, ETA {eta})",
        )
        .unwrap_or_else(|_| ProgressStyle::default_bar()),
    );
    bar
}
