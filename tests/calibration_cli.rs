//! `bridgewatch calibrate --campaign` and `bridgewatch evaluate --reference` end to end: a
//! simulated calibration run calibrated from a campaign file that holds only the trucks' static
//! loads, spacings and rough windows; traffic replayed with that calibration and scored against
//! a CSV of "statically weighed" trucks written from the simulator's truths — the same records
//! and trucks that `evaluate --recording` scores, so both must agree.

mod common;

use std::fmt::Write as _;
use std::path::Path;

use bridgewatch::ingest::mcap::McapSource;
use bridgewatch::model::time::rfc3339;
use bridgewatch::model::{NS_PER_S, SourceItem, VehicleTruth};
use common::cli::{bw, ok, p};

/// The recording's truths and its last block's start.
fn truths(path: &Path) -> (Vec<VehicleTruth>, i64) {
    let mut out = Vec::new();
    let mut last = 0;
    for item in McapSource::open(path).unwrap() {
        match item.unwrap() {
            SourceItem::Truth(t) => out.push(t),
            SourceItem::Block(b) => last = b.start_ns,
            SourceItem::Temperature(_) => {}
        }
    }
    (out, last)
}

#[test]
fn a_campaign_calibrates_and_a_reference_csv_scores_like_the_ground_truth() {
    let dir = tempfile::tempdir().unwrap();
    let (calib, il, campaign) = (
        dir.path().join("calib.mcap"),
        dir.path().join("il.json"),
        dir.path().join("campaign.toml"),
    );
    ok(&bw(&[
        "simulate",
        "--calibration",
        "5",
        "--seed",
        "3",
        "--out",
        p(&calib),
    ]));
    // The campaign: a truck per pass (loads in kN to 0.1, spacings to 1 cm) and a window of
    // whole seconds around each arrival; nothing else of the truth.
    let (trucks, _) = truths(&calib);
    let mut text = String::from("[campaign]\nname = \"cli\"\n");
    for (k, t) in trucks.iter().enumerate() {
        let kn: Vec<String> = t
            .axle_loads_n
            .iter()
            .map(|w| format!("{:.1}", w / 1e3))
            .collect();
        let sp: Vec<String> = t.spacings_m.iter().map(|s| format!("{s:.2}")).collect();
        let s = t.arrival_ns / NS_PER_S;
        write!(
            text,
            "[[truck]]\nname = \"T{k}\"\naxle_loads_kn = [{}]\naxle_spacings_m = [{}]\n\
             [[pass]]\ntruck = \"T{k}\"\nlane = {}\nfrom = \"{}\"\nto = \"{}\"\n",
            kn.join(", "),
            sp.join(", "),
            t.lane,
            rfc3339((s - 2) * NS_PER_S),
            rfc3339((s + 3) * NS_PER_S)
        )
        .unwrap();
    }
    std::fs::write(&campaign, text).unwrap();
    let out = ok(&bw(&[
        "calibrate",
        "--campaign",
        p(&campaign),
        p(&calib),
        "--out",
        p(&il),
        "--json",
    ]));
    let j: serde_json::Value = serde_json::from_str(&out).unwrap();
    let r = &j["report"];
    let used = r["used"].as_u64().unwrap() as usize;
    assert_eq!(
        used + r["left_out"].as_u64().unwrap() as usize,
        trucks.len(),
        "{out}"
    );
    assert!(used + 2 >= trucks.len(), "{out}");
    assert!(
        r["leave_one_out"]["gross_weight"]["class"].is_string(),
        "{out}"
    );
    assert_eq!(r["plan"], "RR1");
    let cal =
        bridgewatch::wim::Calibration::from_json(&std::fs::read_to_string(&il).unwrap()).unwrap();
    assert_eq!(cal.lanes.len(), 2);
    // The text report names every pass.
    let text = ok(&bw(&[
        "calibrate",
        "--campaign",
        p(&campaign),
        p(&calib),
        "--out",
        p(&il),
    ]));
    assert!(
        text.contains("leave-one-out") && text.contains("pass[0]"),
        "{text}"
    );

    // Traffic weighed with it, then scored against a CSV written from the truths.
    let (rec, db, csv) = (
        dir.path().join("traffic.mcap"),
        dir.path().join("bw.db"),
        dir.path().join("reference.csv"),
    );
    ok(&bw(&[
        "simulate",
        "--duration",
        "10min",
        "--seed",
        "9",
        "--single-presence",
        "--vehicles-per-day",
        "20000",
        "--out",
        p(&rec),
    ]));
    ok(&bw(&[
        "replay",
        p(&rec),
        "--calibration",
        p(&il),
        "--db",
        p(&db),
    ]));
    let (refs, last) = truths(&rec);
    let mut text = String::from("time,lane,axle_loads_kn,plate,class\n");
    let mut n = 0;
    for t in refs.iter().filter(|t| t.arrival_ns <= last - 2 * NS_PER_S) {
        let kn: Vec<String> = t
            .axle_loads_n
            .iter()
            .map(|w| format!("{:.3}", w / 1e3))
            .collect();
        writeln!(
            text,
            "{},{},{},SIM-{},{}",
            rfc3339(t.arrival_ns),
            t.lane,
            kn.join(" "),
            t.id,
            t.class
        )
        .unwrap();
        n += 1;
    }
    // One bad row: named, skipped, the rest scored.
    text.push_str("2026-01-01T00:00:00Z,1,heavy,,\n");
    std::fs::write(&csv, text).unwrap();
    let o = bw(&["evaluate", "--reference", p(&csv), "--db", p(&db), "--json"]);
    let out = ok(&o);
    assert!(
        String::from_utf8_lossy(&o.stderr)
            .contains(&format!("line {}, column 3 (axle_loads_kn)", n + 2)),
        "{}",
        String::from_utf8_lossy(&o.stderr)
    );
    let e: serde_json::Value = serde_json::from_str(&out).unwrap();
    let e = &e["report"];
    assert_eq!(e["references"].as_u64().unwrap() as usize, n);
    let g = &e["gross_weight"]["stats"];
    // The ground-truth path on the same records and vehicles.
    let truth = ok(&bw(&[
        "evaluate",
        "--recording",
        p(&rec),
        "--db",
        p(&db),
        "--json",
    ]));
    let t: serde_json::Value = serde_json::from_str(&truth).unwrap();
    let tg = &t["strain"]["gross_weight"]["stats"];
    assert_eq!(e["matched"], t["detection"]["detected"], "{out}\n{truth}");
    assert_eq!(e["axle_count_right"], t["detection"]["axle_count_correct"]);
    assert_eq!(g["n"], tg["n"]);
    // Loads rounded to 1 N and times to 1 ms in the CSV: the same errors to 0.01 points.
    let d = |k: &str| (g[k].as_f64().unwrap() - tg[k].as_f64().unwrap()).abs();
    assert!(d("mean_pct") < 0.01 && d("std_pct") < 0.01, "{g} vs {tg}");
    assert!(e["gross_weight"]["class"].is_string(), "{out}");
}

