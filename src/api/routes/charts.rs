//! Read-only views shaped for the dashboard's charts (`docs/dashboard.md`): per-bin time series
//! of the rolling statistics against their baselines, the gross-weight histogram, and the
//! first natural frequency against deck temperature. Each is a reshaping of what the store
//! already holds; the numbers come from the monitor's own functions
//! ([`count_into`](crate::monitor::indicators::count_into),
//! [`fit_line`](crate::monitor::stats::fit_line)), so the page does no statistics of its own.
//! Arrays are columnar (one array per quantity, `null` for a gap) because that is what a chart
//! library plots directly.

use axum::Json;
use axum::extract::State;
use serde::{Deserialize, Serialize};

use crate::api::error::ApiError;
use crate::api::extract::{ApiQuery, time_range};
use crate::api::routes::vehicles::{RangeParams, check_limit};
use crate::api::state::AppState;
use crate::config::monitor::Statistic;
use crate::monitor::indicators::count_into;
use crate::monitor::stats::{LineFit, fit_line};
use crate::monitor::{IndicatorSnapshot, Summary};
use crate::store::VehicleQuery;

/// Nanoseconds per second.
const NS: i64 = 1_000_000_000;

/// Query of `GET /indicators/series`.
#[derive(Debug, Default, Deserialize)]
#[serde(deny_unknown_fields)]
pub(crate) struct SeriesParams {
    /// Statistic name (`strain_gvw`, …); default: the snapshot's first statistic.
    pub statistic: Option<Statistic>,
    #[serde(alias = "from_ns")]
    pub from: Option<String>,
    #[serde(alias = "to_ns")]
    pub to: Option<String>,
    /// Most snapshots read (default 2,000, at most 10,000); the oldest in the range come first.
    pub limit: Option<u32>,
}

/// The history of one bin: one entry per stored snapshot that has the bin.
#[derive(Debug, Default, Serialize)]
pub(crate) struct BinSeries {
    pub bin: usize,
    pub lower_c: f64,
    pub upper_c: f64,
    /// Snapshot data time, ns since the epoch.
    pub time_ns: Vec<i64>,
    /// Rolling (current-window) mean and std, in `unit`; `null` while the window has < 2 values.
    pub current_mean: Vec<Option<f64>>,
    pub current_std: Vec<Option<f64>>,
    pub current_n: Vec<usize>,
    /// Baseline mean and std, in `unit`; `null` while the baseline has < 2 values.
    pub baseline_mean: Vec<Option<f64>>,
    pub baseline_std: Vec<Option<f64>>,
    /// Whether the baseline was frozen at each snapshot.
    pub baseline_frozen: Vec<bool>,
}

#[derive(Debug, Serialize)]
pub(crate) struct ChartSeries {
    pub statistic: Option<Statistic>,
    /// Unit of the means and stds (`N` or `Hz`).
    pub unit: String,
    /// Snapshots read.
    pub snapshots: usize,
    pub bins: Vec<BinSeries>,
}

fn defined(s: &Summary) -> (Option<f64>, Option<f64>) {
    if s.n >= 2 && s.mean.is_finite() && s.std.is_finite() {
        (Some(s.mean), Some(s.std))
    } else {
        (None, None)
    }
}

/// `GET /api/v1/indicators/series`: per bin, the rolling mean and std and the baseline over the
/// stored snapshot history. Without `from`, the last 24 h of data time before the newest
/// snapshot.
pub(crate) async fn series(
    State(st): State<AppState>,
    ApiQuery(p): ApiQuery<SeriesParams>,
) -> Result<Json<ChartSeries>, ApiError> {
    let (from, to) = time_range(p.from.as_deref(), p.to.as_deref())?;
    let limit = check_limit(p.limit, 2_000, 10_000)?;
    let from = match from {
        Some(f) => f,
        None => match st.store.latest_snapshot().await? {
            Some(s) => s.time_ns.saturating_sub(86_400 * NS),
            None => i64::MIN,
        },
    };
    let stored = st
        .store
        .snapshot_history(from, to.unwrap_or(i64::MAX), limit)
        .await?;
    let mut out = ChartSeries {
        statistic: p.statistic,
        unit: p
            .statistic
            .map(|s| s.unit().to_string())
            .unwrap_or_default(),
        snapshots: 0,
        bins: Vec::new(),
    };
    for row in stored {
        let snap: IndicatorSnapshot = match serde_json::from_value(row.data) {
            Ok(s) => s,
            Err(e) => {
                tracing::warn!(id = row.id, error = %e, "stored snapshot unreadable; skipped");
                continue;
            }
        };
        let stat = match out.statistic {
            Some(want) => snap.statistics.iter().find(|s| s.statistic == want),
            None => snap.statistics.first(),
        };
        let Some(stat) = stat else { continue };
        out.statistic = Some(stat.statistic);
        out.unit.clone_from(&stat.unit);
        out.snapshots += 1;
        for b in &stat.bins {
            // Bins are re-numbered only when edges are learnt; key on the index and keep the
            // newest bounds.
            let k = match out.bins.iter().position(|x| x.bin == b.bin) {
                Some(k) => k,
                None => {
                    out.bins.push(BinSeries {
                        bin: b.bin,
                        ..BinSeries::default()
                    });
                    out.bins.len() - 1
                }
            };
            let s = &mut out.bins[k];
            s.lower_c = b.lower_c;
            s.upper_c = b.upper_c;
            s.time_ns.push(snap.at_ns.unwrap_or(row.time_ns));
            let (m, sd) = defined(&b.current);
            s.current_mean.push(m);
            s.current_std.push(sd);
            s.current_n.push(b.current.n);
            let (m, sd) = defined(&b.baseline);
            s.baseline_mean.push(m);
            s.baseline_std.push(sd);
            s.baseline_frozen.push(b.baseline_frozen);
        }
    }
    out.bins.sort_by_key(|b| b.bin);
    Ok(Json(out))
}

