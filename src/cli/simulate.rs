//! `bridgewatch simulate`: play synthetic traffic over a site with the built-in VBI simulator and
//! record what a SiWIM-style logger would have recorded (blocks, temperature) together with the
//! ground truth of every vehicle, to an MCAP file.

use anyhow::Context;
use clap::Args;
use indicatif::{ProgressBar, ProgressStyle};
use std::io::IsTerminal;

use crate::config::simulator::RoadProfileConfig;
use crate::config::{Config, Site};
use crate::ingest::mcap::McapRecorder;
use crate::model::{NS_PER_S, SourceItem, VehicleTruth};
use crate::vbi::damage::DamageSchedule;
use crate::vbi::sim::Simulator;
use crate::vbi::traffic::{TrafficGenerator, calibration_run};

#[derive(Debug, Args)]
pub(crate) struct SimulateArgs {
    /// Site file.
    /// Default: `config/default.toml` if that file exists here, else the built-in default site.
    #[arg(long)]
    pub config: Option<std::path::PathBuf>,
    /// How long to simulate (e.g. 2h, 30min, 7d). With --calibration, the default is just long
    /// enough for the calibration trucks.
    #[arg(long)]
    pub duration: Option<String>,
    /// Random seed for traffic, noise and environment (the road comes from the site file's
    /// `road.profile.seed`, so it stays the same across runs as on a real bridge).
    #[arg(long, default_value_t = 7)]
    pub seed: u64,
    /// Output MCAP file.
    #[arg(long, default_value = "traffic.mcap")]
    pub out: std::path::PathBuf,
    /// Damage scenario, repeatable: KIND:LOSS@START[+RAMP][:X0-X1], e.g. `global:3%@1h`,
    /// `global:5%@10d+30d`, `local:30%@0s:2.8-3.2`.
    #[arg(long = "damage", value_name = "SPEC")]
    pub damage: Vec<String>,
    /// Road surface: an ISO 8608 class A–H, or `smooth` (overrides the site file).
    #[arg(long, value_name = "CLASS")]
    pub road_class: Option<String>,
    /// Play a calibration run instead of random traffic: in every lane in turn, N known 5-axle
    /// trucks (plus one 2-axle), each crossing the bridge alone.
    #[arg(long, value_name = "N", conflicts_with = "campaign")]
    pub calibration: Option<usize>,
    /// Play a calibration campaign instead of random traffic: one known loaded 5-axle truck,
    /// `--campaign-passes` times in every lane, `--campaign-gap` apart, and write the campaign file a real
    /// campaign would have (static loads and spacings, each pass's lane and a 60 s window; no
    /// arrival times or speeds) to FILE, for `calibrate --campaign FILE` (docs/calibration.md).
    #[arg(long, value_name = "FILE")]
    pub campaign: Option<std::path::PathBuf>,
    /// Passes per lane of `--campaign`.
    #[arg(long, value_name = "N", default_value_t = 6, requires = "campaign")]
    pub campaign_passes: usize,
    /// Time from the configured start to the campaign's first pass (`6h`: a crew starting at
    /// 06:00 of a simulation that starts at midnight).
    #[arg(
        long,
        value_name = "DURATION",
        default_value = "0s",
        requires = "campaign"
    )]
    pub campaign_start: String,
    /// Time between two passes of `--campaign` (`25min` over a day; default 3 min).
    #[arg(
        long,
        value_name = "DURATION",
        default_value = "3min",
        requires = "campaign"
    )]
    pub campaign_gap: String,
    /// Alternate the lanes between passes and play the speeds in a random order (seeded), as a
    /// truck looping over the bridge all day does: over a day-long campaign neither lane nor
    /// speed then follows the deck temperature, so the strain factor's temperature and speed
    /// terms can be fitted (docs/calibration.md). Default: each lane's passes in turn.
    #[arg(long, requires = "campaign")]
    pub campaign_alternate: bool,
    /// Only one vehicle on the bridge at a time (for accuracy tests).
    #[arg(long)]
    pub single_presence: bool,
    /// Only vehicles of this class code (`11`, `12`, `22`, `113`).
    #[arg(long, value_name = "CODE")]
    pub class: Option<String>,
    /// Mean vehicles per day over all lanes (overrides the site file).
    #[arg(long, value_name = "N")]
    pub vehicles_per_day: Option<f64>,
    /// Play a logger instead of writing a file: listen on HOST:PORT and send the blocks over
    /// the TCP feed (docs/tcp-feed.md) to whichever `bridgewatch run --tcp` connects.
    #[arg(long, value_name = "HOST:PORT")]
    pub tcp: Option<String>,
    /// Pace of `--tcp`: data seconds per wall second (1 = real time, as a logger; 0 = as fast
    /// as the client reads).
    #[arg(long, default_value_t = 1.0)]
    pub speed: f64,
    /// `--tcp`: how much recent data (data time, e.g. 10min, 2h) the logger keeps to send again
    /// when a client resumes after a reconnection or a restart (docs/tcp-feed.md, "Resume").
    #[arg(long, value_name = "DURATION", default_value = "10min")]
    pub ring: String,
    /// `--tcp`: at most this many blocks in that ring, as well.
    #[arg(long, value_name = "N")]
    pub ring_blocks: Option<usize>,
    /// `--tcp`: play an old logger that ignores resume requests and keeps no ring (a client
    /// that was away sees a gap).
    #[arg(long)]
    pub no_resume: bool,
    /// `--tcp`: once the simulation has ended, keep serving the ring to clients that resume,
    /// until interrupted (SIGINT/SIGTERM).
    #[arg(long)]
    pub linger: bool,
}

