//! Reading a recording back as source items, lazily, and saying how the file ended.
//!
//! The reader walks the file's top-level records itself (opcode, u64 length, body) so that it
//! knows the byte offset of every record and can tell a file that was cut (a crash, a copy in
//! progress) from one whose bytes were damaged. Each chunk is read whole (chunks are small, see
//! `RecorderOptions`), decompressed and CRC-checked by the `mcap` crate's `ChunkReader` before
//! any of its messages is handed out, so a corrupt chunk costs exactly its own messages. The
//! summary section after the data-end record is not needed and is not read; memory stays at one
//! chunk however large the file is.

use std::collections::{BTreeMap, HashMap, VecDeque};
use std::fmt;
use std::fs::File;
use std::io::{BufReader, Read};
use std::path::Path;
use std::sync::Arc;

use mcap::records::{self, Record, op};

use crate::ingest::{IngestError, proto};
use crate::model::{SourceItem, TemperatureReading, VehicleTruth};

use super::{TOPIC_BLOCKS, TOPIC_SITE, TOPIC_TEMPERATURE, TOPIC_TRUTH};

/// Records longer than this are treated as damage rather than allocated (our chunks are ~100 kB;
/// other writers' default is 1 MB of uncompressed data per chunk).
const RECORD_LENGTH_LIMIT: u64 = 1 << 30;

/// How the file ended.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum EndOfFile {
    /// The data section ended with its data-end record: the recording was finished properly.
    Complete,
    /// The file stops before its data-end record — the normal end of a recording whose writer
    /// crashed or was killed, or of a file still being written. Everything before `offset` was
    /// read.
    Truncated { offset: u64, reason: String },
    /// The record framing is damaged at `offset`; nothing after it could be read.
    Corrupt { offset: u64, reason: String },
}

impl fmt::Display for EndOfFile {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            EndOfFile::Complete => write!(f, "complete"),
            EndOfFile::Truncated { offset, reason } => write!(
                f,
                "truncated at byte {offset}: {reason} (the normal end of a recording that was not \
                 finished, e.g. after a crash; everything before it was read)"
            ),
            EndOfFile::Corrupt { offset, reason } => {
                write!(
                    f,
                    "corrupt at byte {offset}: {reason}; reading stopped there"
                )
            }
        }
    }
}

/// Counts of what a reader has seen so far.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct ReadStats {
    /// Messages read, by topic (including skipped and bad ones).
    pub messages: BTreeMap<String, u64>,
    /// Messages on topics this reader does not know, by topic; they are skipped.
    pub skipped_unknown_topics: BTreeMap<String, u64>,
    /// Messages that could not be decoded (each was yielded as an error item).
    pub bad_messages: u64,
    /// Chunks lost to corruption (each was yielded as an error item).
    pub corrupt_chunks: u64,
    /// Messages whose log time is earlier than the previous message of the same topic.
    pub out_of_order: u64,
    /// Bytes of the file consumed so far.
    pub bytes_read: u64,
}

/// Counts bytes as they are read, so that every record has an offset.
struct Counting<R> {
    inner: R,
    pos: u64,
}

impl<R: Read> Counting<R> {
    /// Read up to `buf.len()` bytes; returns how many were read (fewer only at the end).
    fn fill(&mut self, buf: &mut [u8]) -> std::io::Result<usize> {
        let mut got = 0;
        while got < buf.len() {
            match self.inner.read(&mut buf[got..]) {
                Ok(0) => break,
                Ok(n) => got += n,
                Err(e) if e.kind() == std::io::ErrorKind::Interrupted => {}
                Err(e) => return Err(e),
            }
        }
        self.pos += got as u64;
        Ok(got)
    }

    /// Read exactly `len` bytes (without allocating more than arrives); returns what arrived.
    fn take_vec(&mut self, len: u64) -> std::io::Result<Vec<u8>> {
        let mut out = Vec::with_capacity(len.min(1 << 20) as usize);
        let n = (&mut self.inner).take(len).read_to_end(&mut out)?;
        self.pos += n as u64;
        Ok(out)
    }
}

