//! Criterion benchmark of `bridgewatch replay`'s whole path: an hour of default-site recording
//! (MCAP, 16 channels at 512 Hz, the simulator's traffic) read, weighed and stored in a fresh
//! SQLite database with every record, rejected event and truth — `daemon::replay::replay_to_store`,
//! the function the CLI calls.
//!
//! The recording and the calibration (10 simulated trucks per lane, as the daemon makes on first
//! start) are made once; each iteration replays into a new database file. Throughput is counted
//! in seconds of recording, so criterion's "elem/s" **is the real-time factor**. Target (issue 3):
//! ≥ 2,000× real time including the database writes.
//!
//! Run: `cargo bench --bench replay` (about a minute: 10 samples of one replay each).

use bridgewatch::config::Config;
use bridgewatch::daemon::replay::replay_to_store;
use bridgewatch::ingest::mcap::McapRecorder;
use bridgewatch::model::NS_PER_S;
use bridgewatch::store::Store;
use bridgewatch::vbi::damage::DamageSchedule;
use bridgewatch::vbi::sim::Simulator;
use bridgewatch::vbi::traffic::TrafficGenerator;
use criterion::{Criterion, Throughput, criterion_group, criterion_main};

const HOUR_S: u64 = 3600;

fn replay_hour(c: &mut Criterion) {
    let config = Config::default_config();
    let (site, simulator) = (&config.site, &config.simulator);
    let dir = tempfile::tempdir().expect("temp dir");
    let rec_path = dir.path().join("hour.mcap");
    let start_ns = simulator.environment.start_unix_s * NS_PER_S;
    let traffic = TrafficGenerator::new(site, simulator, 1).expect("traffic");
    let sim = Simulator::new(site, simulator, 1, traffic, DamageSchedule::new(&[]))
        .expect("simulator")
        .until_ns(start_ns + HOUR_S as i64 * NS_PER_S);
    let mut rec =
        McapRecorder::create_file(&rec_path, &config.published_site()).expect("recording");
    for item in sim {
        rec.write(&item).expect("write");
    }
    rec.finish().expect("finish");
    let calibration =
        bridgewatch::daemon::simulated_calibration(site, simulator, 10, 1).expect("calibration");
    let rt = tokio::runtime::Runtime::new().expect("runtime");

    let mut g = c.benchmark_group("replay");
    g.sample_size(10);
    g.throughput(Throughput::Elements(HOUR_S));
    let mut run = 0u64;
    g.bench_function("hour_default_site_into_sqlite", |b| {
        b.iter(|| {
            run += 1;
            let db = dir.path().join(format!("run{run}.db"));
            rt.block_on(async {
                let store = Store::open_path(&db).await.expect("store");
                let s = replay_to_store(
                    site,
                    &rec_path,
                    Some(calibration.clone()),
                    &store,
                    None,
                    |_| {},
                )
                .await
                .expect("replay");
                assert!(s.vehicles.inserted > 0, "the hour holds vehicles");
                store.close().await;
                s.vehicles.inserted
            })
        })
    });
    g.finish();
}

criterion_group!(group, replay_hour);
criterion_main!(group);
