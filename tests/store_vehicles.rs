//! Store: idempotent batched inserts, round trips, filtered keyset paging, per-day counts,
//! rejects, truths, checkpoint, calibrations, snapshots.

use bridgewatch::model::{
    EventSignals, RejectReason, RejectedEvent, VehicleKind, VehicleRecord, VehicleTruth,
    WarningFlags, WeighResult,
};
use bridgewatch::store::{
    CalibrationMeta, Checkpoint, Cursor, IngestBatch, Store, StoreError, VehicleQuery,
};

const DAY_NS: i64 = 86_400 * 1_000_000_000;
/// 2026-12-01T00:00:00Z = 20_788 days after the epoch (1_796_083_200 s).
const DEC1_NS: i64 = 1_796_083_200 * 1_000_000_000;

fn record(i: usize) -> VehicleRecord {
    // Two lanes; every third vehicle shares its time with the previous one on the other lane,
    // so the keyset has to order on lane as well as time.
    let time_ns = DEC1_NS + (i as i64 / 3 * 2 + (i % 3 == 2) as i64) * 7_000_000_000;
    let axles = 2 + i % 4;
    let loads: Vec<f64> = (0..axles)
        .map(|a| 40_000.0 + 1_000.0 * (a + i % 7) as f64)
        .collect();
    VehicleRecord {
        time_ns,
        lane: (i % 2) as u8 + 1,
        speed_mps: 20.0 + (i % 9) as f64,
        spacings_m: (1..axles).map(|a| 1.3 + a as f64).collect(),
        class: ["11", "12", "22", "113"][axles - 2].to_string(),
        temperature_c: if i.is_multiple_of(5) {
            None
        } else {
            Some(10.0 + i as f64 * 0.01)
        },
        strain: WeighResult {
            gvw_n: loads.iter().sum(),
            axle_loads_n: loads.clone(),
            reduced_chi2: 1.1,
            condition_number: 12.5,
            regularisation: 0.0,
        },
        acceleration: (!i.is_multiple_of(4)).then(|| WeighResult {
            gvw_n: loads.iter().sum::<f64>() * 0.94,
            axle_loads_n: loads.iter().map(|l| l * 0.94).collect(),
            reduced_chi2: f64::NAN,
            condition_number: f64::INFINITY,
            regularisation: 1e-3,
        }),
        free_vibration_hz: i.is_multiple_of(3).then_some(17.2),
        flags: WarningFlags(i as u32 & 0x3f),
        truth_id: Some(i as u64),
    }
}

fn signals(i: usize) -> EventSignals {
    EventSignals {
        start_ns: record(i).time_ns - 500_000_000,
        sample_rate_hz: 512,
        weighing_sum: (0..1024).map(|k| (k as f32 * 1e-3).sin() * 1e-5).collect(),
        weighing_fit: vec![0.0; 1024],
        acceleration: vec![f32::NAN; 8],
        acceleration_fit: vec![],
        fad: [vec![1.0; 16], vec![2.0; 16]],
        axle_samples: vec![100.5, 300.25],
    }
}

async fn temp_store() -> (tempfile::TempDir, Store) {
    let dir = tempfile::tempdir().unwrap();
    // A nested path also checks that the parent directory is created.
    let store = Store::open_path(&dir.path().join("sub/dir/bw.db"))
        .await
        .unwrap();
    (dir, store)
}

#[tokio::test]
async fn replaying_the_same_batch_inserts_nothing_twice() {
    let (_d, store) = temp_store().await;
    let rows: Vec<_> = (0..120)
        .map(|i| (record(i), (i % 2 == 0).then(|| signals(i))))
        .collect();
    let c = store.insert_vehicles(&rows).await.unwrap();
    assert_eq!((c.inserted, c.duplicates), (120, 0));
    let c = store.insert_vehicles(&rows).await.unwrap();
    assert_eq!((c.inserted, c.duplicates), (0, 120));
    // A batch that repeats a key internally and overlaps the stored rows: 10 new (120..130),
    // 5 stored (115..120), 10 internal repeats of the new ones.
    let mut mixed: Vec<_> = (115..130).map(|i| (record(i), None)).collect();
    mixed.extend((120..130).map(|i| (record(i), None)));
    let c = store.insert_vehicles(&mixed).await.unwrap();
    assert_eq!((c.inserted, c.duplicates), (10, 15));
    assert_eq!(store.vehicle_count().await.unwrap(), 130);
    assert!(store.integrity_ok().await.unwrap());
}

