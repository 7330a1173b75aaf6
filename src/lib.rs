//! bridgewatch: bridge weigh-in-motion and statistical damage monitoring.
//!
//! The crate is laid out as the rooms of `ARCHITECTURE.md`: a functional core of synchronous,
//! deterministic numeric rooms (`signal`, `vbi`, `wim`, `monitor`) and a thin asynchronous shell
//! (`ingest`, `store`, `api`, `alert`, `daemon`) that only moves data between them. The data that
//! crosses room boundaries lives in [`model`].

// `!(x >= 0.0)` is how this crate rejects NaN together with out-of-range values; the lint's
// suggested `partial_cmp` form hides that intent.
#![allow(clippy::neg_cmp_op_on_partial_ord)]

pub mod analysis;
pub mod cli;
pub mod config;
pub mod daemon;
pub mod ingest;
pub mod model;
pub mod monitor;
pub mod signal;
// Experiments end to end: the paper's figures, detection delay and false alarms.
pub mod study;
pub mod vbi;
pub mod wim;
// The durable shell rooms: SQLite repository and webhook dispatcher.
pub mod alert;
pub mod store;
// The HTTP API over the store and the daemon's live state.
pub mod api;
