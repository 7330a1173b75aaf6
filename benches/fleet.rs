//! Fleet benchmarks against a real PostgreSQL the bench starts itself (tests/support/postgres.rs;
//! needs Debian's `postgresql` server binaries):
//!
//! 1. `central_ingest`: a fleet catching up after an outage — `Central::ship` of full batches of
//!    backlog vehicle records (5,000 per shipment, the default `ship_batch`), the whole
//!    shipment transaction (site lock, conflict probe, insert, per-day rollup, marks, summary
//!    refresh). `ship_5000_vehicles`: every iteration new rows (fresh site id), so the figure is
//!    real inserts, not skipped duplicates — target ≥ 10,000 records/s;
//!    `reship_5000_stored_vehicles`: the same batch again (lost marks: every row a duplicate).
//! 2. `drain` (printed, not criterion): the whole path of one bridge catching up — an edge
//!    SQLite holding a backlog of 50,000 vehicles, the real shipper (`fleet::ship`, batches of
//!    5,000) from its start until the central marks reach the edge's last row: what a bridge's
//!    backlog drains at, edge reads included.
//! 3. `overview` (printed, not criterion): `GET /api/v1/fleet?days=7` over HTTP from the fleet
//!    API served in-process (request, query, JSON, transfer, the whole body read), over 1,000
//!    bridges × a year, filled in SQL with generate_series: 1,000 sites with indicator states
//!    (3 statistics × 4 bins), 365 days of per-day traffic each (1,100–1,300 vehicles/day),
//!    5,000 alarms of which 1,000 open, and a year of hourly indicator snapshots for 20 of the
//!    bridges; then each bridge's summary made by `fleet_refresh_summary`, as its shipments
//!    would have. 200 timed requests after 20 warm-up ones; p50, p99 and max are printed.
//!    Target p99 < 200 ms.
//!
//! `cargo bench --bench fleet -- --warm-up-time 1 --measurement-time 5`

#[path = "../tests/support/postgres.rs"]
mod postgres;

use std::time::{Duration, Instant};

use bridgewatch::fleet::api::{FleetState, OVERVIEW_SQL, Overview};
use bridgewatch::fleet::{Central, EdgeStatus, Shipment};
use bridgewatch::model::{VehicleRecord, WarningFlags, WeighResult};
use bridgewatch::store::{ShipMarks, VehicleRow};
use criterion::{Criterion, Throughput};

const BATCH: usize = 5000;
const NS: i64 = 1_000_000_000;

fn backlog(n: usize) -> Vec<VehicleRow> {
    (0..n as i64)
        .map(|i| VehicleRow {
            id: i + 1,
            record: VehicleRecord {
                time_ns: 1_400_000_000 * NS + i * 70 * NS,
                lane: (i % 2) as u8,
                speed_mps: 22.0 + (i % 9) as f64 * 0.3,
                spacings_m: vec![3.6, 1.31, 1.31, 5.2],
                class: "113".into(),
                temperature_c: Some(12.0 + (i % 50) as f64 * 0.1),
                strain: WeighResult {
                    axle_loads_n: vec![60e3, 70e3, 70e3, 65e3, 65e3],
                    gvw_n: 330e3 + i as f64,
                    reduced_chi2: 1.2,
                    condition_number: 45.0,
                    regularisation: 1e-3,
                },
                acceleration: None,
                free_vibration_hz: Some(3.95),
                flags: WarningFlags(0),
                truth_id: None,
            },
            selfcal_factor: None,
        })
        .collect()
}

/// One shipment of `rows` (vehicles only) for site `id`, marks at the batch's last row.
fn shipment<'a>(id: &'a str, rows: &'a [VehicleRow], status: &'a EdgeStatus) -> Shipment<'a> {
    Shipment {
        site_id: id,
        edge_instance: "bench",
        site_name: "bench",
        vehicles: rows,
        snapshots: &[],
        alarms: &[],
        alarm_events: &[],
        calibrations: &[],
        active_calibration: None,
        marks: ShipMarks {
            vehicles: BATCH as i64,
            ..ShipMarks::default()
        },
        status,
        wall_ns: 0,
    }
}

fn ingest(c: &mut Criterion, rt: &tokio::runtime::Runtime, central: &Central) {
    let rows = backlog(BATCH);
    let status = EdgeStatus::default();
    let mut site = 0u64;
    let mut g = c.benchmark_group("central_ingest");
    g.throughput(Throughput::Elements(BATCH as u64));
    g.sample_size(10);
    g.bench_function("ship_5000_vehicles", |b| {
        b.iter_custom(|iters| {
            let mut total = Duration::ZERO;
            for _ in 0..iters {
                site += 1;
                let id = format!("bench-{site}");
                let s = shipment(&id, &rows, &status);
                let t0 = Instant::now();
                let n = rt.block_on(central.ship(&s)).unwrap();
                total += t0.elapsed();
                assert_eq!(n.vehicles, BATCH as u64);
            }
            total
        })
    });
    let id = "bench-reship".to_string();
    let s = shipment(&id, &rows, &status);
    assert_eq!(
        rt.block_on(central.ship(&s)).unwrap().vehicles,
        BATCH as u64
    );
    g.bench_function("reship_5000_stored_vehicles", |b| {
        b.iter(|| {
            let n = rt.block_on(central.ship(&s)).unwrap();
            assert_eq!(n.vehicles, 0);
        })
    });
    g.finish();
}

