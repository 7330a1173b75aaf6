//! Vehicles (filtered, cursor-paged, JSON or CSV), one vehicle with its event signals, counts per
//! day, and rejected events.

use std::fmt::Write as _;

use axum::Json;
use axum::extract::State;
use axum::http::{HeaderMap, HeaderValue, header};
use axum::response::{IntoResponse, Response};
use serde::{Deserialize, Serialize};

use crate::alert::rfc3339;
use crate::api::error::ApiError;
use crate::api::extract::{ApiPath, ApiQuery, time_range};
use crate::api::state::AppState;
use crate::model::{EventSignals, RejectedEvent};
use crate::store::{Cursor, DayCount, VehicleQuery, VehicleRow};

/// Largest page a client may ask for.
pub(crate) const MAX_LIMIT: u32 = 1000;

#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "lowercase")]
pub(crate) enum Order {
    Asc,
    #[default]
    Desc,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "lowercase")]
pub(crate) enum Format {
    Json,
    Csv,
}

/// Query parameters of `GET /vehicles`.
#[derive(Debug, Default, Deserialize)]
#[serde(deny_unknown_fields)]
pub(crate) struct VehiclesParams {
    #[serde(alias = "from_ns")]
    pub from: Option<String>,
    #[serde(alias = "to_ns")]
    pub to: Option<String>,
    pub lane: Option<u8>,
    pub class: Option<String>,
    pub min_gvw_kn: Option<f64>,
    pub max_gvw_kn: Option<f64>,
    pub cursor: Option<String>,
    pub limit: Option<u32>,
    pub order: Option<Order>,
    pub format: Option<Format>,
}

impl VehiclesParams {
    fn to_query(&self) -> Result<VehicleQuery, ApiError> {
        let (from_ns, to_ns) = time_range(self.from.as_deref(), self.to.as_deref())?;
        let kn = |name: &str, v: Option<f64>| -> Result<Option<f64>, ApiError> {
            match v {
                Some(x) if !x.is_finite() => Err(ApiError::bad_request(
                    "bad_parameter",
                    format!("{name} must be a finite number of kN"),
                )),
                other => Ok(other.map(|x| x * 1000.0)),
            }
        };
        let min_gvw_n = kn("min_gvw_kn", self.min_gvw_kn)?;
        let max_gvw_n = kn("max_gvw_kn", self.max_gvw_kn)?;
        if let (Some(a), Some(b)) = (min_gvw_n, max_gvw_n)
            && a > b
        {
            return Err(ApiError::bad_request(
                "bad_parameter",
                "min_gvw_kn must not exceed max_gvw_kn",
            ));
        }
        Ok(VehicleQuery {
            from_ns,
            to_ns,
            lane: self.lane,
            class: self.class.clone(),
            min_gvw_n,
            max_gvw_n,
            after: self.cursor.as_deref().map(Cursor::decode).transpose()?,
            limit: check_limit(self.limit, 100, MAX_LIMIT)?,
            descending: self.order.unwrap_or_default() == Order::Desc,
        })
    }
}

/// `limit` within 1..=max (default `default`).
pub(crate) fn check_limit(limit: Option<u32>, default: u32, max: u32) -> Result<u32, ApiError> {
    match limit {
        None => Ok(default),
        Some(n) if (1..=max).contains(&n) => Ok(n),
        Some(n) => Err(ApiError::bad_request(
            "bad_parameter",
            format!("limit={n} is out of range 1..={max}"),
        )),
    }
}

/// One vehicle as the API shows it: the stored record plus the names of its warning flags and
/// its reported weights.
#[derive(Debug, Serialize)]
pub(crate) struct VehicleView {
    #[serde(flatten)]
    pub vehicle: VehicleRow,
    pub axle_count: usize,
    pub flag_names: Vec<&'static str>,
    pub reported: ReportedWeights,
}

/// The weights an operator is given: the strain weights divided by the self-calibration factor
/// in force when the vehicle was weighed (1 without self-calibration). `strain` stays what the
/// campaign's calibration made, which the damage indicators use.
#[derive(Debug, Serialize)]
pub(crate) struct ReportedWeights {
    pub selfcal_factor: f64,
    pub gvw_n: f64,
    pub axle_loads_n: Vec<f64>,
}

/// The self-calibration factor a vehicle's reported weights are divided by: the stored one, or
/// 1 when none was stored (self-calibration off, older rows, `replay`).
fn reported_factor(vehicle: &VehicleRow) -> f64 {
    vehicle
        .selfcal_factor
        .filter(|f| f.is_finite() && *f > 0.0)
        .unwrap_or(1.0)
}