/// Which weight a histogram counts.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Deserialize, Serialize)]
#[serde(rename_all = "lowercase")]
pub(crate) enum Weight {
    /// Classic strain B-WIM gross weight.
    #[default]
    Strain,
    /// Acceleration B-WIM gross weight (vehicles without one are left out).
    Acceleration,
}

/// Query of `GET /vehicles/histogram`.
#[derive(Debug, Default, Deserialize)]
#[serde(deny_unknown_fields)]
pub(crate) struct HistogramParams {
    #[serde(alias = "from_ns")]
    pub from: Option<String>,
    #[serde(alias = "to_ns")]
    pub to: Option<String>,
    pub lane: Option<u8>,
    pub class: Option<String>,
    /// Bar width, kN (default 20, 1 to 1,000).
    pub width_kn: Option<f64>,
    pub weight: Option<Weight>,
}

/// Most vehicles a histogram reads (the newest first).
pub(crate) const HISTOGRAM_MAX_VEHICLES: usize = 100_000;

#[derive(Debug, Serialize)]
pub(crate) struct GvwHistogram {
    pub weight: Weight,
    pub width_kn: f64,
    /// Bar edges, kN, from 0 up to the first multiple of the width above the heaviest vehicle;
    /// one more entry than `counts`.
    pub edges_kn: Vec<f64>,
    pub counts: Vec<u64>,
    /// Vehicles counted.
    pub vehicles: usize,
    /// Vehicles below 0 kN (a weighing artefact), not in `counts`.
    pub negative: u64,
    /// True when the range held more than the vehicles read.
    pub truncated: bool,
}

/// `GET /api/v1/vehicles/histogram`: gross weights of the vehicles in a range, kN, counted into
/// equal bars with the monitor's `count_into`.
pub(crate) async fn histogram(
    State(st): State<AppState>,
    ApiQuery(p): ApiQuery<HistogramParams>,
) -> Result<Json<GvwHistogram>, ApiError> {
    let (from_ns, to_ns) = time_range(p.from.as_deref(), p.to.as_deref())?;
    let width_kn = p.width_kn.unwrap_or(20.0);
    if !(1.0..=1000.0).contains(&width_kn) {
        return Err(ApiError::bad_request(
            "bad_parameter",
            format!("width_kn={width_kn} is out of range 1..=1000"),
        ));
    }
    let weight = p.weight.unwrap_or_default();
    let mut q = VehicleQuery {
        from_ns,
        to_ns,
        lane: p.lane,
        class: p.class.clone(),
        limit: 1000,
        descending: true,
        ..VehicleQuery::default()
    };
    let mut kn: Vec<f64> = Vec::new();
    let mut truncated = false;
    loop {
        let page = st.store.list_vehicles(&q).await?;
        for v in &page.items {
            let w = match weight {
                Weight::Strain => Some(v.record.strain.gvw_n),
                Weight::Acceleration => v.record.acceleration.as_ref().map(|a| a.gvw_n),
            };
            if let Some(w) = w.filter(|w| w.is_finite()) {
                kn.push(w / 1000.0);
            }
        }
        match page.next {
            Some(c) if kn.len() < HISTOGRAM_MAX_VEHICLES => q.after = Some(c),
            Some(_) => {
                truncated = true;
                break;
            }
            None => break,
        }
    }
    if kn.len() > HISTOGRAM_MAX_VEHICLES {
        kn.truncate(HISTOGRAM_MAX_VEHICLES);
        truncated = true;
    }
    let top = kn.iter().copied().fold(0.0_f64, f64::max);
    let bars = ((top / width_kn).floor() as usize + 1).max(1);
    // The last edge is above the heaviest vehicle, so nothing overflows.
    let edges_kn: Vec<f64> = (0..=bars).map(|i| i as f64 * width_kn).collect();
    let (counts, negative, _over) = count_into(&edges_kn, kn.iter());
    Ok(Json(GvwHistogram {
        weight,
        width_kn,
        edges_kn,
        counts,
        vehicles: kn.len(),
        negative,
        truncated,
    }))
}

