//! `bridgewatch simulate` end to end: the binary writes a recording that reads back with the
//! expected layout, the same seed gives the same file, and a bad site file is a configuration
//! error (exit code 2) that names the field.

use bridgewatch::ingest::mcap::{EndOfFile, McapSource};
use bridgewatch::model::{NS_PER_S, SourceItem};
use std::process::Command;

fn simulate(args: &[&str]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_bridgewatch"))
        .arg("simulate")
        .args(args)
        .current_dir(env!("CARGO_MANIFEST_DIR"))
        .output()
        .expect("run bridgewatch")
}

#[test]
fn recording_has_blocks_truth_and_temperature() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("t.mcap");
    let o = simulate(&[
        "--duration",
        "3min",
        "--seed",
        "3",
        "--vehicles-per-day",
        "20000",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));

    let mut src = McapSource::open(&out).unwrap();
    let (mut blocks, mut temps, mut truths) = (Vec::new(), 0, Vec::new());
    for item in src.by_ref() {
        match item.unwrap() {
            SourceItem::Block(b) => blocks.push(b),
            SourceItem::Temperature(_) => temps += 1,
            SourceItem::Truth(t) => truths.push(t),
        }
    }
    assert!(
        matches!(src.end(), Some(EndOfFile::Complete)),
        "{:?}",
        src.end()
    );
    // 3 minutes of 1 s blocks; the default site has 16 channels at 512 Hz.
    assert_eq!(blocks.len(), 180);
    for (k, b) in blocks.iter().enumerate() {
        assert_eq!(b.seq, k as u64);
        assert_eq!(b.sample_rate_hz, 512);
        assert_eq!(b.channels.len(), 16);
        assert!(
            b.channels
                .iter()
                .all(|c| c.samples.len() == 512 && c.valid.len() == 512)
        );
        if k > 0 {
            assert_eq!(b.start_ns - blocks[k - 1].start_ns, NS_PER_S);
        }
    }
    // One temperature reading a minute.
    assert!((3..=4).contains(&temps), "{temps} readings");
    // 20,000 a day at 00:00 UTC (hourly weight 0.3 of the mean 1.0-ish): expect a few vehicles.
    assert!(!truths.is_empty(), "no vehicles in 3 min at 20,000/day");
    for t in &truths {
        assert!(t.temperature_c > 0.0 && t.temperature_c < 50.0);
        assert!((t.gvw_n - t.axle_loads_n.iter().sum::<f64>()).abs() < 1e-6 * t.gvw_n);
        assert_eq!(t.spacings_m.len() + 1, t.axle_loads_n.len());
    }
    // A vehicle raises the lane's mid-span strain well above the noise while it crosses.
    let t = &truths[0];
    let lane_ch = if t.lane == 1 { 3u16 } else { 11 };
    let hit = blocks
        .iter()
        .filter(|b| b.start_ns <= t.arrival_ns + NS_PER_S && b.start_ns + NS_PER_S > t.arrival_ns)
        .flat_map(|b| b.channel(lane_ch).unwrap().samples.iter().copied())
        .fold(0.0f32, f32::max);
    assert!(hit > 2e-6, "peak strain {hit} under vehicle {}", t.id);
}

#[test]
fn same_seed_same_file_other_seed_other_file() {
    let dir = tempfile::tempdir().unwrap();
    let run = |seed: &str, name: &str| {
        let p = dir.path().join(name);
        let o = simulate(&[
            "--duration",
            "20s",
            "--seed",
            seed,
            "--out",
            p.to_str().unwrap(),
        ]);
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        std::fs::read(p).unwrap()
    };
    let a = run("5", "a.mcap");
    let b = run("5", "b.mcap");
    let c = run("6", "c.mcap");
    assert_eq!(a, b, "same seed must give the same recording");
    assert_ne!(a, c, "another seed must give another recording");
}

#[test]
fn bad_site_file_is_a_config_error_naming_the_field() {
    let dir = tempfile::tempdir().unwrap();
    let text = std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/config/default.toml"))
        .unwrap()
        .replacen("x = \"3.0 m\"", "x = \"9 m\"", 1);
    let cfg = dir.path().join("bad.toml");
    std::fs::write(&cfg, text).unwrap();
    let o = simulate(&[
        "--config",
        cfg.to_str().unwrap(),
        "--duration",
        "1s",
        "--out",
        dir.path().join("x.mcap").to_str().unwrap(),
    ]);
    assert_eq!(o.status.code(), Some(2));
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        err.contains("sensor off the bridge") && err.contains("id 1"),
        "{err}"
    );
}

#[test]
fn bad_damage_spec_is_a_clear_error() {
    let o = simulate(&[
        "--duration",
        "1s",
        "--damage",
        "global:150%@0s",
        "--out",
        "/dev/null",
    ]);
    assert!(!o.status.success());
    assert!(String::from_utf8_lossy(&o.stderr).contains("[0, 1)"));
}
