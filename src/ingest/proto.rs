//! The protobuf encoding of a [`Block`]: compact, self-describing, and plottable in Foxglove.
//!
//! The messages are written by hand with `prost` derives (no `protoc` in the build), and the
//! schema that MCAP's protobuf profile stores with the `/bridgewatch/blocks` channel — a
//! serialized `google.protobuf.FileDescriptorSet` — is built programmatically with `prost-types`
//! so that it cannot drift from the structs: [`file_descriptor_set`] describes exactly the fields
//! below. The equivalent `.proto` text is [`BLOCK_PROTO`] and is printed in `docs/mcap.md`.
//!
//! Validity is a bitmask, least-significant bit first: sample `i` is valid when bit `i % 8` of
//! byte `i / 8` is 1. An empty mask means every sample is valid (the common case, and the easy
//! one for a logger that has no validity information).

use prost::Message;
use prost_types::field_descriptor_proto::{Label, Type};
use prost_types::{
    DescriptorProto, FieldDescriptorProto, FileDescriptorProto, FileDescriptorSet,
    OneofDescriptorProto,
};

use crate::model::{Block, ChannelSamples};

/// Full protobuf name of the block message (the MCAP schema name).
pub const BLOCK_MESSAGE_NAME: &str = "bridgewatch.Block";
/// Full protobuf name of the per-channel message.
pub const CHANNEL_MESSAGE_NAME: &str = "bridgewatch.ChannelSamples";
/// File name the descriptor gives the schema.
pub const PROTO_FILE_NAME: &str = "bridgewatch/block.proto";

/// The `.proto` text equivalent to [`file_descriptor_set`] (for documentation and for writers
/// that prefer `protoc`).
pub const BLOCK_PROTO: &str = r#"syntax = "proto3";
package bridgewatch;

// One channel's samples within a block.
message ChannelSamples {
  uint32 id = 1;                // channel number as the site file names it (1-based, <= 65535)
  repeated float samples = 2;   // samples in SI units (strain ratio, m/s^2, m); packed
  bytes valid = 3;              // validity bitmask, LSB first, 1 = valid; empty = all valid
  uint32 n = 4;                 // number of samples; must equal the length of `samples`
}

// A fixed span of samples (1 s at 512 Hz by default) of every channel of a site.
message Block {
  uint64 seq = 1;                         // block number in the stream, from 0; gaps = lost blocks
  int64 start_ns = 2;                     // time of the first sample, ns since the Unix epoch
  uint32 sample_rate_hz = 3;              // sampling rate, Hz (a power of two)
  repeated ChannelSamples channels = 4;   // every channel, all of the same length n
  optional double temperature_c = 5;      // latest internal deck temperature, deg C
  optional double temperature_age_s = 6;  // age of that reading at start_ns, s
}
"#;

/// Wire form of [`ChannelSamples`].
#[derive(Clone, PartialEq, prost::Message)]
pub struct ChannelSamplesProto {
    #[prost(uint32, tag = "1")]
    pub id: u32,
    #[prost(float, repeated, tag = "2")]
    pub samples: Vec<f32>,
    #[prost(bytes = "vec", tag = "3")]
    pub valid: Vec<u8>,
    #[prost(uint32, tag = "4")]
    pub n: u32,
}

/// Wire form of [`Block`].
#[derive(Clone, PartialEq, prost::Message)]
pub struct BlockProto {
    #[prost(uint64, tag = "1")]
    pub seq: u64,
    #[prost(int64, tag = "2")]
    pub start_ns: i64,
    #[prost(uint32, tag = "3")]
    pub sample_rate_hz: u32,
    #[prost(message, repeated, tag = "4")]
    pub channels: Vec<ChannelSamplesProto>,
    #[prost(double, optional, tag = "5")]
    pub temperature_c: Option<f64>,
    #[prost(double, optional, tag = "6")]
    pub temperature_age_s: Option<f64>,
}

