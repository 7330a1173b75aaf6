//! `bridgewatch study <name>`: experiments run end to end in-process — simulator → B-WIM →
//! indicators → alarms, no files in between — that reproduce seed-000's figures and measure what
//! an operator needs (detection delay, false alarms).
//!
//! Each study is a synchronous, deterministic function of the site and [`StudyOptions`] that
//! returns a [`report::Report`] (Markdown sections, figures, every number); the CLI writes it to
//! disk and tests assert on its numbers. Studies may use both cores (scoped threads); results do
//! not depend on the number of threads.

pub(crate) mod bias;
pub mod chain;
pub mod detection;
pub(crate) mod feasibility;
pub(crate) mod report;
pub(crate) mod stiffness;
pub(crate) mod temperature;
pub mod year;

use crate::config::Config;

pub use report::{Figure, Report, Series, SeriesStyle};

/// The `created` stamp of a study's calibrations: the simulated start of the site's clock, so a
/// study stays a deterministic function of its inputs.
pub(crate) fn stamp_ns(config: &Config) -> i64 {
    config.simulator.environment.start_unix_s * crate::model::NS_PER_S
}

/// What can stop a study.
#[derive(Debug, thiserror::Error)]
pub enum StudyError {
    #[error("unknown study `{0}` (known: {known})", known = names().join(", "))]
    Unknown(String),
    #[error("study setup: {0}")]
    Setup(String),
    #[error("simulator: {0}")]
    Vbi(#[from] crate::vbi::VbiError),
    #[error("weighing: {0}")]
    Wim(#[from] crate::wim::WimError),
    #[error("monitor: {0}")]
    Monitor(#[from] crate::monitor::MonitorError),
    #[error("{0}")]
    Other(String),
}

impl From<crate::harness::HarnessError> for StudyError {
    fn from(e: crate::harness::HarnessError) -> Self {
        match e {
            crate::harness::HarnessError::Vbi(e) => Self::Vbi(e),
            crate::harness::HarnessError::Wim(e) => Self::Wim(e),
        }
    }
}

/// Knobs every study understands; each study documents how it uses them.
#[derive(Debug, Clone, PartialEq)]
pub struct StudyOptions {
    /// Base seed; a study derives its independent traffic seeds from it.
    pub seed: u64,
    /// Scale of the sample sizes, 1.0 = the paper's / the sizes. Tests run small scales.
    pub scale: f64,
    /// Worker threads (≥ 1); 0 = all available cores.
    pub threads: usize,
}

impl Default for StudyOptions {
    fn default() -> Self {
        Self {
            seed: 1,
            scale: 1.0,
            threads: 0,
        }
    }
}

impl StudyOptions {
    /// The thread count to use.
    pub fn workers(&self) -> usize {
        if self.threads > 0 {
            self.threads
        } else {
            std::thread::available_parallelism().map_or(1, |n| n.get())
        }
    }

    /// `n` scaled, at least `min`.
    pub fn scaled(&self, n: usize, min: usize) -> usize {
        ((n as f64 * self.scale).round() as usize).max(min)
    }
}

/// Progress of a running study: work units done out of a total, from any thread.
pub trait Progress: Sync {
    /// Announce (or re-announce) the total number of units and what they are.
    fn start(&self, total: u64, unit: &str);
    /// `n` more units done.
    fn advance(&self, n: u64);
}

/// A [`Progress`] that shows nothing.
pub struct NoProgress;

impl Progress for NoProgress {
    fn start(&self, _total: u64, _unit: &str) {}
    fn advance(&self, _n: u64) {}
}

type StudyFn = fn(&Config, &StudyOptions, &dyn Progress) -> Result<Report, StudyError>;

/// Every study: name, one-line description, function.
const STUDIES: &[(&str, &str, StudyFn)] = &[
    (
        "feasibility",
        "seed-000 Figs. 3-4: first-peak acceleration vs axle mass on 3 roads; superposition",
        feasibility::run,
    ),
    (
        "bias",
        "seed-000 Fig. 6: acceleration B-WIM GVW bias of 3 x 500 half-cars, smooth and class A",
        bias::run,
    ),
    (
        "stiffness",
        "seed-000 Fig. 10: std of acceleration B-WIM GVW and f1 against stiffness loss 0-10 %",
        stiffness::run,
    ),
    (
        "year",
        "a healthy year of full default-site traffic through simulator, B-WIM and monitor: speed",
        year::study,
    ),
    (
        "temperature",
        "seed-000 Figs. 16-18: std of the steer-axle weight against deck temperature over a year",
        temperature::study,
    ),
    (
        "detection",
        "false alarms in a healthy year and days to alarm after a 1/2/3/5 % loss, per rule",
        detection::study,
    ),
];

/// The names of the known studies.
pub fn names() -> Vec<&'static str> {
    STUDIES.iter().map(|s| s.0).collect()
}

/// (name, description) of every study.
pub fn catalogue() -> Vec<(&'static str, &'static str)> {
    STUDIES.iter().map(|s| (s.0, s.1)).collect()
}

/// Run the study `name`.
pub fn run(
    name: &str,
    config: &Config,
    opts: &StudyOptions,
    progress: &dyn Progress,
) -> Result<Report, StudyError> {
    let (_, _, f) = STUDIES
        .iter()
        .find(|s| s.0 == name)
        .ok_or_else(|| StudyError::Unknown(name.to_string()))?;
    f(config, opts, progress)
}
