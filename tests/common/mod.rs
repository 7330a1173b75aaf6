//! Helpers shared by the integration tests (each test binary includes what it uses with
//! `mod common;`): the counting allocator of the memory-bound tests, the daemon process and
//! the binary run as a command.
#![allow(dead_code)]

pub mod alloc;
pub mod cli;
pub mod daemon;

/// Proptest cases: `default` for the CI smoke run, or `PROPTEST_CASES` from the environment
/// for a longer run (docs/fuzzing.md).
pub fn cases(default: u32) -> u32 {
    std::env::var("PROPTEST_CASES")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(default)
}