#[test]
fn a_campaign_over_the_day_alternates_lanes_and_a_too_short_gap_is_refused() {
    // Four passes per lane, 20 s apart, the first 30 s after the configured start, lanes
    // alternating: the campaign file's passes name lanes 1, 2, 1, 2, … and each window is
    // 10 s (half the gap) of whole seconds, the first one after the 30 s offset.
    let dir = tempfile::tempdir().unwrap();
    let (campaign, rec) = (dir.path().join("day.toml"), dir.path().join("day.mcap"));
    ok(&bw(&[
        "simulate",
        "--campaign",
        p(&campaign),
        "--campaign-passes",
        "4",
        "--campaign-start",
        "30s",
        "--campaign-gap",
        "20s",
        "--campaign-alternate",
        "--seed",
        "5",
        "--out",
        p(&rec),
    ]));
    // The passes' keys, read line by line (the file's format: docs/calibration.md).
    let text = std::fs::read_to_string(&campaign).unwrap();
    let value = |key: &str| -> Vec<String> {
        text.lines()
            .filter_map(|l| l.strip_prefix(key))
            .map(|v| v.trim_start_matches(" = ").trim_matches('"').to_string())
            .collect()
    };
    let (lanes, froms, tos) = (value("lane"), value("from"), value("to"));
    assert_eq!(lanes.len(), 8, "{text}");
    let config = bridgewatch::config::Config::default_config();
    let start_ns = config.simulator.environment.start_unix_s * NS_PER_S;
    let (_, last_block) = truths(&rec);
    for i in 0..8 {
        assert_eq!(lanes[i], ["1", "2"][i % 2], "pass {i}");
        let from = bridgewatch::model::time::parse_rfc3339(&froms[i]).unwrap();
        let to = bridgewatch::model::time::parse_rfc3339(&tos[i]).unwrap();
        assert_eq!(to - from, 10 * NS_PER_S);
        assert!(
            from >= start_ns + 30 * NS_PER_S,
            "pass {i} window before the offset"
        );
        assert!(
            to <= last_block + 10 * NS_PER_S,
            "pass {i} window after the recording"
        );
    }
    // A gap too short for a window is refused by name.
    let bad = bw(&[
        "simulate",
        "--campaign",
        p(&campaign),
        "--campaign-gap",
        "1s",
        "--out",
        p(&rec),
    ]);
    assert!(!bad.status.success());
    let err = String::from_utf8_lossy(&bad.stderr);
    assert!(
        err.contains("--campaign-gap") && err.contains("too short"),
        "{err}"
    );
}
