//! The central PostgreSQL of a fleet: its schema (`migrations/postgres/`), the one transaction
//! that ships a batch of one bridge's rows, and the reads `bridgewatch fleet` serves.
//!
//! Writes are idempotent by (site id, natural key): vehicles by (site, time, lane), snapshots by
//! (site, time), alarms by (site, rule, bin, start), alarm transitions by (alarm, state, time),
//! calibrations by (site, version). A shipment and the site's new marks commit together, so the
//! central marks never claim rows the database does not hold. The same transaction recomputes
//! the bridge's overview summary (`fleet_refresh_summary`, migration 0002), so the overview is
//! exactly what the base tables say after every commit. A site id belongs to the edge instance
//! that shipped it first; a shipment from another instance is refused (`FleetError::SiteConflict`)
//! and recorded, so two edges configured with one site id never interleave.
//!
//! Vehicles take one of two statements: when none of the batch's keys is in the table yet (the
//! normal case, a backlog of new rows) a plain `INSERT … SELECT FROM UNNEST`, about twice as
//! cheap for the server as the `ON CONFLICT DO NOTHING` form, which re-shipped batches take.

use serde::Serialize;
use sqlx::postgres::{PgConnectOptions, PgPool, PgPoolOptions};
use sqlx::{Postgres, Transaction};
use std::str::FromStr;
use std::time::Duration;

use super::FleetError;
use crate::store::{
    AlarmEventRow, AlarmRow, CalibrationRow, IndicatorSnapshotRow, ShipBacklog, ShipMarks,
    VehicleRow,
};

/// A handle on the central database (a pool; cheap to clone).
#[derive(Debug, Clone)]
pub struct Central {
    pool: PgPool,
}

/// The edge's state reported with each shipment.
#[derive(Debug, Clone, Default, Serialize)]
pub struct EdgeStatus {
    /// The edge's ingest status (its `/status` `ingest` object).
    pub ingest: serde_json::Value,
    pub last_block_ns: Option<i64>,
    /// Rows the edge still holds unshipped after this shipment.
    pub backlog: ShipBacklog,
}

/// One bridge's rows to ship, in local id order per stream, and the marks they bring the site
/// to.
#[derive(Debug, Clone, Copy)]
pub struct Shipment<'a> {
    pub site_id: &'a str,
    /// The edge's instance id (`Store::edge_instance`): a site id is shipped by one instance.
    pub edge_instance: &'a str,
    pub site_name: &'a str,
    pub vehicles: &'a [VehicleRow],
    pub snapshots: &'a [IndicatorSnapshotRow],
    /// The alarm rows: every open alarm and every alarm a shipped transition belongs to.
    pub alarms: &'a [AlarmRow],
    pub alarm_events: &'a [AlarmEventRow],
    pub calibrations: &'a [CalibrationRow],
    pub active_calibration: Option<i64>,
    pub marks: ShipMarks,
    pub status: &'a EdgeStatus,
    pub wall_ns: i64,
}

/// How many rows a shipment really inserted (the rest were already there).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize)]
pub struct ShipCounts {
    pub vehicles: u64,
    pub snapshots: u64,
    pub alarm_events: u64,
}

/// A float array as a PostgreSQL array literal: Rust prints the shortest text that reads back
/// to the same f64, and PostgreSQL reads `NaN`, `Infinity` and `-Infinity`.
fn pg_array(v: &[f64]) -> String {
    let mut s = String::with_capacity(2 + v.len() * 12);
    s.push('{');
    for (i, x) in v.iter().enumerate() {
        if i > 0 {
            s.push(',');
        }
        if x.is_nan() {
            s.push_str("NaN");
        } else if x.is_infinite() {
            s.push_str(if *x > 0.0 { "Infinity" } else { "-Infinity" });
        } else {
            s.push_str(&x.to_string());
        }
    }
    s.push('}');
    s
}

