//! `bridgewatch analyze`: the time–frequency and EMD analysis of one recorded event.
//!
//! Reads a recording, finds its events with the B-WIM engine (`harness::weigh_each`), picks one (`--event N`, the N-th
//! weighed vehicle from 0, or `--time`, the vehicle nearest to that time) and writes what
//! [`crate::harness::analysis_for`] (the site's model frequency, then
//! [`crate::analysis::analyze_signals`]) makes of its acceleration: `analysis.json` (the
//! [`EventAnalysis`]) and three SVG plots — `cwt.svg` (the energy-normalised CWT map with its
//! ridge), `imfs.svg` (the period-averaged acceleration and its IMFs) and `acceleration.svg`
//! (the acceleration with the damage-location marker). [`write_outputs`] is the part a caller
//! with an [`EventSignals`] from elsewhere (the database) reuses after [`analysis_for`].

use anyhow::{Context, bail};
use clap::Args;
use plotters::prelude::*;
use std::ops::ControlFlow;
use std::path::{Path, PathBuf};

use crate::analysis::EventAnalysis;
use crate::config::Site;
use crate::ingest::mcap::McapSource;
use crate::model::{EventSignals, SourceItem, VehicleRecord};
use crate::wim::{WimEngine, WimOutput};

#[derive(Debug, Args)]
pub(crate) struct AnalyzeArgs {
    /// MCAP recording (from `bridgewatch simulate` or the recorder).
    #[arg(long)]
    pub recording: PathBuf,
    /// Site file the recording was made with.
    /// Default: `config/default.toml` if that file exists here, else the built-in default site.
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// The N-th weighed vehicle of the recording, from 0 (default 0).
    #[arg(long, conflicts_with = "time")]
    pub event: Option<usize>,
    /// The weighed vehicle whose bridge-entry time is nearest to this time, ns since the epoch.
    #[arg(long)]
    pub time: Option<i64>,
    /// Output directory (created if missing).
    #[arg(long, default_value = "analysis")]
    pub out: PathBuf,
}

/// The analysis of one event of `site` (see [`crate::harness::analysis_for`]).
pub fn analysis_for(
    site: &Site,
    record: &VehicleRecord,
    signals: &EventSignals,
) -> anyhow::Result<EventAnalysis> {
    crate::harness::analysis_for(site, record, signals)
        .map_err(|e| anyhow::anyhow!("analysing the event at {} ns: {e}", record.time_ns))
}

pub fn run(args: AnalyzeArgs) -> anyhow::Result<()> {
    let site = super::load_config(args.config.as_deref())?.site;
    let (record, signals) = find_event(&site, &args)?;
    let analysis = analysis_for(&site, &record, &signals)?;
    write_outputs(&analysis, &args.out)?;
    let d = &analysis.damage;
    eprintln!(
        "event at {} ns (lane {}, {:.2} m/s, class {}): ridge at mid-span {} Hz ({}), damage {} (x* {} m, peak/σ̂ {:.1}); wrote {}",
        record.time_ns,
        record.lane,
        record.speed_mps,
        record.class,
        analysis
            .frequency
            .midspan_hz
            .map_or("–".into(), |f| format!("{f:.3}")),
        analysis
            .frequency
            .midspan_shift
            .map_or("–".into(), |s| format!("{:+.1} %", 100.0 * s)),
        if d.detected {
            "detected"
        } else {
            "not detected"
        },
        d.location_m.map_or("–".into(), |x| format!("{x:.2}")),
        d.peak_to_noise,
        args.out.display()
    );
    Ok(())
}

/// Replay the recording through the B-WIM engine and return the chosen vehicle.
fn find_event(site: &Site, args: &AnalyzeArgs) -> anyhow::Result<(VehicleRecord, EventSignals)> {
    let mut src = McapSource::open(&args.recording)
        .with_context(|| format!("opening {}", args.recording.display()))?;
    let mut engine = WimEngine::new(site, None).context("setting up the B-WIM engine")?;
    let want = args.event.unwrap_or(0);
    let mut seen = 0usize;
    let mut best: Option<(i64, VehicleRecord, EventSignals)> = None;
    let mut found: Option<(VehicleRecord, EventSignals)> = None;
    let mut bad = None;
    let blocks = src.by_ref().map_while(|item| match item {
        Ok(item) => Some(item),
        Err(e) => {
            bad = Some(e);
            None
        }
    });
    let blocks = blocks.filter_map(|item| match item {
        SourceItem::Block(b) => Some(b),
        _ => None,
    });
    let _ = crate::harness::weigh_each(&mut engine, blocks, |o| {
        if let WimOutput::Vehicle { record, signals } = o {
            match args.time {
                Some(t) => {
                    let d = (record.time_ns - t).abs();
                    if best.as_ref().is_none_or(|b| d < b.0) {
                        best = Some((d, *record, *signals));
                    }
                }
                None => {
                    if seen == want {
                        found = Some((*record, *signals));
                        return ControlFlow::Break(());
                    }
                    seen += 1;
                }
            }
        }
        ControlFlow::Continue(())
    });
    if let Some(e) = bad {
        return Err(anyhow::Error::new(e).context("reading the recording"));
    }
    if let Some(found) = found {
        return Ok(found);
    }
    if let Some((_, r, s)) = best {
        return Ok((r, s));
    }
    match args.time {
        Some(t) => bail!("no weighed vehicle in the recording (looked for one near {t} ns)"),
        None => {
            bail!("the recording holds {seen} weighed vehicles; --event {want} is not one of them")
        }
    }
}

