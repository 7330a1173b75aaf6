//! `bridgewatch evaluate`: match the weighed vehicles in a database to a recording's ground truth
//! and print the COST 323 report and the detection statistics (`wim::evaluate`); or, with
//! `--reference FILE`, to a CSV of statically weighed trucks (`wim::reference`,
//! docs/calibration.md).

use std::path::PathBuf;

use anyhow::Context;
use clap::Args;

use crate::ingest::mcap::McapSource;
use crate::model::{NS_PER_S, SourceItem, VehicleRecord, VehicleTruth};
use crate::store::{Cursor, Store, VehicleQuery};
use crate::wim::campaign::parse_plan;
use crate::wim::cost323::EnvironmentalConditions;
use crate::wim::evaluate::{EvaluateOptions, MATCH_TOLERANCE_NS, evaluate};
use crate::wim::reference::{evaluate_reference, parse_reference_csv};

#[derive(Debug, Args)]
pub(crate) struct EvaluateArgs {
    /// The recording whose ground truth the records are compared with.
    #[arg(
        long,
        conflicts_with = "reference",
        required_unless_present = "reference"
    )]
    pub recording: Option<PathBuf>,
    /// A CSV of statically weighed trucks (time, lane, axle_loads_kn, optional plate and class;
    /// docs/calibration.md) to score the stored records against.
    #[arg(long)]
    pub reference: Option<PathBuf>,
    /// With --reference: largest |record time − reference time| for a match, seconds (default:
    /// the house's 0.2 s; a reference timed by hand needs more).
    #[arg(long, requires = "reference")]
    pub window: Option<f64>,
    /// With --reference: COST 323 test plan (r1, r2, RR1, RR2).
    #[arg(long, default_value = "RR2", requires = "reference")]
    pub plan: String,
    /// With --reference: COST 323 environment (I, II, III).
    #[arg(long, default_value = "I", requires = "reference")]
    pub environment: String,
    /// Database filled by `bridgewatch replay` of that recording.
    #[arg(long, default_value = "data/bridgewatch.db")]
    pub db: String,
    /// Print the report as JSON.
    #[arg(long)]
    pub json: bool,
}

/// Every stored vehicle with a time in [from, to].
async fn records_between(store: &Store, from: i64, to: i64) -> anyhow::Result<Vec<VehicleRecord>> {
    let mut records: Vec<VehicleRecord> = Vec::new();
    let mut after: Option<Cursor> = None;
    loop {
        let page = store
            .list_vehicles(&VehicleQuery {
                from_ns: Some(from),
                to_ns: Some(to),
                after,
                limit: 1000,
                ..Default::default()
            })
            .await?;
        records.extend(page.items.into_iter().map(|v| v.record));
        match page.next {
            Some(c) => after = Some(c),
            None => break,
        }
    }
    Ok(records)
}