impl Central {
    /// Connects to `url` (a `postgres://` connection string) and applies the central migrations.
    pub async fn connect(url: &str, max_connections: u32) -> Result<Central, FleetError> {
        let opts = PgConnectOptions::from_str(url)
            .map_err(|e| FleetError::BadUrl(e.to_string()))?
            .application_name("bridgewatch");
        let pool = PgPoolOptions::new()
            .max_connections(max_connections.max(1))
            .acquire_timeout(Duration::from_secs(5))
            .idle_timeout(Some(Duration::from_secs(300)))
            .connect_with(opts)
            .await?;
        sqlx::migrate!("./migrations/postgres").run(&pool).await?;
        Ok(Central { pool })
    }

    pub fn pool(&self) -> &PgPool {
        &self.pool
    }

    pub async fn close(&self) {
        self.pool.close().await;
    }

    /// The marks the central database holds for `site_id` (`None`: the site is new here).
    pub async fn site_marks(&self, site_id: &str) -> Result<Option<ShipMarks>, FleetError> {
        let row: Option<(serde_json::Value,)> =
            sqlx::query_as("SELECT marks FROM sites WHERE site_id = $1")
                .bind(site_id)
                .fetch_optional(&self.pool)
                .await?;
        Ok(row.map(|(m,)| serde_json::from_value(m).unwrap_or_default()))
    }

    /// Creates the monthly partitions `table` needs for rows at `times`.
    async fn ensure_partitions(&self, table: &str, mut times: Vec<i64>) -> Result<(), FleetError> {
        // One time per UTC day is enough to name every month (a batch spans a few days).
        const DAY_NS: i64 = 86_400_000_000_000;
        for t in &mut times {
            *t = t.div_euclid(DAY_NS) * DAY_NS;
        }
        times.sort_unstable();
        times.dedup();
        if times.is_empty() {
            return Ok(());
        }
        let _: (i32,) = sqlx::query_as("SELECT fleet_ensure_partitions($1, $2)")
            .bind(table)
            .bind(times)
            .fetch_one(&self.pool)
            .await?;
        Ok(())
    }

