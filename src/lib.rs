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
pub mod wim;
pub mod signal;
pub mod vbi;
// The durable shell rooms; behind the `store` feature until verified (see docs/storage.md).
#[cfg(feature = "store")]
pub mod alert;
#[cfg(feature = "store")]
pub mod store;