/// Why a protobuf block could not become a [`Block`].
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum BlockDecodeError {
    #[error("not a valid bridgewatch.Block protobuf: {0}")]
    Protobuf(String),
    #[error("channel id {0} does not fit a u16 channel number")]
    ChannelId(u32),
    #[error("channel {channel}: n = {n} but {samples} samples")]
    CountMismatch {
        channel: u32,
        n: u32,
        samples: usize,
    },
    #[error("channel {channel}: validity mask has {got} bytes, expected 0 or {expected}")]
    MaskLength {
        channel: u32,
        got: usize,
        expected: usize,
    },
    #[error(
        "channels disagree in length: channel {first} has {first_len} samples, channel {other} has {other_len}"
    )]
    RaggedChannels {
        first: u32,
        first_len: usize,
        other: u32,
        other_len: usize,
    },
    #[error("sample_rate_hz is 0")]
    ZeroRate,
}

/// Pack per-sample validity into the LSB-first bitmask; all-valid gives an empty mask.
pub(crate) fn pack_validity(valid: &[bool]) -> Vec<u8> {
    if valid.iter().all(|v| *v) {
        return Vec::new();
    }
    let mut out = vec![0u8; valid.len().div_ceil(8)];
    for (i, v) in valid.iter().enumerate() {
        if *v {
            out[i / 8] |= 1 << (i % 8);
        }
    }
    out
}

/// Unpack an LSB-first bitmask of `n` samples (an empty mask means all valid).
pub(crate) fn unpack_validity(mask: &[u8], n: usize) -> Option<Vec<bool>> {
    if mask.is_empty() {
        return Some(vec![true; n]);
    }
    if mask.len() != n.div_ceil(8) {
        return None;
    }
    Some((0..n).map(|i| mask[i / 8] & (1 << (i % 8)) != 0).collect())
}

impl From<&Block> for BlockProto {
    fn from(b: &Block) -> Self {
        BlockProto {
            seq: b.seq,
            start_ns: b.start_ns,
            sample_rate_hz: b.sample_rate_hz,
            channels: b
                .channels
                .iter()
                .map(|c| ChannelSamplesProto {
                    id: u32::from(c.channel),
                    samples: c.samples.clone(),
                    valid: pack_validity(&c.valid),
                    n: c.samples.len() as u32,
                })
                .collect(),
            temperature_c: b.temperature_c,
            temperature_age_s: b.temperature_age_s,
        }
    }
}

impl TryFrom<BlockProto> for Block {
    type Error = BlockDecodeError;

    fn try_from(p: BlockProto) -> Result<Self, Self::Error> {
        if p.sample_rate_hz == 0 {
            return Err(BlockDecodeError::ZeroRate);
        }
        let mut channels = Vec::with_capacity(p.channels.len());
        let mut first: Option<(u32, usize)> = None;
        for c in p.channels {
            let channel = u16::try_from(c.id).map_err(|_| BlockDecodeError::ChannelId(c.id))?;
            let len = c.samples.len();
            if c.n as usize != len {
                return Err(BlockDecodeError::CountMismatch {
                    channel: c.id,
                    n: c.n,
                    samples: len,
                });
            }
            match first {
                None => first = Some((c.id, len)),
                Some((f, flen)) if flen != len => {
                    return Err(BlockDecodeError::RaggedChannels {
                        first: f,
                        first_len: flen,
                        other: c.id,
                        other_len: len,
                    });
                }
                Some(_) => {}
            }
            let valid = unpack_validity(&c.valid, len).ok_or(BlockDecodeError::MaskLength {
                channel: c.id,
                got: c.valid.len(),
                expected: len.div_ceil(8),
            })?;
            channels.push(ChannelSamples {
                channel,
                samples: c.samples,
                valid,
            });
        }
        Ok(Block {
            seq: p.seq,
            start_ns: p.start_ns,
            sample_rate_hz: p.sample_rate_hz,
            channels,
            temperature_c: p.temperature_c,
            temperature_age_s: p.temperature_age_s,
        })
    }
}

/// Encode a block as `bridgewatch.Block` protobuf bytes.
pub fn encode_block(b: &Block) -> Vec<u8> {
    BlockProto::from(b).encode_to_vec()
}