fn run_reference(args: &EvaluateArgs, path: &std::path::Path) -> anyhow::Result<()> {
    let text = std::fs::read_to_string(path)
        .with_context(|| format!("cannot read reference file {}", path.display()))?;
    let list = parse_reference_csv(&text, &path.display().to_string())?;
    for b in &list.bad_rows {
        eprintln!("warning: skipped {b}");
    }
    if list.trucks.is_empty() {
        anyhow::bail!("{} holds no usable reference truck", path.display());
    }
    let plan = parse_plan(&args.plan)
        .with_context(|| format!("--plan {}: not one of r1, r2, RR1, RR2", args.plan))?;
    let env = match args.environment.as_str() {
        "I" => EnvironmentalConditions::I,
        "II" => EnvironmentalConditions::II,
        "III" => EnvironmentalConditions::III,
        e => anyhow::bail!("--environment {e}: not one of I, II, III"),
    };
    let window_ns = match args.window {
        None => MATCH_TOLERANCE_NS,
        Some(w) if w.is_finite() && w > 0.0 => (w * NS_PER_S as f64) as i64,
        Some(w) => anyhow::bail!("--window {w}: not a positive number of seconds"),
    };
    let from = list.trucks.iter().map(|t| t.time_ns).min().unwrap_or(0) - window_ns;
    let to = list.trucks.iter().map(|t| t.time_ns).max().unwrap_or(0) + window_ns;
    let rt = tokio::runtime::Runtime::new()?;
    let records = rt.block_on(async {
        let store = Store::open(&args.db)
            .await
            .with_context(|| format!("opening the database {}", args.db))?;
        let r = records_between(&store, from, to).await;
        store.close().await;
        r
    })?;
    let report = evaluate_reference(&records, &list.trucks, window_ns, plan, env);
    if args.json {
        crate::outln!(
            "{}",
            serde_json::to_string_pretty(&serde_json::json!({
                "report": report,
                "bad_rows": list.bad_rows,
            }))?
        )?;
    } else {
        crate::cli::write_stdout(format_args!("{report}"))?;
        if !list.bad_rows.is_empty() {
            crate::outln!("{} bad rows skipped", list.bad_rows.len())?;
        }
    }
    Ok(())
}

pub fn run(args: EvaluateArgs) -> anyhow::Result<()> {
    if let Some(path) = &args.reference {
        return run_reference(&args, path);
    }
    let Some(recording) = args.recording.clone() else {
        anyhow::bail!("give --recording (simulator truth) or --reference FILE");
    };
    let mut truths: Vec<VehicleTruth> = Vec::new();
    let (mut first, mut last) = (None, None);
    let mut source = McapSource::open(&recording)
        .with_context(|| format!("cannot open recording {}", recording.display()))?;
    for item in source.by_ref() {
        match item {
            Ok(SourceItem::Truth(t)) => truths.push(t),
            Ok(SourceItem::Block(b)) => {
                first.get_or_insert(b.start_ns);
                last = Some(b.start_ns);
            }
            Ok(SourceItem::Temperature(_)) => {}
            Err(e) => tracing::warn!(error = %e, "skipped a bad item of the recording"),
        }
    }
    let (Some(first), Some(last)) = (first, last) else {
        anyhow::bail!("{} holds no blocks", recording.display());
    };
    if truths.is_empty() {
        anyhow::bail!(
            "{} holds no ground truth (only simulator recordings carry it)",
            recording.display()
        );
    }
    let rt = tokio::runtime::Runtime::new()?;
    let (records, rejected) = rt.block_on(async {
        let store = Store::open(&args.db)
            .await
            .with_context(|| format!("opening the database {}", args.db))?;
        let records = records_between(&store, first, last + 2 * NS_PER_S).await?;
        let mut rejected = Vec::new();
        let mut from = first;
        loop {
            let chunk = store
                .rejected_events(from, last + 2 * NS_PER_S, 10_000)
                .await?;
            let n = chunk.len();
            if let Some(l) = chunk.last() {
                from = l.start_ns + 1;
            }
            rejected.extend(chunk);
            if n < 10_000 {
                break;
            }
        }
        store.close().await;
        anyhow::Ok((records, rejected))
    })?;
    if records.is_empty() {
        anyhow::bail!(
            "the database {} holds no vehicles in the recording's time span: run `bridgewatch replay {} --db {}` first",
            args.db,
            recording.display(),
            args.db
        );
    }
    // A vehicle arriving in the last seconds of the recording may not have left the bridge.
    let opts = EvaluateOptions {
        truth_until_ns: Some(last - 2 * NS_PER_S),
        ..EvaluateOptions::default()
    };
    let report = evaluate(&records, &truths, &rejected, &opts);
    if args.json {
        crate::outln!("{}", serde_json::to_string_pretty(&report)?)?;
    } else {
        crate::cli::write_stdout(format_args!("{}", report.to_text()))?;
    }
    Ok(())
}
