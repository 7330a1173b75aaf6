//! bridgewatch-core: the numeric core of bridgewatch.
//!
//! Everything here is synchronous, deterministic for a given seed and free of I/O beyond reading
//! a site file: the plain data that crosses rooms ([`model`]), the site file ([`config`]), DSP
//! ([`signal`]), the vehicle–bridge interaction simulator ([`vbi`]), the B-WIM engine ([`wim`]),
//! the damage monitor ([`monitor`]), one event's analysis ([`analysis`]), the chain that plays
//! simulated traffic through calibration and weighing and matches records to the truth
//! ([`harness`]), and the studies built on it ([`study`]). It depends on no async runtime,
//! database or HTTP crate — Cargo holds that rule, not discipline. The service crate
//! (`bridgewatch`: ingest, store, api, alert, daemon, cli) is built on top.

// `!(x >= 0.0)` is how this crate rejects NaN together with out-of-range values; the lint's
// suggested `partial_cmp` form hides that intent.
#![allow(clippy::neg_cmp_op_on_partial_ord)]

pub mod analysis;
pub mod config;
pub mod harness;
pub mod model;
pub mod monitor;
pub mod signal;
// Experiments end to end: the paper's figures, detection delay and false alarms.
pub mod study;
pub mod vbi;
pub mod wim;
