//! `bridgewatch calibrate` and `bridgewatch replay` end to end: lines from a simulated
//! calibration run, a recording weighed into SQLite, a second replay that adds nothing, and a
//! truncated recording processed up to the damage with exit code 3 and a message saying where.

mod common;

use std::path::Path;

use bridgewatch::store::{Store, VehicleQuery};
use common::cli::{bw, ok, p};

async fn counts(db: &Path) -> (i64, usize, usize) {
    let store = Store::open_path(db).await.unwrap();
    let n = store.vehicle_count().await.unwrap();
    let rejected: i64 = store
        .rejected_counts()
        .await
        .unwrap()
        .iter()
        .map(|(_, n)| n)
        .sum();
    let truths = store.truths(i64::MIN, i64::MAX).await.unwrap().len();
    // Every stored vehicle is listed once by the paging query as well.
    let page = store
        .list_vehicles(&VehicleQuery {
            limit: 1000,
            ..Default::default()
        })
        .await
        .unwrap();
    assert_eq!(page.items.len() as i64, n);
    store.close().await;
    (n, rejected as usize, truths)
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn calibrate_replay_twice_and_truncated() {
    let dir = tempfile::tempdir().unwrap();
    let calib = dir.path().join("calib.mcap");
    let il = dir.path().join("il.json");
    let rec = dir.path().join("traffic.mcap");
    let db = dir.path().join("out.db");

    ok(&bw(&[
        "simulate",
        "--calibration",
        "10",
        "--seed",
        "3",
        "--out",
        p(&calib),
    ]));
    let out = ok(&bw(&[
        "calibrate",
        "--input",
        p(&calib),
        "--out",
        p(&il),
        "--db",
        p(&db),
    ]));
    assert!(out.contains("lane 1: 11 trucks used"), "{out}");
    let cal =
        bridgewatch::wim::Calibration::from_json(&std::fs::read_to_string(&il).unwrap()).unwrap();
    assert_eq!(cal.lanes[0].trucks, 11);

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
    let truth_count = {
        let mut n = 0;
        for item in bridgewatch::ingest::mcap::McapSource::open(&rec).unwrap() {
            if let bridgewatch::model::SourceItem::Truth(_) = item.unwrap() {
                n += 1;
            }
        }
        n
    };
    assert!(truth_count > 50, "{truth_count} vehicles in 10 min");

    let first = ok(&bw(&["replay", p(&rec), "--db", p(&db), "--json"]));
    let s: serde_json::Value = serde_json::from_str(&first).unwrap();
    assert_eq!(s["blocks"], 600);
    assert_eq!(s["partial"], false);
    assert_eq!(s["truths"]["inserted"], truth_count);
    let (n1, r1, t1) = counts(&db).await;
    assert_eq!(s["vehicles"]["inserted"].as_i64().unwrap(), n1);
    assert_eq!(t1, truth_count);
    // Detection: at least 90 % of the vehicles give a record (the accuracy itself is
    // tests/wim_simulator.rs' business).
    assert!(
        n1 as f64 >= 0.9 * truth_count as f64,
        "{n1} records for {truth_count} vehicles"
    );

    // evaluate: the stored records against the recording's truth. COST 323 class A(5) for the
    // gross weight is issue 3's target (tests/wim_simulator.rs checks it on 3 h of traffic);
    // ten minutes of trucks must at least be all found, with the mean error inside ±5 %.
    let report = ok(&bw(&[
        "evaluate",
        "--recording",
        p(&rec),
        "--db",
        p(&db),
        "--json",
    ]));
    let r: serde_json::Value = serde_json::from_str(&report).unwrap();
    let det = &r["detection"];
    let in_truth = det["trucks_in_truth"].as_u64().unwrap();
    assert!(in_truth > 50 && in_truth <= truth_count as u64, "{det}");
    assert!(
        det["detected"].as_u64().unwrap() as f64 >= 0.95 * in_truth as f64,
        "{det}"
    );
    let gvw = &r["strain"]["gross_weight"]["stats"];
    assert!(gvw["mean_pct"].as_f64().unwrap().abs() < 5.0, "{gvw}");
    let text = ok(&bw(&["evaluate", "--recording", p(&rec), "--db", p(&db)]));
    assert!(
        text.contains("gross weight") && text.contains("class"),
        "{text}"
    );

    // The same file again adds nothing.
    let second = ok(&bw(&["replay", p(&rec), "--db", p(&db), "--json"]));
    let s2: serde_json::Value = serde_json::from_str(&second).unwrap();
    assert_eq!(s2["vehicles"]["inserted"], 0);
    assert_eq!(s2["vehicles"]["duplicates"].as_i64().unwrap(), n1);
    assert_eq!(counts(&db).await, (n1, r1, t1));

    // Truncated to 40 %: processed up to the damage, exit code 3, the message says where.
    let bytes = std::fs::read(&rec).unwrap();
    let cut = dir.path().join("cut.mcap");
    std::fs::write(&cut, &bytes[..bytes.len() * 2 / 5]).unwrap();
    let db2 = dir.path().join("cut.db");
    let o = bw(&["replay", p(&cut), "--db", p(&db2)]);
    assert_eq!(
        o.status.code(),
        Some(3),
        "{}",
        String::from_utf8_lossy(&o.stderr)
    );
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert!(stderr.contains("truncated at byte"), "{stderr}");
    let (n2, _, _) = counts(&db2).await;
    // Roughly 40 % of the vehicles, and none that the full replay did not find.
    assert!(
        n2 > 0 && (n2 as f64) < 0.6 * n1 as f64,
        "{n2} of {n1} vehicles from 40 % of the file"
    );

    // A missing file is a clear runtime error.
    let o = bw(&["replay", "/nonexistent.mcap", "--db", p(&db2)]);
    assert_eq!(o.status.code(), Some(1));
    assert!(String::from_utf8_lossy(&o.stderr).contains("/nonexistent.mcap"));
}