/// Replays an MCAP recording as [`SourceItem`]s.
///
/// Items come in file order, which for files written by `McapRecorder` is the order the source
/// produced them (time order). The iterator ends at the end of the data; [`McapSource::end`] then
/// says whether the file was complete, truncated or corrupt. A corrupt chunk, an undecodable
/// message or an unknown channel is yielded as an `Err` item and reading continues; damage to the
/// file's framing yields one last `Err` ([`IngestError::Corrupt`]) and ends the iteration.
pub struct McapSource<R: Read = BufReader<File>> {
    input: Counting<R>,
    name: String,
    schemas: HashMap<u16, Arc<mcap::Schema<'static>>>,
    channels: HashMap<u16, Arc<mcap::Channel<'static>>>,
    pending: VecDeque<Result<SourceItem, IngestError>>,
    site: Option<serde_json::Value>,
    end: Option<EndOfFile>,
    stats: ReadStats,
    message_index: u64,
    chunk_index: u64,
    last_time: HashMap<u16, u64>,
    last_record_end: u64,
}

impl McapSource<BufReader<File>> {
    /// Open a recording and read up to its first items (so that [`McapSource::site`] is known).
    pub fn open(path: impl AsRef<Path>) -> Result<Self, IngestError> {
        let path = path.as_ref();
        let file = File::open(path).map_err(|source| IngestError::Io {
            context: format!("cannot open {}", path.display()),
            source,
        })?;
        Self::from_reader(
            BufReader::with_capacity(1 << 16, file),
            &path.display().to_string(),
        )
    }
}

impl<R: Read> McapSource<R> {
    /// Read a recording from any byte stream; `name` identifies it in messages.
    pub fn from_reader(reader: R, name: &str) -> Result<Self, IngestError> {
        let mut input = Counting {
            inner: reader,
            pos: 0,
        };
        let mut magic = [0u8; 8];
        let got = input.fill(&mut magic).map_err(|source| IngestError::Io {
            context: format!("cannot read {name}"),
            source,
        })?;
        if got < magic.len() || magic != mcap::MAGIC {
            return Err(IngestError::NotMcap {
                path: name.to_string(),
            });
        }
        let mut me = Self {
            input,
            name: name.to_string(),
            schemas: HashMap::new(),
            channels: HashMap::new(),
            pending: VecDeque::new(),
            site: None,
            end: None,
            stats: ReadStats::default(),
            message_index: 0,
            chunk_index: 0,
            last_time: HashMap::new(),
            last_record_end: 8,
        };
        while me.pending.is_empty() && me.end.is_none() && me.site.is_none() {
            me.step();
        }
        Ok(me)
    }

    /// The site the recording was made for (the `/bridgewatch/site` message, the serde form of
    /// `config::Site`), once it has been read — right after `open` for our recordings.
    pub fn site(&self) -> Option<&serde_json::Value> {
        self.site.as_ref()
    }

    /// How the file ended; `None` while reading is still in progress.
    pub fn end(&self) -> Option<&EndOfFile> {
        self.end.as_ref()
    }

    /// What has been read so far.
    pub fn stats(&self) -> &ReadStats {
        &self.stats
    }

    fn finish(&mut self, end: EndOfFile) {
        match &end {
            EndOfFile::Complete => tracing::debug!(file = %self.name, "recording read to its end"),
            EndOfFile::Truncated { .. } => tracing::warn!(file = %self.name, "recording {end}"),
            EndOfFile::Corrupt { offset, reason } => {
                tracing::error!(file = %self.name, "recording {end}");
                self.pending.push_back(Err(IngestError::Corrupt {
                    offset: *offset,
                    reason: reason.clone(),
                }));
            }
        }
        self.end = Some(end);
    }