    /// Ships one batch in ONE transaction, with the site's marks and status.
    pub async fn ship(&self, s: &Shipment<'_>) -> Result<ShipCounts, FleetError> {
        // Partitions first, in their own short statements: creating one locks the parent table,
        // which must not be held for a whole shipment (other bridges insert meanwhile).
        self.ensure_partitions(
            "vehicles",
            s.vehicles.iter().map(|v| v.record.time_ns).collect(),
        )
        .await?;
        self.ensure_partitions(
            "indicator_snapshots",
            s.snapshots.iter().map(|v| v.time_ns).collect(),
        )
        .await?;
        let mut tx = self.pool.begin().await?;
        // The site row, locked: shipments of one site are serialised.
        sqlx::query(
            "INSERT INTO sites (site_id, name, first_seen_wall_ns) VALUES ($1, $2, $3) \
             ON CONFLICT (site_id) DO NOTHING",
        )
        .bind(s.site_id)
        .bind(s.site_name)
        .bind(s.wall_ns)
        .execute(&mut *tx)
        .await?;
        let (owner,): (Option<String>,) =
            sqlx::query_as("SELECT edge_instance FROM sites WHERE site_id = $1 FOR UPDATE")
                .bind(s.site_id)
                .fetch_one(&mut *tx)
                .await?;
        match owner {
            Some(o) if o != s.edge_instance => {
                tx.rollback().await?;
                sqlx::query(
                    "UPDATE sites SET conflict_instance = $2, conflict_wall_ns = $3 \
                     WHERE site_id = $1",
                )
                .bind(s.site_id)
                .bind(s.edge_instance)
                .bind(s.wall_ns)
                .execute(&self.pool)
                .await?;
                return Err(FleetError::SiteConflict {
                    site_id: s.site_id.to_string(),
                    owner: o,
                    instance: s.edge_instance.to_string(),
                });
            }
            _ => {}
        }
        sqlx::query("UPDATE sites SET name = $2, edge_instance = $3 WHERE site_id = $1")
            .bind(s.site_id)
            .bind(s.site_name)
            .bind(s.edge_instance)
            .execute(&mut *tx)
            .await?;
        let mut counts = ShipCounts::default();
        for c in s.calibrations {
            sqlx::query(
                "INSERT INTO calibrations (site_id, version, created_ns, label, metadata, data, \
                 active) VALUES ($1, $2, $3, $4, $5, $6, false) ON CONFLICT DO NOTHING",
            )
            .bind(s.site_id)
            .bind(c.id)
            .bind(c.created_ns)
            .bind(&c.label)
            .bind(&c.metadata)
            .bind(&c.data)
            .execute(&mut *tx)
            .await?;
        }
        sqlx::query(
            "UPDATE calibrations SET active = (version IS NOT DISTINCT FROM $2) \
             WHERE site_id = $1 AND active IS DISTINCT FROM (version IS NOT DISTINCT FROM $2)",
        )
        .bind(s.site_id)
        .bind(s.active_calibration)
        .execute(&mut *tx)
        .await?;
        counts.alarm_events = ship_alarms(&mut tx, s).await?;
        counts.snapshots = ship_snapshots(&mut tx, s).await?;
        counts.vehicles = ship_vehicles(&mut tx, s).await?;
        let last_vehicle = s.vehicles.iter().map(|v| v.record.time_ns).max();
        sqlx::query(
            "UPDATE sites SET marks = $2, last_ship_wall_ns = $3, \
             last_data_ns = greatest(last_data_ns, $4), last_block_ns = $5, ingest = $6, \
             backlog_rows = $7, backlog = $8, active_calibration = $9 WHERE site_id = $1",
        )
        .bind(s.site_id)
        .bind(serde_json::to_value(s.marks)?)
        .bind(s.wall_ns)
        .bind(last_vehicle)
        .bind(s.status.last_block_ns)
        .bind(&s.status.ingest)
        .bind(s.status.backlog.total())
        .bind(serde_json::to_value(s.status.backlog)?)
        .bind(s.active_calibration)
        .execute(&mut *tx)
        .await?;
        sqlx::query("SELECT fleet_refresh_summary($1)")
            .bind(s.site_id)
            .execute(&mut *tx)
            .await?;
        tx.commit().await?;
        Ok(counts)
    }
}

async fn ship_alarms(
    tx: &mut Transaction<'static, Postgres>,
    s: &Shipment<'_>,
) -> Result<u64, FleetError> {
    let mut central_id = std::collections::HashMap::new();
    for a in s.alarms {
        let (id,): (i64,) = sqlx::query_as(
            "INSERT INTO alarms (site_id, edge_id, rule, bin, state, value, threshold, labels, \
             annotations, started_ns, updated_ns, resolved_ns, acked_ns, acked_by) \
             VALUES ($1, $2, $3, $4, $5, $6, $7, $8, $9, $10, $11, $12, $13, $14) \
             ON CONFLICT (site_id, rule, (coalesce(bin, -1)), started_ns) DO UPDATE SET \
             edge_id = EXCLUDED.edge_id, state = EXCLUDED.state, value = EXCLUDED.value, \
             threshold = EXCLUDED.threshold, labels = EXCLUDED.labels, \
             annotations = EXCLUDED.annotations, updated_ns = EXCLUDED.updated_ns, \
             resolved_ns = EXCLUDED.resolved_ns, acked_ns = EXCLUDED.acked_ns, \
             acked_by = EXCLUDED.acked_by RETURNING id",
        )
        .bind(s.site_id)
        .bind(a.id)
        .bind(&a.rule)
        .bind(a.bin.map(|b| b as i32))
        .bind(a.state.as_str())
        .bind(a.value)
        .bind(a.threshold)
        .bind(serde_json::to_value(&a.labels)?)
        .bind(serde_json::to_value(&a.annotations)?)
        .bind(a.started_ns)
        .bind(a.updated_ns)
        .bind(a.resolved_ns)
        .bind(a.acked_ns)
        .bind(a.acked_by.as_deref())
        .fetch_one(&mut **tx)
        .await?;
        central_id.insert(a.id, id);
    }
    let mut inserted = 0;
    for e in s.alarm_events {
        let Some(alarm) = central_id.get(&e.alarm_id) else {
            return Err(FleetError::Inconsistent(format!(
                "alarm transition {} belongs to alarm {}, which was not in the shipment",
                e.id, e.alarm_id
            )));
        };
        inserted += sqlx::query(
            "INSERT INTO alarm_events (alarm_id, site_id, edge_id, state, at_ns, value, by) \
             VALUES ($1, $2, $3, $4, $5, $6, $7) ON CONFLICT DO NOTHING",
        )
        .bind(alarm)
        .bind(s.site_id)
        .bind(e.id)
        .bind(&e.state)
        .bind(e.at_ns)
        .bind(e.value)
        .bind(e.by.as_deref())
        .execute(&mut **tx)
        .await?
        .rows_affected();
    }
    Ok(inserted)
}

