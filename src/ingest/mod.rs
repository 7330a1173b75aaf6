//! Sources and sinks at the edge of the crate: MCAP recording and replay, the live TCP feed of a
//! logger, and the import of a logger's text exports into a recording ([`import`]).
//!
//! Everything here speaks [`crate::model::SourceItem`]: the simulator's stream is written to an
//! MCAP file by [`mcap::McapRecorder`] (or hourly files by [`mcap::RotatingRecorder`]) and read
//! back by [`mcap::McapSource`], so the daemon and the studies see the same items whether they
//! come from the simulator, a recording or hardware. The wire encodings shared by the file and
//! the feed live in [`proto`] (the protobuf `bridgewatch.Block`) and [`schema`] (the JSON
//! schemas of the low-rate topics). Formats are documented in `docs/mcap.md`.

pub mod import;
pub mod mcap;
pub mod proto;
pub(crate) mod schema;
pub mod tcp;
pub mod validate;

/// The ingest room's error: what went wrong while writing or reading a source, and where.
#[derive(Debug, thiserror::Error)]
pub enum IngestError {
    /// An operating-system I/O failure.
    #[error("{context}: {source}")]
    Io {
        context: String,
        #[source]
        source: std::io::Error,
    },
    /// The MCAP library refused a write.
    #[error("{context}: {source}")]
    Mcap {
        context: String,
        #[source]
        source: ::mcap::McapError,
    },
    /// The file does not start with the MCAP magic bytes.
    #[error("{path} is not an MCAP file (it does not start with the MCAP magic bytes)")]
    NotMcap { path: String },
    /// A chunk could not be decompressed or failed its CRC; its messages are lost, reading
    /// continues with the next record.
    #[error(
        "chunk #{chunk} at byte {offset} is corrupt ({reason}); its messages were skipped and \
         reading continues after it"
    )]
    CorruptChunk {
        chunk: u64,
        offset: u64,
        reason: String,
    },
    /// One message could not be decoded into a source item; only that message is lost.
    #[error(
        "message #{message_index} on topic {topic} (in the record at byte {offset}) is bad: {reason}"
    )]
    BadMessage {
        topic: String,
        /// Index of the message among all messages of the file, from 0.
        message_index: u64,
        /// Byte offset of the top-level record (chunk or message) that holds it.
        offset: u64,
        reason: String,
    },
    /// A message names a channel whose definition was never read (for example because it was in
    /// a corrupt chunk).
    #[error(
        "message #{message_index} (in the record at byte {offset}) uses MCAP channel {channel_id}, \
         which was never defined (its definition may have been in a corrupt chunk)"
    )]
    UnknownChannel {
        channel_id: u16,
        message_index: u64,
        offset: u64,
    },
    /// The file's record framing is damaged: reading cannot go on past `offset`.
    #[error("the file is corrupt at byte {offset}: {reason}; reading stopped there")]
    Corrupt { offset: u64, reason: String },
    /// An item could not be encoded for writing.
    #[error("cannot encode {what}: {reason}")]
    Encode { what: String, reason: String },
}

/// The error of one item read from a source (the ingest room has a single error type).
pub type ReadError = IngestError;
