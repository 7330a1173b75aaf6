//! The `bridgewatch` binary run as a command, from the repository root (so `config/` resolves):
//! its output, a success check that shows both streams when it fails, and paths as arguments.
//! Shared by the CLI tests (`calibration_cli`, `replay_cli`).

use std::path::Path;
use std::process::{Command, Output};

/// `bridgewatch ARGS…` from the repository root, `RUST_LOG=warn`.
pub fn bw(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_bridgewatch"))
        .args(args)
        .current_dir(env!("CARGO_MANIFEST_DIR"))
        .env("RUST_LOG", "warn")
        .output()
        .expect("run bridgewatch")
}

/// The stdout of a run that must have succeeded (panics with status, stdout and stderr).
pub fn ok(o: &Output) -> String {
    assert!(
        o.status.success(),
        "status {:?}\nstdout: {}\nstderr: {}",
        o.status,
        String::from_utf8_lossy(&o.stdout),
        String::from_utf8_lossy(&o.stderr)
    );
    String::from_utf8_lossy(&o.stdout).into_owned()
}

/// A path as a command-line argument.
pub fn p(path: &Path) -> &str {
    path.to_str().unwrap()
}
