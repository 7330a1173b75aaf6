//! `bridgewatch study <name>`: run one experiment of `crate::study` and write its report —
//! `report.md`, one SVG per figure and `report.json` — into `--out DIR/<name>/`.

use std::io::IsTerminal;
use std::path::PathBuf;
use std::sync::Mutex;

use anyhow::Context;
use clap::Args;
use indicatif::{ProgressBar, ProgressStyle};

use crate::study::{self, Progress, StudyOptions};

#[derive(Debug, Args)]
pub(crate) struct StudyArgs {
    /// The study to run; `list` prints the catalogue.
    pub name: String,
    /// Site file.
    /// Default: `config/default.toml` if that file exists here, else the built-in default site.
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Output folder; the report goes to `<out>/<name>/`.
    #[arg(long, default_value = "studies")]
    pub out: PathBuf,
    /// Base seed of the study's traffic.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Scale of the sample sizes (1 = the paper's / the sizes).
    #[arg(long, default_value_t = 1.0)]
    pub scale: f64,
    /// Worker threads (0 = every core).
    #[arg(long, default_value_t = 0)]
    pub threads: usize,
}

/// A progress bar with the time left on a terminal; nothing otherwise.
struct Bar(Mutex<Option<ProgressBar>>);

impl Progress for Bar {
    fn start(&self, total: u64, unit: &str) {
        if !std::io::stderr().is_terminal() {
            return;
        }
        let bar = ProgressBar::new(total);
        bar.set_style(
            ProgressStyle::with_template(&format!(
                "{{spinner}} [{{elapsed_precise}}] {{wide_bar}} {{pos}}/{{len}} {unit} ({{per_sec}}, ETA {{eta}})"
            ))
            .unwrap_or_else(|_| ProgressStyle::default_bar()),
        );
        if let Ok(mut b) = self.0.lock() {
            if let Some(old) = b.take() {
                old.finish_and_clear();
            }
            *b = Some(bar);
        }
    }

    fn advance(&self, n: u64) {
        if let Ok(b) = self.0.lock()
            && let Some(b) = b.as_ref()
        {
            b.inc(n);
        }
    }
}

pub fn run(args: StudyArgs) -> anyhow::Result<()> {
    if args.name == "list" {
        for (name, what) in study::catalogue() {
            crate::outln!("{name:12} {what}")?;
        }
        return Ok(());
    }
    if !(args.scale > 0.0 && args.scale.is_finite()) {
        anyhow::bail!("--scale must be a positive number, got {}", args.scale);
    }
    let config = super::load_config(args.config.as_deref())?;
    let opts = StudyOptions {
        seed: args.seed,
        scale: args.scale,
        threads: args.threads,
    };
    let bar = Bar(Mutex::new(None));
    let started = std::time::Instant::now();
    let report = study::run(&args.name, &config, &opts, &bar)?;
    if let Ok(mut b) = bar.0.lock()
        && let Some(b) = b.take()
    {
        b.finish_and_clear();
    }
    let dir = args.out.join(&args.name);
    std::fs::create_dir_all(&dir).with_context(|| format!("creating {}", dir.display()))?;
    for fig in &report.figures {
        let svg = fig.to_svg().map_err(anyhow::Error::msg)?;
        let path = dir.join(format!("{}.svg", fig.name));
        std::fs::write(&path, svg).with_context(|| format!("writing {}", path.display()))?;
    }
    let md = dir.join("report.md");
    std::fs::write(&md, report.to_markdown())
        .with_context(|| format!("writing {}", md.display()))?;
    let json = dir.join("report.json");
    std::fs::write(&json, serde_json::to_string_pretty(&report.to_json())?)
        .with_context(|| format!("writing {}", json.display()))?;
    eprintln!(
        "study {}: {} figures, report in {} ({:.1} s)",
        args.name,
        report.figures.len(),
        md.display(),
        started.elapsed().as_secs_f64()
    );
    Ok(())
}
