//! `bridgewatch fleet`: the HTTP API, the overview page and the Prometheus metrics of a fleet,
//! read from the central PostgreSQL (never from an edge).
//!
//! The per-bridge routes answer in the edge API's JSON shapes (`VehiclePage`, `AlarmList`,
//! the indicator history), with the edge's row ids as `id`, so a client written for one bridge
//! reads the fleet's copy of it. What the fleet serves that an edge does not: the overview of
//! every bridge (and a page per bridge) and the fleet metrics (bridges stale, backlog per bridge,
//! site-id conflicts). The overview reads one `sites` row per bridge — the summary each
//! shipment keeps (migration 0002) — and copies its JSON parts into the response as they are,
//! which is what keeps 1,000 bridges well under the 200 ms target (docs/fleet.md). What it does not
//! serve: event signals and analysis (they stay at the edge), rejected events, live status
//! beyond what the edge reported at its last shipment, and every state-changing command
//! (acknowledge, calibrate: those belong to the bridge's own daemon, which ships the result).

use std::sync::Arc;
use std::time::Duration;

use axum::Json;
use axum::Router;
use axum::extract::State;
use axum::http::header;
use axum::response::{Html, IntoResponse, Response};
use axum::routing::get;
use serde::{Deserialize, Serialize};
use sqlx::Row;

use super::central::Central;
use crate::api::error::ApiError;
use crate::api::extract::{ApiPath, ApiQuery, time_range};
use crate::api::routes::alarms::{AlarmList, AlarmsParams};
use crate::api::routes::indicators::History;
use crate::api::routes::vehicles::{RangeParams, VehiclePage, VehicleView, check_limit};
use crate::model::{VehicleRecord, WarningFlags, WeighResult};
use crate::store::{AlarmFilter, AlarmRow, AlarmStatus, Cursor, IndicatorSnapshotRow, VehicleRow};

/// What the fleet API needs.
#[derive(Clone)]
pub struct FleetState {
    pub central: Central,
    /// A bridge whose last shipment is older than this (wall clock) is stale.
    pub stale_after: Duration,
}

fn internal(e: impl std::fmt::Display) -> ApiError {
    ApiError::Internal(format!("central database: {e}"))
}

/// The router: `/api/v1/fleet`, `/api/v1/sites/{site}/…`, `/metrics` and the page at `/`.
pub fn router(state: FleetState) -> Router {
    Router::new()
        .route("/", get(page))
        .route(
            "/api/v1/health",
            get(|| async { Json(serde_json::json!({"status": "ok"})) }),
        )
        .route("/api/v1/fleet", get(overview))
        .route("/sites/{site}", get(site_page))
        .route("/api/v1/sites/{site}", get(bridge))
        .route("/api/v1/sites/{site}/vehicles/counts", get(counts))
        .route("/api/v1/sites/{site}/vehicles", get(vehicles))
        .route("/api/v1/sites/{site}/alarms", get(alarms))
        .route("/api/v1/sites/{site}/indicators", get(indicators))
        .route("/api/v1/sites/{site}/indicators/history", get(history))
        .route("/metrics", get(metrics))
        .with_state(Arc::new(state))
}

/// Days of traffic the summary keeps per bridge (`fleet_traffic_window()`, migration 0002):
/// the overview's `days` is at most this; `/api/v1/sites/{id}/vehicles/counts` reads longer
/// spans from `vehicle_days`.
pub const TRAFFIC_WINDOW_DAYS: u32 = 31;