/// The monitor's first-frequency indicator of one bin, for drawing over the scatter.
#[derive(Debug, Serialize)]
pub(crate) struct FrequencyBin {
    pub bin: usize,
    pub lower_c: f64,
    pub upper_c: f64,
    /// Mean deck temperature and mean frequency of the current window / baseline.
    pub current_temperature_c: Option<f64>,
    pub current_mean_hz: Option<f64>,
    pub baseline_temperature_c: Option<f64>,
    pub baseline_mean_hz: Option<f64>,
}

#[derive(Debug, Serialize)]
pub(crate) struct Frequencies {
    /// Per vehicle with both a deck temperature and a free-vibration frequency, oldest first.
    pub time_ns: Vec<i64>,
    pub temperature_c: Vec<f64>,
    pub frequency_hz: Vec<f64>,
    /// Least-squares line frequency_hz = intercept + slope · temperature_c (slope in Hz/°C);
    /// `null` with fewer than two distinct temperatures.
    pub fit: Option<LineFit>,
    /// The monitor's `first_frequency` bins, when that statistic is tracked.
    pub bins: Vec<FrequencyBin>,
}

/// `GET /api/v1/vehicles/frequencies`: the first natural frequency of each vehicle's free
/// vibration against deck temperature, its line fit, and the monitor's per-bin means. `limit`:
/// the newest vehicles read (default 2,000, at most 20,000).
pub(crate) async fn frequencies(
    State(st): State<AppState>,
    ApiQuery(p): ApiQuery<RangeParams>,
) -> Result<Json<Frequencies>, ApiError> {
    let (from_ns, to_ns) = time_range(p.from.as_deref(), p.to.as_deref())?;
    let limit = check_limit(p.limit, 2_000, 20_000)? as usize;
    let mut q = VehicleQuery {
        from_ns,
        to_ns,
        limit: 1000,
        descending: true,
        ..VehicleQuery::default()
    };
    let mut pts: Vec<(i64, f64, f64)> = Vec::new();
    let mut read = 0usize;
    'pages: loop {
        let page = st.store.list_vehicles(&q).await?;
        for v in &page.items {
            read += 1;
            if let (Some(t), Some(f)) = (v.record.temperature_c, v.record.free_vibration_hz)
                && t.is_finite()
                && f.is_finite()
            {
                pts.push((v.record.time_ns, t, f));
            }
            if read >= limit {
                break 'pages;
            }
        }
        match page.next {
            Some(c) => q.after = Some(c),
            None => break,
        }
    }
    pts.reverse();
    let xy: Vec<(f64, f64)> = pts.iter().map(|p| (p.1, p.2)).collect();
    let snapshot = match st.live.snapshot() {
        Some(s) => Some(s),
        None => st
            .store
            .latest_snapshot()
            .await?
            .and_then(|row| serde_json::from_value::<IndicatorSnapshot>(row.data).ok()),
    };
    let bins = snapshot
        .map(|s| s.statistics)
        .unwrap_or_default()
        .into_iter()
        .filter(|s| s.statistic == Statistic::FirstFrequency)
        .flat_map(|s| s.bins)
        .map(|b| FrequencyBin {
            bin: b.bin,
            lower_c: b.lower_c,
            upper_c: b.upper_c,
            current_temperature_c: b.current_mean_temperature_c,
            current_mean_hz: (b.current.n > 0).then_some(b.current.mean),
            baseline_temperature_c: b.baseline_mean_temperature_c,
            baseline_mean_hz: (b.baseline.n > 0).then_some(b.baseline.mean),
        })
        .collect();
    Ok(Json(Frequencies {
        time_ns: pts.iter().map(|p| p.0).collect(),
        temperature_c: pts.iter().map(|p| p.1).collect(),
        frequency_hz: pts.iter().map(|p| p.2).collect(),
        fit: fit_line(&xy),
        bins,
    }))
}
