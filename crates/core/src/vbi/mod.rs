//! The built-in vehicle–bridge interaction (VBI) simulator.
//!
//! bridgewatch must run and be tested without hardware, and everything downstream needs ground
//! truth. This room produces what a SiWIM-style logger records on a real bridge — 1 s blocks of
//! every channel, temperature readings — together with the truth of every vehicle it plays.
//! It is pure and deterministic for a given seed: no I/O beyond reading a road-profile CSV that
//! the caller names, no clocks, no async.
//!
//! - [`road`]: ISO 8608 random profiles, measured profiles from CSV, tyre-patch smoothing.
//! - [`traffic`]: Poisson arrivals with a daily profile, class mix, weights, spacings, speeds.
//! - [`environment`]: internal deck temperature, a seasonal plus a daily cycle.
//! - [`damage`]: global and local stiffness-loss scenarios over time.
//! - [`restraint`]: end restraint that follows the deck temperature (hazard).
//! - [`logger`]: the logger's anti-alias low-pass and its own units (hazards).
//! - [`campaign`]: the description a real calibration campaign would have (no ground truth).

pub mod beam;
pub mod campaign;
pub mod coupled;
pub mod damage;
pub(crate) mod environment;
pub mod integrate;
pub mod logger;
pub mod restraint;
pub mod road;
pub mod sensors;
pub mod sim;
pub mod traffic;
pub mod vehicle;

/// Errors of the `vbi` room.
#[derive(Debug, thiserror::Error)]
pub enum VbiError {
    /// A vehicle that cannot be modelled (bad loads, spacings, or a degenerate body).
    #[error("vehicle model: {0}")]
    Vehicle(String),
    /// A site or simulation setting the simulator cannot play.
    #[error("simulation setup: {0}")]
    Setup(String),
    /// The bridge model could not be built.
    #[error(transparent)]
    Beam(#[from] beam::BeamError),
    /// A road profile could not be generated or read.
    #[error(transparent)]
    Road(#[from] road::RoadError),
}