/// Decode `bridgewatch.Block` protobuf bytes and check them into a [`Block`].
pub fn decode_block(bytes: &[u8]) -> Result<Block, BlockDecodeError> {
    let p = BlockProto::decode(bytes).map_err(|e| BlockDecodeError::Protobuf(e.to_string()))?;
    Block::try_from(p)
}

fn field(name: &str, number: i32, ty: Type, label: Label) -> FieldDescriptorProto {
    FieldDescriptorProto {
        name: Some(name.to_string()),
        number: Some(number),
        label: Some(label as i32),
        r#type: Some(ty as i32),
        json_name: Some(lower_camel(name)),
        ..Default::default()
    }
}

fn lower_camel(name: &str) -> String {
    let mut out = String::with_capacity(name.len());
    let mut up = false;
    for ch in name.chars() {
        if ch == '_' {
            up = true;
        } else if up {
            out.extend(ch.to_uppercase());
            up = false;
        } else {
            out.push(ch);
        }
    }
    out
}

/// A proto3 `optional` field: its own synthetic oneof `_name`, at `oneof_index`.
fn optional_field(name: &str, number: i32, ty: Type, oneof_index: i32) -> FieldDescriptorProto {
    FieldDescriptorProto {
        oneof_index: Some(oneof_index),
        proto3_optional: Some(true),
        ..field(name, number, ty, Label::Optional)
    }
}

/// The `FileDescriptorSet` of `bridgewatch/block.proto`: the MCAP schema data of the blocks topic.
pub fn file_descriptor_set() -> FileDescriptorSet {
    let channel = DescriptorProto {
        name: Some("ChannelSamples".to_string()),
        field: vec![
            field("id", 1, Type::Uint32, Label::Optional),
            field("samples", 2, Type::Float, Label::Repeated),
            field("valid", 3, Type::Bytes, Label::Optional),
            field("n", 4, Type::Uint32, Label::Optional),
        ],
        ..Default::default()
    };
    let block = DescriptorProto {
        name: Some("Block".to_string()),
        field: vec![
            field("seq", 1, Type::Uint64, Label::Optional),
            field("start_ns", 2, Type::Int64, Label::Optional),
            field("sample_rate_hz", 3, Type::Uint32, Label::Optional),
            FieldDescriptorProto {
                type_name: Some(format!(".{CHANNEL_MESSAGE_NAME}")),
                ..field("channels", 4, Type::Message, Label::Repeated)
            },
            optional_field("temperature_c", 5, Type::Double, 0),
            optional_field("temperature_age_s", 6, Type::Double, 1),
        ],
        oneof_decl: vec![
            OneofDescriptorProto {
                name: Some("_temperature_c".to_string()),
                options: None,
            },
            OneofDescriptorProto {
                name: Some("_temperature_age_s".to_string()),
                options: None,
            },
        ],
        ..Default::default()
    };
    FileDescriptorSet {
        file: vec![FileDescriptorProto {
            name: Some(PROTO_FILE_NAME.to_string()),
            package: Some("bridgewatch".to_string()),
            message_type: vec![channel, block],
            syntax: Some("proto3".to_string()),
            ..Default::default()
        }],
    }
}

