//! Fuzz target: the MCAP reader over arbitrary bytes (seeded with real recordings, see
//! docs/fuzzing.md). No panic; with `-malloc_limit_mb` no single allocation beyond the limit.
#![no_main]

use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let size = Some(data.len() as u64);
    if let Ok(mut src) =
        bridgewatch::ingest::mcap::McapSource::from_reader_sized(data, "fuzz.mcap", size)
    {
        for item in src.by_ref() {
            let _ = item;
        }
        let _ = src.end();
    }
});
