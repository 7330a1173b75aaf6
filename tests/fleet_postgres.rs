//! The fleet against a real PostgreSQL (issue 16): every edge's rows reach the central
//! database exactly, through outages of the database and restarts of the daemons.
//!
//! - `the_shipper_copies_every_stream_exactly_through_an_outage`: an edge SQLite holding
//!   vehicles on both sides of a month boundary (two partitions) with NaN and ∞ in their fits,
//!   calibration versions, indicator snapshots and alarms that fire, refresh, get acknowledged
//!   and resolve; the shipper runs in-process with batches of 100 while the server is killed
//!   (`pg_ctl stop -m immediate`) and rows keep arriving; after it returns, a restarted shipper
//!   and then one whose local marks were wiped (it re-ships everything) leave the central rows
//!   equal to the edge's, row for row and bit for bit, with per-day counts equal to a count of
//!   the edge's rows.
//! - `several_daemons_ship_through_an_outage_and_restarts`: three `bridgewatch run` processes
//!   on the simulator (own sites, seeds and SQLite files, full speed) ship to one database;
//!   the server is killed for a while, during which one daemon is `kill -9`ed and restarted and
//!   another stopped and restarted later; after the server is back a third is `kill -9`ed and
//!   restarted; after a clean stop the central rows of every bridge equal its edge's, the
//!   site's marks equal the edge's last ids, and `bridgewatch fleet` serves the three bridges
//!   with the edge's shapes and counts.
//!
//! Without a PostgreSQL server these tests print a loud SKIPPED line and pass, unless `CI` is
//! set: then they fail (`.ci/run` installs Debian's `postgresql`).

#[path = "support/postgres.rs"]
mod postgres;

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::Arc;
use std::time::{Duration, Instant};

use bridgewatch::daemon::status::{IngestStatus, Live, Metrics};
use bridgewatch::fleet::api::{TRAFFIC_WINDOW_DAYS, read_alarms, read_overview, read_vehicles};
use bridgewatch::fleet::indicator_states;
use bridgewatch::fleet::{Central, ShipConfig};
use bridgewatch::model::{VehicleRecord, WarningFlags, WeighResult};
use bridgewatch::store::{
    AlarmFilter, AlarmStatus, AlertNotice, CalibrationMeta, ShipMarks, Store, VehicleRow,
};
use sqlx::postgres::PgPool;

const NS: i64 = 1_000_000_000;
/// 2014-01-31T23:00:00Z: the records straddle the January/February partitions.
const T0: i64 = 1_391_209_200 * NS;

fn vehicle(i: i64) -> VehicleRecord {
    let lane = (i % 2) as u8;
    let odd = i % 7 == 3;
    VehicleRecord {
        time_ns: T0 + i * 10 * NS + i64::from(lane) * 17,
        lane,
        speed_mps: 20.0 + (i % 13) as f64 * 0.37,
        spacings_m: vec![3.2 + i as f64 * 1e-3, 1.31],
        class: if odd { "113".into() } else { "11".into() },
        temperature_c: if i % 5 == 0 {
            None
        } else {
            Some(4.5 + i as f64 * 0.01)
        },
        strain: WeighResult {
            axle_loads_n: vec![50_000.0 + i as f64, if odd { f64::NAN } else { 81_234.5 }],
            gvw_n: 131_234.5 + i as f64 / 3.0,
            reduced_chi2: if odd {
                f64::NAN
            } else {
                1.0 / (1.0 + i as f64)
            },
            condition_number: if i % 11 == 0 { f64::INFINITY } else { 12.5 },
            regularisation: 0.1 + 0.2,
        },
        acceleration: (i % 3 == 0).then(|| WeighResult {
            axle_loads_n: vec![49_000.0, 80_000.0 + i as f64],
            gvw_n: 129_000.0 + i as f64,
            reduced_chi2: 2.5,
            condition_number: f64::NAN,
            regularisation: 1e-7,
        }),
        free_vibration_hz: (i % 4 == 0).then_some(3.9 + i as f64 * 1e-4),
        flags: WarningFlags((i % 8) as u32),
        truth_id: (i % 2 == 0).then_some(i as u64),
    }
}

async fn add_vehicles(store: &Store, from: i64, to: i64) {
    let rows: Vec<_> = (from..to).map(|i| (vehicle(i), None)).collect();
    let c = store.insert_vehicles(&rows).await.unwrap();
    assert_eq!(c.inserted, (to - from) as u64);
}

fn notice(rule: &str, bin: u32, state: AlarmStatus, at_ns: i64, value: f64) -> AlertNotice {
    AlertNotice {
        alarm_id: None,
        rule: rule.into(),
        bin: Some(bin),
        state,
        value,
        threshold: 0.8,
        labels: BTreeMap::from([("severity".into(), "warning".into())]),
        annotations: BTreeMap::from([("summary".into(), format!("{rule} in bin {bin}"))]),
        at_ns,
        by: None,
    }
}

/// The JSON of every vehicle, ordered by (time, lane): the edge's and the central copy.
fn vehicle_json(rows: &[VehicleRow]) -> Vec<serde_json::Value> {
    let mut rows = rows.to_vec();
    rows.sort_by_key(|v| (v.record.time_ns, v.record.lane));
    rows.iter()
        .map(|v| {
            // NaN and ∞ have no JSON form: compare their bits through a debug string.
            // The central schema does not carry the edge's self-calibration factor
            // (`selfcal_factor`, docs/calibration.md): the row's id and record are compared.
            serde_json::json!({
                "id": v.id,
                "record": v.record,
                "bits": format!("{:?}", bits(&v.record)),
            })
        })
        .collect()
}

