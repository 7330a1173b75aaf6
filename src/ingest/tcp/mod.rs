//! The live TCP feed of a logger: the wire framing (this module, pure and synchronous) that a
//! hardware logger — or `bridgewatch simulate --tcp` playing one — uses to stream source items.
//!
//! The framing is documented in `docs/tcp-feed.md`. Payloads are the same encodings as the MCAP
//! topics (protobuf `bridgewatch.Block`, JSON `TemperatureReading` / `VehicleTruth`), so a logger
//! that can write a recording can feed the daemon live. The async client (connect, reconnect with
//! backoff) and server are not built yet; [`FrameDecoder`] and [`GapDetector`] are the parts they
//! will drive.

mod frame;

pub use frame::{
    Frame, FrameDecoder, FrameError, FrameKind, Gap, GapDetector, HEADER_LEN, MAGIC, MAX_PAYLOAD,
    VERSION, decode_item, encode_frame, encode_item,
};