async fn ship_snapshots(
    tx: &mut Transaction<'static, Postgres>,
    s: &Shipment<'_>,
) -> Result<u64, FleetError> {
    if s.snapshots.is_empty() {
        return Ok(0);
    }
    let times: Vec<i64> = s.snapshots.iter().map(|x| x.time_ns).collect();
    let ids: Vec<i64> = s.snapshots.iter().map(|x| x.id).collect();
    let data: Vec<serde_json::Value> = s.snapshots.iter().map(|x| x.data.clone()).collect();
    let n = sqlx::query(
        "INSERT INTO indicator_snapshots (site_id, time_ns, edge_id, data) \
         SELECT $1, u.t, u.id, u.d FROM UNNEST($2::int8[], $3::int8[], $4::jsonb[]) AS u(t, id, d) \
         ON CONFLICT DO NOTHING",
    )
    .bind(s.site_id)
    .bind(&times)
    .bind(&ids)
    .bind(&data)
    .execute(&mut **tx)
    .await?
    .rows_affected();
    if let Some(newest) = s.snapshots.iter().max_by_key(|x| x.time_ns) {
        sqlx::query(
            "UPDATE sites SET latest_snapshot_ns = $2, latest_snapshot = $3, indicator_states = $4 \
             WHERE site_id = $1 AND (latest_snapshot_ns IS NULL OR latest_snapshot_ns <= $2)",
        )
        .bind(s.site_id)
        .bind(newest.time_ns)
        .bind(&newest.data)
        .bind(indicator_states(&newest.data))
        .execute(&mut **tx)
        .await?;
    }
    Ok(n)
}

