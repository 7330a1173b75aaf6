//! `bridgewatch analyze` end to end: simulate a short recording, analyse one event, check the
//! JSON against the simulator's ground truth and the bridge model, and that the SVG plots exist
//! and hold data; a missing event is an error.

use bridgewatch::ingest::mcap::McapSource;
use bridgewatch::model::{NS_PER_S, SourceItem, VehicleTruth};
use std::path::Path;
use std::process::Command;

fn bridgewatch(args: &[&str]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_bridgewatch"))
        .args(args)
        .current_dir(env!("CARGO_MANIFEST_DIR"))
        .output()
        .expect("run bridgewatch")
}

fn truths(path: &Path) -> Vec<VehicleTruth> {
    McapSource::open(path)
        .unwrap()
        .filter_map(|i| match i.unwrap() {
            SourceItem::Truth(t) => Some(t),
            _ => None,
        })
        .collect()
}

/// Number of points of the longest polyline/path in an SVG (a plotted series).
fn longest_series(svg: &str) -> usize {
    svg.split("<polyline")
        .skip(1)
        .map(|p| {
            let pts = p.split("points=\"").nth(1).unwrap_or("");
            let pts = &pts[..pts.find('"').unwrap_or(0)];
            pts.split_whitespace().count()
        })
        .max()
        .unwrap_or(0)
}