impl From<VehicleRow> for VehicleView {
    fn from(vehicle: VehicleRow) -> Self {
        let f = reported_factor(&vehicle);
        let s = &vehicle.record.strain;
        Self {
            axle_count: vehicle.record.axle_count(),
            flag_names: vehicle.record.flags.names(),
            reported: ReportedWeights {
                selfcal_factor: f,
                gvw_n: s.gvw_n / f,
                axle_loads_n: s.axle_loads_n.iter().map(|w| w / f).collect(),
            },
            vehicle,
        }
    }
}

#[derive(Debug, Serialize)]
pub(crate) struct VehiclePage {
    pub items: Vec<VehicleView>,
    /// Pass as `cursor` (with the same filters and order) for the next page; `null` at the end.
    pub next_cursor: Option<String>,
}

/// `GET /api/v1/vehicles`
pub(crate) async fn list(
    State(st): State<AppState>,
    headers: HeaderMap,
    ApiQuery(p): ApiQuery<VehiclesParams>,
) -> Result<Response, ApiError> {
    let q = p.to_query()?;
    let page = st.store.list_vehicles(&q).await?;
    let next_cursor = page.next.map(|c| c.encode());
    let wants_csv = match p.format {
        Some(f) => f == Format::Csv,
        None => headers
            .get(header::ACCEPT)
            .and_then(|v| v.to_str().ok())
            .is_some_and(|v| v.contains("text/csv")),
    };
    if wants_csv {
        let mut resp = (
            [(header::CONTENT_TYPE, "text/csv; charset=utf-8")],
            to_csv(&page.items),
        )
            .into_response();
        if let Some(c) = next_cursor.and_then(|c| HeaderValue::from_str(&c).ok()) {
            resp.headers_mut().insert("x-next-cursor", c);
        }
        return Ok(resp);
    }
    Ok(Json(VehiclePage {
        items: page.items.into_iter().map(VehicleView::from).collect(),
        next_cursor,
    })
    .into_response())
}

/// The CSV header: units in the column names.
pub(crate) const CSV_HEADER: &str = "id,time_ns,time_utc,lane,class,axle_count,speed_mps,speed_kmh,\
temperature_c,strain_gvw_kn,strain_axle_loads_kn,acc_gvw_kn,acc_axle_loads_kn,spacings_m,\
strain_reduced_chi2,free_vibration_hz,flags,selfcal_factor,reported_gvw_kn,reported_axle_loads_kn";

fn num(out: &mut String, v: f64) {
    if v.is_finite() {
        let _ = write!(out, "{v}");
    }
}

fn list_of(out: &mut String, v: &[f64], scale: f64) {
    for (i, x) in v.iter().enumerate() {
        if i > 0 {
            out.push(';');
        }
        num(out, x * scale);
    }
}

fn text(out: &mut String, s: &str) {
    if s.contains([',', '"', '\n', '\r']) {
        out.push('"');
        out.push_str(&s.replace('"', "\"\""));
        out.push('"');
    } else {
        out.push_str(s);
    }
}

/// Renders vehicles as CSV (RFC 4180, `\r\n` line ends, arrays as `;`-separated lists, NaN as an
/// empty field).
pub(crate) fn to_csv(items: &[VehicleRow]) -> String {
    let mut out = String::with_capacity(200 * (items.len() + 1));
    out.push_str(CSV_HEADER);
    out.push_str("\r\n");
    for v in items {
        let r = &v.record;
        let _ = write!(
            out,
            "{},{},{},{},",
            v.id,
            r.time_ns,
            rfc3339(r.time_ns),
            r.lane
        );
        text(&mut out, &r.class);
        let _ = write!(out, ",{},", r.axle_count());
        num(&mut out, r.speed_mps);
        out.push(',');
        num(&mut out, r.speed_mps * 3.6);
        out.push(',');
        num(&mut out, r.temperature_c.unwrap_or(f64::NAN));
        out.push(',');
        num(&mut out, r.strain.gvw_n / 1000.0);
        out.push(',');
        list_of(&mut out, &r.strain.axle_loads_n, 1e-3);
        out.push(',');
        if let Some(a) = &r.acceleration {
            num(&mut out, a.gvw_n / 1000.0);
            out.push(',');
            list_of(&mut out, &a.axle_loads_n, 1e-3);
        } else {
            out.push(',');
        }
        out.push(',');
        list_of(&mut out, &r.spacings_m, 1.0);
        out.push(',');
        num(&mut out, r.strain.reduced_chi2);
        out.push(',');
        num(&mut out, r.free_vibration_hz.unwrap_or(f64::NAN));
        out.push(',');
        out.push_str(&r.flags.names().join("|"));
        let f = reported_factor(v);
        out.push(',');
        num(&mut out, f);
        out.push(',');
        num(&mut out, r.strain.gvw_n / f / 1000.0);
        out.push(',');
        list_of(&mut out, &r.strain.axle_loads_n, 1e-3 / f);
        out.push_str("\r\n");
    }
    out
}