#[tokio::test]
async fn a_record_and_its_signals_round_trip() {
    let (_d, store) = temp_store().await;
    let rows = vec![(record(1), Some(signals(1))), (record(4), None)];
    store.insert_vehicles(&rows).await.unwrap();
    let id = store
        .vehicle_id_by_key(rows[0].0.lane, rows[0].0.time_ns)
        .await
        .unwrap()
        .unwrap();
    let (v, s) = store.vehicle(id).await.unwrap().unwrap();
    let want = &rows[0].0;
    assert_eq!(v.record.time_ns, want.time_ns);
    assert_eq!(v.record.strain, want.strain);
    assert_eq!(v.record.spacings_m, want.spacings_m);
    assert_eq!(v.record.flags, want.flags);
    assert_eq!(v.record.temperature_c, want.temperature_c);
    assert_eq!(v.record.free_vibration_hz, want.free_vibration_hz);
    let acc = v.record.acceleration.unwrap();
    let want_acc = want.acceleration.as_ref().unwrap();
    assert_eq!(acc.axle_loads_n, want_acc.axle_loads_n);
    // Non-finite values are stored as NULL and come back as NaN.
    assert!(acc.reduced_chi2.is_nan() && acc.condition_number.is_nan());
    let s = s.unwrap();
    assert_eq!(s.weighing_sum, rows[0].1.as_ref().unwrap().weighing_sum);
    assert!(s.acceleration.iter().all(|x| x.is_nan()));
    // Record 4 has no acceleration result (4 % 4 == 0) and no signals.
    let id4 = store
        .vehicle_id_by_key(rows[1].0.lane, rows[1].0.time_ns)
        .await
        .unwrap()
        .unwrap();
    let (v4, s4) = store.vehicle(id4).await.unwrap().unwrap();
    assert!(v4.record.acceleration.is_none() && s4.is_none());
    assert!(store.vehicle(9_999).await.unwrap().is_none());
}

#[tokio::test]
async fn paging_returns_every_matching_row_once_in_key_order() {
    let (_d, store) = temp_store().await;
    let n = 537;
    let all: Vec<VehicleRecord> = (0..n).map(record).collect();
    let rows: Vec<_> = all.iter().cloned().map(|r| (r, None)).collect();
    store.insert_vehicles(&rows).await.unwrap();

    // Independent reference: filter and sort the generated records in memory.
    let filters = [
        VehicleQuery::default(),
        VehicleQuery {
            lane: Some(2),
            ..Default::default()
        },
        VehicleQuery {
            class: Some("113".into()),
            min_gvw_n: Some(170_000.0),
            ..Default::default()
        },
        VehicleQuery {
            from_ns: Some(DEC1_NS + 100 * 7_000_000_000),
            to_ns: Some(DEC1_NS + 200 * 7_000_000_000),
            max_gvw_n: Some(100_000.0),
            ..Default::default()
        },
    ];
    for (fi, base) in filters.iter().enumerate() {
        for descending in [false, true] {
            let mut want: Vec<(i64, u8)> = all
                .iter()
                .filter(|r| base.lane.is_none_or(|l| r.lane == l))
                .filter(|r| base.class.as_ref().is_none_or(|c| &r.class == c))
                .filter(|r| base.min_gvw_n.is_none_or(|g| r.strain.gvw_n >= g))
                .filter(|r| base.max_gvw_n.is_none_or(|g| r.strain.gvw_n <= g))
                .filter(|r| base.from_ns.is_none_or(|t| r.time_ns >= t))
                .filter(|r| base.to_ns.is_none_or(|t| r.time_ns < t))
                .map(|r| (r.time_ns, r.lane))
                .collect();
            want.sort();
            if descending {
                want.reverse();
            }
            assert!(!want.is_empty(), "filter {fi} selects something");
            let mut got = Vec::new();
            let mut q = VehicleQuery {
                limit: 50,
                descending,
                ..base.clone()
            };
            let mut pages = 0;
            loop {
                let page = store.list_vehicles(&q).await.unwrap();
                assert!(page.items.len() <= 50);
                got.extend(page.items.iter().map(|v| (v.record.time_ns, v.record.lane)));
                pages += 1;
                match page.next {
                    Some(c) => {
                        // The cursor survives its string form.
                        q.after = Some(Cursor::decode(&c.encode()).unwrap());
                    }
                    None => break,
                }
            }
            assert_eq!(got, want, "filter {fi}, descending {descending}");
            assert_eq!(pages, want.len().div_ceil(50).max(1), "filter {fi}");
        }
    }
    assert!(matches!(
        Cursor::decode("12-3"),
        Err(StoreError::BadCursor(_))
    ));
}