/// One bridge in the overview (what `GET /api/v1/fleet` lists and `GET /api/v1/sites/{id}`
/// answers).
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct BridgeOverview {
    pub site_id: String,
    pub name: String,
    /// Newest vehicle shipped (data time), ns and RFC 3339.
    pub last_data_ns: Option<i64>,
    pub last_data: Option<String>,
    /// Wall clock of the last shipment the bridge committed.
    pub last_ship_wall_ns: Option<i64>,
    pub seconds_since_ship: Option<f64>,
    /// `ok`; `conflict` (within `stale_after`, another edge tried to ship under this site id
    /// and was refused); `stale` (no shipment for `stale_after`); `not_ready` (the edge says
    /// its source is not delivering).
    pub ingest_state: String,
    /// The edge's ingest status at its last shipment.
    pub ingest: serde_json::Value,
    /// Rows the edge still held unshipped at its last shipment.
    pub backlog_rows: i64,
    pub open_alarm_count: i64,
    pub open_alarms: Vec<OpenAlarm>,
    /// Per-statistic, per-bin indicator states of the newest snapshot.
    pub indicators: serde_json::Value,
    /// Vehicles per UTC day, the `days` days up to the bridge's last data (zero-count days
    /// included), oldest first.
    pub traffic_per_day: Vec<DayTraffic>,
}

#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct OpenAlarm {
    pub rule: String,
    pub bin: Option<i64>,
    pub state: String,
    pub started_ns: i64,
}

#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct DayTraffic {
    pub day: String,
    pub count: i64,
}

#[derive(Debug, Serialize, Deserialize)]
pub struct Overview {
    pub generated_wall_ns: i64,
    pub bridges: Vec<BridgeOverview>,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct OverviewParams {
    pub days: Option<u32>,
}

/// The overview query: one row per bridge, all from `sites` — the summary the shipments keep
/// (`fleet_refresh_summary`), its JSON parts already as text. `$1`: days of traffic (≤ the
/// window), `$2`: one site id or NULL for all.
pub const OVERVIEW_SQL: &str = "SELECT site_id, name, last_data_ns, last_ship_wall_ns, \
     ingest_json, ingest -> 'ready' = 'false'::jsonb AS not_ready, backlog_rows, \
     open_alarm_count, open_alarms_json, indicators_json, \
     traffic_end_day - date '1970-01-01' AS end_day, \
     traffic_counts[greatest(1, cardinality(traffic_counts) - $1 + 1):] AS traffic, \
     conflict_wall_ns \
     FROM sites WHERE ($2::text IS NULL OR site_id = $2) ORDER BY site_id";

/// One `sites` row as the overview reads it.
#[derive(Debug, sqlx::FromRow)]
struct SummaryRow {
    site_id: String,
    name: String,
    last_data_ns: Option<i64>,
    last_ship_wall_ns: Option<i64>,
    ingest_json: Option<String>,
    not_ready: Option<bool>,
    backlog_rows: i64,
    open_alarm_count: i32,
    open_alarms_json: String,
    indicators_json: Option<String>,
    end_day: Option<i32>,
    traffic: Vec<i64>,
    conflict_wall_ns: Option<i64>,
}

impl SummaryRow {
    fn ingest_state(&self, now: i64, stale_after: Duration) -> (&'static str, Option<f64>) {
        let horizon = stale_after.as_secs_f64();
        let since = self.last_ship_wall_ns.map(|t| (now - t) as f64 / 1e9);
        let state = if self
            .conflict_wall_ns
            .is_some_and(|c| (now - c) as f64 / 1e9 <= horizon)
        {
            "conflict"
        } else if since.is_none_or(|s| s > horizon) {
            "stale"
        } else if self.not_ready == Some(true) {
            "not_ready"
        } else {
            "ok"
        };
        (state, since)
    }

