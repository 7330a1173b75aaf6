//! Clocks and identities (issue 15, item 12), on real SQLite files and the real binary:
//! - `webhook_outbox.created_ns` is wall time, like `delivered_ns`; the alarm's data time is kept
//!   in `data_ns` (the simulator's clock is in 2014);
//! - the simulator's truth ids stay unique across restarts of the daemon on one database;
//! - a busy API port fails before the database is even created (bind early, serve later).

use std::io::Read;
use std::net::TcpListener;
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use bridgewatch::store::{AlarmStatus, AlertNotice, NewOutbox, Store};

/// 2014-01-01T00:00:00Z, the simulator's default start.
const Y2014_NS: i64 = 1_388_534_400 * 1_000_000_000;

#[tokio::test]
async fn outbox_created_ns_is_wall_time_and_data_time_has_its_own_column() {
    let dir = tempfile::tempdir().unwrap();
    let store = Store::open_path(&dir.path().join("bw.db")).await.unwrap();
    let notice = AlertNotice {
        alarm_id: None,
        rule: "gvw_shift".into(),
        bin: Some(0),
        state: AlarmStatus::Firing,
        value: 2.0,
        threshold: 1.0,
        labels: Default::default(),
        annotations: Default::default(),
        at_ns: Y2014_NS + 42,
        by: None,
    };
    let before = bridgewatch::model::time::now_ns();
    store
        .apply_alarm_transition(&notice, |_| {
            vec![NewOutbox {
                receiver: "ops".into(),
                fingerprint: "f".into(),
                payload: "{}".into(),
            }]
        })
        .await
        .unwrap();
    let after = bridgewatch::model::time::now_ns();
    let rows = store.outbox_rows("ops").await.unwrap();
    assert_eq!(rows.len(), 1);
    let r = &rows[0];
    assert!(
        (before..=after).contains(&r.created_ns),
        "created_ns {} is not the wall clock [{before}, {after}]",
        r.created_ns
    );
    assert!((before..=after).contains(&r.next_attempt_ns));
    assert_eq!(r.data_ns, Some(Y2014_NS + 42));
    store.mark_delivered(r.id, 200, after + 1).await.unwrap();
    let r = &store.outbox_rows("ops").await.unwrap()[0];
    assert!(
        r.delivered_ns.unwrap() >= r.created_ns,
        "delivered before created"
    );
    let stats = store.outbox_stats().await.unwrap();
    assert_eq!(stats[0].delivered, 1);
}

fn free_port() -> u16 {
    TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port()
}

fn site_file(dir: &std::path::Path) -> std::path::PathBuf {
    let mut text =
        std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/config/default.toml"))
            .unwrap();
    text.push_str(
        "\n[daemon]\ncalibration_trucks = 0\n\n[simulator.traffic]\nvehicles_per_day = 20000\n",
    );
    let path = dir.join("site.toml");
    std::fs::write(&path, text).unwrap();
    path
}

fn start(config: &std::path::Path, db: &std::path::Path, port: u16) -> Child {
    Command::new(env!("CARGO_BIN_EXE_bridgewatch"))
        .arg("run")
        .args(["--config", config.to_str().unwrap()])
        .args(["--db", db.to_str().unwrap()])
        .args(["--listen", &format!("127.0.0.1:{port}")])
        .args(["--speed", "max"])
        .env("RUST_LOG", "info")
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap()
}

fn vehicles(port: u16) -> u64 {
    let url = format!("http://127.0.0.1:{port}/api/v1/status");
    let rt = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .unwrap();
    rt.block_on(async {
        let r = reqwest::get(&url).await.ok()?;
        let v: serde_json::Value = r.json().await.ok()?;
        v["ingest"]["vehicles"].as_u64()
    })
    .unwrap_or(0)
}

/// Runs a daemon until it has stored at least `n` more vehicles, then SIGTERM.
fn run_until(config: &std::path::Path, db: &std::path::Path, n: u64) {
    let port = free_port();
    let mut child = start(config, db, port);
    let t0 = Instant::now();
    while vehicles(port) < n {
        assert!(child.try_wait().unwrap().is_none(), "the daemon exited");
        assert!(t0.elapsed() < Duration::from_secs(120), "too slow");
        std::thread::sleep(Duration::from_millis(200));
    }
    Command::new("kill")
        .args(["-TERM", &child.id().to_string()])
        .status()
        .unwrap();
    assert_eq!(child.wait().unwrap().code(), Some(0));
}

async fn truth_counts(db: &std::path::Path) -> (i64, i64) {
    let store = Store::open_path(db).await.unwrap();
    let r: (i64, i64) =
        sqlx::query_as("SELECT count(*), count(DISTINCT truth_id) FROM truth_vehicles")
            .fetch_one(store.pool())
            .await
            .unwrap();
    let dup: (i64,) = sqlx::query_as(
        "SELECT count(*) FROM (SELECT truth_id FROM vehicles WHERE truth_id IS NOT NULL \
         GROUP BY truth_id HAVING count(*) > 1)",
    )
    .fetch_one(store.pool())
    .await
    .unwrap();
    assert_eq!(dup.0, 0, "vehicles share a truth id");
    store.close().await;
    r
}

#[tokio::test(flavor = "multi_thread")]
async fn truth_ids_stay_unique_across_restarts() {
    let dir = tempfile::tempdir().unwrap();
    let config = site_file(dir.path());
    let db = dir.path().join("bw.db");
    let (c2, d2) = (config.clone(), db.clone());
    tokio::task::spawn_blocking(move || run_until(&c2, &d2, 5))
        .await
        .unwrap();
    let (n1, distinct1) = truth_counts(&db).await;
    assert!(n1 >= 5);
    assert_eq!(n1, distinct1);
    let (c2, d2) = (config.clone(), db.clone());
    tokio::task::spawn_blocking(move || run_until(&c2, &d2, 5))
        .await
        .unwrap();
    let (n2, distinct2) = truth_counts(&db).await;
    assert!(n2 > n1, "the second run stored no truth");
    assert_eq!(
        n2, distinct2,
        "truth ids reused after a restart: {n2} truths, {distinct2} distinct ids"
    );
}

#[test]
fn a_busy_port_fails_before_the_database_is_touched() {
    let dir = tempfile::tempdir().unwrap();
    let mut text =
        std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/config/default.toml"))
            .unwrap();
    // The slow setup the bind must not wait for: a simulated calibration run.
    text.push_str("\n[daemon]\ncalibration_trucks = 10\n");
    let config = dir.path().join("site.toml");
    std::fs::write(&config, text).unwrap();
    let db = dir.path().join("bw.db");
    let busy = TcpListener::bind("127.0.0.1:0").unwrap();
    let port = busy.local_addr().unwrap().port();
    let mut child = start(&config, &db, port);
    let t0 = Instant::now();
    let status = loop {
        if let Some(s) = child.try_wait().unwrap() {
            break s;
        }
        assert!(t0.elapsed() < Duration::from_secs(60), "still running");
        std::thread::sleep(Duration::from_millis(20));
    };
    let mut err = String::new();
    child
        .stderr
        .take()
        .unwrap()
        .read_to_string(&mut err)
        .unwrap();
    assert_eq!(status.code(), Some(1), "{err}");
    assert!(err.contains("cannot listen"), "{err}");
    assert!(
        !db.exists(),
        "the database was opened (and the calibration run) before the port was tried: {err}"
    );
    drop(busy);
}
