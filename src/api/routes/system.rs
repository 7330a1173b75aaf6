//! Liveness, readiness, the site, the daemon's status, `/metrics` and `/openapi.json`.

use axum::Json;
use axum::extract::State;
use axum::http::{StatusCode, header};
use axum::response::{IntoResponse, Response};
use serde::Serialize;

use crate::api::error::{ApiError, error_response};
use crate::api::routes::vehicles::VehicleView;
use crate::api::state::{AppState, IngestStatus};
use crate::config::PublishedSite;
use crate::model::time::now_ns;
use crate::store::{AlarmFilter, VehicleQuery};

#[derive(Debug, Serialize)]
pub(crate) struct Health {
    pub status: &'static str,
    pub version: &'static str,
}

/// `GET /api/v1/health`: 200 while the process serves.
pub(crate) async fn health() -> Json<Health> {
    Json(Health {
        status: "ok",
        version: env!("CARGO_PKG_VERSION"),
    })
}

#[derive(Debug, Serialize)]
pub(crate) struct Ready {
    pub ready: bool,
    pub source: String,
    pub message: Option<String>,
}

/// `GET /api/v1/ready`: 200 when ingest is ready (the source delivering, its last block at most
/// `stale_after_s` ago), else 503 with the reason.
pub(crate) async fn ready(State(st): State<AppState>) -> Response {
    let s = st.live.ingest();
    if s.ready {
        Json(Ready {
            ready: true,
            source: s.source,
            message: s.message,
        })
        .into_response()
    } else {
        error_response(
            StatusCode::SERVICE_UNAVAILABLE,
            "not_ready",
            s.message
                .as_deref()
                .unwrap_or("not ready: the store or the source is not up yet"),
        )
    }
}

/// `GET /api/v1/site`
pub(crate) async fn site(State(st): State<AppState>) -> Json<PublishedSite> {
    Json(PublishedSite::clone(&st.published_site))
}

#[derive(Debug, Serialize)]
pub(crate) struct Status {
    pub site: String,
    pub now_ns: i64,
    pub ingest: IngestStatus,
    /// Firing or acknowledged alarms.
    pub open_alarms: usize,
    pub stored_vehicles: i64,
    pub last_vehicle: Option<VehicleView>,
}

/// `GET /api/v1/status`
pub(crate) async fn status(State(st): State<AppState>) -> Result<Json<Status>, ApiError> {
    let open = st.store.alarms(AlarmFilter::Open, 10_000).await?.len();
    let last = st
        .store
        .list_vehicles(&VehicleQuery {
            limit: 1,
            descending: true,
            ..VehicleQuery::default()
        })
        .await?
        .items
        .pop()
        .map(VehicleView::from);
    Ok(Json(Status {
        site: st.site.name.clone(),
        now_ns: now_ns(),
        ingest: st.live.ingest(),
        open_alarms: open,
        stored_vehicles: st.store.vehicle_count().await?,
        last_vehicle: last,
    }))
}

/// `GET /metrics` (OpenMetrics text). Store-derived values are best effort: a store failure
/// leaves them at their last value rather than failing the scrape.
pub(crate) async fn metrics(State(st): State<AppState>) -> Response {
    let open = match st.store.alarms(AlarmFilter::Open, 10_000).await {
        Ok(a) => Some(a.len() as i64),
        Err(e) => {
            tracing::warn!(error = %e, "metrics: cannot count open alarms");
            None
        }
    };
    let outbox = st.store.outbox_stats().await.unwrap_or_else(|e| {
        tracing::warn!(error = %e, "metrics: cannot read outbox stats");
        Vec::new()
    });
    let body = st
        .metrics
        .render(&st.live.ingest(), open, st.dispatcher.as_ref(), &outbox);
    (
        [(
            header::CONTENT_TYPE,
            "application/openmetrics-text; version=1.0.0; charset=utf-8",
        )],
        body,
    )
        .into_response()
}

/// `GET /openapi.json`
pub(crate) async fn openapi(State(st): State<AppState>) -> Json<serde_json::Value> {
    Json(crate::api::openapi::document(&st.config.external_url))
}