fn bits(r: &VehicleRecord) -> Vec<u64> {
    let mut out = vec![r.speed_mps.to_bits()];
    out.extend(r.spacings_m.iter().map(|x| x.to_bits()));
    out.extend(r.strain.axle_loads_n.iter().map(|x| x.to_bits()));
    for x in [
        r.strain.gvw_n,
        r.strain.reduced_chi2,
        r.strain.condition_number,
        r.strain.regularisation,
    ] {
        out.push(x.to_bits());
    }
    if let Some(a) = &r.acceleration {
        out.extend(a.axle_loads_n.iter().map(|x| x.to_bits()));
        for x in [
            a.gvw_n,
            a.reduced_chi2,
            a.condition_number,
            a.regularisation,
        ] {
            out.push(x.to_bits());
        }
    }
    out.extend(r.temperature_c.map(f64::to_bits));
    out.extend(r.free_vibration_hz.map(f64::to_bits));
    out
}

/// Every vehicle of `site` in the central database, through the fleet API's pager.
async fn central_vehicles(central: &Central, site: &str) -> Vec<VehicleRow> {
    let mut out = Vec::new();
    let mut after = None;
    loop {
        let (items, next) = read_vehicles(central, site, None, None, None, after, 1000, false)
            .await
            .unwrap();
        out.extend(items);
        match next {
            Some(c) => after = Some(c),
            None => return out,
        }
    }
}

/// Asserts that the central copy of `site` equals the edge database `store`, stream by stream.
async fn assert_site_equal(store: &Store, central: &Central, site: &str) {
    let pool: &PgPool = central.pool();
    // Vehicles, every field, bit for bit.
    let edge = store.vehicles_after_id(0, 1_000_000).await.unwrap();
    let cent = central_vehicles(central, site).await;
    assert_eq!(cent.len(), edge.len(), "{site}: vehicle count");
    assert_eq!(
        vehicle_json(&cent),
        vehicle_json(&edge),
        "{site}: vehicles differ"
    );
    // Per-day counts against a count of the edge's rows.
    let days = store.counts_per_day(None, None).await.unwrap();
    let central_days: Vec<(String, i64)> = sqlx::query_as(
        "SELECT day::text, vehicles FROM vehicle_days WHERE site_id = $1 ORDER BY day",
    )
    .bind(site)
    .fetch_all(pool)
    .await
    .unwrap();
    let edge_days: Vec<(String, i64)> = days.into_iter().map(|d| (d.day, d.count)).collect();
    assert_eq!(central_days, edge_days, "{site}: vehicles per day");
    // Snapshots.
    let edge_snaps = store.snapshots_after_id(0, 1_000_000).await.unwrap();
    let cent_snaps: Vec<(i64, i64, serde_json::Value)> = sqlx::query_as(
        "SELECT edge_id, time_ns, data FROM indicator_snapshots WHERE site_id = $1 ORDER BY edge_id",
    )
    .bind(site)
    .fetch_all(pool)
    .await
    .unwrap();
    let edge_snaps: Vec<(i64, i64, serde_json::Value)> = edge_snaps
        .into_iter()
        .map(|s| (s.id, s.time_ns, s.data))
        .collect();
    assert_eq!(cent_snaps, edge_snaps, "{site}: indicator snapshots");
    // Alarms (current state) and their transitions.
    let mut edge_alarms = store.alarms(AlarmFilter::All, 10_000).await.unwrap();
    let mut cent_alarms = read_alarms(central, site, "all", 10_000).await.unwrap();
    edge_alarms.sort_by_key(|a| a.id);
    cent_alarms.sort_by_key(|a| a.id);
    assert_eq!(cent_alarms, edge_alarms, "{site}: alarms");
    let mut edge_events = Vec::new();
    for a in &edge_alarms {
        for e in store.alarm_events(a.id).await.unwrap() {
            edge_events.push((e.id, e.alarm_id, e.state, e.at_ns, e.value, e.by));
        }
    }
    edge_events.sort_by_key(|e| e.0);
    type Ev = (i64, i64, String, i64, Option<f64>, Option<String>);
    let cent_events: Vec<Ev> = sqlx::query_as(
        "SELECT e.edge_id, a.edge_id, e.state, e.at_ns, e.value, e.by FROM alarm_events e \
         JOIN alarms a ON a.id = e.alarm_id WHERE e.site_id = $1 ORDER BY e.edge_id",
    )
    .bind(site)
    .fetch_all(pool)
    .await
    .unwrap();
    assert_eq!(cent_events, edge_events, "{site}: alarm transitions");
    // Calibrations: versions, labels, data and the active flag.
    let mut edge_cals = Vec::new();
    for c in store.list_calibrations().await.unwrap() {
        let full = store.calibration(c.id).await.unwrap().unwrap();
        edge_cals.push((full.id, full.label, full.data, full.active));
    }
    edge_cals.sort_by_key(|c| c.0);
    let cent_cals: Vec<(i64, String, serde_json::Value, bool)> = sqlx::query_as(
        "SELECT version, label, data, active FROM calibrations WHERE site_id = $1 ORDER BY version",
    )
    .bind(site)
    .fetch_all(pool)
    .await
    .unwrap();
    assert_eq!(cent_cals, edge_cals, "{site}: calibrations");
    assert_summary_exact(store, central, site).await;
}