/// The serialized [`file_descriptor_set`], as stored in the MCAP schema record.
pub fn file_descriptor_set_bytes() -> Vec<u8> {
    file_descriptor_set().encode_to_vec()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn block_with_mask() -> Block {
        let n = 13; // not a multiple of 8, so the last mask byte is partial
        let samples: Vec<f32> = (0..n).map(|i| i as f32 * 1.5e-6 - 3.0e-6).collect();
        let valid: Vec<bool> = (0..n).map(|i| i % 5 != 3).collect();
        Block {
            seq: 41,
            start_ns: 1_700_000_000_123_456_789,
            sample_rate_hz: 512,
            channels: vec![
                ChannelSamples {
                    channel: 1,
                    samples: samples.clone(),
                    valid,
                },
                ChannelSamples::all_valid(16, samples),
            ],
            temperature_c: Some(21.25),
            temperature_age_s: None,
        }
    }

    #[test]
    fn validity_mask_is_lsb_first() {
        // Hand-packed: samples 0 and 9 invalid of 10 → byte0 = 0b1111_1110, byte1 = 0b0000_0001.
        let mut valid = vec![true; 10];
        valid[0] = false;
        valid[9] = false;
        assert_eq!(pack_validity(&valid), vec![0b1111_1110, 0b0000_0001]);
        assert_eq!(
            unpack_validity(&[0b1111_1110, 0b0000_0001], 10).unwrap(),
            valid
        );
        assert!(pack_validity(&[true; 7]).is_empty());
        assert_eq!(unpack_validity(&[], 3).unwrap(), vec![true; 3]);
        assert!(unpack_validity(&[0], 9).is_none());
    }

    #[test]
    fn block_round_trips_bit_exact() {
        let b = block_with_mask();
        let back = decode_block(&encode_block(&b)).unwrap();
        assert_eq!(back, b);
        for (x, y) in back.channels[0].samples.iter().zip(&b.channels[0].samples) {
            assert_eq!(x.to_bits(), y.to_bits());
        }
    }

    #[test]
    fn packed_floats_are_compact() {
        // Packed repeated float: 4 bytes a sample plus a few bytes of tags and lengths, so a
        // 16-channel 512-sample block is 16·(2048 + ~10) + header bytes.
        let b = Block {
            seq: 0,
            start_ns: 0,
            sample_rate_hz: 512,
            channels: (1..=16)
                .map(|c| ChannelSamples::all_valid(c, vec![1.0e-5; 512]))
                .collect(),
            temperature_c: None,
            temperature_age_s: None,
        };
        let len = encode_block(&b).len();
        assert!(
            (16 * 2048..16 * 2048 + 16 * 16 + 16).contains(&len),
            "{len}"
        );
    }

    #[test]
    fn ragged_or_miscounted_channels_are_rejected() {
        let mut p = BlockProto::from(&block_with_mask());
        p.channels[1].samples.pop();
        p.channels[1].n -= 1;
        assert!(matches!(
            Block::try_from(p.clone()),
            Err(BlockDecodeError::RaggedChannels {
                first: 1,
                first_len: 13,
                other: 16,
                other_len: 12
            })
        ));
        p.channels[1].n += 1;
        assert!(matches!(
            Block::try_from(p),
            Err(BlockDecodeError::CountMismatch { .. })
        ));
        assert!(matches!(
            decode_block(&[0xff, 0xff, 0xff]),
            Err(BlockDecodeError::Protobuf(_))
        ));
    }

    #[test]
    fn descriptor_names_every_field_with_its_tag() {
        let set = FileDescriptorSet::decode(file_descriptor_set_bytes().as_slice()).unwrap();
        let file = &set.file[0];
        assert_eq!(file.package(), "bridgewatch");
        assert_eq!(file.syntax(), "proto3");
        let msg = |n: &str| file.message_type.iter().find(|m| m.name() == n).unwrap();
        let names = |m: &DescriptorProto| -> Vec<(String, i32)> {
            m.field
                .iter()
                .map(|f| (f.name().to_string(), f.number()))
                .collect()
        };
        // The tags of the prost derives above, field by field.
        assert_eq!(
            names(msg("Block")),
            [
                ("seq", 1),
                ("start_ns", 2),
                ("sample_rate_hz", 3),
                ("channels", 4),
                ("temperature_c", 5),
                ("temperature_age_s", 6)
            ]
            .map(|(n, t)| (n.to_string(), t))
        );
        assert_eq!(
            names(msg("ChannelSamples")),
            [("id", 1), ("samples", 2), ("valid", 3), ("n", 4)].map(|(n, t)| (n.to_string(), t))
        );
        let ch = &msg("Block").field[3];
        assert_eq!(ch.type_name(), ".bridgewatch.ChannelSamples");
        assert_eq!(msg("Block").oneof_decl.len(), 2);
        // Every field named in the .proto text is in the descriptor.
        for m in &file.message_type {
            for f in &m.field {
                assert!(
                    BLOCK_PROTO.contains(&format!(" {} = {};", f.name(), f.number())),
                    "{}",
                    f.name()
                );
            }
        }
    }
}
