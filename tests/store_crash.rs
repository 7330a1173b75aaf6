//! Store crash safety: a writer process killed with SIGKILL in the middle of a stream of batched
//! transactions loses no committed batch and leaves a sound database.
//!
//! The test binary re-runs itself as the writer (`BW_CRASH_DB` set, the ignored test
//! `crash_child_writer` selected). The writer prints `committed <n>` after each commit returns;
//! the parent kills it with SIGKILL after a number of commits while it keeps writing.

use std::io::{BufRead, BufReader};
use std::process::{Command, Stdio};

use bridgewatch::model::{VehicleRecord, WarningFlags, WeighResult};
use bridgewatch::store::{Checkpoint, IngestBatch, Store};

const BATCH: usize = 40;

fn record(i: usize) -> VehicleRecord {
    VehicleRecord {
        time_ns: 1_800_000_000_000_000_000 + i as i64 * 1_000_000_000,
        lane: 1,
        speed_mps: 24.0,
        spacings_m: vec![3.6, 5.6, 1.3, 1.3],
        class: "113".into(),
        temperature_c: Some(20.0),
        strain: WeighResult {
            axle_loads_n: vec![60e3, 100e3, 70e3, 70e3, 70e3],
            gvw_n: 370e3,
            reduced_chi2: 1.0,
            condition_number: 10.0,
            regularisation: 0.0,
        },
        acceleration: None,
        free_vibration_hz: None,
        flags: WarningFlags::default(),
        truth_id: Some(i as u64),
    }
}

/// The writer. Ignored in a normal run; the parent test starts it with `--ignored`.
#[tokio::test]
#[ignore = "child process of kill_minus_nine_loses_no_committed_batch"]
async fn crash_child_writer() {
    let Ok(path) = std::env::var("BW_CRASH_DB") else {
        return;
    };
    let store = Store::open(&path).await.unwrap();
    for b in 0.. {
        let rows: Vec<_> = (b * BATCH..(b + 1) * BATCH)
            .map(|i| (record(i), None))
            .collect();
        let cp = Checkpoint {
            state: serde_json::json!({"batch": b}),
            last_seq: Some(((b + 1) * BATCH - 1) as u64),
            last_block_ns: None,
        };
        store
            .write_batch(IngestBatch {
                vehicles: &rows,
                checkpoint: Some(&cp),
                ..Default::default()
            })
            .await
            .unwrap();
        // Only after the commit returned: this batch is durable from here on.
        use std::io::Write;
        let mut out = std::io::stdout().lock();
        writeln!(out, "committed {}", (b + 1) * BATCH).unwrap();
        out.flush().unwrap();
    }
}

#[tokio::test]
async fn kill_minus_nine_loses_no_committed_batch() {
    let dir = tempfile::tempdir().unwrap();
    let db = dir.path().join("crash.db");
    let exe = std::env::current_exe().unwrap();
    let mut child = Command::new(exe)
        .args([
            "crash_child_writer",
            "--exact",
            "--ignored",
            "--nocapture",
            "--test-threads=1",
        ])
        .env("BW_CRASH_DB", &db)
        .stdout(Stdio::piped())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    let stdout = child.stdout.take().unwrap();
    let mut committed = 0usize;
    for line in BufReader::new(stdout).lines() {
        let line = line.unwrap();
        if let Some(n) = line.strip_prefix("committed ") {
            committed = n.trim().parse().unwrap();
            if committed >= 60 * BATCH {
                // Child::kill sends SIGKILL on Unix: no destructor, no WAL checkpoint runs.
                child.kill().unwrap();
                break;
            }
        }
    }
    child.wait().unwrap();
    assert!(
        committed >= 60 * BATCH,
        "writer died early after {committed} rows"
    );

    let store = Store::open_path(&db).await.unwrap();
    assert!(
        store.integrity_ok().await.unwrap(),
        "database corrupt after SIGKILL"
    );
    let n = store.vehicle_count().await.unwrap() as usize;
    // Every reported commit is there; at most the batch in flight after the last report
    // (committed but not yet printed) may be extra, and batches are all-or-nothing.
    assert!(
        n >= committed && n <= committed + BATCH,
        "{n} rows, {committed} committed"
    );
    assert_eq!(n % BATCH, 0, "a batch was torn: {n} rows");
    for i in (0..committed).step_by(97) {
        assert!(
            store
                .vehicle_id_by_key(1, record(i).time_ns)
                .await
                .unwrap()
                .is_some(),
            "row {i}"
        );
    }
    // The checkpoint was written in the same transaction as the vehicles it covers.
    let cp = store.load_checkpoint().await.unwrap().unwrap();
    assert_eq!(cp.last_seq, Some(n as u64 - 1));
}
