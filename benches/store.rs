//! Criterion benchmarks of the `store` room: batched vehicle inserts.
//!
//! `hour_of_traffic`: one replay batch of an hour of default-site traffic — 100 vehicles, each
//! with its event signals (6 traces × 1,024 samples) — plus the checkpoint, in one transaction.
//! Replay at 2,000× real time leaves 1.8 s of wall time per hour of traffic for everything; this
//! shows how much of that the store takes. `vehicles_1000`: 1,000 records without signals, for
//! the raw row rate.
//!
//! Run: `cargo bench --bench store -- --warm-up-time 1 --measurement-time 3`

use std::sync::atomic::{AtomicI64, Ordering};

use bridgewatch::model::{EventSignals, VehicleRecord, WarningFlags, WeighResult};
use bridgewatch::store::{Checkpoint, IngestBatch, Store};
use criterion::{Criterion, Throughput, criterion_group, criterion_main};

static NEXT_T: AtomicI64 = AtomicI64::new(1_800_000_000_000_000_000);

fn record(t: i64) -> VehicleRecord {
    VehicleRecord {
        time_ns: t,
        lane: 1,
        speed_mps: 24.3,
        spacings_m: vec![3.6, 5.6, 1.3, 1.3],
        class: "113".into(),
        temperature_c: Some(21.0),
        strain: WeighResult {
            axle_loads_n: vec![60e3, 100e3, 70e3, 70e3, 70e3],
            gvw_n: 370e3,
            reduced_chi2: 1.02,
            condition_number: 14.0,
            regularisation: 0.0,
        },
        acceleration: Some(WeighResult {
            axle_loads_n: vec![56e3, 95e3, 66e3, 66e3, 66e3],
            gvw_n: 349e3,
            reduced_chi2: 1.4,
            condition_number: 30.0,
            regularisation: 1e-3,
        }),
        free_vibration_hz: Some(17.1),
        flags: WarningFlags::default(),
        truth_id: None,
    }
}

fn signals(t: i64) -> EventSignals {
    let trace: Vec<f32> = (0..1024).map(|k| (k as f32 * 0.01).sin() * 1e-5).collect();
    EventSignals {
        start_ns: t,
        sample_rate_hz: 512,
        weighing_sum: trace.clone(),
        weighing_fit: trace.clone(),
        acceleration: trace.clone(),
        acceleration_fit: trace.clone(),
        fad: [trace.clone(), trace],
        axle_samples: vec![100.0, 180.0, 300.0, 320.0, 340.0],
    }
}

fn batch(n: usize, with_signals: bool) -> Vec<(VehicleRecord, Option<EventSignals>)> {
    let t0 = NEXT_T.fetch_add(n as i64 * 1_000_000_000, Ordering::Relaxed);
    (0..n)
        .map(|i| {
            let t = t0 + i as i64 * 1_000_000_000;
            (record(t), with_signals.then(|| signals(t)))
        })
        .collect()
}

fn benches(c: &mut Criterion) {
    let rt = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .unwrap();
    let dir = tempfile::tempdir().unwrap();
    let store = rt
        .block_on(Store::open_path(&dir.path().join("bench.db")))
        .unwrap();
    let cp = Checkpoint {
        state: serde_json::json!({"k": 1}),
        last_seq: Some(3_599),
        last_block_ns: None,
    };

    let mut g = c.benchmark_group("store");
    g.throughput(Throughput::Elements(100));
    g.bench_function("hour_of_traffic_100_vehicles_with_signals", |b| {
        b.iter_batched(
            || batch(100, true),
            |rows| {
                rt.block_on(store.write_batch(IngestBatch {
                    vehicles: &rows,
                    checkpoint: Some(&cp),
                    ..Default::default()
                }))
                .unwrap()
            },
            criterion::BatchSize::LargeInput,
        )
    });
    g.throughput(Throughput::Elements(1_000));
    g.bench_function("vehicles_1000_no_signals", |b| {
        b.iter_batched(
            || batch(1_000, false),
            |rows| rt.block_on(store.insert_vehicles(&rows)).unwrap(),
            criterion::BatchSize::LargeInput,
        )
    });
    g.finish();
}

criterion_group!(group, benches);
criterion_main!(group);
