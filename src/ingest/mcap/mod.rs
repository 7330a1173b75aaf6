//! MCAP recordings of a source's items: the file format shared by `bridgewatch simulate --out`,
//! the daemon's hourly raw-data archive and replay.
//!
//! A recording has four topics (documented field by field in `docs/mcap.md`):
//!
//! | topic | encoding | schema | content |
//! |---|---|---|---|
//! | `/bridgewatch/site` | `json` | `jsonschema` `bridgewatch.Site` | the validated site, once, first |
//! | `/bridgewatch/blocks` | `protobuf` | `protobuf` `bridgewatch.Block` | 1 s of every channel |
//! | `/bridgewatch/temperature` | `json` | `jsonschema` `bridgewatch.TemperatureReading` | deck temperature |
//! | `/bridgewatch/truth` | `json` | `jsonschema` `bridgewatch.VehicleTruth` | simulator ground truth |
//!
//! Every message's log and publish time is the item's own time (block start, reading time,
//! vehicle arrival) in ns. Chunks are zstd-compressed and small (see [`RecorderOptions`]) so a
//! crash loses only the last few seconds; [`McapSource`] reads such a crashed file up to its last
//! complete chunk and says so.

mod bounded;
mod reader;
mod recorder;
mod rotate;

pub use bounded::{MAX_CHUNK_BYTES, MAX_RECORD_BYTES};
pub use reader::{EndOfFile, McapSource, ReadStats};
pub use recorder::{McapRecorder, RecorderOptions, RecordingSummary};
pub use rotate::{RotatingRecorder, hour_file_name};

use crate::model::SourceItem;

/// Topic of the validated site (JSON, once).
pub const TOPIC_SITE: &str = "/bridgewatch/site";
/// Topic of the raw sample blocks (protobuf `bridgewatch.Block`).
pub const TOPIC_BLOCKS: &str = "/bridgewatch/blocks";
/// Topic of the deck temperature readings (JSON `TemperatureReading`).
pub const TOPIC_TEMPERATURE: &str = "/bridgewatch/temperature";
/// Topic of the simulator's ground-truth vehicles (JSON `VehicleTruth`).
pub const TOPIC_TRUTH: &str = "/bridgewatch/truth";

/// MCAP profile written in the header (the ROS-independent Foxglove convention: empty profile).
pub const PROFILE: &str = "";

/// The time of an item, ns since the Unix epoch: block start, reading time or vehicle arrival.
pub fn item_time_ns(item: &SourceItem) -> i64 {
    match item {
        SourceItem::Block(b) => b.start_ns,
        SourceItem::Temperature(t) => t.time_ns,
        SourceItem::Truth(v) => v.arrival_ns,
    }
}