/// Vehicles as one `INSERT … SELECT FROM UNNEST(arrays)` (no bound-parameter limit, one round
/// trip per batch), and in the same statement the per-day counts of the rows really inserted.
async fn ship_vehicles(
    tx: &mut Transaction<'static, Postgres>,
    s: &Shipment<'_>,
) -> Result<u64, FleetError> {
    if s.vehicles.is_empty() {
        return Ok(0);
    }
    let n = s.vehicles.len();
    let mut t = Vec::with_capacity(n);
    let mut lane = Vec::with_capacity(n);
    let mut edge = Vec::with_capacity(n);
    let mut speed = Vec::with_capacity(n);
    let mut spacings = Vec::with_capacity(n);
    let mut class = Vec::with_capacity(n);
    let mut axles = Vec::with_capacity(n);
    let mut temp: Vec<Option<f64>> = Vec::with_capacity(n);
    let mut sl = Vec::with_capacity(n);
    let mut sg = Vec::with_capacity(n);
    let mut sc = Vec::with_capacity(n);
    let mut scn = Vec::with_capacity(n);
    let mut sr = Vec::with_capacity(n);
    let mut al: Vec<Option<String>> = Vec::with_capacity(n);
    let mut ag: Vec<Option<f64>> = Vec::with_capacity(n);
    let mut ac: Vec<Option<f64>> = Vec::with_capacity(n);
    let mut acn: Vec<Option<f64>> = Vec::with_capacity(n);
    let mut ar: Vec<Option<f64>> = Vec::with_capacity(n);
    let mut fv: Vec<Option<f64>> = Vec::with_capacity(n);
    let mut flags = Vec::with_capacity(n);
    let mut truth: Vec<Option<i64>> = Vec::with_capacity(n);
    for v in s.vehicles {
        let r = &v.record;
        t.push(r.time_ns);
        lane.push(i16::from(r.lane));
        edge.push(v.id);
        speed.push(r.speed_mps);
        spacings.push(pg_array(&r.spacings_m));
        class.push(r.class.clone());
        axles.push(r.axle_count() as i16);
        temp.push(r.temperature_c);
        sl.push(pg_array(&r.strain.axle_loads_n));
        sg.push(r.strain.gvw_n);
        sc.push(r.strain.reduced_chi2);
        scn.push(r.strain.condition_number);
        sr.push(r.strain.regularisation);
        let a = r.acceleration.as_ref();
        al.push(a.map(|a| pg_array(&a.axle_loads_n)));
        ag.push(a.map(|a| a.gvw_n));
        ac.push(a.map(|a| a.reduced_chi2));
        acn.push(a.map(|a| a.condition_number));
        ar.push(a.map(|a| a.regularisation));
        fv.push(r.free_vibration_hz);
        flags.push(i64::from(r.flags.0));
        truth.push(r.truth_id.map(|x| x as i64));
    }
    let fresh = none_stored(tx, s.site_id, &t, &lane).await?;
    let sql = if fresh {
        VEHICLES_INSERT
    } else {
        VEHICLES_UPSERT
    };
    let (inserted,): (Option<i64>,) = sqlx::query_as(sql)
        .bind(s.site_id)
        .bind(&t)
        .bind(&lane)
        .bind(&edge)
        .bind(&speed)
        .bind(&spacings)
        .bind(&class)
        .bind(&axles)
        .bind(&temp)
        .bind(&sl)
        .bind(&sg)
        .bind(&sc)
        .bind(&scn)
        .bind(&sr)
        .bind(&al)
        .bind(&ag)
        .bind(&ac)
        .bind(&acn)
        .bind(&ar)
        .bind(&fv)
        .bind(&flags)
        .bind(&truth)
        .fetch_one(&mut **tx)
        .await?;
    Ok(inserted.unwrap_or(0) as u64)
}

/// True when none of the batch's (time, lane) keys is stored for the site yet, and the batch
/// holds no key twice: then the plain insert cannot conflict. Runs under the site's row lock,
/// so no other shipment of the site can insert in between. First one index range probe (is
/// anything stored in the batch's time span?); only if so, a probe per key.
async fn none_stored(
    tx: &mut Transaction<'static, Postgres>,
    site: &str,
    t: &[i64],
    lane: &[i16],
) -> Result<bool, FleetError> {
    let mut keys: Vec<(i64, i16)> = t.iter().copied().zip(lane.iter().copied()).collect();
    keys.sort_unstable();
    if keys.windows(2).any(|w| w[0] == w[1]) {
        return Ok(false);
    }
    let (lo, hi) = (keys[0].0, keys[keys.len() - 1].0);
    let (any,): (bool,) = sqlx::query_as(
        "SELECT EXISTS (SELECT 1 FROM vehicles WHERE site_id = $1 AND time_ns >= $2 \
         AND time_ns <= $3)",
    )
    .bind(site)
    .bind(lo)
    .bind(hi)
    .fetch_one(&mut **tx)
    .await?;
    if !any {
        return Ok(true);
    }
    let (hits,): (bool,) = sqlx::query_as(
        "SELECT EXISTS (SELECT 1 FROM UNNEST($2::int8[], $3::int2[]) AS u(t, lane) \
         JOIN vehicles v ON v.site_id = $1 AND v.time_ns = u.t AND v.lane = u.lane)",
    )
    .bind(site)
    .bind(t)
    .bind(lane)
    .fetch_one(&mut **tx)
    .await?;
    Ok(!hits)
}

