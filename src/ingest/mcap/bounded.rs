//! Bounded parsing of the few MCAP records the reader needs (chunk, schema, channel, message) and
//! bounded chunk decompression.
//!
//! Why not the `mcap` crate's parsers: they trust the length prefixes. `mcap::parse_record`
//! reserves a string's declared u32 length before reading it (up to 4 GiB from one flipped byte),
//! and `mcap::read::ChunkReader` runs without a record-length limit, so a corrupt length inside a
//! decompressed chunk made replay allocate 2.16 GB (issue 15, item 5). Here every length prefix
//! is checked against the bytes actually present before anything is sliced, decompression is
//! capped at the chunk's declared `uncompressed_size`, which itself must be at most
//! [`MAX_CHUNK_BYTES`], and nothing is allocated but the decompressed chunk: records are borrowed
//! slices of it. The limits are documented in `docs/mcap.md` ("Limits").

use std::io::Read;

/// Largest chunk accepted, compressed (the record's length) and uncompressed (its declared
/// `uncompressed_size`): 32 MiB. Ours are ~100 kB; other writers default to 1–4 MiB.
pub const MAX_CHUNK_BYTES: u64 = 32 << 20;
/// Largest top-level record other than a chunk that is read into memory (schema, channel,
/// message): 32 MiB. Records the reader does not need (attachments, metadata, indexes) are
/// skipped without being buffered, whatever their length (bounded by the file's size).
pub const MAX_RECORD_BYTES: u64 = 32 << 20;
/// zstd window limit (log2 bytes): a frame header claiming a larger window is refused before the
/// decoder allocates it. 2^25 = 32 MiB = [`MAX_CHUNK_BYTES`], so every acceptable chunk decodes.
const ZSTD_WINDOW_LOG_MAX: u32 = 25;

/// A little-endian cursor over a record body that never reads past its end.
pub(crate) struct ByteCursor<'a> {
    buf: &'a [u8],
    what: &'static str,
}

impl<'a> ByteCursor<'a> {
    pub fn new(buf: &'a [u8], what: &'static str) -> Self {
        Self { buf, what }
    }

    pub fn bytes(&mut self, n: u64) -> Result<&'a [u8], String> {
        if n > self.buf.len() as u64 {
            return Err(format!(
                "{}: a field declares {n} bytes but only {} remain in the record",
                self.what,
                self.buf.len()
            ));
        }
        let (head, rest) = self.buf.split_at(n as usize);
        self.buf = rest;
        Ok(head)
    }

    fn array<const N: usize>(&mut self) -> Result<[u8; N], String> {
        Ok(self.bytes(N as u64)?.try_into().expect("N bytes"))
    }

    pub fn u16(&mut self) -> Result<u16, String> {
        Ok(u16::from_le_bytes(self.array()?))
    }

    pub fn u32(&mut self) -> Result<u32, String> {
        Ok(u32::from_le_bytes(self.array()?))
    }

    pub fn u64(&mut self) -> Result<u64, String> {
        Ok(u64::from_le_bytes(self.array()?))
    }

    /// A u32-length-prefixed UTF-8 string, borrowed.
    pub fn string(&mut self) -> Result<&'a str, String> {
        let n = self.u32()?;
        let b = self.bytes(u64::from(n))?;
        std::str::from_utf8(b).map_err(|e| format!("{}: a string is not UTF-8: {e}", self.what))
    }

    /// The rest of the record.
    pub fn rest(&mut self) -> &'a [u8] {
        std::mem::take(&mut self.buf)
    }
}

/// The fields of a Channel record the reader uses.
pub struct ChannelRec<'a> {
    pub id: u16,
    pub topic: &'a str,
    pub message_encoding: &'a str,
}

/// Parse a Channel record body (id, schema id, topic, message encoding, metadata).
pub fn channel(body: &[u8]) -> Result<ChannelRec<'_>, String> {
    let mut c = ByteCursor::new(body, "channel record");
    let id = c.u16()?;
    let _schema_id = c.u16()?;
    let topic = c.string()?;
    let message_encoding = c.string()?;
    // Metadata: a u32 byte length and that many bytes of key/value strings (not needed).
    let meta = c.u32()?;
    c.bytes(u64::from(meta))?;
    Ok(ChannelRec {
        id,
        topic,
        message_encoding,
    })
}

/// Check a Schema record body (id, name, encoding, data); the reader needs none of it.
pub fn schema(body: &[u8]) -> Result<u16, String> {
    let mut c = ByteCursor::new(body, "schema record");
    let id = c.u16()?;
    c.string()?;
    c.string()?;
    let n = c.u32()?;
    c.bytes(u64::from(n))?;
    Ok(id)
}

