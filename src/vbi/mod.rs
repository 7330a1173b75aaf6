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

pub mod beam;
pub mod damage;
pub mod environment;
pub mod integrate;
pub mod road;
pub mod traffic;