#[tokio::test]
async fn counts_per_day_match_a_hand_count() {
    let (_d, store) = temp_store().await;
    // 3 vehicles on 2026-12-01, 1 on 12-02 (at 23:59:59), 2 on 12-04.
    let times = [
        DEC1_NS,
        DEC1_NS + 3_600_000_000_000,
        DEC1_NS + DAY_NS - 1,
        DEC1_NS + 2 * DAY_NS - 1_000_000_000,
        DEC1_NS + 3 * DAY_NS + 5,
        DEC1_NS + 3 * DAY_NS + 6,
    ];
    let rows: Vec<_> = times
        .iter()
        .map(|&t| {
            (
                VehicleRecord {
                    time_ns: t,
                    ..record(0)
                },
                None,
            )
        })
        .collect();
    store.insert_vehicles(&rows).await.unwrap();
    let days = store.counts_per_day(None, None).await.unwrap();
    let got: Vec<(&str, i64)> = days.iter().map(|d| (d.day.as_str(), d.count)).collect();
    assert_eq!(
        got,
        vec![("2026-12-01", 3), ("2026-12-02", 1), ("2026-12-04", 2)]
    );
    let days = store
        .counts_per_day(Some(DEC1_NS + DAY_NS), None)
        .await
        .unwrap();
    assert_eq!(days.len(), 2);
}

