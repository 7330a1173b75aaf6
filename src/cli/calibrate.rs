//! `bridgewatch calibrate`: influence lines from a recording of calibration trucks whose axle
//! loads and spacings are known — from a real campaign (`--campaign FILE RECORDING…`: static
//! loads and pass windows, docs/calibration.md, by `harness::calibrate_campaign`), or from the
//! simulator's ground truth (`--input sim.mcap`, by `harness::calibrate`).

use std::path::{Path, PathBuf};

use anyhow::Context;
use clap::{Args, ValueEnum};

use crate::harness::calibrate;
use crate::harness::calibrate_campaign;
use crate::ingest::mcap::{EndOfFile, McapSource};
use crate::model::{Block, SourceItem, VehicleTruth};
use crate::store::{CalibrationMeta, Store};
use crate::wim::Calibration;
use crate::wim::calibrate::CalibrationMethod;
use crate::wim::campaign::{Campaign, CampaignClasses, CampaignReport, PassErrors};
use crate::wim::cost323::CriterionResult;

#[derive(Debug, Clone, Copy, ValueEnum)]
pub(crate) enum Method {
    /// Least-squares influence-line ordinates from all trucks at once, smoothness-regularised.
    Matrix,
    /// Seed-000: one line per truck, aligned at the highest peak and averaged.
    Aligned,
}

#[derive(Debug, Args)]
pub(crate) struct CalibrateArgs {
    /// Site file.
    /// Default: `config/default.toml` if that file exists here, else the built-in default site.
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Recording of the calibration trucks, with their ground truth (simulator recordings).
    #[arg(
        long,
        conflicts_with = "campaign",
        required_unless_present = "campaign"
    )]
    pub input: Option<PathBuf>,
    /// Campaign file (TOML, docs/calibration.md): the trucks' static loads and spacings and their
    /// pass windows. The recordings are then given as arguments; no ground truth is used.
    #[arg(long)]
    pub campaign: Option<PathBuf>,
    /// The campaign's recordings (MCAP), in any order.
    #[arg(requires = "campaign")]
    pub recordings: Vec<PathBuf>,
    /// Print the campaign report as JSON (with --campaign).
    #[arg(long, requires = "campaign")]
    pub json: bool,
    /// Where to write the calibration (versioned JSON).
    #[arg(long, default_value = "il.json")]
    pub out: PathBuf,
    #[arg(long, value_enum, default_value_t = Method::Matrix)]
    pub method: Method,
    /// Also store the calibration in this database and make it the active one.
    #[arg(long)]
    pub db: Option<String>,
}

/// A recording's blocks and truths, and the count of bad items skipped.
fn read_recording(path: &Path) -> anyhow::Result<(Vec<Block>, Vec<VehicleTruth>, u64)> {
    let mut source = McapSource::open(path)
        .with_context(|| format!("cannot open recording {}", path.display()))?;
    let mut blocks: Vec<Block> = Vec::new();
    let mut truths: Vec<VehicleTruth> = Vec::new();
    let mut bad = 0u64;
    for item in source.by_ref() {
        match item {
            Ok(SourceItem::Block(b)) => blocks.push(b),
            Ok(SourceItem::Truth(t)) => truths.push(t),
            Ok(SourceItem::Temperature(_)) => {}
            Err(e) => {
                bad += 1;
                tracing::warn!(error = %e, "skipped a bad item of the recording");
            }
        }
    }
    if let Some(end) = source.end()
        && *end != EndOfFile::Complete
    {
        eprintln!("warning: recording {} {end}", path.display());
    }
    Ok((blocks, truths, bad))
}

fn method_of(m: Method) -> CalibrationMethod {
    match m {
        Method::Matrix => CalibrationMethod::Matrix,
        Method::Aligned => CalibrationMethod::PerTruckAligned,
    }
}

