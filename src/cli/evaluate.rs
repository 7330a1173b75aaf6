//! `bridgewatch evaluate`: match the weighed vehicles in a database to a recording's ground truth
//! and print the COST 323 report and the detection statistics (`wim::evaluate`).

use std::path::PathBuf;

use anyhow::Context;
use clap::Args;

use crate::ingest::mcap::McapSource;
use crate::model::{NS_PER_S, SourceItem, VehicleRecord, VehicleTruth};
use crate::store::{Cursor, Store, VehicleQuery};
use crate::wim::evaluate::{EvaluateOptions, evaluate};

#[derive(Debug, Args)]
pub struct EvaluateArgs {
    /// The recording whose ground truth the records are compared with.
    #[arg(long)]
    pub recording: PathBuf,
    /// Database filled by `bridgewatch replay` of that recording.
    #[arg(long, default_value = "data/bridgewatch.db")]
    pub db: String,
    /// Print the report as JSON.
    #[arg(long)]
    pub json: bool,
}

pub fn run(args: EvaluateArgs) -> anyhow::Result<()> {
    let mut truths: Vec<VehicleTruth> = Vec::new();
    let (mut first, mut last) = (None, None);
    let mut source = McapSource::open(&args.recording)
        .with_context(|| format!("cannot open recording {}", args.recording.display()))?;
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
        anyhow::bail!("{} holds no blocks", args.recording.display());
    };
    if truths.is_empty() {
        anyhow::bail!(
            "{} holds no ground truth (only simulator recordings carry it)",
            args.recording.display()
        );
    }
    let rt = tokio::runtime::Runtime::new()?;
    let (records, rejected) = rt.block_on(async {
        let store = Store::open(&args.db)
            .await
            .with_context(|| format!("opening the database {}", args.db))?;
        let mut records: Vec<VehicleRecord> = Vec::new();
        let mut after: Option<Cursor> = None;
        loop {
            let page = store
                .list_vehicles(&VehicleQuery {
                    from_ns: Some(first),
                    to_ns: Some(last + 2 * NS_PER_S),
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
            args.recording.display(),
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
