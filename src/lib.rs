//! bridgewatch: bridge weigh-in-motion and statistical damage monitoring.
//!
//! The crate is laid out as the rooms of `ARCHITECTURE.md`: a functional core of synchronous,
//! deterministic numeric rooms (`signal`, `vbi`, `wim`, `monitor`) and a thin asynchronous shell
//! (`ingest`, `store`, `api`, `alert`, `daemon`) that only moves data between them. The data that
//! crosses room boundaries lives in [`model`].

pub mod cli;
pub mod config;
pub mod ingest;
pub mod model;
pub mod monitor;
pub mod signal;
pub mod vbi;
pub mod wim;
