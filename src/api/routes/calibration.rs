//! Influence-line calibrations: the active one, the list of versions, one version, and uploading
//! a new one (validated against the site, stored, optionally activated through the daemon).

use axum::Json;
use axum::extract::State;
use axum::http::StatusCode;
use serde::{Deserialize, Serialize};
use serde_json::json;

use crate::api::error::ApiError;
use crate::api::extract::{ApiBody, ApiPath, ApiQuery, Authorized};
use crate::api::state::{AppState, ControlCommand};
use crate::store::{CalibrationMeta, CalibrationRow};
use crate::wim::calibrate::Calibration;

/// `GET /api/v1/calibration`
pub(crate) async fn active(State(st): State<AppState>) -> Result<Json<CalibrationRow>, ApiError> {
    st.store
        .active_calibration()
        .await?
        .map(Json)
        .ok_or_else(|| {
            ApiError::NotFound(
                "no calibration is active: weights come from the theoretical influence lines"
                    .into(),
            )
        })
}

#[derive(Debug, Serialize)]
pub(crate) struct CalibrationList {
    /// Newest first, without their data.
    pub items: Vec<CalibrationRow>,
}

/// `GET /api/v1/calibration/selfcal`: the steer-axle self-calibration as last committed — per
/// lane the correction applied to the reported weights, the trucks in the window, the reference
/// and `drift_exceeded` (docs/calibration.md, "Between campaigns").
pub(crate) async fn selfcal(
    State(st): State<AppState>,
) -> Json<crate::daemon::status::SelfCalView> {
    Json(st.live.selfcal())
}

/// `GET /api/v1/calibrations`
pub(crate) async fn list(State(st): State<AppState>) -> Result<Json<CalibrationList>, ApiError> {
    Ok(Json(CalibrationList {
        items: st.store.list_calibrations().await?,
    }))
}

/// `GET /api/v1/calibrations/{id}`
pub(crate) async fn one(
    State(st): State<AppState>,
    ApiPath(id): ApiPath<i64>,
) -> Result<Json<CalibrationRow>, ApiError> {
    st.store
        .calibration(id)
        .await?
        .map(Json)
        .ok_or_else(|| ApiError::NotFound(format!("no calibration with id {id}")))
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub(crate) struct UploadParams {
    #[serde(default)]
    pub activate: bool,
    pub label: Option<String>,
}

#[derive(Debug, Serialize)]
pub(crate) struct Uploaded {
    pub id: i64,
    pub active: bool,
    pub label: String,
    pub metadata: serde_json::Value,
}

/// What the list shows about a calibration file.
fn metadata(c: &Calibration) -> serde_json::Value {
    json!({
        "format_version": c.format_version,
        "site": c.site,
        "created": c.created,
        "method": c.method,
        "lanes": c.lanes.iter().map(|l| json!({
            "lane": l.lane,
            "weighing_channels": l.weighing_channels,
            "acceleration_channel": l.acceleration_channel,
            "has_acceleration_line": l.acceleration.is_some(),
            "trucks": l.trucks,
            "temperature_range_c": l.temperature_range_c,
            "speed_range_mps": l.speed_range_mps,
        })).collect::<Vec<_>>(),
    })
}

/// `POST /api/v1/calibrations[?activate=true&label=...]` (bearer token; body = calibration JSON)
pub(crate) async fn upload(
    _auth: Authorized,
    State(st): State<AppState>,
    ApiQuery(p): ApiQuery<UploadParams>,
    ApiBody(body): ApiBody,
) -> Result<(StatusCode, Json<Uploaded>), ApiError> {
    let text = std::str::from_utf8(&body)
        .map_err(|_| ApiError::bad_request("bad_body", "the body is not UTF-8 text"))?;
    if text.trim().is_empty() {
        return Err(ApiError::bad_request(
            "bad_body",
            "the body must be a calibration file (JSON, as `bridgewatch calibrate` writes it)",
        ));
    }
    if serde_json::from_str::<serde::de::IgnoredAny>(text).is_err() {
        return Err(ApiError::bad_request(
            "bad_json",
            "the body is not valid JSON",
        ));
    }
    let cal = Calibration::from_json(text)
        .map_err(|e| ApiError::Unprocessable(format!("not a usable calibration: {e}")))?;
    cal.check_site(&st.site).map_err(|e| {
        ApiError::Unprocessable(format!(
            "the calibration does not fit site {:?}: {e}",
            st.site.name
        ))
    })?;
    if cal.site != st.site.name {
        tracing::warn!(calibration_site = %cal.site, site = %st.site.name,
            "calibration names another site but fits this one's lanes and channels");
    }
    let label = p
        .label
        .filter(|l| !l.trim().is_empty())
        .unwrap_or_else(|| format!("{} {:?} {}", cal.site, cal.method, cal.created));
    let meta = CalibrationMeta {
        label: label.clone(),
        metadata: metadata(&cal),
    };
    // Store the parsed document (canonical JSON), not the raw text.
    let data = serde_json::to_value(&cal)
        .map_err(|e| ApiError::Internal(format!("calibration does not serialise: {e}")))?;
    let id = st.store.insert_calibration(&meta, &data, false).await?;
    tracing::info!(id, %label, "calibration stored");
    if p.activate {
        st.ask("activate calibration", |reply| ControlCommand::ActivateCalibration { id, reply })
            .await
            .map_err(|e| match e {
                ApiError::Unavailable(m) => ApiError::Unavailable(format!(
                    "calibration stored as id {id} but not activated: {m}; retry with POST /api/v1/calibrations/{id}/activate"
                )),
                other => other,
            })?;
    }
    Ok((
        StatusCode::CREATED,
        Json(Uploaded {
            id,
            active: p.activate,
            label,
            metadata: meta.metadata,
        }),
    ))
}

#[derive(Debug, Serialize)]
pub(crate) struct Activated {
    pub id: i64,
    pub active: bool,
}

/// `POST /api/v1/calibrations/{id}/activate` (bearer token)
pub(crate) async fn activate(
    _auth: Authorized,
    State(st): State<AppState>,
    ApiPath(id): ApiPath<i64>,
) -> Result<Json<Activated>, ApiError> {
    if st.store.calibration(id).await?.is_none() {
        return Err(ApiError::NotFound(format!("no calibration with id {id}")));
    }
    st.ask("activate calibration", |reply| {
        ControlCommand::ActivateCalibration { id, reply }
    })
    .await?;
    Ok(Json(Activated { id, active: true }))
}