    /// Read one top-level record and queue what it yields.
    fn step(&mut self) {
        let offset = self.input.pos;
        let mut head = [0u8; 9];
        let got = match self.input.fill(&mut head) {
            Ok(n) => n,
            Err(e) => {
                return self.finish(EndOfFile::Corrupt {
                    offset,
                    reason: format!("read error: {e}"),
                });
            }
        };
        self.stats.bytes_read = self.input.pos;
        if got == 0 {
            return self.finish(EndOfFile::Truncated {
                offset,
                reason: format!(
                    "the file ends after the record that ends at byte {}, before the data-end record",
                    self.last_record_end
                ),
            });
        }
        if got < head.len() {
            return self.finish(EndOfFile::Truncated {
                offset,
                reason: format!(
                    "the file ends in the middle of a record header ({got} of 9 bytes)"
                ),
            });
        }
        let opcode = head[0];
        let len = u64::from_le_bytes(head[1..9].try_into().expect("8 bytes"));
        if opcode == 0 || (0x10..0x80).contains(&opcode) {
            return self.finish(EndOfFile::Corrupt {
                offset,
                reason: format!("no MCAP record has opcode {opcode:#04x}"),
            });
        }
        if opcode == op::DATA_END || opcode == op::FOOTER {
            // The data section is over; the summary section is not needed.
            return self.finish(EndOfFile::Complete);
        }
        if len > RECORD_LENGTH_LIMIT {
            return self.finish(if opcode == op::CHUNK && len == u64::MAX {
                EndOfFile::Truncated {
                    offset,
                    reason: "the last chunk was never finished (its header still holds the \
                             writer's placeholder length)"
                        .into(),
                }
            } else {
                EndOfFile::Corrupt {
                    offset,
                    reason: format!("record with opcode {opcode:#04x} declares {len} bytes, which is implausible"),
                }
            });
        }
        let body = match self.input.take_vec(len) {
            Ok(b) => b,
            Err(e) => {
                return self.finish(EndOfFile::Corrupt {
                    offset,
                    reason: format!("read error: {e}"),
                });
            }
        };
        self.stats.bytes_read = self.input.pos;
        if (body.len() as u64) < len {
            let what = if opcode == op::CHUNK {
                "chunk"
            } else {
                "record"
            };
            return self.finish(EndOfFile::Truncated {
                offset,
                reason: format!(
                    "the file ends in the middle of a {what} (it declares {len} bytes, {} are present)",
                    body.len()
                ),
            });
        }
        self.last_record_end = self.input.pos;
        match opcode {
            op::CHUNK => self.read_chunk(offset, &body),
            op::SCHEMA | op::CHANNEL | op::MESSAGE => match mcap::parse_record(opcode, &body) {
                Ok(rec) => self.handle_record(rec.into_owned(), offset),
                Err(e) => self.finish(EndOfFile::Corrupt {
                    offset,
                    reason: format!("record with opcode {opcode:#04x} does not parse: {e}"),
                }),
            },
            // Header, message indexes, attachments, metadata, private records: not needed.
            _ => {}
        }
    }

    fn read_chunk(&mut self, offset: u64, body: &[u8]) {
        let chunk = self.chunk_index;
        self.chunk_index += 1;
        let corrupt = |me: &mut Self, reason: String| {
            me.stats.corrupt_chunks += 1;
            tracing::warn!(file = %me.name, chunk, offset, %reason, "corrupt chunk skipped");
            me.pending.push_back(Err(IngestError::CorruptChunk {
                chunk,
                offset,
                reason,
            }));
        };
        let (header, data) = match mcap::parse_record(op::CHUNK, body) {
            Ok(Record::Chunk { header, data }) => (header, data),
            Ok(_) => unreachable!("parse_record(CHUNK) returns a chunk"),
            Err(e) => return corrupt(self, format!("its header does not parse: {e}")),
        };
        let reader = match mcap::read::ChunkReader::new(header, &data) {
            Ok(r) => r,
            Err(e) => return corrupt(self, e.to_string()),
        };
        // Collect the whole chunk first: the CRC is checked after its last record.
        let mut recs: Vec<Record<'static>> = Vec::new();
        for r in reader {
            match r {
                Ok(rec) => recs.push(rec.into_owned()),
                Err(e) => return corrupt(self, e.to_string()),
            }
        }
        for rec in recs {
            self.handle_record(rec, offset);
        }
    }

