//! Alarms: the list (open, past or all), one alarm with its history and the delivery status of
//! its webhooks, and acknowledging one through the daemon.

use axum::Json;
use axum::extract::State;
use serde::{Deserialize, Serialize};

use crate::alert::ReceiverMetrics;
use crate::api::error::ApiError;
use crate::api::extract::{ApiBody, ApiPath, ApiQuery, Authorized};
use crate::api::routes::vehicles::check_limit;
use crate::api::state::{AppState, ControlCommand};
use crate::store::{AlarmEventRow, AlarmFilter, AlarmRow, Delivery};

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub(crate) struct AlarmsParams {
    pub state: Option<AlarmFilter>,
    pub limit: Option<u32>,
}

#[derive(Debug, Serialize)]
pub(crate) struct AlarmList {
    pub items: Vec<AlarmRow>,
}

/// `GET /api/v1/alarms`
pub(crate) async fn list(
    State(st): State<AppState>,
    ApiQuery(p): ApiQuery<AlarmsParams>,
) -> Result<Json<AlarmList>, ApiError> {
    let limit = check_limit(p.limit, 100, 10_000)?;
    let items = st
        .store
        .alarms(p.state.unwrap_or(AlarmFilter::Open), limit)
        .await?;
    Ok(Json(AlarmList { items }))
}

#[derive(Debug, Serialize)]
pub(crate) struct AlarmDetail {
    pub alarm: AlarmRow,
    pub events: Vec<AlarmEventRow>,
    pub deliveries: Vec<Delivery>,
    /// Per-receiver counters and breaker state; empty when no dispatcher runs.
    pub receivers: Vec<ReceiverMetrics>,
}

/// `GET /api/v1/alarms/{id}`
pub(crate) async fn one(
    State(st): State<AppState>,
    ApiPath(id): ApiPath<i64>,
) -> Result<Json<AlarmDetail>, ApiError> {
    let alarm = st
        .store
        .alarm(id)
        .await?
        .ok_or_else(|| ApiError::NotFound(format!("no alarm with id {id}")))?;
    let events = st.store.alarm_events(id).await?;
    let deliveries = st.store.deliveries_for_alarm(id).await?;
    let receivers = st
        .dispatcher
        .as_ref()
        .map(|d| d.metrics())
        .unwrap_or_default();
    Ok(Json(AlarmDetail {
        alarm,
        events,
        deliveries,
        receivers,
    }))
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct AckBody {
    by: Option<String>,
}

/// Who acknowledges when the body names no one.
pub(crate) const DEFAULT_ACK_BY: &str = "api";

/// `POST /api/v1/alarms/{id}/ack` (bearer token; body optional `{"by": "name"}`)
pub(crate) async fn ack(
    _auth: Authorized,
    State(st): State<AppState>,
    ApiPath(id): ApiPath<i64>,
    ApiBody(body): ApiBody,
) -> Result<Json<AlarmRow>, ApiError> {
    let by = if body.iter().all(u8::is_ascii_whitespace) {
        DEFAULT_ACK_BY.to_string()
    } else {
        let b: AckBody = serde_json::from_slice(&body).map_err(|e| {
            ApiError::bad_request(
                "bad_json",
                format!("the body must be empty or {{\"by\": \"name\"}}: {e}"),
            )
        })?;
        match b.by.map(|s| s.trim().to_string()) {
            None => DEFAULT_ACK_BY.to_string(),
            Some(s)
                if s.is_empty() || s.chars().count() > 100 || s.chars().any(char::is_control) =>
            {
                return Err(ApiError::Unprocessable(
                    "`by` must be 1 to 100 printable characters".into(),
                ));
            }
            Some(s) => s,
        }
    };
    // Answer 404/409 here rather than bothering the daemon.
    let alarm = st
        .store
        .alarm(id)
        .await?
        .ok_or_else(|| ApiError::NotFound(format!("no alarm with id {id}")))?;
    if alarm.resolved_ns.is_some() {
        return Err(ApiError::Conflict(format!(
            "alarm {id} is resolved; only an open alarm can be acknowledged"
        )));
    }
    let row = st
        .ask("acknowledge alarm", |reply| ControlCommand::Acknowledge {
            alarm_id: id,
            by,
            reply,
        })
        .await?;
    Ok(Json(row))
}