const FILL: &str = r#"
-- The ingest benchmark's sites stay out of the overview (their vehicles stay in the table).
DELETE FROM sites WHERE site_id LIKE 'bench-%';
INSERT INTO sites (site_id, name, first_seen_wall_ns, last_ship_wall_ns, last_data_ns,
                   last_block_ns, ingest, backlog_rows, backlog, marks, indicator_states)
SELECT 'bridge-' || lpad(s::text, 4, '0'), 'Bridge ' || s, 0,
       (extract(epoch FROM now()) * 1e9)::bigint - (s % 400) * 1000000000,
       1420070400000000000 - s * 1000000000, 1420070400000000000 - s * 1000000000,
       jsonb_build_object('source', 'tcp', 'ready', s % 50 <> 0, 'vehicles', 438000),
       (s % 7) * 10, '{}'::jsonb, '{}'::jsonb,
       jsonb_build_object('at_ns', 1420070400000000000, 'phase', 'monitoring', 'bins',
         (SELECT jsonb_agg(jsonb_build_object('statistic', st, 'unit', 'kN', 'bin', b,
                 'lower_c', b * 5.0, 'upper_c', b * 5.0 + 5.0, 'baseline_frozen', true,
                 'mean_shift_sigma', 0.1 * b, 'std_ratio', 1.0 + 0.01 * b))
          FROM unnest(array['strain_gvw', 'frequency', 'acc_gvw']) AS st, generate_series(0, 3) AS b))
FROM generate_series(1::bigint, 1000) AS s;

INSERT INTO vehicle_days (site_id, day, vehicles)
SELECT 'bridge-' || lpad(s::text, 4, '0'), date '2014-01-01' + d, 1100 + (s * d) % 200
FROM generate_series(1, 1000) AS s, generate_series(0, 364) AS d;

INSERT INTO alarms (site_id, edge_id, rule, bin, state, value, threshold, labels, annotations,
                    started_ns, updated_ns, resolved_ns)
SELECT 'bridge-' || lpad((1 + k % 1000)::text, 4, '0'), k, 'strain_gvw_mean_shift', k % 4,
       CASE WHEN k <= 1000 THEN 'firing' ELSE 'resolved' END, 1.1, 0.8, '{}'::jsonb, '{}'::jsonb,
       1388534400000000000 + k * 3600000000000, 1388534400000000000 + k * 3600000000000,
       CASE WHEN k <= 1000 THEN NULL ELSE 1388534400000000000 + k * 3600000000000 + 1 END
FROM generate_series(1::bigint, 5000) AS k;

-- Each bridge's summary, as its shipments keep it.
SELECT count(fleet_refresh_summary(site_id)) FROM sites;
"#;