/// Write `analysis.json`, `cwt.svg`, `imfs.svg` and `acceleration.svg` into `dir`.
pub fn write_outputs(a: &EventAnalysis, dir: &Path) -> anyhow::Result<()> {
    std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    let json = serde_json::to_string_pretty(a).context("serialising the analysis")?;
    std::fs::write(dir.join("analysis.json"), json).context("writing analysis.json")?;
    plot_cwt(a, &dir.join("cwt.svg")).map_err(|e| anyhow::anyhow!("cwt.svg: {e}"))?;
    plot_imfs(a, &dir.join("imfs.svg")).map_err(|e| anyhow::anyhow!("imfs.svg: {e}"))?;
    plot_acceleration(a, &dir.join("acceleration.svg"))
        .map_err(|e| anyhow::anyhow!("acceleration.svg: {e}"))?;
    Ok(())
}

type PlotResult = Result<(), Box<dyn std::error::Error>>;

/// A perceptually ordered dark-blue → yellow ramp for shares of energy in [0, 1].
fn ramp(u: f64) -> RGBColor {
    let u = u.clamp(0.0, 1.0);
    let stops = [
        (0.0, (68.0, 1.0, 84.0)),
        (0.25, (59.0, 82.0, 139.0)),
        (0.5, (33.0, 145.0, 140.0)),
        (0.75, (94.0, 201.0, 98.0)),
        (1.0, (253.0, 231.0, 37.0)),
    ];
    let k = stops
        .windows(2)
        .position(|w| u <= w[1].0)
        .unwrap_or(stops.len() - 2);
    let ((u0, c0), (u1, c1)) = (stops[k], stops[k + 1]);
    let s = (u - u0) / (u1 - u0);
    let mix = |a: f64, b: f64| (a + s * (b - a)).round() as u8;
    RGBColor(mix(c0.0, c1.0), mix(c0.1, c1.1), mix(c0.2, c1.2))
}

fn range_of<'a>(v: impl Iterator<Item = &'a f64>) -> (f64, f64) {
    let (lo, hi) = v
        .filter(|x| x.is_finite())
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), &x| {
            (a.min(x), b.max(x))
        });
    if !(lo < hi) {
        (lo.min(0.0) - 1.0, hi.max(0.0) + 1.0)
    } else {
        let pad = 0.05 * (hi - lo);
        (lo - pad, hi + pad)
    }
}

fn plot_cwt(a: &EventAnalysis, path: &Path) -> PlotResult {
    let m = &a.energy_map;
    let root = SVGBackend::new(path, (900, 500)).into_drawing_area();
    root.fill(&WHITE)?;
    let (t_end, f_lo, f_hi) = (
        m.times_s.last().copied().unwrap_or(1.0) + 1.0 / a.sample_rate_hz,
        m.freqs_hz.first().copied().unwrap_or(0.0),
        m.freqs_hz.last().copied().unwrap_or(1.0),
    );
    let mut chart = ChartBuilder::on(&root)
        .caption(
            "Normalised CWT energy map and ridge (seed-004)",
            ("sans-serif", 18),
        )
        .margin(10)
        .x_label_area_size(35)
        .y_label_area_size(50)
        .build_cartesian_2d(0.0..t_end, f_lo..f_hi)?;
    chart
        .configure_mesh()
        .x_desc("time, s")
        .y_desc("frequency, Hz")
        .disable_mesh()
        .draw()?;
    // Column peaks scale the colours so every time column shows where its energy is.
    let peak = m
        .values
        .iter()
        .flat_map(|r| r.iter())
        .fold(0.0f32, |p, v| p.max(*v))
        .max(f32::MIN_POSITIVE);
    let edges = |v: &[f64], i: usize, last: f64| -> (f64, f64) {
        let lo = if i == 0 {
            v[0]
        } else {
            0.5 * (v[i - 1] + v[i])
        };
        let hi = if i + 1 < v.len() {
            0.5 * (v[i] + v[i + 1])
        } else {
            last
        };
        (lo, hi)
    };
    let mut cells = Vec::new();
    for (r, row) in m.values.iter().enumerate() {
        let (f0, f1) = edges(&m.freqs_hz, r, f_hi);
        for (c, v) in row.iter().enumerate() {
            let (t0, t1) = edges(&m.times_s, c, t_end);
            cells.push(Rectangle::new(
                [(t0, f0), (t1, f1)],
                ramp(f64::from(*v / peak)).filled(),
            ));
        }
    }
    chart.draw_series(cells)?;
    let ridge: Vec<(f64, f64)> = m
        .times_s
        .iter()
        .zip(&m.ridge_hz)
        .filter_map(|(t, f)| f.map(|f| (*t, f)))
        .collect();
    chart
        .draw_series(LineSeries::new(ridge, RED.stroke_width(2)))?
        .label("ridge")
        .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], RED));
    chart
        .configure_series_labels()
        .background_style(WHITE.mix(0.8))
        .draw()?;
    root.present()?;
    Ok(())
}