/// The fields of a Message record the reader uses.
pub struct MessageRec<'a> {
    pub channel_id: u16,
    pub log_time: u64,
    pub data: &'a [u8],
}

/// Parse a Message record body (channel id, sequence, log time, publish time, data).
pub fn message(body: &[u8]) -> Result<MessageRec<'_>, String> {
    let mut c = ByteCursor::new(body, "message record");
    let channel_id = c.u16()?;
    let _sequence = c.u32()?;
    let log_time = c.u64()?;
    let _publish_time = c.u64()?;
    Ok(MessageRec {
        channel_id,
        log_time,
        data: c.rest(),
    })
}

/// Decompress and CRC-check a Chunk record body; returns the chunk's records, uncompressed.
/// Allocates at most the declared `uncompressed_size` (≤ [`MAX_CHUNK_BYTES`]) plus the
/// decompressor's state (its window is capped at the same size).
pub fn chunk_records(body: &[u8]) -> Result<Vec<u8>, String> {
    let mut c = ByteCursor::new(body, "chunk header");
    let _start = c.u64()?;
    let _end = c.u64()?;
    let uncompressed_size = c.u64()?;
    let crc = c.u32()?;
    let compression = c.string()?;
    let compressed_size = c.u64()?;
    let data = c.bytes(compressed_size)?;
    if uncompressed_size > MAX_CHUNK_BYTES {
        return Err(format!(
            "it declares {uncompressed_size} uncompressed bytes, more than the limit of \
             {MAX_CHUNK_BYTES}"
        ));
    }
    let out = match compression {
        "" => {
            if data.len() as u64 != uncompressed_size {
                return Err(format!(
                    "an uncompressed chunk of {} bytes declares {uncompressed_size}",
                    data.len()
                ));
            }
            data.to_vec()
        }
        "zstd" => {
            let mut d =
                zstd::stream::read::Decoder::with_buffer(data).map_err(|e| format!("zstd: {e}"))?;
            d.window_log_max(ZSTD_WINDOW_LOG_MAX)
                .map_err(|e| format!("zstd: {e}"))?;
            read_capped(d, uncompressed_size, data.len(), "zstd")?
        }
        "lz4" => {
            let d = lz4::Decoder::new(data).map_err(|e| format!("lz4: {e}"))?;
            read_capped(d, uncompressed_size, data.len(), "lz4")?
        }
        other => return Err(format!("unsupported compression {other:?}")),
    };
    if crc != 0 {
        let computed = crc32fast::hash(&out);
        if computed != crc {
            return Err(format!(
                "CRC mismatch (stored {crc:08x}, computed {computed:08x})"
            ));
        }
    }
    Ok(out)
}

/// Read a decompressor to its end, refusing output beyond `declared` bytes.
fn read_capped(
    d: impl Read,
    declared: u64,
    compressed_len: usize,
    what: &str,
) -> Result<Vec<u8>, String> {
    // Grow from a modest guess rather than trusting the declared size for a tiny input.
    let guess = declared.min(compressed_len as u64 * 8 + (64 << 10));
    let mut out = Vec::with_capacity(guess as usize);
    d.take(declared + 1)
        .read_to_end(&mut out)
        .map_err(|e| format!("{what}: {e}"))?;
    if out.len() as u64 != declared {
        return Err(format!(
            "{what}: it decompresses to {}{} bytes, the chunk declares {declared}",
            out.len().min(declared as usize),
            if out.len() as u64 > declared { "+" } else { "" }
        ));
    }
    Ok(out)
}

/// Walk the records of an uncompressed chunk: `(opcode, body)` pairs, every length checked
/// against what remains.
pub fn walk(records: &[u8]) -> Result<Vec<(u8, &[u8])>, String> {
    let mut c = ByteCursor::new(records, "chunk records");
    let mut out = Vec::new();
    while !c.buf.is_empty() {
        let head = c.bytes(9).map_err(|_| {
            format!(
                "the chunk ends in the middle of a record header ({} bytes)",
                c.buf.len()
            )
        })?;
        let opcode = head[0];
        let len = u64::from_le_bytes(head[1..9].try_into().expect("8 bytes"));
        let remaining = c.buf.len();
        let body = c.bytes(len).map_err(|_| {
            format!(
                "a record with opcode {opcode:#04x} declares {len} bytes but only {remaining} \
                 remain in the chunk"
            )
        })?;
        out.push((opcode, body));
    }
    Ok(out)
}