fn overview(rt: &tokio::runtime::Runtime, central: &Central) {
    rt.block_on(async {
        // Sizing: bytes per central vehicle row (heap + TOAST + primary key), from the ingest runs.
        let (bytes, rows): (Option<i64>, i64) = sqlx::query_as(
            "SELECT (SELECT sum(pg_total_relation_size(inhrelid))::bigint FROM pg_inherits \
             WHERE inhparent = 'vehicles'::regclass), (SELECT count(*) FROM vehicles)",
        )
        .fetch_one(central.pool())
        .await
        .unwrap();
        println!(
            "central vehicles: {rows} rows, {} bytes per row with its index",
            bytes.unwrap_or(0) / rows.max(1)
        );
        sqlx::raw_sql(sqlx::AssertSqlSafe(FILL))
            .execute(central.pool())
            .await
            .unwrap();
        // A year of hourly snapshots for 20 bridges (175,200 rows in 13 monthly partitions).
        let times: Vec<i64> = (0..366).map(|d| 1_388_534_400 * NS + d * 86_400 * NS).collect();
        sqlx::query("SELECT fleet_ensure_partitions('indicator_snapshots', $1)")
            .bind(times)
            .execute(central.pool())
            .await
            .unwrap();
        sqlx::raw_sql(
            "INSERT INTO indicator_snapshots (site_id, time_ns, edge_id, data) \
             SELECT 'bridge-' || lpad(s::text, 4, '0'), 1388534400000000000 + h * 3600000000000, h, \
                    jsonb_build_object('h', h) \
             FROM generate_series(1, 20) AS s, generate_series(0, 8759) AS h; ANALYZE;",
        )
        .execute(central.pool())
        .await
        .unwrap();
        // The fleet API, in-process on a loopback port; requests as a client makes them.
        let listener = tokio::net::TcpListener::bind("127.0.0.1:0").await.unwrap();
        let url = format!("http://{}/api/v1/fleet?days=7", listener.local_addr().unwrap());
        let (stop, stopped) = tokio::sync::oneshot::channel::<()>();
        let server = tokio::spawn(bridgewatch::fleet::api::serve(
            listener,
            FleetState {
                central: central.clone(),
                stale_after: Duration::from_secs(300),
            },
            async move {
                let _ = stopped.await;
            },
        ));
        let client = reqwest::Client::new();
        let mut times = Vec::new();
        let mut bytes = 0;
        for i in 0..220 {
            let t0 = Instant::now();
            let r = client.get(&url).send().await.unwrap();
            assert!(r.status().is_success());
            let body = r.bytes().await.unwrap();
            let dt = t0.elapsed();
            bytes = body.len();
            if i == 0 {
                let o: Overview = serde_json::from_slice(&body).unwrap();
                assert_eq!(o.bridges.len(), 1000);
                assert_eq!(o.bridges[0].traffic_per_day.len(), 7);
                assert_eq!(o.bridges[0].open_alarm_count, 1);
            }
            if i >= 20 {
                times.push(dt);
            }
        }
        let _ = stop.send(());
        server.await.unwrap().unwrap();
        times.sort();
        let p = |q: f64| times[((times.len() as f64 * q).ceil() as usize).min(times.len()) - 1];
        println!(
            "overview (1,000 bridges × 365 days, GET /api/v1/fleet?days=7 over HTTP, {bytes} bytes): \
             p50 {:.1} ms, p99 {:.1} ms, max {:.1} ms over {} requests",
            p(0.5).as_secs_f64() * 1e3,
            p(0.99).as_secs_f64() * 1e3,
            times.last().unwrap().as_secs_f64() * 1e3,
            times.len()
        );
        let plan: Vec<(String,)> = sqlx::query_as(sqlx::AssertSqlSafe(format!(
            "EXPLAIN (ANALYZE, BUFFERS) {}",
            OVERVIEW_SQL
                .replace("$1", "7")
                .replace("$2::text", "NULL::text")
                .replace("= $2", "= NULL")
        )))
        .fetch_all(central.pool())
        .await
        .unwrap();
        let last = plan.iter().rev().take(2).map(|p| p.0.clone()).collect::<Vec<_>>();
        println!("overview query plan tail: {last:?}");
    });
}

fn drain(rt: &tokio::runtime::Runtime, url: &str) {
    use bridgewatch::daemon::status::{Live, Metrics};
    use bridgewatch::store::Store;
    use std::sync::Arc;
    const N: usize = 50_000;
    rt.block_on(async {
        let dir = tempfile::tempdir().unwrap();
        let store = Store::open_path(&dir.path().join("edge.db")).await.unwrap();
        let mut rows = backlog(N);
        // Another bridge's times than the ingest runs', so the rows are new.
        for r in &mut rows {
            r.record.time_ns += 400 * 86_400 * NS;
        }
        for chunk in rows.chunks(5000) {
            let batch: Vec<_> = chunk.iter().map(|r| (r.record.clone(), None)).collect();
            store.insert_vehicles(&batch).await.unwrap();
        }
        let cfg = bridgewatch::fleet::ShipConfig {
            site_id: "bench-drain".into(),
            site_name: "drain".into(),
            url: url.into(),
            batch: BATCH as u32,
            interval: Duration::from_millis(100),
            max_backoff: Duration::from_secs(1),
        };
        let (stop, rx) = tokio::sync::watch::channel(false);
        let t0 = Instant::now();
        let task = bridgewatch::fleet::ship::spawn(
            store.clone(),
            cfg,
            Arc::new(Live::new(Duration::from_secs(30))),
            Arc::new(Metrics::new()),
            rx,
        );
        let central = Central::connect(url, 1).await.unwrap();
        loop {
            let m = central.site_marks("bench-drain").await.unwrap();
            if m.is_some_and(|m| m.vehicles == N as i64) {
                break;
            }
            tokio::time::sleep(Duration::from_millis(20)).await;
        }
        let dt = t0.elapsed();
        stop.send(true).unwrap();
        task.await.unwrap();
        println!(
            "drain: an edge backlog of {N} vehicles shipped by fleet::ship in {:.2} s = {:.0} records/s \
             (connect, migrations check and edge reads included)",
            dt.as_secs_f64(),
            N as f64 / dt.as_secs_f64()
        );
        central.close().await;
    });
}

fn main() {
    let Some(pg) = postgres::server_or_skip("bench fleet") else {
        return;
    };
    let rt = tokio::runtime::Runtime::new().unwrap();
    let central = rt.block_on(Central::connect(&pg.url(), 4)).unwrap();
    let mut c = Criterion::default().configure_from_args();
    ingest(&mut c, &rt, &central);
    drain(&rt, &pg.url());
    overview(&rt, &central);
    c.final_summary();
}