pub fn run(args: CalibrateArgs) -> anyhow::Result<()> {
    let site = super::load_config(args.config.as_deref())?.site;
    if let Some(campaign) = &args.campaign {
        return run_campaign(&args, &site, campaign);
    }
    let input = args
        .input
        .clone()
        .context("give --input RECORDING (simulator truth) or --campaign FILE RECORDING…")?;
    let (blocks, truths, bad) = read_recording(&input)?;
    if truths.is_empty() {
        anyhow::bail!(
            "{} holds no ground truth: calibration needs trucks of known axle loads \
             (record one with `bridgewatch simulate --calibration 10`, or describe a real \
             campaign: `--campaign FILE`, docs/calibration.md)",
            input.display()
        );
    }
    let method = method_of(args.method);
    let created = crate::model::time::rfc3339(crate::model::time::now_ns());
    let cal = calibrate(&site, &blocks, &truths, method, &created).context("calibration failed")?;
    std::fs::write(&args.out, cal.to_json())
        .with_context(|| format!("cannot write {}", args.out.display()))?;
    crate::outln!(
        "{}: {} blocks, {} known trucks{}",
        input.display(),
        blocks.len(),
        truths.len(),
        if bad > 0 {
            format!(", {bad} bad items skipped")
        } else {
            String::new()
        }
    )?;
    for l in &cal.lanes {
        crate::outln!(
            "lane {}: {} trucks used, {:.1}–{:.1} °C, {:.2}–{:.2} m/s, acceleration line: {}",
            l.lane,
            l.trucks,
            l.temperature_range_c[0],
            l.temperature_range_c[1],
            l.speed_range_mps[0],
            l.speed_range_mps[1],
            if l.acceleration.is_some() {
                "yes"
            } else {
                "no"
            }
        )?;
    }
    crate::outln!("wrote {}", args.out.display())?;
    store_calibration(&args, &cal, &created, &input.display().to_string())
}

/// With `--db`: store `cal` as the active calibration.
fn store_calibration(
    args: &CalibrateArgs,
    cal: &Calibration,
    created: &str,
    source: &str,
) -> anyhow::Result<()> {
    if let Some(db) = &args.db {
        let rt = tokio::runtime::Runtime::new()?;
        let id = rt.block_on(async {
            let store = Store::open(db).await?;
            let meta = CalibrationMeta {
                label: format!(
                    "{} trucks, {}",
                    cal.lanes.iter().map(|l| l.trucks).sum::<usize>(),
                    created
                ),
                metadata: serde_json::json!({
                    "site": cal.site,
                    "method": cal.method,
                    "source": source,
                    "lanes": cal.lanes.iter().map(|l| serde_json::json!({
                        "lane": l.lane,
                        "weighing_channels": l.weighing_channels,
                        "acceleration_channel": l.acceleration_channel,
                        "trucks": l.trucks,
                        "temperature_range_c": l.temperature_range_c,
                        "speed_range_mps": l.speed_range_mps,
                        "factor": l.factor,
                    })).collect::<Vec<_>>(),
                }),
            };
            let id = store
                .insert_calibration(&meta, &serde_json::to_value(cal)?, true)
                .await?;
            store.close().await;
            anyhow::Ok(id)
        })?;
        crate::outln!("stored as calibration {id} (active) in {db}")?;
    }
    Ok(())
}

/// `--campaign FILE RECORDING…`: the campaign's calibration and its report.
fn run_campaign(
    args: &CalibrateArgs,
    site: &crate::config::Site,
    path: &Path,
) -> anyhow::Result<()> {
    let text = std::fs::read_to_string(path)
        .with_context(|| format!("cannot read campaign file {}", path.display()))?;
    let campaign = Campaign::parse(&text, site)
        .with_context(|| format!("campaign file {}", path.display()))?;
    if args.recordings.is_empty() {
        anyhow::bail!("--campaign needs the campaign's recordings as arguments");
    }
    let mut recordings = Vec::new();
    let mut bad = 0;
    for r in &args.recordings {
        let (blocks, _, b) = read_recording(r)?;
        bad += b;
        if blocks.is_empty() {
            eprintln!("warning: recording {} holds no blocks", r.display());
            continue;
        }
        recordings.push(blocks);
    }
    // The recordings in time order, one stream (a gap between them is a sequence gap).
    recordings.sort_by_key(|b| b[0].start_ns);
    let blocks: Vec<Block> = recordings.into_iter().flatten().collect();
    let created = crate::model::time::rfc3339(crate::model::time::now_ns());
    let got = calibrate_campaign(site, &blocks, &campaign, method_of(args.method), &created)
        .context("campaign calibration failed")?;
    let cal = &got.calibration;
    std::fs::write(&args.out, cal.to_json())
        .with_context(|| format!("cannot write {}", args.out.display()))?;
    if args.json {
        crate::outln!(
            "{}",
            serde_json::to_string_pretty(&serde_json::json!({
                "report": got.report,
                "calibration_file": args.out.display().to_string(),
                "lanes": cal.lanes.iter().map(|l| serde_json::json!({
                    "lane": l.lane, "trucks": l.trucks, "fad_distance_m": l.fad_distance_m,
                    "factor": l.factor,
                })).collect::<Vec<_>>(),
                "bad_items_skipped": bad,
            }))?
        )?;
    } else {
        crate::cli::write_stdout(format_args!("{}", report_text(&got.report, cal)))?;
        crate::outln!("wrote {}", args.out.display())?;
    }
    store_calibration(args, cal, &created, &path.display().to_string())
}