/// Apply the command-line overrides to the site file's simulator section and validate again.
pub fn config_with_overrides(args: &SimulateArgs) -> anyhow::Result<Config> {
    let mut config = super::load_config(args.config.as_deref())?;
    let sim = &mut config.simulator;
    if let Some(class) = &args.road_class {
        sim.road.profile = if class.eq_ignore_ascii_case("smooth") {
            RoadProfileConfig::Smooth
        } else {
            let seed = match &sim.road.profile {
                RoadProfileConfig::Iso8608 { seed, .. } => *seed,
                _ => 1,
            };
            RoadProfileConfig::Iso8608 {
                class: class.to_ascii_uppercase(),
                seed,
            }
        };
    }
    if args.single_presence {
        sim.traffic.single_presence = true;
    }
    if let Some(c) = &args.class {
        sim.traffic.only_class = Some(c.clone());
    }
    if let Some(v) = args.vehicles_per_day {
        sim.traffic.vehicles_per_day = v;
    }
    for spec in &args.damage {
        sim.damage
            .push(super::damage_spec::parse(spec).map_err(anyhow::Error::msg)?);
    }
    let problems = sim.validate(&config.site.channels);
    if !problems.is_empty() {
        return Err(crate::config::ConfigError::Invalid {
            path: "command-line overrides".into(),
            problems,
        }
        .into());
    }
    Ok(config)
}

