//! The wiring: sources, the weighing stage, the store writer, the monitor, the webhook
//! dispatcher and the API, as tasks joined by bounded channels.
//!
//! The daemon does no numeric work of its own; it moves data between the rooms, keeps the
//! ingest checkpoint in the same transaction as the records it covers, and turns signals into a
//! clean shutdown. `replay` is the same weighing stage driven by a file as fast as possible.

pub mod pipeline;
pub mod replay;