#[test]
fn analyze_writes_json_and_plots_of_one_event() {
    let dir = tempfile::tempdir().unwrap();
    let rec = dir.path().join("t.mcap");
    let o = bridgewatch(&[
        "simulate",
        "--duration",
        "90s",
        "--seed",
        "3",
        "--vehicles-per-day",
        "8000",
        "--single-presence",
        "--out",
        rec.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let truth = truths(&rec);
    assert!(!truth.is_empty());

    let out = dir.path().join("a");
    let o = bridgewatch(&[
        "analyze",
        "--recording",
        rec.to_str().unwrap(),
        "--config",
        "config/default.toml",
        "--event",
        "0",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));

    let text = std::fs::read_to_string(out.join("analysis.json")).unwrap();
    // The file reads back as the room's type (what the API will serve).
    let _: bridgewatch::analysis::EventAnalysis = serde_json::from_str(&text).unwrap();
    let j: serde_json::Value = serde_json::from_str(&text).unwrap();
    assert_eq!(j["sample_rate_hz"].as_f64(), Some(512.0));
    // Kinematics against the ground truth of the nearest simulated vehicle: entry time within
    // 20 ms and speed within 3 % (the B-WIM engine's FAD timing; docs/wim.md reports < 1 %).
    let c = &j["crossing"];
    let entry_ns =
        j["start_ns"].as_i64().unwrap() + (c["entry_s"].as_f64().unwrap() * NS_PER_S as f64) as i64;
    let t = truth
        .iter()
        .min_by_key(|t| (t.arrival_ns - entry_ns).abs())
        .unwrap();
    assert!(
        (t.arrival_ns - entry_ns).abs() < 20_000_000,
        "entry {entry_ns} vs truth {}",
        t.arrival_ns
    );
    let v = c["speed_mps"].as_f64().unwrap();
    assert!(
        (v / t.speed_mps - 1.0).abs() < 0.03,
        "{v} vs {}",
        t.speed_mps
    );
    assert_eq!(c["bridge_length_m"].as_f64(), Some(6.0));
    // Acceleration source of lane 1 is W6 at x = 3 m (config/default.toml, wim defaults).
    assert_eq!(c["sensor_x_m"].as_f64(), Some(3.0));
    // Reference: the first frequency of the deck model, 32.9 Hz (docs/physics-vbi.md).
    let f_ref = j["frequency"]["reference_hz"].as_f64().unwrap();
    assert!((f_ref - 32.9).abs() < 0.2, "{f_ref}");

    // The map: one row per frequency, one column per time, shares in [0, 1], the band ±40 %.
    let m = &j["energy_map"];
    let freqs: Vec<f64> = m["freqs_hz"]
        .as_array()
        .unwrap()
        .iter()
        .map(|v| v.as_f64().unwrap())
        .collect();
    let times = m["times_s"].as_array().unwrap().len();
    let values = m["values"].as_array().unwrap();
    assert_eq!(values.len(), freqs.len());
    assert!(times > 10 && times <= 256, "{times} columns");
    assert!(values.iter().all(|r| r.as_array().unwrap().len() == times));
    assert!((freqs[0] / (0.6 * f_ref) - 1.0).abs() < 1e-9);
    assert!((freqs[freqs.len() - 1] / (1.4 * f_ref) - 1.0).abs() < 1e-9);
    let ridge: Vec<f64> = m["ridge_hz"]
        .as_array()
        .unwrap()
        .iter()
        .filter_map(|v| v.as_f64())
        .collect();
    assert!(ridge.len() > times / 2);
    assert!(
        ridge
            .iter()
            .all(|f| *f >= 0.99 * freqs[0] && *f <= 1.01 * freqs[freqs.len() - 1])
    );
    // Each column of the full map sums to 1; the decimated columns are columns of it.
    for col in 0..times {
        let s: f64 = values.iter().map(|r| r[col].as_f64().unwrap()).sum();
        assert!(s == 0.0 || (s - 1.0).abs() < 1e-4, "column {col}: {s}");
    }

    // IMFs: as long as the averaged signal, which covers the on-bridge time less the trimmed
    // ends; the damage block is consistent with its own threshold rule.
    let imfs = &j["imfs"];
    let n = imfs["filtered"].as_array().unwrap().len();
    let list = imfs["imfs"].as_array().unwrap();
    assert!(!list.is_empty());
    assert!(list.iter().all(|m| m.as_array().unwrap().len() == n));
    let on_bridge = 6.0 / v * 512.0;
    assert!(
        (n as f64) < on_bridge && (n as f64) > 0.3 * on_bridge,
        "{n} vs {on_bridge}"
    );
    let d = &j["damage"];
    let detected = d["detected"].as_bool().unwrap();
    let (peak, thr) = (
        d["peak_value"].as_f64().unwrap(),
        d["threshold"].as_f64().unwrap(),
    );
    assert_eq!(detected, peak > thr && peak > 0.0, "{d}");

    // The plots exist and hold data: the acceleration line has one point per sample, the IMF
    // panels one per averaged sample, the map one rectangle per cell.
    let acc_svg = std::fs::read_to_string(out.join("acceleration.svg")).unwrap();
    let samples = j["acceleration"].as_array().unwrap().len();
    assert!(longest_series(&acc_svg) >= samples / 2, "acceleration.svg");
    let imf_svg = std::fs::read_to_string(out.join("imfs.svg")).unwrap();
    assert!(longest_series(&imf_svg) >= n / 2, "imfs.svg");
    let cwt_svg = std::fs::read_to_string(out.join("cwt.svg")).unwrap();
    assert!(cwt_svg.matches("<rect").count() >= freqs.len() * times);
    assert!(longest_series(&cwt_svg) >= ridge.len() / 2, "cwt.svg ridge");

    // --time picks the same event when given its entry time; a missing event is an error.
    let out2 = dir.path().join("b");
    let o = bridgewatch(&[
        "analyze",
        "--recording",
        rec.to_str().unwrap(),
        "--time",
        &entry_ns.to_string(),
        "--out",
        out2.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let j2: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out2.join("analysis.json")).unwrap())
            .unwrap();
    assert_eq!(j2["start_ns"], j["start_ns"]);
    let o = bridgewatch(&[
        "analyze",
        "--recording",
        rec.to_str().unwrap(),
        "--event",
        "999",
        "--out",
        dir.path().join("c").to_str().unwrap(),
    ]);
    assert!(!o.status.success());
    assert!(String::from_utf8_lossy(&o.stderr).contains("--event 999"));
}
