//! `bridgewatch study feasibility` and `study year` write their reports: Markdown, JSON numbers and SVG figures, the
//! table quoting the same number as the JSON (the studies' numbers are asserted in
//! crates/core/tests/study_paper.rs).

#[test]
fn cli_writes_the_feasibility_report() {
    let dir = tempfile::tempdir().unwrap();
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_bridgewatch"))
        .args(["study", "feasibility", "--scale", "0.1", "--threads", "1"])
        .arg("--out")
        .arg(dir.path())
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let d = dir.path().join("feasibility");
    let md = std::fs::read_to_string(d.join("report.md")).unwrap();
    let json: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(d.join("report.json")).unwrap()).unwrap();
    let slope = json["numbers"]["class_a_slope"].as_f64().unwrap();
    assert!(slope > 0.3 && slope < 1.0, "{slope}");
    // The Markdown table quotes the same number.
    assert!(
        md.contains(&format!("| ISO class A | {slope:.3} |")),
        "{md}"
    );
    for svg in ["scaling.svg", "superposition.svg"] {
        let s = std::fs::read_to_string(d.join(svg)).unwrap();
        assert!(s.starts_with("<svg"), "{svg}");
        assert!(md.contains(&format!("({svg})")), "{svg} not linked");
    }
    assert!(s_contains(&json, "superposition_acc_error_pct_of_peak"));
}

fn s_contains(j: &serde_json::Value, key: &str) -> bool {
    j["numbers"][key].as_f64().is_some_and(f64::is_finite)
}

/// `bridgewatch study year` on a site with light traffic writes report.md, report.json and the
/// figure, and the JSON holds the vehicle count.
#[test]
fn the_cli_writes_the_report_files() {
    let dir = std::env::temp_dir().join(format!("bw_study_year_{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    let mut toml =
        std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/config/default.toml"))
            .unwrap();
    toml.push_str(
        "\n[simulator.traffic]\nvehicles_per_day = 40\n\n[daemon]\ncalibration_trucks = 2\n",
    );
    let cfg = dir.join("site.toml");
    std::fs::write(&cfg, toml).unwrap();
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_bridgewatch"))
        .args([
            "study",
            "year",
            "--scale",
            "0.001",
            "--threads",
            "2",
            "--config",
        ])
        .arg(&cfg)
        .arg("--out")
        .arg(&dir)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let d = dir.join("year");
    let md = std::fs::read_to_string(d.join("report.md")).unwrap();
    assert!(md.contains("vehicles/s"), "{md}");
    assert!(d.join("records_per_day.svg").exists());
    let json: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(d.join("report.json")).unwrap()).unwrap();
    let n = json["numbers"]["vehicles"].as_f64().unwrap();
    // 40 vehicles/day over one day: Poisson, 40 ± 3σ.
    assert!((20.0..=60.0).contains(&n), "{n} vehicles");
    let _ = std::fs::remove_dir_all(&dir);
}