    /// Appends this bridge as a JSON object (the `BridgeOverview` shape): the summary's JSON
    /// parts are copied as they are, so the cost is a copy, not a parse and a re-encode.
    fn write_json(&self, out: &mut Vec<u8>, now: i64, stale_after: Duration) {
        use std::io::Write as _;
        fn opt_i64(out: &mut Vec<u8>, v: Option<i64>) {
            match v {
                Some(v) => {
                    let _ = write!(out, "{v}");
                }
                None => out.extend_from_slice(b"null"),
            }
        }
        let (state, since) = self.ingest_state(now, stale_after);
        out.extend_from_slice(b"{\"site_id\":");
        let _ = serde_json::to_writer(&mut *out, &self.site_id);
        out.extend_from_slice(b",\"name\":");
        let _ = serde_json::to_writer(&mut *out, &self.name);
        out.extend_from_slice(b",\"last_data_ns\":");
        opt_i64(out, self.last_data_ns);
        out.extend_from_slice(b",\"last_data\":");
        match self.last_data_ns {
            Some(t) => {
                let _ = write!(out, "\"{}\"", crate::model::time::rfc3339(t));
            }
            None => out.extend_from_slice(b"null"),
        }
        out.extend_from_slice(b",\"last_ship_wall_ns\":");
        opt_i64(out, self.last_ship_wall_ns);
        out.extend_from_slice(b",\"seconds_since_ship\":");
        let _ = serde_json::to_writer(&mut *out, &since);
        let _ = write!(out, ",\"ingest_state\":\"{state}\",\"ingest\":");
        out.extend_from_slice(self.ingest_json.as_deref().unwrap_or("null").as_bytes());
        let _ = write!(
            out,
            ",\"backlog_rows\":{},\"open_alarm_count\":{},\"open_alarms\":",
            self.backlog_rows, self.open_alarm_count
        );
        out.extend_from_slice(self.open_alarms_json.as_bytes());
        out.extend_from_slice(b",\"indicators\":");
        out.extend_from_slice(self.indicators_json.as_deref().unwrap_or("null").as_bytes());
        out.extend_from_slice(b",\"traffic_per_day\":[");
        if let Some(end) = self.end_day {
            let n = self.traffic.len() as i64;
            for (k, count) in self.traffic.iter().enumerate() {
                let (y, m, d) =
                    crate::model::time::civil_from_days(i64::from(end) - n + 1 + k as i64);
                if k > 0 {
                    out.push(b',');
                }
                let _ = write!(
                    out,
                    "{{\"day\":\"{y:04}-{m:02}-{d:02}\",\"count\":{count}}}"
                );
            }
        }
        out.extend_from_slice(b"]}");
    }
}

async fn read_summaries(
    central: &Central,
    days: u32,
    site: Option<&str>,
) -> Result<Vec<SummaryRow>, sqlx::Error> {
    sqlx::query_as::<_, SummaryRow>(OVERVIEW_SQL)
        .bind(days.min(TRAFFIC_WINDOW_DAYS) as i32)
        .bind(site)
        .fetch_all(central.pool())
        .await
}

/// The overview as `GET /api/v1/fleet` sends it (JSON bytes of an `Overview`).
pub(crate) async fn overview_json(
    central: &Central,
    days: u32,
    stale_after: Duration,
) -> Result<Vec<u8>, sqlx::Error> {
    let rows = read_summaries(central, days, None).await?;
    let now = crate::model::time::now_ns();
    let mut out = Vec::with_capacity(64 + rows.len() * 2048);
    let _ = std::io::Write::write_fmt(
        &mut out,
        format_args!("{{\"generated_wall_ns\":{now},\"bridges\":["),
    );
    for (i, r) in rows.iter().enumerate() {
        if i > 0 {
            out.push(b',');
        }
        r.write_json(&mut out, now, stale_after);
    }
    out.extend_from_slice(b"]}");
    Ok(out)
}

/// The overview, decoded (the metrics, tests and Rust clients; the HTTP route sends the bytes).
pub async fn read_overview(
    central: &Central,
    days: u32,
    stale_after: Duration,
) -> Result<Overview, super::FleetError> {
    let bytes = overview_json(central, days, stale_after).await?;
    Ok(serde_json::from_slice(&bytes)?)
}

/// One bridge's overview entry, `None` for an unknown site id.
pub(crate) async fn read_bridge(
    central: &Central,
    site: &str,
    days: u32,
    stale_after: Duration,
) -> Result<Option<Vec<u8>>, sqlx::Error> {
    let rows = read_summaries(central, days, Some(site)).await?;
    Ok(rows.first().map(|r| {
        let mut out = Vec::with_capacity(2048);
        r.write_json(&mut out, crate::model::time::now_ns(), stale_after);
        out
    }))
}

fn json_bytes(body: Vec<u8>) -> Response {
    ([(header::CONTENT_TYPE, "application/json")], body).into_response()
}

/// `GET /api/v1/fleet?days=7`
async fn overview(
    State(st): State<Arc<FleetState>>,
    ApiQuery(p): ApiQuery<OverviewParams>,
) -> Result<Response, ApiError> {
    let days = check_days(p.days)?;
    Ok(json_bytes(
        overview_json(&st.central, days, st.stale_after)
            .await
            .map_err(internal)?,
    ))
}

fn check_days(days: Option<u32>) -> Result<u32, ApiError> {
    match days {
        None => Ok(7),
        Some(n) if (1..=TRAFFIC_WINDOW_DAYS).contains(&n) => Ok(n),
        Some(n) => Err(ApiError::bad_request(
            "bad_parameter",
            format!(
                "days={n} is out of range 1..={TRAFFIC_WINDOW_DAYS} (the overview keeps \
                 {TRAFFIC_WINDOW_DAYS} days per bridge; /api/v1/sites/{{id}}/vehicles/counts \
                 has any span)"
            ),
        )),
    }
}

/// `GET /api/v1/sites/{site}?days=7`: the bridge's overview entry.
async fn bridge(
    State(st): State<Arc<FleetState>>,
    ApiPath(site): ApiPath<String>,
    ApiQuery(p): ApiQuery<OverviewParams>,
) -> Result<Response, ApiError> {
    let days = check_days(p.days)?;
    match read_bridge(&st.central, &site, days, st.stale_after)
        .await
        .map_err(internal)?
    {
        Some(b) => Ok(json_bytes(b)),
        None => Err(ApiError::NotFound(format!(
            "no bridge with site id {site:?}"
        ))),
    }
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub(crate) struct CountsParams {
    pub from: Option<String>,
    pub to: Option<String>,
}

/// `GET /api/v1/sites/{site}/vehicles/counts?from&to`: vehicles per UTC day from the
/// `vehicle_days` rollup, in the edge's `/vehicles/counts` shape. The rollup holds whole days,
/// so `from`/`to` select the days they fall in (the edge counts to the nanosecond).
async fn counts(
    State(st): State<Arc<FleetState>>,
    ApiPath(site): ApiPath<String>,
    ApiQuery(p): ApiQuery<CountsParams>,
) -> Result<Json<serde_json::Value>, ApiError> {
    known_site(&st, &site).await?;
    let (from, to) = time_range(p.from.as_deref(), p.to.as_deref())?;
    const DAY_NS: i64 = 86_400_000_000_000;
    let first = from.map(|f| f.div_euclid(DAY_NS));
    let last = to.map(|t| (t - 1).div_euclid(DAY_NS));
    let rows: Vec<(String, i64)> = sqlx::query_as(
        "SELECT day::text, vehicles FROM vehicle_days WHERE site_id = $1 \
         AND ($2::integer IS NULL OR day >= date '1970-01-01' + $2::integer) \
         AND ($3::integer IS NULL OR day <= date '1970-01-01' + $3::integer) ORDER BY day",
    )
    .bind(&site)
    .bind(first.map(|d| d.clamp(-1_000_000, 1_000_000) as i32))
    .bind(last.map(|d| d.clamp(-1_000_000, 1_000_000) as i32))
    .fetch_all(st.central.pool())
    .await
    .map_err(internal)?;
    let total: i64 = rows.iter().map(|r| r.1).sum();
    let days: Vec<_> = rows
        .into_iter()
        .map(|(day, count)| serde_json::json!({"day": day, "count": count}))
        .collect();
    Ok(Json(serde_json::json!({"days": days, "total": total})))
}

async fn known_site(st: &FleetState, site: &str) -> Result<(), ApiError> {
    let row: Option<(String,)> = sqlx::query_as("SELECT site_id FROM sites WHERE site_id = $1")
        .bind(site)
        .fetch_optional(st.central.pool())
        .await
        .map_err(internal)?;
    match row {
        Some(_) => Ok(()),
        None => Err(ApiError::NotFound(format!(
            "no bridge with site id {site:?}"
        ))),
    }
}

/// Query of a bridge's central `/vehicles`: the edge's `VehiclesParams` without the class and
/// weight filters the central indexes do not serve (a request for them gets a 400).
#[derive(Debug, Default, Deserialize)]
#[serde(deny_unknown_fields)]
pub(crate) struct CentralVehiclesParams {
    pub from: Option<String>,
    pub to: Option<String>,
    pub lane: Option<u8>,
    pub cursor: Option<String>,
    pub limit: Option<u32>,
    pub order: Option<String>,
}

/// A central vehicle row back into the edge's `VehicleRow` (the edge id as `id`).
fn vehicle_from_pg(r: &sqlx::postgres::PgRow) -> Result<VehicleRow, sqlx::Error> {
    let acc: Option<Vec<f64>> = r.try_get("acc_axle_loads_n")?;
    let acceleration = match acc {
        Some(axle_loads_n) => Some(WeighResult {
            axle_loads_n,
            gvw_n: r
                .try_get::<Option<f64>, _>("acc_gvw_n")?
                .unwrap_or(f64::NAN),
            reduced_chi2: r
                .try_get::<Option<f64>, _>("acc_reduced_chi2")?
                .unwrap_or(f64::NAN),
            condition_number: r
                .try_get::<Option<f64>, _>("acc_condition_number")?
                .unwrap_or(f64::NAN),
            regularisation: r
                .try_get::<Option<f64>, _>("acc_regularisation")?
                .unwrap_or(f64::NAN),
        }),
        None => None,
    };
    Ok(VehicleRow {
        id: r.try_get("edge_id")?,
        record: VehicleRecord {
            time_ns: r.try_get("time_ns")?,
            lane: r.try_get::<i16, _>("lane")? as u8,
            speed_mps: r.try_get("speed_mps")?,
            spacings_m: r.try_get("spacings_m")?,
            class: r.try_get("class")?,
            temperature_c: r.try_get("temperature_c")?,
            strain: WeighResult {
                axle_loads_n: r.try_get("strain_axle_loads_n")?,
                gvw_n: r.try_get("strain_gvw_n")?,
                reduced_chi2: r.try_get("strain_reduced_chi2")?,
                condition_number: r.try_get("strain_condition_number")?,
                regularisation: r.try_get("strain_regularisation")?,
            },
            acceleration,
            free_vibration_hz: r.try_get("free_vibration_hz")?,
            flags: WarningFlags(r.try_get::<i64, _>("flags")? as u32),
            truth_id: r.try_get::<Option<i64>, _>("truth_id")?.map(|t| t as u64),
        },
        // The central schema does not carry the edge's self-calibration factor.
        selfcal_factor: None,
    })
}

/// One page of a bridge's vehicles from the central database, keyset-paged on (time, lane)
/// like the edge's `Store::list_vehicles` (the same filter arguments, one each).
#[allow(clippy::too_many_arguments)]
pub async fn read_vehicles(
    central: &Central,
    site: &str,
    from_ns: Option<i64>,
    to_ns: Option<i64>,
    lane: Option<u8>,
    after: Option<Cursor>,
    limit: u32,
    descending: bool,
) -> Result<(Vec<VehicleRow>, Option<Cursor>), sqlx::Error> {
    let (cmp, dir) = if descending {
        ("<", "DESC")
    } else {
        (">", "ASC")
    };
    let sql = format!(
        "SELECT * FROM vehicles WHERE site_id = $1 AND time_ns >= $2 AND time_ns < $3 \
         AND ($4::smallint IS NULL OR lane = $4) \
         AND ($5::bigint IS NULL OR (time_ns, lane) {cmp} ($5, $6::smallint)) \
         ORDER BY time_ns {dir}, lane {dir} LIMIT $7"
    );
    let rows = sqlx::query(sqlx::AssertSqlSafe(sql))
        .bind(site)
        .bind(from_ns.unwrap_or(i64::MIN))
        .bind(to_ns.unwrap_or(i64::MAX))
        .bind(lane.map(i16::from))
        .bind(after.map(|c| c.time_ns))
        .bind(after.map(|c| i16::from(c.lane)).unwrap_or(0))
        .bind(i64::from(limit) + 1)
        .fetch_all(central.pool())
        .await?;
    let mut items = rows
        .iter()
        .map(vehicle_from_pg)
        .collect::<Result<Vec<_>, _>>()?;
    let next = if items.len() > limit as usize {
        items.truncate(limit as usize);
        items.last().map(|v| Cursor {
            time_ns: v.record.time_ns,
            lane: v.record.lane,
        })
    } else {
        None
    };
    Ok((items, next))
}

/// `GET /api/v1/sites/{site}/vehicles` — the edge's `/vehicles` JSON shape (JSON only).
async fn vehicles(
    State(st): State<Arc<FleetState>>,
    ApiPath(site): ApiPath<String>,
    ApiQuery(p): ApiQuery<CentralVehiclesParams>,
) -> Result<Json<VehiclePage>, ApiError> {
    known_site(&st, &site).await?;
    let (from, to) = time_range(p.from.as_deref(), p.to.as_deref())?;
    let limit = check_limit(p.limit, 100, 1000)?;
    let descending = match p.order.as_deref() {
        None | Some("desc") => true,
        Some("asc") => false,
        Some(o) => {
            return Err(ApiError::bad_request(
                "bad_parameter",
                format!("order={o:?}: use asc or desc"),
            ));
        }
    };
    let after = p.cursor.as_deref().map(Cursor::decode).transpose()?;
    let (items, next) = read_vehicles(
        &st.central,
        &site,
        from,
        to,
        p.lane,
        after,
        limit,
        descending,
    )
    .await
    .map_err(internal)?;
    Ok(Json(VehiclePage {
        items: items.into_iter().map(VehicleView::from).collect(),
        next_cursor: next.map(|c| c.encode()),
    }))
}

/// A bridge's alarms from the central database, newest first (the edge's `AlarmRow`, its id).
pub async fn read_alarms(
    central: &Central,
    site: &str,
    which: &str,
    limit: u32,
) -> Result<Vec<AlarmRow>, sqlx::Error> {
    let cond = match which {
        "open" => "AND resolved_ns IS NULL",
        "past" => "AND resolved_ns IS NOT NULL",
        _ => "",
    };
    let rows = sqlx::query(sqlx::AssertSqlSafe(format!(
        "SELECT * FROM alarms WHERE site_id = $1 {cond} ORDER BY started_ns DESC, edge_id DESC \
         LIMIT $2"
    )))
    .bind(site)
    .bind(i64::from(limit))
    .fetch_all(central.pool())
    .await?;
    rows.iter()
        .map(|r| {
            let state: String = r.try_get("state")?;
            let labels: serde_json::Value = r.try_get("labels")?;
            let annotations: serde_json::Value = r.try_get("annotations")?;
            Ok(AlarmRow {
                id: r.try_get("edge_id")?,
                rule: r.try_get("rule")?,
                bin: r.try_get::<Option<i32>, _>("bin")?.map(|b| b as u32),
                state: match state.as_str() {
                    "resolved" => AlarmStatus::Resolved,
                    "acknowledged" => AlarmStatus::Acknowledged,
                    _ => AlarmStatus::Firing,
                },
                value: r.try_get("value")?,
                threshold: r.try_get("threshold")?,
                labels: serde_json::from_value(labels).unwrap_or_default(),
                annotations: serde_json::from_value(annotations).unwrap_or_default(),
                started_ns: r.try_get("started_ns")?,
                updated_ns: r.try_get("updated_ns")?,
                resolved_ns: r.try_get("resolved_ns")?,
                acked_ns: r.try_get("acked_ns")?,
                acked_by: r.try_get("acked_by")?,
            })
        })
        .collect()
}

/// `GET /api/v1/sites/{site}/alarms?state=open|past|all`
async fn alarms(
    State(st): State<Arc<FleetState>>,
    ApiPath(site): ApiPath<String>,
    ApiQuery(p): ApiQuery<AlarmsParams>,
) -> Result<Json<AlarmList>, ApiError> {
    known_site(&st, &site).await?;
    let which = match p.state.unwrap_or(AlarmFilter::Open) {
        AlarmFilter::Open => "open",
        AlarmFilter::Past => "past",
        AlarmFilter::All => "all",
    };
    let limit = check_limit(p.limit, 100, 10_000)?;
    let items = read_alarms(&st.central, &site, which, limit)
        .await
        .map_err(internal)?;
    Ok(Json(AlarmList { items }))
}

/// `GET /api/v1/sites/{site}/indicators` — the newest indicator snapshot as the edge stored it.
async fn indicators(
    State(st): State<Arc<FleetState>>,
    ApiPath(site): ApiPath<String>,
) -> Result<Json<serde_json::Value>, ApiError> {
    known_site(&st, &site).await?;
    let row: Option<(Option<serde_json::Value>,)> =
        sqlx::query_as("SELECT latest_snapshot FROM sites WHERE site_id = $1")
            .bind(&site)
            .fetch_optional(st.central.pool())
            .await
            .map_err(internal)?;
    match row.and_then(|(s,)| s) {
        Some(s) => Ok(Json(s)),
        None => Err(ApiError::NotFound(format!(
            "bridge {site:?} has shipped no indicator snapshot yet"
        ))),
    }
}

/// `GET /api/v1/sites/{site}/indicators/history` — the edge's shape, the edge's ids.
async fn history(
    State(st): State<Arc<FleetState>>,
    ApiPath(site): ApiPath<String>,
    ApiQuery(p): ApiQuery<RangeParams>,
) -> Result<Json<History>, ApiError> {
    known_site(&st, &site).await?;
    let (from, to) = time_range(p.from.as_deref(), p.to.as_deref())?;
    let limit = check_limit(p.limit, 100, 10_000)?;
    let rows: Vec<(i64, i64, serde_json::Value)> = sqlx::query_as(
        "SELECT edge_id, time_ns, data FROM indicator_snapshots WHERE site_id = $1 \
         AND time_ns >= $2 AND time_ns < $3 ORDER BY time_ns LIMIT $4",
    )
    .bind(&site)
    .bind(from.unwrap_or(i64::MIN))
    .bind(to.unwrap_or(i64::MAX))
    .bind(i64::from(limit))
    .fetch_all(st.central.pool())
    .await
    .map_err(internal)?;
    Ok(Json(History {
        items: rows
            .into_iter()
            .map(|(id, time_ns, data)| IndicatorSnapshotRow { id, time_ns, data })
            .collect(),
    }))
}

/// `GET /metrics`: the fleet in the Prometheus text format.
async fn metrics(State(st): State<Arc<FleetState>>) -> Result<Response, ApiError> {
    let o = read_overview(&st.central, 1, st.stale_after)
        .await
        .map_err(internal)?;
    Ok((
        [(
            header::CONTENT_TYPE,
            "text/plain; version=0.0.4; charset=utf-8",
        )],
        render_metrics(&o),
    )
        .into_response())
}

/// The fleet metrics. Site ids are `[A-Za-z0-9_.-]` (checked by the schema), so label values
/// need no escaping.
pub fn render_metrics(o: &Overview) -> String {
    use std::fmt::Write as _;
    let mut s = String::new();
    let stale = o
        .bridges
        .iter()
        .filter(|b| b.ingest_state == "stale")
        .count();
    let _ = writeln!(
        s,
        "# HELP bridgewatch_fleet_bridges Bridges known to the central database"
    );
    let _ = writeln!(s, "# TYPE bridgewatch_fleet_bridges gauge");
    let _ = writeln!(s, "bridgewatch_fleet_bridges {}", o.bridges.len());
    let _ = writeln!(
        s,
        "# HELP bridgewatch_fleet_bridges_stale Bridges with no shipment for longer than --stale-after-s"
    );
    let _ = writeln!(s, "# TYPE bridgewatch_fleet_bridges_stale gauge");
    let _ = writeln!(s, "bridgewatch_fleet_bridges_stale {stale}");
    type Family = (
        &'static str,
        &'static str,
        fn(&BridgeOverview) -> Option<f64>,
    );
    let families: [Family; 6] = [
        (
            "bridgewatch_fleet_backlog_rows",
            "Rows the bridge still held unshipped at its last shipment",
            |b| Some(b.backlog_rows as f64),
        ),
        (
            "bridgewatch_fleet_seconds_since_ship",
            "Wall-clock seconds since the bridge's last committed shipment",
            |b| b.seconds_since_ship,
        ),
        (
            "bridgewatch_fleet_stale",
            "1 when the bridge has not shipped for longer than --stale-after-s",
            |b| Some(f64::from(u8::from(b.ingest_state == "stale"))),
        ),
        (
            "bridgewatch_fleet_open_alarms",
            "Alarms of the bridge not yet resolved",
            |b| Some(b.open_alarm_count as f64),
        ),
        (
            "bridgewatch_fleet_site_conflict",
            "1 while a second edge is refused shipping under the bridge's site id",
            |b| Some(f64::from(u8::from(b.ingest_state == "conflict"))),
        ),
        (
            "bridgewatch_fleet_last_data_timestamp_seconds",
            "Data time of the bridge's newest shipped vehicle, Unix s",
            |b| b.last_data_ns.map(|t| t as f64 / 1e9),
        ),
    ];
    for (name, help, f) in families {
        let _ = writeln!(s, "# HELP {name} {help}");
        let _ = writeln!(s, "# TYPE {name} gauge");
        for b in &o.bridges {
            if let Some(v) = f(b) {
                let _ = writeln!(s, "{name}{{site_id=\"{}\"}} {v}", b.site_id);
            }
        }
    }
    s
}

/// `GET /`: the fleet overview page (reads `/api/v1/fleet`).
async fn page() -> Html<&'static str> {
    Html(include_str!("fleet.html"))
}

/// `GET /sites/{site}`: one bridge's page (reads `/api/v1/sites/{site}` and its sub-routes);
/// 404 for a site id the central database does not know.
async fn site_page(
    State(st): State<Arc<FleetState>>,
    ApiPath(site): ApiPath<String>,
) -> Result<Html<&'static str>, ApiError> {
    known_site(&st, &site).await?;
    Ok(Html(include_str!("site.html")))
}

/// Serves the fleet API on `listener` until `shutdown`, with the edge API's connection limits.
pub async fn serve(
    listener: tokio::net::TcpListener,
    state: FleetState,
    shutdown: impl std::future::Future<Output = ()> + Send + 'static,
) -> std::io::Result<()> {
    let config = crate::api::ApiConfig::default();
    let app = router(state).layer(tower_http::timeout::TimeoutLayer::with_status_code(
        axum::http::StatusCode::SERVICE_UNAVAILABLE,
        config.request_timeout,
    ));
    tracing::info!(address = %listener.local_addr()?, "fleet API listening");
    crate::api::server::serve_with_limits(listener, app, &config, shutdown).await
}