/// The vehicles' insert and, in the same statement, the per-day counts of the rows inserted.
/// `{conflict}` is empty or `ON CONFLICT DO NOTHING`.
macro_rules! vehicles_sql {
    ($conflict:literal) => {
        concat!(
            "WITH ins AS (\
           INSERT INTO vehicles (site_id, time_ns, lane, edge_id, speed_mps, spacings_m, class, \
             axle_count, temperature_c, strain_axle_loads_n, strain_gvw_n, strain_reduced_chi2, \
             strain_condition_number, strain_regularisation, acc_axle_loads_n, acc_gvw_n, \
             acc_reduced_chi2, acc_condition_number, acc_regularisation, free_vibration_hz, \
             flags, truth_id) \
           SELECT $1, u.t, u.lane, u.edge, u.speed, u.spacings::float8[], u.class, u.axles, \
             u.temp, u.sl::float8[], u.sg, u.sc, u.scn, u.sr, u.al::float8[], u.ag, u.ac, \
             u.acn, u.ar, u.fv, u.flags, u.truth \
           FROM UNNEST($2::int8[], $3::int2[], $4::int8[], $5::float8[], $6::text[], \
             $7::text[], $8::int2[], $9::float8[], $10::text[], $11::float8[], $12::float8[], \
             $13::float8[], $14::float8[], $15::text[], $16::float8[], $17::float8[], \
             $18::float8[], $19::float8[], $20::float8[], $21::int8[], $22::int8[]) \
             AS u(t, lane, edge, speed, spacings, class, axles, temp, sl, sg, sc, scn, sr, al, \
                  ag, ac, acn, ar, fv, flags, truth) ",
            $conflict,
            " RETURNING time_ns), \
         days AS (\
           INSERT INTO vehicle_days (site_id, day, vehicles) \
           SELECT $1, fleet_day(time_ns), count(*) FROM ins GROUP BY 2 \
           ON CONFLICT (site_id, day) DO UPDATE \
             SET vehicles = vehicle_days.vehicles + EXCLUDED.vehicles) \
         SELECT count(*) FROM ins"
        )
    };
}
const VEHICLES_INSERT: &str = vehicles_sql!("");
const VEHICLES_UPSERT: &str = vehicles_sql!("ON CONFLICT DO NOTHING");

/// The overview's digest of an indicator snapshot (`monitor::IndicatorSnapshot` as JSON): its
/// phase and, per statistic and temperature bin, the bounds, whether the baseline is frozen and
/// the two headline indicators — a few hundred bytes instead of the snapshot's histograms.
pub fn indicator_states(snapshot: &serde_json::Value) -> serde_json::Value {
    use serde_json::{Value, json};
    let mut bins = Vec::new();
    for st in snapshot["statistics"].as_array().into_iter().flatten() {
        for b in st["bins"].as_array().into_iter().flatten() {
            bins.push(json!({
                "statistic": st["statistic"],
                "unit": st["unit"],
                "bin": b["bin"],
                "lower_c": b["lower_c"],
                "upper_c": b["upper_c"],
                "baseline_frozen": b["baseline_frozen"],
                "mean_shift_sigma": b.get("mean_shift_sigma").cloned().unwrap_or(Value::Null),
                "std_ratio": b.get("std_ratio").cloned().unwrap_or(Value::Null),
            }));
        }
    }
    json!({ "at_ns": snapshot["at_ns"], "phase": snapshot["phase"], "bins": bins })
}

#[cfg(test)]
mod tests {
    use super::pg_array;

    #[test]
    fn float_arrays_become_postgres_literals_that_keep_every_bit() {
        assert_eq!(pg_array(&[]), "{}");
        assert_eq!(
            pg_array(&[1.5, f64::NAN, f64::INFINITY, -f64::INFINITY, -0.25]),
            "{1.5,NaN,Infinity,-Infinity,-0.25}"
        );
        // Shortest round-trip text: reading it back gives the same bits.
        let x = 0.1 + 0.2;
        let s = pg_array(&[x]);
        let back: f64 = s.trim_matches(|c| c == '{' || c == '}').parse().unwrap();
        assert_eq!(back.to_bits(), x.to_bits());
    }
}