#[derive(Debug, Serialize)]
pub(crate) struct VehicleDetail {
    pub vehicle: VehicleView,
    /// The event's signals, `null` when they were not stored.
    pub signals: Option<EventSignals>,
}

/// `GET /api/v1/vehicles/{id}`
pub(crate) async fn one(
    State(st): State<AppState>,
    ApiPath(id): ApiPath<i64>,
) -> Result<Json<VehicleDetail>, ApiError> {
    let (vehicle, signals) = st
        .store
        .vehicle(id)
        .await?
        .ok_or_else(|| ApiError::NotFound(format!("no vehicle with id {id}")))?;
    Ok(Json(VehicleDetail {
        vehicle: vehicle.into(),
        signals,
    }))
}

/// `GET /api/v1/vehicles/{id}/analysis`: the CWT, EMD and damage-location analysis of the
/// vehicle's event (`docs/analysis.md`), the same as `bridgewatch analyze` writes as JSON.
pub(crate) async fn analysis(
    State(st): State<AppState>,
    ApiPath(id): ApiPath<i64>,
) -> Result<Json<crate::analysis::EventAnalysis>, ApiError> {
    let (vehicle, signals) = st
        .store
        .vehicle(id)
        .await?
        .ok_or_else(|| ApiError::NotFound(format!("no vehicle with id {id}")))?;
    let signals = signals.ok_or_else(|| {
        ApiError::NotFound(format!(
            "vehicle {id} has no stored event signals to analyse"
        ))
    })?;
    let site = st.site.clone();
    // A few milliseconds of numeric work: off the async workers.
    let out = tokio::task::spawn_blocking(move || {
        crate::harness::analysis_for(&site, &vehicle.record, &signals)
    })
    .await
    .map_err(|e| ApiError::Internal(format!("the analysis task failed: {e}")))?;
    out.map(Json)
        .map_err(|e| ApiError::Unprocessable(format!("vehicle {id} cannot be analysed: {e}")))
}

/// A `from`/`to` time range.
#[derive(Debug, Default, Deserialize)]
#[serde(deny_unknown_fields)]
pub(crate) struct RangeParams {
    #[serde(alias = "from_ns")]
    pub from: Option<String>,
    #[serde(alias = "to_ns")]
    pub to: Option<String>,
    pub limit: Option<u32>,
}

#[derive(Debug, Serialize)]
pub(crate) struct Counts {
    pub days: Vec<DayCount>,
    pub total: i64,
}

/// `GET /api/v1/vehicles/counts`
pub(crate) async fn counts(
    State(st): State<AppState>,
    ApiQuery(p): ApiQuery<RangeParams>,
) -> Result<Json<Counts>, ApiError> {
    if p.limit.is_some() {
        return Err(ApiError::bad_request(
            "bad_parameter",
            "limit is not a parameter of /vehicles/counts",
        ));
    }
    let (from, to) = time_range(p.from.as_deref(), p.to.as_deref())?;
    let days = st.store.counts_per_day(from, to).await?;
    let total = days.iter().map(|d| d.count).sum();
    Ok(Json(Counts { days, total }))
}

#[derive(Debug, Serialize)]
pub(crate) struct ReasonCount {
    pub reason: String,
    pub count: i64,
}

#[derive(Debug, Serialize)]
pub(crate) struct Rejected {
    pub items: Vec<RejectedEvent>,
    /// All-time counts per reason.
    pub counts: Vec<ReasonCount>,
}

/// `GET /api/v1/rejected`
pub(crate) async fn rejected(
    State(st): State<AppState>,
    ApiQuery(p): ApiQuery<RangeParams>,
) -> Result<Json<Rejected>, ApiError> {
    let (from, to) = time_range(p.from.as_deref(), p.to.as_deref())?;
    let limit = check_limit(p.limit, 100, 10_000)?;
    let items = st
        .store
        .rejected_events(from.unwrap_or(i64::MIN), to.unwrap_or(i64::MAX), limit)
        .await?;
    let counts = st
        .store
        .rejected_counts()
        .await?
        .into_iter()
        .map(|(reason, count)| ReasonCount { reason, count })
        .collect();
    Ok(Json(Rejected { items, counts }))
}