#[tokio::test]
async fn batch_with_checkpoint_rejects_and_truth_is_atomic_and_idempotent() {
    let (_d, store) = temp_store().await;
    let vehicles: Vec<_> = (0..5).map(|i| (record(i), None)).collect();
    let rejected = vec![
        RejectedEvent {
            start_ns: 10,
            end_ns: 20,
            lane: None,
            reason: RejectReason::TooShort,
            detail: "0.1 s".into(),
        },
        RejectedEvent {
            start_ns: 10,
            end_ns: 20,
            lane: Some(1),
            reason: RejectReason::NoAxles,
            detail: String::new(),
        },
        RejectedEvent {
            start_ns: 30,
            end_ns: 40,
            lane: Some(2),
            reason: RejectReason::NoAxles,
            detail: String::new(),
        },
    ];
    let truths: Vec<VehicleTruth> = (0..3)
        .map(|i| VehicleTruth {
            id: i,
            arrival_ns: DEC1_NS + i as i64,
            lane: 1,
            speed_mps: 24.0,
            kind: VehicleKind::Artic5,
            class: "113".into(),
            axle_loads_n: vec![60e3, 100e3, 70e3, 70e3, 70e3],
            spacings_m: vec![3.6, 5.6, 1.3, 1.3],
            gvw_n: 370e3,
            temperature_c: 21.5,
            stiffness_factor: 1.0,
        })
        .collect();
    let cp = Checkpoint {
        state: serde_json::json!({"bins": [1, 2, 3]}),
        last_seq: Some(3_599),
        last_block_ns: Some(DEC1_NS + 3_599 * 1_000_000_000),
    };
    let batch = IngestBatch {
        vehicles: &vehicles,
        rejected: &rejected,
        truths: &truths,
        checkpoint: Some(&cp),
        selfcal_factors: &[],
    };
    let c = store.write_batch(batch).await.unwrap();
    assert_eq!(
        (c.vehicles.inserted, c.rejected.inserted, c.truths.inserted),
        (5, 3, 3)
    );
    let c = store.write_batch(batch).await.unwrap();
    // The lane-less reject is a duplicate too (the unique index maps NULL lane to -1).
    assert_eq!(
        (
            c.vehicles.duplicates,
            c.rejected.duplicates,
            c.truths.duplicates
        ),
        (5, 3, 3)
    );
    assert_eq!(store.load_checkpoint().await.unwrap(), Some(cp.clone()));
    let cp2 = Checkpoint {
        last_seq: Some(7_199),
        ..cp
    };
    store.save_checkpoint(&cp2).await.unwrap();
    assert_eq!(
        store.load_checkpoint().await.unwrap().unwrap().last_seq,
        Some(7_199)
    );
    assert_eq!(
        store.rejected_counts().await.unwrap(),
        vec![("no_axles".to_string(), 2), ("too_short".to_string(), 1)]
    );
    assert_eq!(
        store.rejected_events(0, 100, 10).await.unwrap()[0].lane,
        None
    );
    assert_eq!(store.truths(DEC1_NS, DEC1_NS + 10).await.unwrap(), truths);
}

#[tokio::test]
async fn one_active_calibration_and_snapshot_history() {
    let (_d, store) = temp_store().await;
    let meta = CalibrationMeta {
        label: "ten trucks".into(),
        metadata: serde_json::json!({"site": "sentvid"}),
    };
    let a = store
        .insert_calibration(&meta, &serde_json::json!({"il": [0.0, 1.0]}), true)
        .await
        .unwrap();
    let b = store
        .insert_calibration(&meta, &serde_json::json!({"il": [0.0, 2.0]}), true)
        .await
        .unwrap();
    assert!(b > a);
    assert_eq!(store.active_calibration().await.unwrap().unwrap().id, b);
    store.activate_calibration(a).await.unwrap();
    let act = store.active_calibration().await.unwrap().unwrap();
    assert_eq!((act.id, act.data["il"][1].as_f64()), (a, Some(1.0)));
    assert_eq!(
        store
            .list_calibrations()
            .await
            .unwrap()
            .iter()
            .filter(|c| c.active)
            .count(),
        1
    );
    assert!(matches!(
        store.activate_calibration(99).await,
        Err(StoreError::NotFound { .. })
    ));
    // The failed activation rolled back: `a` is still active.
    assert_eq!(store.active_calibration().await.unwrap().unwrap().id, a);

    for k in 0..5 {
        store
            .insert_snapshot(k * 10, &serde_json::json!({"k": k}))
            .await
            .unwrap();
    }
    assert_eq!(store.latest_snapshot().await.unwrap().unwrap().data["k"], 4);
    let h = store.snapshot_history(10, 40, 100).await.unwrap();
    assert_eq!(
        h.iter().map(|s| s.time_ns).collect::<Vec<_>>(),
        vec![10, 20, 30]
    );
}

#[tokio::test]
async fn in_memory_store_and_bad_locations() {
    let store = Store::open("sqlite::memory:").await.unwrap();
    assert_eq!(store.vehicle_count().await.unwrap(), 0);
    assert!(matches!(
        Store::open("").await,
        Err(StoreError::BadLocation(_))
    ));
}
