#!/usr/bin/env python3
"""Write a small bridgewatch MCAP recording the way a third-party logger would, from docs/mcap.md alone.

Usage: write_blocks.py OUT.mcap

The values follow closed formulas that tests/mcap_python.rs recomputes:
  block seq in 0..3, start_ns = T0 + seq * 1e9, 512 Hz, 16 channels (ids 1..16), 512 samples each;
  sample i of channel c in block s = ((c * 1000 + i + 7 * s) - 8000) * 2**-20  (exact in float32);
  in block 1 only, sample i of channel c is invalid when (i + c) % 97 == 0;
  block temperature_c = 18.5 + s (block 2 has no temperature);
  one temperature reading per block: time_ns = start_ns, sensor 100, celsius 18.25 + 0.5 * s;
  one message on an extra topic "/logger/status" that bridgewatch must skip.
"""
import json
import sys

from google.protobuf import descriptor_pb2, descriptor_pool, message_factory
from mcap.writer import CompressionType, Writer

T0 = 1_797_192_000 * 10**9
F = descriptor_pb2.FieldDescriptorProto


def field(msg, name, number, ftype, label=F.LABEL_OPTIONAL, type_name=None, oneof=None):
    f = msg.field.add(name=name, number=number, type=ftype, label=label)
    if type_name:
        f.type_name = type_name
    if oneof is not None:  # proto3 `optional`: a synthetic oneof of its own
        f.oneof_index = oneof
        f.proto3_optional = True


def block_class():
    fdp = descriptor_pb2.FileDescriptorProto(
        name="bridgewatch/block.proto", package="bridgewatch", syntax="proto3"
    )
    ch = fdp.message_type.add(name="ChannelSamples")
    field(ch, "id", 1, F.TYPE_UINT32)
    field(ch, "samples", 2, F.TYPE_FLOAT, F.LABEL_REPEATED)
    field(ch, "valid", 3, F.TYPE_BYTES)
    field(ch, "n", 4, F.TYPE_UINT32)
    blk = fdp.message_type.add(name="Block")
    field(blk, "seq", 1, F.TYPE_UINT64)
    field(blk, "start_ns", 2, F.TYPE_INT64)
    field(blk, "sample_rate_hz", 3, F.TYPE_UINT32)
    field(blk, "channels", 4, F.TYPE_MESSAGE, F.LABEL_REPEATED, ".bridgewatch.ChannelSamples")
    blk.oneof_decl.add(name="_temperature_c")
    blk.oneof_decl.add(name="_temperature_age_s")
    field(blk, "temperature_c", 5, F.TYPE_DOUBLE, oneof=0)
    field(blk, "temperature_age_s", 6, F.TYPE_DOUBLE, oneof=1)
    pool = descriptor_pool.DescriptorPool()
    pool.Add(fdp)
    cls = message_factory.GetMessageClass(pool.FindMessageTypeByName("bridgewatch.Block"))
    return cls, descriptor_pb2.FileDescriptorSet(file=[fdp]).SerializeToString()


def pack_valid(flags):  # LSB first; all valid -> b""
    if all(flags):
        return b""
    out = bytearray((len(flags) + 7) // 8)
    for i, ok in enumerate(flags):
        if ok:
            out[i // 8] |= 1 << (i % 8)
    return bytes(out)


def main(path):
    Block, fds = block_class()
    with open(path, "wb") as f:
        w = Writer(f, compression=CompressionType.ZSTD)
        w.start(profile="", library="write_blocks.py")
        blocks = w.register_channel(
            "/bridgewatch/blocks", "protobuf", w.register_schema("bridgewatch.Block", "protobuf", fds)
        )
        temp_schema = w.register_schema(
            "bridgewatch.TemperatureReading", "jsonschema", json.dumps({"type": "object"}).encode()
        )
        temps = w.register_channel("/bridgewatch/temperature", "json", temp_schema)
        other = w.register_channel(
            "/logger/status", "json", w.register_schema("status", "jsonschema", b'{"type":"object"}')
        )
        w.add_message(other, log_time=T0, publish_time=T0, data=b'{"ok": true}')
        for s in range(3):
            start = T0 + s * 10**9
            b = Block(seq=s, start_ns=start, sample_rate_hz=512)
            if s != 2:
                b.temperature_c = 18.5 + s
            for c in range(1, 17):
                samples = [((c * 1000 + i + 7 * s) - 8000) * 2.0**-20 for i in range(512)]
                valid = [not (s == 1 and (i + c) % 97 == 0) for i in range(512)]
                ch = b.channels.add(id=c, samples=samples, n=len(samples))
                ch.valid = pack_valid(valid)
            w.add_message(blocks, log_time=start, publish_time=start, data=b.SerializeToString())
            reading = {"time_ns": start, "sensor": 100, "celsius": 18.25 + 0.5 * s}
            w.add_message(temps, log_time=start, publish_time=start, data=json.dumps(reading).encode())
        w.finish()


if __name__ == "__main__":
    main(sys.argv[1])