pub fn run(args: SimulateArgs) -> anyhow::Result<()> {
    let config = config_with_overrides(&args)?;
    let (site, simulator) = (&config.site, &config.simulator);
    let start_ns = simulator.environment.start_unix_s * NS_PER_S;
    let damage = DamageSchedule::new(&simulator.damage);

    let (traffic, duration_s): (Box<dyn Iterator<Item = VehicleTruth> + Send>, f64) = match (
        args.calibration,
        &args.campaign,
    ) {
        (_, Some(path)) => {
            let gap_s = super::parse_duration_s(&args.campaign_gap)
                .map_err(|e| anyhow::anyhow!("--campaign-gap: {e}"))?;
            let start_after_s = super::parse_duration_s(&args.campaign_start)
                .map_err(|e| anyhow::anyhow!("--campaign-start: {e}"))?;
            let defaults = crate::vbi::campaign::CampaignOptions::default();
            // Windows are at most 60 s and shorter than the gap, so a lane's windows never overlap.
            anyhow::ensure!(
                gap_s > 2.0,
                "--campaign-gap: {} is too short (passes must be more than 2 s apart)",
                args.campaign_gap
            );
            let opts = crate::vbi::campaign::CampaignOptions {
                passes_per_lane: args.campaign_passes.max(1),
                gap_s,
                window_s: defaults.window_s.min(0.5 * gap_s),
                start_after_s,
                alternate_lanes: args.campaign_alternate,
            };
            let trucks = crate::vbi::campaign::campaign_run(site, simulator, &opts, args.seed);
            let text = crate::vbi::campaign::campaign_toml(
                &format!("{} (simulated, seed {})", site.name, args.seed),
                &trucks,
                opts.window_s,
                args.seed,
            );
            std::fs::write(path, text)
                .with_context(|| format!("writing the campaign file {}", path.display()))?;
            tracing::info!(campaign = %path.display(), passes = trucks.len(), "campaign file written");
            let last = trucks.last().map_or(start_ns, |t| t.arrival_ns);
            let needed = (last - start_ns) as f64 / NS_PER_S as f64 + 10.0;
            let d = match &args.duration {
                Some(d) => super::parse_duration_s(d).map_err(anyhow::Error::msg)?,
                None => needed.ceil(),
            };
            (Box::new(trucks.into_iter()), d)
        }
        (Some(n), None) => {
            let trucks = calibration_run(site, simulator, n, args.seed);
            let last = trucks.last().map_or(start_ns, |t| t.arrival_ns);
            let needed = (last - start_ns) as f64 / NS_PER_S as f64 + 10.0;
            let d = match &args.duration {
                Some(d) => super::parse_duration_s(d).map_err(anyhow::Error::msg)?,
                None => needed.ceil(),
            };
            (Box::new(trucks.into_iter()), d)
        }
        (None, None) => {
            let d = super::parse_duration_s(args.duration.as_deref().unwrap_or("1h"))
                .map_err(anyhow::Error::msg)?;
            let generator = TrafficGenerator::new(site, simulator, args.seed)
                .map_err(|e| anyhow::anyhow!("traffic: {e}"))?;
            (Box::new(generator), d)
        }
    };
    if !(duration_s > 0.0) {
        anyhow::bail!("--duration must be positive");
    }
    let end_ns = start_ns + (duration_s * NS_PER_S as f64) as i64;
    let sim = Simulator::new(site, simulator, args.seed, traffic, damage)
        .context("setting up the simulator")?
        .until_ns(end_ns);

    if let Some(addr) = &args.tcp {
        let ring_s =
            super::parse_duration_s(&args.ring).map_err(|e| anyhow::anyhow!("--ring: {e}"))?;
        let options = crate::ingest::tcp::ServeOptions {
            ring_blocks: if args.no_resume {
                0
            } else {
                args.ring_blocks.unwrap_or(usize::MAX)
            },
            ring_span_ns: Some((ring_s * NS_PER_S as f64) as i64),
            honour_resume: !args.no_resume,
            // A paced logger acquires whether a client listens or not; an unpaced one would
            // run through its ring while nobody reads, so it waits for a client.
            advance_while_disconnected: args.speed > 0.0,
            linger: args.linger,
            ..crate::ingest::tcp::ServeOptions::default()
        };
        return play_logger(site, sim, addr, args.speed, &options);
    }
    let mut rec = McapRecorder::create_file(&args.out, &config.published_site())
        .with_context(|| format!("creating {}", args.out.display()))?;
    let bar = progress_bar(duration_s);
    tracing::info!(
        site = %site.name,
        duration_s,
        seed = args.seed,
        out = %args.out.display(),
        "simulating"
    );
    let mut vehicles = 0u64;
    let mut blocks = 0u64;
    for item in sim {
        match &item {
            SourceItem::Block(b) => {
                blocks += 1;
                bar.set_position(((b.start_ns - start_ns) / NS_PER_S).max(0) as u64);
            }
            SourceItem::Truth(_) => {
                vehicles += 1;
                bar.set_message(format!("{vehicles} vehicles"));
            }
            SourceItem::Temperature(_) => {}
        }
        rec.write(&item)
            .with_context(|| format!("writing {}", args.out.display()))?;
    }
    let (_, summary) = rec
        .finish()
        .with_context(|| format!("finishing {}", args.out.display()))?;
    bar.finish_and_clear();
    tracing::info!(vehicles, blocks, messages = ?summary.messages, "wrote {}", args.out.display());
    eprintln!(
        "wrote {}: {blocks} blocks ({duration_s:.0} s), {vehicles} vehicles",
        args.out.display()
    );
    Ok(())
}