fn errors_text(e: &Option<PassErrors>) -> String {
    match e {
        Some(e) => format!("{:+6.2} %", e.gross_pct),
        None => "   —    ".into(),
    }
}

fn class_line(out: &mut String, name: &str, c: &Option<CriterionResult>) {
    use std::fmt::Write as _;
    let _ = match c {
        Some(c) => writeln!(
            out,
            "  {name:<14} n={:<3} mean {:+6.2} %  std {:5.2} %  π0 {:.3}  δmin {:5.2} %  class {}",
            c.stats.n,
            c.stats.mean_pct,
            c.stats.std_pct,
            c.pi0,
            c.delta_min_pct,
            c.class.as_deref().unwrap_or("E")
        ),
        None => writeln!(out, "  {name:<14} (fewer than 2 values: no class)"),
    };
}

fn classes_text(out: &mut String, title: &str, c: &CampaignClasses) {
    out.push_str(title);
    out.push('\n');
    class_line(out, "gross weight", &c.gross_weight);
    class_line(out, "group of axles", &c.group_of_axles);
    class_line(out, "single axle", &c.single_axle);
}

/// The campaign report as text.
pub fn report_text(r: &CampaignReport, cal: &Calibration) -> String {
    use std::fmt::Write as _;
    let mut out = String::new();
    let _ = writeln!(
        out,
        "campaign {}: {} passes used, {} left out; COST 323 initial verification, plan {:?}, \
         environment {:?}",
        if r.campaign.is_empty() {
            "(unnamed)"
        } else {
            &r.campaign
        },
        r.used,
        r.left_out,
        r.plan,
        r.environment
    );
    let _ = writeln!(
        out,
        "  {:<11} {:<8} {:>4} {:<24} {:>6} {:>6}  {:>9} {:>9}",
        "entry", "truck", "lane", "time", "m/s", "°C", "residual", "LOO"
    );
    for p in &r.passes {
        let _ = write!(
            out,
            "  {:<11} {:<8} {:>4} {:<24} {:>6} {:>6}  ",
            p.entry,
            p.truck,
            p.lane,
            p.time.as_deref().unwrap_or("—"),
            p.speed_mps.map_or("—".into(), |v| format!("{v:.2}")),
            p.temperature_c.map_or("—".into(), |t| format!("{t:.1}")),
        );
        if p.used {
            let _ = writeln!(
                out,
                "{} {}{}",
                errors_text(&p.residual),
                errors_text(&p.leave_one_out),
                p.leave_one_out_note
                    .as_deref()
                    .map_or(String::new(), |n| format!("  ({n})"))
            );
        } else {
            let _ = writeln!(out, "left out: {}", p.reason.as_deref().unwrap_or(""));
        }
    }
    classes_text(
        &mut out,
        "leave-one-out (the campaign's accuracy):",
        &r.leave_one_out,
    );
    classes_text(
        &mut out,
        "in-sample residuals (for reference; a line weighs its own passes too well):",
        &r.in_sample,
    );
    for l in &cal.lanes {
        let _ = write!(
            out,
            "lane {}: {} passes, FAD distance {}",
            l.lane,
            l.trucks,
            l.fad_distance_m
                .map_or("geometric".into(), |d| format!("{d:.4} m"))
        );
        match &l.factor {
            None => {
                let _ = writeln!(
                    out,
                    ", one factor (the passes do not span speed or temperature)"
                );
            }
            Some(f) => {
                let _ = write!(out, ", factor g = 1");
                if let (Some(a), Some(se)) = (f.per_degree_c, f.per_degree_c_se) {
                    let _ = write!(
                        out,
                        " {:+.4}(±{:.4})·(T − {:.1} °C)",
                        a, se, f.reference_temperature_c
                    );
                }
                if let (Some(a), Some(se)) = (f.per_mps, f.per_mps_se) {
                    let _ = write!(
                        out,
                        " {:+.4}(±{:.4})·(v − {:.2} m/s)",
                        a, se, f.reference_speed_mps
                    );
                }
                let _ = writeln!(out, ", residual {:.2} %", 100.0 * f.residual_std);
            }
        }
    }
    out
}