fn plot_imfs(a: &EventAnalysis, path: &Path) -> PlotResult {
    let imfs = &a.imfs;
    let shown = imfs.imfs.len().min(5);
    let rows = shown + 1;
    let root = SVGBackend::new(path, (900, 160 * rows as u32)).into_drawing_area();
    root.fill(&WHITE)?;
    let panels = root.split_evenly((rows, 1));
    let t = |k: usize| imfs.t0_s + k as f64 / imfs.sample_rate_hz;
    let n = imfs.filtered.len().max(1);
    let (t0, t1) = (t(0), t(n - 1).max(t(0) + 1e-3));
    let series: Vec<(String, &Vec<f64>)> =
        std::iter::once(("period-averaged acceleration".to_string(), &imfs.filtered))
            .chain(
                imfs.imfs
                    .iter()
                    .take(shown)
                    .enumerate()
                    .map(|(i, m)| (format!("IMF {}", i + 1), m)),
            )
            .collect();
    for (panel, (name, ys)) in panels.iter().zip(series) {
        let (lo, hi) = range_of(ys.iter());
        let mut chart = ChartBuilder::on(panel)
            .caption(name, ("sans-serif", 14))
            .margin(6)
            .x_label_area_size(25)
            .y_label_area_size(70)
            .build_cartesian_2d(t0..t1, lo..hi)?;
        chart.configure_mesh().x_desc("time, s").draw()?;
        chart.draw_series(LineSeries::new(
            ys.iter().enumerate().map(|(k, y)| (t(k), *y)),
            BLUE,
        ))?;
        if let Some(tp) = a.damage.peak_time_s {
            chart.draw_series(LineSeries::new(
                [(tp, lo), (tp, hi)],
                RED.mix(if a.damage.detected { 1.0 } else { 0.4 }),
            ))?;
        }
    }
    root.present()?;
    Ok(())
}

fn plot_acceleration(a: &EventAnalysis, path: &Path) -> PlotResult {
    let root = SVGBackend::new(path, (900, 400)).into_drawing_area();
    root.fill(&WHITE)?;
    let fs = a.sample_rate_hz;
    let n = a.acceleration.len().max(2);
    let t1 = (n - 1) as f64 / fs;
    let (lo, hi) = range_of(a.acceleration.iter());
    let d = &a.damage;
    let caption = match (d.detected, d.location_m) {
        (true, Some(x)) => format!("Acceleration; damage located at x* = {x:.2} m (seed-003)"),
        (false, Some(x)) => {
            format!("Acceleration; no damage above threshold (largest IMF-1 peak at {x:.2} m)")
        }
        _ => "Acceleration; no IMF-1 peak in the search zone".to_string(),
    };
    let mut chart = ChartBuilder::on(&root)
        .caption(caption, ("sans-serif", 16))
        .margin(10)
        .x_label_area_size(35)
        .y_label_area_size(70)
        .build_cartesian_2d(0.0..t1, lo..hi)?;
    chart.configure_mesh().x_desc("time, s").draw()?;
    chart
        .draw_series(LineSeries::new(
            a.acceleration
                .iter()
                .enumerate()
                .map(|(k, y)| (k as f64 / fs, *y)),
            BLUE,
        ))?
        .label("acceleration")
        .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], BLUE));
    let c = &a.crossing;
    let exit = c.entry_s + c.bridge_length_m / c.speed_mps;
    for (t, colour) in [(c.entry_s, BLACK.mix(0.5)), (exit, BLACK.mix(0.5))] {
        chart.draw_series(LineSeries::new([(t, lo), (t, hi)], colour))?;
    }
    if let Some(tp) = d.peak_time_s {
        let style = if d.detected {
            RED.mix(1.0)
        } else {
            RED.mix(0.4)
        };
        chart
            .draw_series(LineSeries::new([(tp, lo), (tp, hi)], style.stroke_width(2)))?
            .label(if d.detected {
                "damage location"
            } else {
                "largest IMF-1 peak (below threshold)"
            })
            .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], style));
    }
    chart
        .configure_series_labels()
        .background_style(WHITE.mix(0.8))
        .draw()?;
    root.present()?;
    Ok(())
}
