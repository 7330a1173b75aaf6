//! Retention (issue 15, item 8), on real SQLite files, real recording folders and the real
//! daemon:
//! - `Store::prune_signals` drops exactly the event signals older than the cut, in small
//!   transactions, and keeps every vehicle record;
//! - `daemon::retention::prune_recordings` deletes recording files beyond an age and then the
//!   oldest beyond a total size, never the newest;
//! - `[daemon] keep_signals_days` in the site file makes the running daemon prune (and say so).

use std::io::Read;
use std::net::TcpListener;
use std::process::{Command, Stdio};
use std::time::{Duration, Instant, SystemTime};

use bridgewatch::daemon::retention::prune_recordings;
use bridgewatch::model::{EventSignals, VehicleRecord, WarningFlags, WeighResult};
use bridgewatch::store::Store;

const DAY_NS: i64 = 86_400 * 1_000_000_000;
const T0: i64 = 1_796_083_200 * 1_000_000_000;

fn record(i: usize) -> VehicleRecord {
    VehicleRecord {
        // 10 vehicles a day for 10 days.
        time_ns: T0 + i as i64 * DAY_NS / 10,
        lane: 1,
        speed_mps: 20.0,
        spacings_m: vec![3.0],
        class: "11".into(),
        temperature_c: Some(10.0),
        strain: WeighResult {
            gvw_n: 100_000.0,
            axle_loads_n: vec![50_000.0, 50_000.0],
            reduced_chi2: 1.0,
            condition_number: 10.0,
            regularisation: 0.0,
        },
        acceleration: None,
        free_vibration_hz: None,
        flags: WarningFlags(0),
        truth_id: None,
    }
}

fn signals(i: usize) -> EventSignals {
    EventSignals {
        start_ns: record(i).time_ns,
        sample_rate_hz: 512,
        weighing_sum: vec![1e-5; 4096],
        weighing_fit: vec![0.0; 4096],
        acceleration: vec![],
        acceleration_fit: vec![],
        fad: [vec![], vec![]],
        axle_samples: vec![1.0, 2.0],
    }
}

#[tokio::test]
async fn prune_signals_drops_old_signals_and_keeps_every_record() {
    let dir = tempfile::tempdir().unwrap();
    let store = Store::open_path(&dir.path().join("bw.db")).await.unwrap();
    let batch: Vec<_> = (0..100).map(|i| (record(i), Some(signals(i)))).collect();
    store.insert_vehicles(&batch).await.unwrap();
    assert_eq!(store.signal_count().await.unwrap(), 100);
    assert_eq!(
        store.newest_vehicle_ns().await.unwrap(),
        Some(record(99).time_ns)
    );
    // Keep the last 3 days before the newest: vehicles 0..=69 are older than the cut (hand count:
    // the newest is at 9.9 d, the cut at 6.9 d, vehicle 69 sits exactly on it and stays).
    let cut = record(99).time_ns - 3 * DAY_NS;
    assert_eq!(cut, record(69).time_ns);
    // Batches of 7: ten transactions, the last one partial.
    let n = store.prune_signals(cut, 7).await.unwrap();
    assert_eq!(n, 69);
    assert_eq!(store.signal_count().await.unwrap(), 31);
    assert_eq!(
        store.vehicle_count().await.unwrap(),
        100,
        "records are kept"
    );
    let (old_left,): (i64,) = sqlx::query_as(
        "SELECT count(*) FROM event_signals s JOIN vehicles v ON v.id = s.vehicle_id \
         WHERE v.time_ns < ?",
    )
    .bind(cut)
    .fetch_one(store.pool())
    .await
    .unwrap();
    assert_eq!(old_left, 0);
    // A second pass has nothing to do.
    assert_eq!(store.prune_signals(cut, 7).await.unwrap(), 0);
    assert!(store.integrity_ok().await.unwrap());
}