/// `--tcp`: serve the simulated stream as a logger would, paced to `speed`.
fn play_logger(
    site: &Site,
    sim: impl Iterator<Item = SourceItem> + Send + 'static,
    addr: &str,
    speed: f64,
    options: &crate::ingest::tcp::ServeOptions,
) -> anyhow::Result<()> {
    if !(speed.is_finite() && speed >= 0.0) {
        anyhow::bail!("--speed must be ≥ 0, got {speed}");
    }
    let rt = tokio::runtime::Runtime::new()?;
    let hello = serde_json::json!({ "site": site.name, "sample_rate_hz": site.sample_rate_hz });
    rt.block_on(async {
        let listener = tokio::net::TcpListener::bind(addr)
            .await
            .with_context(|| format!("cannot listen on {addr}"))?;
        tracing::info!(%addr, speed, "playing a logger on the TCP feed");
        eprintln!("serving the simulated logger feed on {addr} (Ctrl-C to stop)");
        let stop = std::sync::Arc::new(std::sync::atomic::AtomicBool::new(false));
        let s2 = stop.clone();
        let (interrupted_tx, interrupted) = tokio::sync::oneshot::channel::<()>();
        tokio::spawn(async move {
            let mut term =
                tokio::signal::unix::signal(tokio::signal::unix::SignalKind::terminate()).ok();
            let terminate = async {
                match term.as_mut() {
                    Some(t) => {
                        t.recv().await;
                    }
                    None => std::future::pending::<()>().await,
                }
            };
            tokio::select! {
                _ = tokio::signal::ctrl_c() => {}
                _ = terminate => {}
            }
            s2.store(true, std::sync::atomic::Ordering::Relaxed);
            let _ = interrupted_tx.send(());
        });
        let mut pacer = crate::daemon::source::Pacer::new(speed);
        let paced = sim.take_while(move |item| match item {
            SourceItem::Block(b) => pacer.wait(b.start_ns, &stop),
            _ => true,
        });
        // The pacer sleeps on the item thread of `serve`; the feed has one client at a time.
        tokio::select! {
            sent = crate::ingest::tcp::serve(&listener, paced, hello, options) => {
                eprintln!("sent {} items", sent?);
            }
            // A signal ends the feed at once (a client may be gone for good; `--linger`
            // serves until one comes).
            _ = interrupted => eprintln!("interrupted"),
        }
        anyhow::Ok(())
    })
}

/// A progress bar over simulated seconds with an estimate of the time left; hidden when stderr
/// is not a terminal.
pub fn progress_bar(total_s: f64) -> ProgressBar {
    if !std::io::stderr().is_terminal() {
        return ProgressBar::hidden();
    }
    let bar = ProgressBar::new(total_s.ceil() as u64);
    bar.set_style(
        ProgressStyle::with_template(
            "{spinner} [{elapsed_precise}] {wide_bar} {pos}/{len} s simulated ({per_sec}, ETA {eta}) {msg}",
        )
        .unwrap_or_else(|_| ProgressStyle::default_bar()),
    );
    bar
}