/// The overview's summary of `site` (migration 0002, kept by the shipments) against the edge's
/// own tables: last data = the edge's newest vehicle, the traffic window = the edge's counts per
/// day (SQLite's grouping, zero days filled in), open alarms = the edge's unresolved alarms,
/// indicators = the digest of the edge's newest snapshot; read through the overview's JSON.
async fn assert_summary_exact(store: &Store, central: &Central, site: &str) {
    const DAY_NS: i64 = 86_400 * NS;
    let o = read_overview(central, TRAFFIC_WINDOW_DAYS, Duration::from_secs(3600))
        .await
        .unwrap();
    let b = o
        .bridges
        .iter()
        .find(|b| b.site_id == site)
        .unwrap_or_else(|| panic!("{site} is in the overview"));
    let edge = store.vehicles_after_id(0, 1_000_000).await.unwrap();
    let last = edge.iter().map(|v| v.record.time_ns).max();
    assert_eq!(b.last_data_ns, last, "{site}: summary last data");
    let per_day: BTreeMap<String, i64> = store
        .counts_per_day(None, None)
        .await
        .unwrap()
        .into_iter()
        .map(|d| (d.day, d.count))
        .collect();
    let expected: Vec<(String, i64)> = match last {
        None => vec![],
        Some(t) => {
            let end = t.div_euclid(DAY_NS);
            (end - i64::from(TRAFFIC_WINDOW_DAYS) + 1..=end)
                .map(|d| {
                    let day = bridgewatch::model::time::rfc3339(d * DAY_NS)[..10].to_string();
                    let n = per_day.get(&day).copied().unwrap_or(0);
                    (day, n)
                })
                .collect()
        }
    };
    let got: Vec<(String, i64)> = b
        .traffic_per_day
        .iter()
        .map(|d| (d.day.clone(), d.count))
        .collect();
    assert_eq!(got, expected, "{site}: summary traffic per day");
    let mut open: Vec<(i64, String, Option<i64>, String)> = store
        .alarms(AlarmFilter::Open, 10_000)
        .await
        .unwrap()
        .into_iter()
        .map(|a| {
            (
                a.started_ns,
                a.rule,
                a.bin.map(i64::from),
                a.state.as_str().to_string(),
            )
        })
        .collect();
    open.sort();
    let got: Vec<(i64, String, Option<i64>, String)> = b
        .open_alarms
        .iter()
        .map(|a| (a.started_ns, a.rule.clone(), a.bin, a.state.clone()))
        .collect();
    assert_eq!(got, open, "{site}: summary open alarms");
    assert_eq!(
        b.open_alarm_count,
        open.len() as i64,
        "{site}: open alarm count"
    );
    let newest = store.latest_snapshot().await.unwrap();
    assert_eq!(
        b.indicators,
        newest.map_or(serde_json::Value::Null, |s| indicator_states(&s.data)),
        "{site}: summary indicator states"
    );
}

async fn central_marks(pool: &PgPool, site: &str) -> Option<ShipMarks> {
    let row: Option<(serde_json::Value,)> =
        sqlx::query_as("SELECT marks FROM sites WHERE site_id = $1")
            .bind(site)
            .fetch_optional(pool)
            .await
            .ok()?;
    row.map(|(m,)| serde_json::from_value(m).unwrap_or_default())
}

/// The largest local id per stream.
async fn edge_heads(store: &Store) -> ShipMarks {
    let one = |sql: &'static str| async move {
        let (n,): (Option<i64>,) = sqlx::query_as(sql).fetch_one(store.pool()).await.unwrap();
        n.unwrap_or(0)
    };
    ShipMarks {
        vehicles: one("SELECT max(id) FROM vehicles").await,
        snapshots: one("SELECT max(id) FROM indicator_snapshots").await,
        alarm_events: one("SELECT max(id) FROM alarm_events").await,
        calibrations: one("SELECT max(id) FROM calibrations").await,
    }
}

/// Waits (polling a fresh connection each time, so an outage is survived) until the central
/// marks of `site` reach the edge's heads and `extra` holds.
async fn wait_shipped(url: &str, store: &Store, site: &str, limit: Duration) {
    let t0 = Instant::now();
    loop {
        let heads = edge_heads(store).await;
        if let Ok(pool) = PgPool::connect(url).await {
            let m = central_marks(&pool, site).await;
            pool.close().await;
            if m == Some(heads) {
                return;
            }
            assert!(
                t0.elapsed() < limit,
                "{site}: not shipped after {limit:?}: central marks {m:?}, edge heads {heads:?}"
            );
        }
        tokio::time::sleep(Duration::from_millis(200)).await;
    }
}