#[test]
fn recordings_are_pruned_by_age_then_by_size_never_the_newest() {
    let dir = tempfile::tempdir().unwrap();
    let now = SystemTime::now();
    let hour = Duration::from_secs(3600);
    // Ten hourly files of 1,000 bytes, the oldest 9 h old, plus a foreign file.
    for h in 0..10u32 {
        let p = dir
            .path()
            .join(format!("site-2026121{}T{h:02}.mcap", h / 10));
        std::fs::write(&p, vec![0u8; 1000]).unwrap();
        let f = std::fs::File::options().write(true).open(&p).unwrap();
        f.set_modified(now - hour * (9 - h)).unwrap();
    }
    std::fs::write(dir.path().join("notes.txt"), "keep me").unwrap();
    let names = |d: &std::path::Path| {
        let mut v: Vec<String> = std::fs::read_dir(d)
            .unwrap()
            .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
            .collect();
        v.sort();
        v
    };

    // Age: older than 6.5 h → the files of hours 0, 1, 2 (9, 8, 7 h old).
    let r = prune_recordings(dir.path(), Some(hour * 13 / 2), None, now).unwrap();
    assert_eq!(r.files, 3);
    assert_eq!(r.bytes, 3000);
    let left = names(dir.path());
    assert_eq!(left.len(), 8, "{left:?}");
    assert!(left.contains(&"notes.txt".to_string()));
    assert!(
        !left
            .iter()
            .any(|n| n.ends_with("T00.mcap") || n.ends_with("T02.mcap"))
    );

    // Size: at most 2,500 bytes of recordings → keep the newest two (hours 8, 9).
    let r = prune_recordings(dir.path(), None, Some(2500), now).unwrap();
    assert_eq!(r.files, 5);
    let left = names(dir.path());
    assert_eq!(
        left,
        vec![
            "notes.txt",
            "site-20261210T08.mcap",
            "site-20261210T09.mcap"
        ]
    );

    // The newest survives any limit (the recorder may be writing it).
    let r = prune_recordings(dir.path(), Some(Duration::ZERO), Some(1), now).unwrap();
    assert_eq!(r.files, 1);
    assert_eq!(left.len() - 1, names(dir.path()).len());
    assert!(names(dir.path()).contains(&"site-20261210T09.mcap".to_string()));

    // A folder that does not exist yet is nothing to do.
    let r = prune_recordings(&dir.path().join("none"), Some(hour), None, now).unwrap();
    assert_eq!(r.files, 0);
}

#[tokio::test(flavor = "multi_thread")]
async fn the_daemon_prunes_signals_per_the_site_file() {
    let dir = tempfile::tempdir().unwrap();
    let mut text =
        std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/config/default.toml"))
            .unwrap();
    // 20,000 vehicles a day; keep 0.005 d = 7.2 min of data time; prune every 0.2 s.
    text.push_str(
        "\n[daemon]\ncalibration_trucks = 0\nkeep_signals_days = 0.005\nretention_interval_s = 0.2\n\n\
         [simulator.traffic]\nvehicles_per_day = 20000\n",
    );
    let config = dir.path().join("site.toml");
    std::fs::write(&config, text).unwrap();
    let db = dir.path().join("bw.db");
    let port = TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port();
    let mut child = Command::new(env!("CARGO_BIN_EXE_bridgewatch"))
        .arg("run")
        .args(["--config", config.to_str().unwrap()])
        .args(["--db", db.to_str().unwrap()])
        .args(["--listen", &format!("127.0.0.1:{port}")])
        .args(["--speed", "max"])
        .env("RUST_LOG", "info")
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    // Until the data spans well over the kept window and a pass has dropped something.
    let t0 = Instant::now();
    // The daemon creates and migrates the file; open it once the API serves (after that).
    let url = format!("http://127.0.0.1:{port}/api/v1/status");
    while reqwest::get(&url).await.is_err() {
        assert!(child.try_wait().unwrap().is_none(), "the daemon exited");
        assert!(
            t0.elapsed() < Duration::from_secs(60),
            "the API never came up"
        );
        tokio::time::sleep(Duration::from_millis(100)).await;
    }
    let store = loop {
        if let Ok(s) = Store::open_path(&db).await {
            break s;
        }
        assert!(
            t0.elapsed() < Duration::from_secs(60),
            "the database never opened"
        );
        tokio::time::sleep(Duration::from_millis(200)).await;
    };
    loop {
        assert!(child.try_wait().unwrap().is_none(), "the daemon exited");
        assert!(t0.elapsed() < Duration::from_secs(120), "no pruning seen");
        tokio::time::sleep(Duration::from_millis(300)).await;
        let (Ok(v), Ok(s)) = (store.vehicle_count().await, store.signal_count().await) else {
            continue;
        };
        if v >= 100 && s + 20 < v {
            break;
        }
    }
    Command::new("kill")
        .args(["-TERM", &child.id().to_string()])
        .status()
        .unwrap();
    let status = child.wait().unwrap();
    let mut err = String::new();
    child
        .stderr
        .take()
        .unwrap()
        .read_to_string(&mut err)
        .unwrap();
    assert_eq!(status.code(), Some(0), "{err}");
    assert!(
        err.contains("retention: dropped the event signals"),
        "{err}"
    );
    // The newest vehicle still has its signals; the oldest has none; every record is there.
    let (oldest_has, newest_has): (i64, i64) = sqlx::query_as(
        "SELECT (SELECT count(*) FROM event_signals WHERE vehicle_id = \
           (SELECT id FROM vehicles ORDER BY time_ns LIMIT 1)), \
         (SELECT count(*) FROM event_signals WHERE vehicle_id = \
           (SELECT id FROM vehicles ORDER BY time_ns DESC LIMIT 1))",
    )
    .fetch_one(store.pool())
    .await
    .unwrap();
    assert_eq!((oldest_has, newest_has), (0, 1));
    assert!(store.vehicle_count().await.unwrap() > store.signal_count().await.unwrap());
}
