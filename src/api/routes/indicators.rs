//! Damage indicators: the monitor's current snapshot (from [`Live`](crate::api::Live), or the
//! newest stored one before the daemon has produced its first), its history from the store, and
//! two views of it — the temperature bins with their current windows, and the frozen baselines.

use axum::Json;
use axum::extract::State;
use serde::Serialize;

use crate::api::error::ApiError;
use crate::api::extract::{ApiQuery, time_range};
use crate::api::routes::vehicles::{RangeParams, check_limit};
use crate::api::state::AppState;
use crate::config::monitor::Statistic;
use crate::monitor::{BinIndicators, IndicatorSnapshot, Phase, Summary, TemperatureRegression};
use crate::store::IndicatorSnapshotRow;

/// The current snapshot: live, else the newest stored, else 404.
async fn current(st: &AppState) -> Result<IndicatorSnapshot, ApiError> {
    if let Some(s) = st.live.snapshot() {
        return Ok(s);
    }
    if let Some(stored) = st.store.latest_snapshot().await? {
        match serde_json::from_value::<IndicatorSnapshot>(stored.data) {
            Ok(s) => return Ok(s),
            Err(e) => tracing::warn!(id = stored.id, error = %e, "stored snapshot unreadable"),
        }
    }
    Err(ApiError::NotFound(
        "no indicator snapshot yet: the monitor has not evaluated any vehicle".into(),
    ))
}

/// `GET /api/v1/indicators`
pub(crate) async fn snapshot(
    State(st): State<AppState>,
) -> Result<Json<IndicatorSnapshot>, ApiError> {
    Ok(Json(current(&st).await?))
}

#[derive(Debug, Serialize)]
pub(crate) struct History {
    pub items: Vec<IndicatorSnapshotRow>,
}

/// `GET /api/v1/indicators/history`
pub(crate) async fn history(
    State(st): State<AppState>,
    ApiQuery(p): ApiQuery<RangeParams>,
) -> Result<Json<History>, ApiError> {
    let (from, to) = time_range(p.from.as_deref(), p.to.as_deref())?;
    let limit = check_limit(p.limit, 100, 10_000)?;
    let items = st
        .store
        .snapshot_history(from.unwrap_or(i64::MIN), to.unwrap_or(i64::MAX), limit)
        .await?;
    Ok(Json(History { items }))
}

#[derive(Debug, Serialize)]
pub(crate) struct BinBounds {
    pub bin: usize,
    pub lower_c: f64,
    pub upper_c: f64,
}

#[derive(Debug, Serialize)]
pub(crate) struct StatisticBins {
    pub statistic: Statistic,
    pub unit: String,
    pub bins: Vec<BinIndicators>,
    pub current_regression: Option<TemperatureRegression>,
}

#[derive(Debug, Serialize)]
pub(crate) struct Bins {
    pub at_ns: Option<i64>,
    pub phase: Phase,
    /// `null` while equal-count edges are still being learnt.
    pub edges_c: Option<Vec<f64>>,
    pub bins: Vec<BinBounds>,
    pub statistics: Vec<StatisticBins>,
}

/// `GET /api/v1/bins`
pub(crate) async fn bins(State(st): State<AppState>) -> Result<Json<Bins>, ApiError> {
    let s = current(&st).await?;
    let bins = s
        .bin_edges_c
        .as_ref()
        .map(|e| {
            e.windows(2)
                .enumerate()
                .map(|(bin, w)| BinBounds {
                    bin,
                    lower_c: w[0],
                    upper_c: w[1],
                })
                .collect()
        })
        .unwrap_or_default();
    Ok(Json(Bins {
        at_ns: s.at_ns,
        phase: s.phase,
        edges_c: s.bin_edges_c,
        bins,
        statistics: s
            .statistics
            .into_iter()
            .map(|x| StatisticBins {
                statistic: x.statistic,
                unit: x.unit,
                bins: x.bins,
                current_regression: x.current_regression,
            })
            .collect(),
    }))
}

#[derive(Debug, Serialize)]
pub(crate) struct BinBaseline {
    pub bin: usize,
    pub lower_c: f64,
    pub upper_c: f64,
    pub baseline: Summary,
    pub mean_temperature_c: Option<f64>,
    pub frozen: bool,
}

#[derive(Debug, Serialize)]
pub(crate) struct StatisticBaselines {
    pub statistic: Statistic,
    pub unit: String,
    pub bins: Vec<BinBaseline>,
    pub regression: Option<TemperatureRegression>,
}

#[derive(Debug, Serialize)]
pub(crate) struct Baselines {
    pub at_ns: Option<i64>,
    pub phase: Phase,
    /// True when every baseline of every statistic is frozen.
    pub all_frozen: bool,
    pub statistics: Vec<StatisticBaselines>,
}

/// `GET /api/v1/baselines`
pub(crate) async fn baselines(State(st): State<AppState>) -> Result<Json<Baselines>, ApiError> {
    let s = current(&st).await?;
    let statistics: Vec<StatisticBaselines> = s
        .statistics
        .into_iter()
        .map(|x| StatisticBaselines {
            statistic: x.statistic,
            unit: x.unit,
            bins: x
                .bins
                .iter()
                .map(|b| BinBaseline {
                    bin: b.bin,
                    lower_c: b.lower_c,
                    upper_c: b.upper_c,
                    baseline: b.baseline,
                    mean_temperature_c: b.baseline_mean_temperature_c,
                    frozen: b.baseline_frozen,
                })
                .collect(),
            regression: x.baseline_regression,
        })
        .collect();
    let all_frozen = !statistics.is_empty()
        && statistics
            .iter()
            .all(|x| !x.bins.is_empty() && x.bins.iter().all(|b| b.frozen));
    Ok(Json(Baselines {
        at_ns: s.at_ns,
        phase: s.phase,
        all_frozen,
        statistics,
    }))
}