    fn handle_record(&mut self, rec: Record<'static>, offset: u64) {
        match rec {
            Record::Schema { header, data } => {
                let schema = mcap::Schema {
                    id: header.id,
                    name: header.name,
                    encoding: header.encoding,
                    data,
                };
                self.schemas.insert(schema.id, Arc::new(schema));
            }
            Record::Channel(ch) => {
                let schema = self.schemas.get(&ch.schema_id).cloned();
                let channel = mcap::Channel {
                    id: ch.id,
                    topic: ch.topic,
                    schema,
                    message_encoding: ch.message_encoding,
                    metadata: ch.metadata,
                };
                self.channels.insert(channel.id, Arc::new(channel));
            }
            Record::Message { header, data } => self.handle_message(header, &data, offset),
            _ => {}
        }
    }

    fn handle_message(&mut self, header: records::MessageHeader, data: &[u8], offset: u64) {
        let message_index = self.message_index;
        self.message_index += 1;
        let Some(channel) = self.channels.get(&header.channel_id).cloned() else {
            self.stats.bad_messages += 1;
            self.pending.push_back(Err(IngestError::UnknownChannel {
                channel_id: header.channel_id,
                message_index,
                offset,
            }));
            return;
        };
        let topic = channel.topic.as_str();
        *self.stats.messages.entry(topic.to_string()).or_insert(0) += 1;
        let last = self.last_time.entry(header.channel_id).or_insert(0);
        if header.log_time < *last {
            self.stats.out_of_order += 1;
        }
        *last = header.log_time;
        let expected = match topic {
            TOPIC_BLOCKS => "protobuf",
            TOPIC_SITE | TOPIC_TEMPERATURE | TOPIC_TRUTH => "json",
            _ => {
                *self
                    .stats
                    .skipped_unknown_topics
                    .entry(topic.to_string())
                    .or_insert(0) += 1;
                return;
            }
        };
        let decoded: Result<Option<SourceItem>, String> = if channel.message_encoding != expected {
            Err(format!(
                "message encoding is {:?}, expected {expected:?}",
                channel.message_encoding
            ))
        } else {
            match topic {
                TOPIC_BLOCKS => proto::decode_block(data)
                    .map(|b| Some(SourceItem::Block(b)))
                    .map_err(|e| e.to_string()),
                TOPIC_TEMPERATURE => serde_json::from_slice::<TemperatureReading>(data)
                    .map(|t| Some(SourceItem::Temperature(t)))
                    .map_err(|e| format!("not a TemperatureReading: {e}")),
                TOPIC_TRUTH => serde_json::from_slice::<VehicleTruth>(data)
                    .map(|v| Some(SourceItem::Truth(v)))
                    .map_err(|e| format!("not a VehicleTruth: {e}")),
                _ => match serde_json::from_slice::<serde_json::Value>(data) {
                    Ok(v) if v.is_object() => {
                        self.site = Some(v);
                        Ok(None)
                    }
                    Ok(_) => Err("the site is not a JSON object".to_string()),
                    Err(e) => Err(format!("not JSON: {e}")),
                },
            }
        };
        match decoded {
            Ok(Some(item)) => self.pending.push_back(Ok(item)),
            Ok(None) => {}
            Err(reason) => {
                self.stats.bad_messages += 1;
                self.pending.push_back(Err(IngestError::BadMessage {
                    topic: topic.to_string(),
                    message_index,
                    offset,
                    reason,
                }));
            }
        }
    }
}

impl<R: Read> Iterator for McapSource<R> {
    type Item = Result<SourceItem, IngestError>;

    fn next(&mut self) -> Option<Self::Item> {
        loop {
            if let Some(item) = self.pending.pop_front() {
                return Some(item);
            }
            if self.end.is_some() {
                return None;
            }
            self.step();
        }
    }
}