fn ship_config(url: &str, site: &str) -> ShipConfig {
    ShipConfig {
        site_id: site.into(),
        site_name: format!("bridge {site}"),
        url: url.into(),
        batch: 100,
        interval: Duration::from_millis(200),
        max_backoff: Duration::from_secs(1),
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_shipper_copies_every_stream_exactly_through_an_outage() {
    let Some(pg) = postgres::server_or_skip("fleet_postgres") else {
        return;
    };
    let url = pg.url();
    let dir = tempfile::tempdir().unwrap();
    let store = Store::open_path(&dir.path().join("edge.db")).await.unwrap();
    let site = "a1-test.bridge";

    // Before the shipper starts: 2 calibrations, 450 vehicles, snapshots, an alarm episode.
    let meta = |l: &str| CalibrationMeta {
        label: l.into(),
        metadata: serde_json::json!({ "trucks": 10 }),
    };
    store
        .insert_calibration(
            &meta("first"),
            &serde_json::json!({"lines": [1.0, 2.5]}),
            true,
        )
        .await
        .unwrap();
    store
        .insert_calibration(&meta("second"), &serde_json::json!({"lines": [1.5]}), true)
        .await
        .unwrap();
    add_vehicles(&store, 0, 450).await;
    for k in 0..12 {
        store
            .insert_snapshot(T0 + k * 100 * NS, &serde_json::json!({"at_ns": T0 + k * 100 * NS, "phase": "baseline", "k": k, "x": 0.1 + 0.2}))
            .await
            .unwrap();
    }
    let a = |st, at, v| notice("strain_gvw_mean_shift", 0, st, T0 + at * NS, v);
    store
        .apply_alarm_transition(&a(AlarmStatus::Firing, 10, 1.2), |_| vec![])
        .await
        .unwrap();
    store
        .apply_alarm_transition(&a(AlarmStatus::Firing, 20, 1.4), |_| vec![])
        .await
        .unwrap();

    let live = Arc::new(Live::new(Duration::from_secs(30)));
    let metrics = Arc::new(Metrics::new());
    let (stop_tx, stop_rx) = tokio::sync::watch::channel(false);
    let task = bridgewatch::fleet::ship::spawn(
        store.clone(),
        ship_config(&url, site),
        live.clone(),
        metrics.clone(),
        stop_rx,
    );
    wait_shipped(&url, &store, site, Duration::from_secs(60)).await;
    let central = Central::connect(&url, 2).await.unwrap();
    assert_site_equal(&store, &central, site).await;
    // Two monthly partitions were made for the vehicles.
    let (parts,): (i64,) =
        sqlx::query_as("SELECT count(*) FROM pg_inherits WHERE inhparent = 'vehicles'::regclass")
            .fetch_one(central.pool())
            .await
            .unwrap();
    assert_eq!(parts, 2, "January and February 2014");
    central.close().await;

    // The server dies; the edge keeps writing: vehicles, a value refresh of the open alarm (a
    // change in place, no transition), an acknowledgement, a second alarm, a new active
    // calibration.
    pg.stop_server();
    add_vehicles(&store, 450, 1000).await;
    store
        .apply_alarm_transition(&a(AlarmStatus::Firing, 30, 1.9), |_| vec![])
        .await
        .unwrap();
    let open = store.alarms(AlarmFilter::Open, 10).await.unwrap();
    store
        .acknowledge_alarm(open[0].id, "operator", T0 + 31 * NS)
        .await
        .unwrap();
    store
        .apply_alarm_transition(
            &notice("std_ratio", 2, AlarmStatus::Firing, T0 + 40 * NS, 2.2),
            |_| vec![],
        )
        .await
        .unwrap();
    store.activate_calibration(1).await.unwrap();
    // The shipper notices (a failed attempt is counted; sqlx gives up on a pool after 5 s).
    let t0 = Instant::now();
    let (text, failures) = loop {
        let text = metrics.render(&IngestStatus::default(), None, None, &[]);
        let failures: f64 = text
            .lines()
            .find_map(|l| l.strip_prefix("bridgewatch_ship_failures_total "))
            .expect("the failure counter is rendered")
            .parse()
            .unwrap();
        if failures >= 1.0 || t0.elapsed() > Duration::from_secs(30) {
            break (text, failures);
        }
        tokio::time::sleep(Duration::from_millis(200)).await;
    };
    assert!(
        failures >= 1.0,
        "the outage was noticed: {failures} failures"
    );
    assert!(
        text.lines()
            .any(|l| l.starts_with("bridgewatch_ship_backlog_rows{stream=\"vehicles\"}")),
        "{text}"
    );
    pg.start_server();
    store
        .apply_alarm_transition(&a(AlarmStatus::Resolved, 50, 0.1), |_| vec![])
        .await
        .unwrap();
    wait_shipped(&url, &store, site, Duration::from_secs(60)).await;
    // The open alarm's in-place refresh travels too (alarms are re-upserted while open).
    tokio::time::sleep(Duration::from_millis(600)).await;
    let central = Central::connect(&url, 2).await.unwrap();
    assert_site_equal(&store, &central, site).await;

    // A stop and a restart of the shipper: it resumes from its marks.
    stop_tx.send(true).unwrap();
    task.await.unwrap();
    let local = store.ship_marks().await.unwrap();
    assert_eq!(
        local,
        edge_heads(&store).await,
        "the local marks were saved"
    );
    add_vehicles(&store, 1000, 1100).await;
    let (stop_tx, stop_rx) = tokio::sync::watch::channel(false);
    let task = bridgewatch::fleet::ship::spawn(
        store.clone(),
        ship_config(&url, site),
        live.clone(),
        metrics.clone(),
        stop_rx,
    );
    wait_shipped(&url, &store, site, Duration::from_secs(60)).await;
    stop_tx.send(true).unwrap();
    task.await.unwrap();
    assert_site_equal(&store, &central, site).await;

    // Local marks lost: everything is shipped again, and nothing is stored twice.
    store.save_ship_marks(&ShipMarks::default()).await.unwrap();
    sqlx::query("UPDATE sites SET marks = '{}'::jsonb")
        .execute(central.pool())
        .await
        .unwrap();
    let (stop_tx, stop_rx) = tokio::sync::watch::channel(false);
    let task = bridgewatch::fleet::ship::spawn(
        store.clone(),
        ship_config(&url, site),
        live,
        metrics,
        stop_rx,
    );
    wait_shipped(&url, &store, site, Duration::from_secs(60)).await;
    stop_tx.send(true).unwrap();
    task.await.unwrap();
    assert_site_equal(&store, &central, site).await;
    let (n,): (i64,) = sqlx::query_as("SELECT sum(vehicles)::bigint FROM vehicle_days")
        .fetch_one(central.pool())
        .await
        .unwrap();
    assert_eq!(n, 1100, "re-shipping counted no vehicle twice");
    central.close().await;
}

// ---------------------------------------------------------------------------------------------
// Several daemons.

const BIN: &str = env!("CARGO_BIN_EXE_bridgewatch");
const URL_ENV: &str = "BW_TEST_CENTRAL_URL";

fn site_file(dir: &Path, site: &str) -> PathBuf {
    let mut text =
        std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/config/default.toml"))
            .unwrap();
    text.push_str(&format!(
        r#"
[daemon]
central_url_env = "{URL_ENV}"
site_id = "{site}"
ship_batch = 20
ship_interval_s = 0.3
ship_max_backoff_s = 1.0
snapshot_interval_s = 30
keep_signals_days = 0.001
retention_interval_s = 1
"#
    ));
    let path = dir.join(format!("{site}.toml"));
    std::fs::write(&path, text).unwrap();
    path
}

struct Daemon {
    child: Child,
    site: String,
}

fn start_daemon(dir: &Path, site: &str, seed: u64, url: &str) -> Daemon {
    let cfg = site_file(dir, site);
    let log = std::fs::OpenOptions::new()
        .create(true)
        .append(true)
        .open(dir.join(format!("{site}.log")))
        .unwrap();
    let child = Command::new(BIN)
        .arg("run")
        .args(["--config", cfg.to_str().unwrap()])
        .args(["--db", dir.join(format!("{site}.db")).to_str().unwrap()])
        .args(["--listen", "127.0.0.1:0"])
        .args(["--speed", "max", "--seed", &seed.to_string()])
        .args(["--vehicles-per-day", "20000"])
        .env(URL_ENV, url)
        .env("RUST_LOG", "info")
        .stdout(Stdio::null())
        .stderr(log)
        .spawn()
        .expect("start bridgewatch run");
    Daemon {
        child,
        site: site.into(),
    }
}

impl Daemon {
    fn stop(mut self, signal: &str) {
        let _ = Command::new("kill")
            .args([signal, &self.child.id().to_string()])
            .status();
        let st = self.child.wait().unwrap();
        if signal == "-TERM" {
            assert!(st.success(), "{}: exit {st:?} after SIGTERM", self.site);
        }
    }
}

/// Waits until the `n`-th start of `site`'s daemon serves (its log says so `n` times), then a
/// second more: a SIGTERM before the daemon installed its handler would kill it outright.
async fn wait_serving(dir: &Path, site: &str, n: usize) {
    let t0 = Instant::now();
    loop {
        let log = std::fs::read_to_string(dir.join(format!("{site}.log"))).unwrap_or_default();
        if log.matches("HTTP API listening").count() >= n {
            tokio::time::sleep(Duration::from_secs(1)).await;
            return;
        }
        assert!(
            t0.elapsed() < Duration::from_secs(120),
            "{site}: start {n} never served:\n{log}"
        );
        tokio::time::sleep(Duration::from_millis(200)).await;
    }
}

async fn central_count(url: &str, site: &str) -> Option<i64> {
    let pool = PgPool::connect(url).await.ok()?;
    let r: Option<(i64,)> = sqlx::query_as("SELECT count(*) FROM vehicles WHERE site_id = $1")
        .bind(site)
        .fetch_optional(&pool)
        .await
        .ok()?;
    pool.close().await;
    r.map(|(n,)| n)
}

async fn wait_count(url: &str, site: &str, at_least: i64, limit: Duration, dir: &Path) {
    let t0 = Instant::now();
    loop {
        if central_count(url, site).await.unwrap_or(0) >= at_least {
            return;
        }
        assert!(
            t0.elapsed() < limit,
            "{site}: fewer than {at_least} vehicles central after {limit:?}; log:\n{}",
            std::fs::read_to_string(dir.join(format!("{site}.log"))).unwrap_or_default()
        );
        tokio::time::sleep(Duration::from_millis(300)).await;
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn several_daemons_ship_through_an_outage_and_restarts() {
    let Some(pg) = postgres::server_or_skip("fleet_postgres") else {
        return;
    };
    let url = pg.url();
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let sites = [("north-1", 11), ("river.2", 22), ("ring_3", 33)];
    let mut daemons: Vec<Daemon> = sites
        .iter()
        .map(|(s, seed)| start_daemon(d, s, *seed, &url))
        .collect();
    for (s, _) in &sites {
        wait_count(&url, s, 3, Duration::from_secs(150), d).await;
    }
    let before: Vec<i64> = {
        let mut v = Vec::new();
        for (s, _) in &sites {
            v.push(central_count(&url, s).await.unwrap());
        }
        v
    };

    // Outage: the server is killed. Meanwhile river.2 is killed and restarted, ring_3 stopped
    // and, later, restarted.
    pg.stop_server();
    tokio::time::sleep(Duration::from_secs(2)).await;
    let river = daemons.remove(1);
    river.stop("-KILL");
    daemons.insert(1, start_daemon(d, "river.2", 22, &url));
    let ring = daemons.remove(2);
    wait_serving(d, "ring_3", 1).await;
    ring.stop("-TERM");
    tokio::time::sleep(Duration::from_secs(4)).await;
    daemons.insert(2, start_daemon(d, "ring_3", 33, &url));
    tokio::time::sleep(Duration::from_secs(2)).await;
    pg.start_server();

    // Back: north-1 is killed mid-way and restarted.
    tokio::time::sleep(Duration::from_secs(2)).await;
    let north = daemons.remove(0);
    north.stop("-KILL");
    daemons.insert(0, start_daemon(d, "north-1", 11, &url));
    for ((s, _), b) in sites.iter().zip(&before) {
        wait_count(&url, s, b + 3, Duration::from_secs(120), d).await;
    }
    // Each was started twice.
    for (s, _) in &sites {
        wait_serving(d, s, 2).await;
    }
    for dm in daemons {
        dm.stop("-TERM");
    }

    let central = Central::connect(&url, 2).await.unwrap();
    for (s, _) in &sites {
        let store = Store::open_path(&d.join(format!("{s}.db"))).await.unwrap();
        let heads = edge_heads(&store).await;
        assert_eq!(
            central_marks(central.pool(), s).await,
            Some(heads),
            "{s}: the central marks reach the edge's last rows after a clean stop"
        );
        assert_eq!(store.ship_marks().await.unwrap(), heads, "{s}: local marks");
        assert_site_equal(&store, &central, s).await;
        assert!(
            heads.vehicles > 0 && heads.calibrations > 0,
            "{s}: {heads:?}"
        );
        eprintln!("{s}: edge = central, last ids {heads:?}");
        store.close().await;
    }

    // The fleet's view of it.
    let o = read_overview(&central, 7, Duration::from_secs(3600))
        .await
        .unwrap();
    assert_eq!(
        o.bridges
            .iter()
            .map(|b| b.site_id.as_str())
            .collect::<Vec<_>>(),
        ["north-1", "ring_3", "river.2"]
    );
    for b in &o.bridges {
        let n = central_count(&url, &b.site_id).await.unwrap();
        let days: i64 = b.traffic_per_day.iter().map(|d| d.count).sum();
        assert_eq!(
            days, n,
            "{}: the simulated traffic spans less than 7 days",
            b.site_id
        );
        assert_ne!(
            b.ingest_state, "stale",
            "{}: shipped moments ago",
            b.site_id
        );
        assert_eq!(b.backlog_rows, 0);
    }
    central.close().await;

    // `bridgewatch fleet` over HTTP.
    let port = std::net::TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port();
    let mut fleet = Command::new(BIN)
        .args([
            "fleet",
            "--database-url-env",
            URL_ENV,
            "--listen",
            &format!("127.0.0.1:{port}"),
        ])
        .env(URL_ENV, &url)
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    let base = format!("http://127.0.0.1:{port}");
    let t0 = Instant::now();
    let overview: serde_json::Value = loop {
        if let Ok(r) = reqwest::get(format!("{base}/api/v1/fleet")).await
            && let Ok(v) = r.json().await
        {
            break v;
        }
        assert!(
            t0.elapsed() < Duration::from_secs(30),
            "bridgewatch fleet did not answer"
        );
        tokio::time::sleep(Duration::from_millis(200)).await;
    };
    assert_eq!(overview["bridges"].as_array().unwrap().len(), 3);
    let page: serde_json::Value = reqwest::get(format!(
        "{base}/api/v1/sites/river.2/vehicles?order=asc&limit=5"
    ))
    .await
    .unwrap()
    .json()
    .await
    .unwrap();
    let store = Store::open_path(&d.join("river.2.db")).await.unwrap();
    let edge = store
        .list_vehicles(&bridgewatch::store::VehicleQuery {
            limit: 5,
            ..Default::default()
        })
        .await
        .unwrap();
    let ids: Vec<i64> = page["items"]
        .as_array()
        .unwrap()
        .iter()
        .map(|v| v["id"].as_i64().unwrap())
        .collect();
    assert_eq!(
        ids,
        edge.items.iter().map(|v| v.id).collect::<Vec<_>>(),
        "same first page"
    );
    assert!(page["items"][0]["axle_count"].is_u64() && page["next_cursor"].is_string());
    let missing = reqwest::get(format!("{base}/api/v1/sites/nowhere/alarms"))
        .await
        .unwrap();
    assert_eq!(missing.status(), 404);
    let metrics = reqwest::get(format!("{base}/metrics"))
        .await
        .unwrap()
        .text()
        .await
        .unwrap();
    assert!(metrics.contains("bridgewatch_fleet_bridges 3"), "{metrics}");
    assert!(
        metrics.contains("bridgewatch_fleet_backlog_rows{site_id=\"ring_3\"} 0"),
        "{metrics}"
    );
    let _ = fleet.kill();
    let _ = fleet.wait();
}

// ---------------------------------------------------------------------------------------------
// Two edges with one site id; the per-bridge routes and page.

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_second_edge_with_the_same_site_id_is_refused_and_shown() {
    let Some(pg) = postgres::server_or_skip("fleet_postgres") else {
        return;
    };
    let url = pg.url();
    let dir = tempfile::tempdir().unwrap();
    let site = "twin";
    let a = Store::open_path(&dir.path().join("a.db")).await.unwrap();
    let b = Store::open_path(&dir.path().join("b.db")).await.unwrap();
    add_vehicles(&a, 0, 300).await;
    // Edge B holds other vehicles (later times) and an open alarm.
    let rows: Vec<_> = (0..200)
        .map(|i| {
            let mut v = vehicle(i);
            v.time_ns += 40 * 86_400 * NS;
            (v, None)
        })
        .collect();
    b.insert_vehicles(&rows).await.unwrap();
    b.apply_alarm_transition(
        &notice("std_ratio", 1, AlarmStatus::Firing, T0, 2.0),
        |_| vec![],
    )
    .await
    .unwrap();
    let (ia, ib) = (
        a.edge_instance().await.unwrap(),
        b.edge_instance().await.unwrap(),
    );
    assert_ne!(ia, ib, "two databases, two instances");
    assert_eq!(
        a.edge_instance().await.unwrap(),
        ia,
        "the instance id is kept"
    );
    assert_eq!(ia.len(), 32);

    let live = Arc::new(Live::new(Duration::from_secs(30)));
    let (ma, mb) = (Arc::new(Metrics::new()), Arc::new(Metrics::new()));
    let (stop_a, rx) = tokio::sync::watch::channel(false);
    let task_a = bridgewatch::fleet::ship::spawn(
        a.clone(),
        ship_config(&url, site),
        live.clone(),
        ma.clone(),
        rx,
    );
    wait_shipped(&url, &a, site, Duration::from_secs(60)).await;
    let (stop_b, rx) = tokio::sync::watch::channel(false);
    let task_b = bridgewatch::fleet::ship::spawn(
        b.clone(),
        ship_config(&url, site),
        live.clone(),
        mb.clone(),
        rx,
    );
    // B is refused: its failures count up, and the central database names it.
    let central = Central::connect(&url, 2).await.unwrap();
    let t0 = Instant::now();
    loop {
        let text = mb.render(&IngestStatus::default(), None, None, &[]);
        let failures: f64 = text
            .lines()
            .find_map(|l| l.strip_prefix("bridgewatch_ship_failures_total "))
            .unwrap()
            .parse()
            .unwrap();
        let (conflict,): (Option<String>,) =
            sqlx::query_as("SELECT conflict_instance FROM sites WHERE site_id = $1")
                .bind(site)
                .fetch_one(central.pool())
                .await
                .unwrap();
        if failures >= 2.0 && conflict.as_deref() == Some(ib.as_str()) {
            break;
        }
        assert!(t0.elapsed() < Duration::from_secs(30), "B was not refused");
        tokio::time::sleep(Duration::from_millis(200)).await;
    }
    // Nothing of B's arrived; A keeps shipping.
    add_vehicles(&a, 300, 350).await;
    wait_shipped(&url, &a, site, Duration::from_secs(60)).await;
    assert_site_equal(&a, &central, site).await;
    let (owner,): (Option<String>,) =
        sqlx::query_as("SELECT edge_instance FROM sites WHERE site_id = $1")
            .bind(site)
            .fetch_one(central.pool())
            .await
            .unwrap();
    assert_eq!(owner.as_deref(), Some(ia.as_str()));
    // Shipping as B directly gives the specific error.
    let status = bridgewatch::fleet::EdgeStatus::default();
    let err = central
        .ship(&bridgewatch::fleet::Shipment {
            site_id: site,
            edge_instance: &ib,
            site_name: "b",
            vehicles: &b.vehicles_after_id(0, 10).await.unwrap(),
            snapshots: &[],
            alarms: &[],
            alarm_events: &[],
            calibrations: &[],
            active_calibration: None,
            marks: ShipMarks::default(),
            status: &status,
            wall_ns: bridgewatch::model::time::now_ns(),
        })
        .await
        .unwrap_err();
    let msg = err.to_string();
    assert!(
        matches!(err, bridgewatch::fleet::FleetError::SiteConflict { .. })
            && msg.contains("\"twin\"")
            && msg.contains(&ia)
            && msg.contains(&ib),
        "{msg}"
    );

    // The fleet shows it: overview, metrics, the per-bridge routes and page.
    let o = read_overview(&central, 7, Duration::from_secs(300))
        .await
        .unwrap();
    assert_eq!(o.bridges.len(), 1);
    assert_eq!(o.bridges[0].ingest_state, "conflict");
    assert!(
        bridgewatch::fleet::api::render_metrics(&o)
            .contains("bridgewatch_fleet_site_conflict{site_id=\"twin\"} 1")
    );
    let listener = tokio::net::TcpListener::bind("127.0.0.1:0").await.unwrap();
    let base = format!("http://{}", listener.local_addr().unwrap());
    let (stop_http, stopped) = tokio::sync::oneshot::channel::<()>();
    let server = tokio::spawn(bridgewatch::fleet::api::serve(
        listener,
        bridgewatch::fleet::api::FleetState {
            central: central.clone(),
            stale_after: Duration::from_secs(300),
        },
        async move {
            let _ = stopped.await;
        },
    ));
    let page = reqwest::get(format!("{base}/sites/twin")).await.unwrap();
    assert_eq!(page.status(), 200);
    assert!(
        page.headers()["content-type"]
            .to_str()
            .unwrap()
            .starts_with("text/html")
    );
    let html = page.text().await.unwrap();
    assert!(html.contains("/api/v1/sites/") && html.contains("/vehicles?limit="));
    let overview_html = reqwest::get(format!("{base}/"))
        .await
        .unwrap()
        .text()
        .await
        .unwrap();
    assert!(
        overview_html.contains("href=\"/sites/"),
        "the overview links each bridge"
    );
    assert_eq!(
        reqwest::get(format!("{base}/sites/nowhere"))
            .await
            .unwrap()
            .status(),
        404
    );
    let one: serde_json::Value = reqwest::get(format!("{base}/api/v1/sites/twin?days=31"))
        .await
        .unwrap()
        .json()
        .await
        .unwrap();
    assert_eq!(one["site_id"], "twin");
    assert_eq!(one["ingest_state"], "conflict");
    assert_eq!(one["traffic_per_day"].as_array().unwrap().len(), 31);
    let counts: serde_json::Value =
        reqwest::get(format!("{base}/api/v1/sites/twin/vehicles/counts"))
            .await
            .unwrap()
            .json()
            .await
            .unwrap();
    let edge_days = a.counts_per_day(None, None).await.unwrap();
    assert_eq!(counts["total"], 350);
    assert_eq!(
        counts["days"].as_array().unwrap().len(),
        edge_days.len(),
        "{counts}"
    );
    for (c, e) in counts["days"].as_array().unwrap().iter().zip(&edge_days) {
        assert_eq!(
            (c["day"].as_str().unwrap(), c["count"].as_i64().unwrap()),
            (e.day.as_str(), e.count)
        );
    }
    let bad = reqwest::get(format!("{base}/api/v1/fleet?days=32"))
        .await
        .unwrap();
    assert_eq!(bad.status(), 400);
    assert!(bad.text().await.unwrap().contains("vehicles/counts"));

    // The documented release: A is retired, its site id released, B claims it and ships.
    stop_a.send(true).unwrap();
    task_a.await.unwrap();
    sqlx::query("UPDATE sites SET edge_instance = NULL, marks = '{}' WHERE site_id = $1")
        .bind(site)
        .execute(central.pool())
        .await
        .unwrap();
    wait_shipped(&url, &b, site, Duration::from_secs(60)).await;
    stop_b.send(true).unwrap();
    task_b.await.unwrap();
    let all = central_vehicles(&central, site).await;
    assert_eq!(all.len(), 350 + 200, "A's rows stay, B's arrived");
    let o = read_overview(&central, 7, Duration::from_secs(300))
        .await
        .unwrap();
    assert_eq!(o.bridges[0].open_alarm_count, 1, "B's open alarm");
    let _ = stop_http.send(());
    server.await.unwrap().unwrap();
    central.close().await;
}

/// A database made by the version-1 schema gets an exact summary when migration 0002 runs.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn migration_2_backfills_the_summary_of_existing_bridges() {
    let Some(pg) = postgres::server_or_skip("fleet_postgres") else {
        return;
    };
    let pool = PgPool::connect(&pg.url()).await.unwrap();
    sqlx::migrate!("./migrations/postgres")
        .run_to(1, &pool)
        .await
        .unwrap();
    // What a version-1 shipper left: two bridges, vehicles on 40 days, alarms open and closed.
    sqlx::raw_sql(
        "SELECT fleet_ensure_partitions('vehicles', array[1388534400000000000, 1391212800000000000, 1393632000000000000]::bigint[]);
         INSERT INTO sites (site_id, name, first_seen_wall_ns, last_data_ns, ingest)
         VALUES ('old-1', 'one', 0, NULL, '{\"ready\": true}'), ('old-2', 'two', 0, NULL, NULL);
         INSERT INTO vehicles (site_id, time_ns, lane, edge_id, speed_mps, spacings_m, class,
           axle_count, strain_axle_loads_n, strain_gvw_n, strain_reduced_chi2,
           strain_condition_number, strain_regularisation, flags)
         SELECT 'old-1', 1388534400000000000 + k * 3000000000000, 0, k, 20, '{3}', '11', 2,
                '{1,2}', 3, 1, 1, 0, 0
         FROM generate_series(0, 1151) AS k;
         INSERT INTO vehicle_days SELECT site_id, fleet_day(time_ns), count(*) FROM vehicles GROUP BY 1, 2;
         UPDATE sites SET last_data_ns = (SELECT max(time_ns) FROM vehicles) WHERE site_id = 'old-1';
         INSERT INTO alarms (site_id, edge_id, rule, bin, state, labels, annotations, started_ns, updated_ns, resolved_ns)
         VALUES ('old-1', 1, 'a', 0, 'firing', '{}', '{}', 10, 10, NULL),
                ('old-1', 2, 'b', NULL, 'acknowledged', '{}', '{}', 5, 5, NULL),
                ('old-1', 3, 'c', 1, 'resolved', '{}', '{}', 1, 2, 2),
                ('old-2', 4, 'd', 2, 'resolved', '{}', '{}', 1, 2, 2);",
    )
    .execute(&pool)
    .await
    .unwrap();
    pool.close().await;
    let central = Central::connect(&pg.url(), 2).await.unwrap();
    let o = read_overview(&central, TRAFFIC_WINDOW_DAYS, Duration::from_secs(300))
        .await
        .unwrap();
    let b1 = &o.bridges[0];
    // 1,152 vehicles every 50 min from 2014-01-01: 28.8 a day, the last at 959 h 10 min, on
    // day 39 (2014-02-09); the window is days 9..=39.
    let last = 1_388_534_400 * NS + 1151 * 3000 * NS;
    assert_eq!(b1.last_data_ns, Some(last));
    let per_day = |day: i64| {
        // Vehicles k with floor(k·3000 s / 86400 s) = day.
        (0..1152i64).filter(|k| k * 3000 / 86_400 == day).count() as i64
    };
    let end = 1151 * 3000 / 86_400;
    assert_eq!(end, 39);
    let expected: Vec<(String, i64)> = (end - 30..=end)
        .map(|d| {
            (
                bridgewatch::model::time::rfc3339(1_388_534_400 * NS + d * 86_400 * NS)[..10]
                    .to_string(),
                per_day(d),
            )
        })
        .collect();
    let got: Vec<(String, i64)> = b1
        .traffic_per_day
        .iter()
        .map(|d| (d.day.clone(), d.count))
        .collect();
    assert_eq!(got, expected);
    assert_eq!(got[0].0, "2014-01-10");
    assert_eq!(got[30].0, "2014-02-09");
    assert!(got.iter().all(|d| d.1 == 28 || d.1 == 29), "{got:?}");
    assert_eq!(
        b1.open_alarms
            .iter()
            .map(|a| (a.rule.as_str(), a.bin, a.started_ns))
            .collect::<Vec<_>>(),
        [("b", None, 5), ("a", Some(0), 10)]
    );
    assert_eq!(b1.open_alarm_count, 2);
    assert_eq!(b1.ingest, serde_json::json!({"ready": true}));
    let b2 = &o.bridges[1];
    assert_eq!(b2.site_id, "old-2");
    assert!(b2.traffic_per_day.is_empty() && b2.open_alarms.is_empty() && b2.last_data.is_none());
    central.close().await;
}

/// The vehicles' two insert paths (plain when no key of the batch is stored, `ON CONFLICT`
/// otherwise) store exactly the new keys, and the per-day rollup and the summary count exactly
/// those: interleaved times without a shared key, a half-stored batch, a repeated batch, and a
/// batch holding one new key twice.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn overlapping_batches_insert_exactly_their_new_keys() {
    let Some(pg) = postgres::server_or_skip("fleet_postgres") else {
        return;
    };
    let central = Central::connect(&pg.url(), 2).await.unwrap();
    let status = bridgewatch::fleet::EdgeStatus::default();
    let rows = |ids: &[i64]| -> Vec<VehicleRow> {
        ids.iter()
            .map(|&i| VehicleRow {
                id: i + 1,
                record: vehicle(i),
                selfcal_factor: None,
            })
            .collect()
    };
    let ship = |v: Vec<VehicleRow>| {
        let central = central.clone();
        let status = status.clone();
        async move {
            central
                .ship(&bridgewatch::fleet::Shipment {
                    site_id: "paths",
                    edge_instance: "one",
                    site_name: "paths",
                    vehicles: &v,
                    snapshots: &[],
                    alarms: &[],
                    alarm_events: &[],
                    calibrations: &[],
                    active_calibration: None,
                    marks: ShipMarks::default(),
                    status: &status,
                    wall_ns: bridgewatch::model::time::now_ns(),
                })
                .await
                .unwrap()
                .vehicles
        }
    };
    let even: Vec<i64> = (0..200).step_by(2).collect();
    let odd: Vec<i64> = (1..200).step_by(2).collect();
    let half: Vec<i64> = (150..250).collect();
    assert_eq!(ship(rows(&even)).await, 100, "a fresh batch");
    assert_eq!(ship(rows(&odd)).await, 100, "same time span, no shared key");
    assert_eq!(ship(rows(&half)).await, 50, "150..200 stored, 200..250 new");
    assert_eq!(ship(rows(&half)).await, 0, "all stored");
    assert_eq!(ship(rows(&[300, 300, 301])).await, 2, "one new key twice");
    let pool = central.pool();
    let (n, distinct): (i64, i64) = sqlx::query_as(
        "SELECT count(*), count(DISTINCT (time_ns, lane)) FROM vehicles WHERE site_id = 'paths'",
    )
    .fetch_one(pool)
    .await
    .unwrap();
    assert_eq!((n, distinct), (252, 252));
    let by_day: Vec<(String, i64)> = sqlx::query_as(
        "SELECT fleet_day(time_ns)::text, count(*) FROM vehicles WHERE site_id = 'paths' \
         GROUP BY 1 ORDER BY 1",
    )
    .fetch_all(pool)
    .await
    .unwrap();
    let rollup: Vec<(String, i64)> = sqlx::query_as(
        "SELECT day::text, vehicles FROM vehicle_days WHERE site_id = 'paths' ORDER BY day",
    )
    .fetch_all(pool)
    .await
    .unwrap();
    assert_eq!(rollup, by_day);
    // i ≤ 301 at 10 s steps from 2014-01-31T23:00Z: all within that day's last hour.
    assert_eq!(by_day, [("2014-01-31".to_string(), 252)]);
    let o = read_overview(&central, 1, Duration::from_secs(300))
        .await
        .unwrap();
    assert_eq!(o.bridges[0].traffic_per_day[0].count, 252, "the summary");
    central.close().await;
}
