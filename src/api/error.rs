//! The API's one error type and the one place where errors become HTTP responses.
//!
//! Every handler returns `Result<_, ApiError>`; extractor rejections (bad query string, bad path
//! parameter, bad JSON, body too large) are converted into it by the `Api*` extractors in
//! `extract`, and responses made outside the handlers (the body-limit and timeout layers, axum's
//! 405) are rewritten by [`json_errors`], so every error a client sees has the same body:
//! `{"error": {"code": "...", "message": "..."}}`. Client mistakes get a 4xx; a 5xx means a real
//! internal failure and is logged with `tracing`.

use axum::Json;
use axum::extract::rejection::{BytesRejection, JsonRejection, PathRejection, QueryRejection};
use axum::http::{HeaderValue, StatusCode, header};
use axum::response::{IntoResponse, Response};
use serde::Serialize;

use crate::store::StoreError;

/// Everything that can go wrong in a request.
#[derive(Debug, thiserror::Error)]
pub enum ApiError {
    /// A bad query parameter, path parameter or body; `code` is machine-readable.
    #[error("{message}")]
    BadRequest { code: &'static str, message: String },
    /// No or a wrong `Authorization: Bearer` token on a state-changing request.
    #[error(
        "this request changes state and needs `Authorization: Bearer <token>` with the configured API token"
    )]
    Unauthorized,
    /// The request is understood but not allowed (e.g. no token is configured at all).
    #[error("{0}")]
    Forbidden(String),
    #[error("{0}")]
    NotFound(String),
    /// The request conflicts with the current state (e.g. acknowledging a resolved alarm).
    #[error("{0}")]
    Conflict(String),
    #[error("{0}")]
    PayloadTooLarge(String),
    /// Well-formed but invalid content (e.g. a calibration for another site).
    #[error("{0}")]
    Unprocessable(String),
    /// The daemon cannot serve this now (command not answered, not ready); retry later.
    #[error("{0}")]
    Unavailable(String),
    /// A real internal failure.
    #[error("{0}")]
    Internal(String),
    #[error(transparent)]
    Store(#[from] StoreError),
    /// An axum extractor rejection, with axum's status and message.
    #[error("{message}")]
    Rejection { status: StatusCode, message: String },
}

impl ApiError {
    /// A 400 with a machine-readable code.
    pub(crate) fn bad_request(code: &'static str, message: impl Into<String>) -> Self {
        ApiError::BadRequest {
            code,
            message: message.into(),
        }
    }

    /// The HTTP status of this error.
    pub(crate) fn status(&self) -> StatusCode {
        match self {
            ApiError::BadRequest { .. } => StatusCode::BAD_REQUEST,
            ApiError::Unauthorized => StatusCode::UNAUTHORIZED,
            ApiError::Forbidden(_) => StatusCode::FORBIDDEN,
            ApiError::NotFound(_) => StatusCode::NOT_FOUND,
            ApiError::Conflict(_) => StatusCode::CONFLICT,
            ApiError::PayloadTooLarge(_) => StatusCode::PAYLOAD_TOO_LARGE,
            ApiError::Unprocessable(_) => StatusCode::UNPROCESSABLE_ENTITY,
            ApiError::Unavailable(_) => StatusCode::SERVICE_UNAVAILABLE,
            ApiError::Internal(_) => StatusCode::INTERNAL_SERVER_ERROR,
            ApiError::Store(e) => match e {
                StoreError::NotFound { .. } => StatusCode::NOT_FOUND,
                StoreError::BadCursor(_) => StatusCode::BAD_REQUEST,
                StoreError::Invalid(_) => StatusCode::CONFLICT,
                _ => StatusCode::INTERNAL_SERVER_ERROR,
            },
            ApiError::Rejection { status, .. } => *status,
        }
    }

    /// The machine-readable code of this error.
    pub(crate) fn code(&self) -> &'static str {
        match self {
            ApiError::BadRequest { code, .. } => code,
            ApiError::Store(StoreError::BadCursor(_)) => "bad_cursor",
            other => code_of(other.status()),
        }
    }

    /// The message shown to the client; internal details stay in the log.
    fn client_message(&self) -> String {
        if self.status().is_server_error() {
            match self {
                ApiError::Unavailable(m) => m.clone(),
                ApiError::Store(_) => "internal error in the store (see the daemon log)".into(),
                _ => "internal error (see the daemon log)".into(),
            }
        } else {
            self.to_string()
        }
    }
}

/// The code used for a status when nothing more specific is known.
pub(crate) fn code_of(status: StatusCode) -> &'static str {
    match status.as_u16() {
        400 => "bad_request",
        401 => "unauthorized",
        403 => "forbidden",
        404 => "not_found",
        405 => "method_not_allowed",
        408 => "timeout",
        409 => "conflict",
        413 => "payload_too_large",
        414 => "uri_too_long",
        415 => "unsupported_media_type",
        422 => "unprocessable",
        431 => "headers_too_large",
        503 => "unavailable",
        s if s >= 500 => "internal",
        _ => "error",
    }
}

#[derive(Serialize)]
struct ErrorBody<'a> {
    error: ErrorDetail<'a>,
}

#[derive(Serialize)]
struct ErrorDetail<'a> {
    code: &'a str,
    message: &'a str,
}

/// The JSON error response for `status`, `code`, `message`.
pub(crate) fn error_response(status: StatusCode, code: &str, message: &str) -> Response {
    let body = ErrorBody {
        error: ErrorDetail { code, message },
    };
    (status, Json(body)).into_response()
}

impl IntoResponse for ApiError {
    fn into_response(self) -> Response {
        let status = self.status();
        if status.is_server_error() {
            tracing::error!(error = %self, status = status.as_u16(), "API request failed");
        } else {
            tracing::debug!(error = %self, status = status.as_u16(), "API request refused");
        }
        let mut resp = error_response(status, self.code(), &self.client_message());
        if status == StatusCode::UNAUTHORIZED {
            resp.headers_mut()
                .insert(header::WWW_AUTHENTICATE, HeaderValue::from_static("Bearer"));
        }
        resp
    }
}

macro_rules! from_rejection {
    ($($t:ty),*) => {$(
        impl From<$t> for ApiError {
            fn from(r: $t) -> Self {
                ApiError::Rejection { status: r.status(), message: r.body_text() }
            }
        }
    )*};
}
from_rejection!(QueryRejection, PathRejection, JsonRejection);

impl From<BytesRejection> for ApiError {
    /// A body that stops arriving (the body-timeout layer's error somewhere in the source chain)
    /// is the client's doing: 408, not the 400 axum gives every unknown body error.
    fn from(r: BytesRejection) -> Self {
        let mut source: Option<&(dyn std::error::Error + 'static)> = Some(&r);
        while let Some(e) = source {
            if e.is::<tower_http::timeout::TimeoutError>() {
                return ApiError::Rejection {
                    status: StatusCode::REQUEST_TIMEOUT,
                    message: "the request body did not arrive in time".into(),
                };
            }
            source = e.source();
        }
        ApiError::Rejection {
            status: r.status(),
            message: r.body_text(),
        }
    }
}

/// The daemon's refusals of a [`ControlCommand`](super::ControlCommand), mapped to HTTP here and nowhere else.
impl From<crate::daemon::status::CommandError> for ApiError {
    fn from(e: crate::daemon::status::CommandError) -> Self {
        use crate::daemon::status::CommandError as C;
        use crate::monitor::MonitorError as M;
        match e {
            C::Store(s) => ApiError::Store(s),
            C::Monitor(m @ M::UnknownAlarm(_)) => ApiError::NotFound(m.to_string()),
            C::Monitor(m @ M::NotFiring { .. }) => ApiError::Conflict(m.to_string()),
            C::Monitor(m @ (M::InvalidConfig(_) | M::StateMismatch(_))) => {
                ApiError::Internal(m.to_string())
            }
            C::Unprocessable(m) => ApiError::Unprocessable(m),
        }
    }
}

/// A complete HTTP/1.1 response (head and JSON body) for what hyper refuses before the router
/// sees a request: 400 (unparsable request line or header), 414 (URI too long), 431 (request
/// head too large). The connection is closed after it, as hyper does.
pub(crate) fn http_layer_response(status: u16) -> Vec<u8> {
    let message = match status {
        414 => "the request URI is too long",
        431 => "the request head (request line and headers) is too large",
        _ => "the request could not be parsed as HTTP/1.1",
    };
    raw_response(status, message)
}

/// The response to a connection over the API's connection cap (`api_max_connections`).
pub(crate) fn over_capacity_response(cap: usize) -> Vec<u8> {
    raw_response(
        503,
        &format!("the API has {cap} open connections, its limit; retry later"),
    )
}

fn raw_response(status: u16, message: &str) -> Vec<u8> {
    let status = StatusCode::from_u16(status).unwrap_or(StatusCode::BAD_REQUEST);
    let body = serde_json::to_vec(&ErrorBody {
        error: ErrorDetail {
            code: code_of(status),
            message,
        },
    })
    .unwrap_or_default();
    let mut out = format!(
        "HTTP/1.1 {} {}\r\ncontent-type: application/json\r\ncontent-length: {}\r\nconnection: close\r\n\r\n",
        status.as_u16(),
        status.canonical_reason().unwrap_or("Error"),
        body.len()
    )
    .into_bytes();
    out.extend_from_slice(&body);
    out
}

/// Rewrites every error response that is not already JSON (axum's 404/405, the body-limit 413,
/// the timeout layer's 503) into the JSON error body, keeping its status.
pub(crate) async fn json_errors(resp: Response) -> Response {
    let status = resp.status();
    if !(status.is_client_error() || status.is_server_error()) {
        return resp;
    }
    let is_json = resp
        .headers()
        .get(header::CONTENT_TYPE)
        .and_then(|v| v.to_str().ok())
        .is_some_and(|v| v.starts_with("application/json"));
    if is_json {
        return resp;
    }
    let (parts, body) = resp.into_parts();
    let text = axum::body::to_bytes(body, 4096)
        .await
        .ok()
        .and_then(|b| String::from_utf8(b.to_vec()).ok())
        .filter(|t| !t.trim().is_empty());
    let message = text.unwrap_or_else(|| match status.as_u16() {
        404 => "no such route".to_string(),
        405 => "method not allowed on this route".to_string(),
        408 | 503 => "the request took too long and was cancelled".to_string(),
        413 => "the request body is larger than the configured limit".to_string(),
        _ => status.canonical_reason().unwrap_or("error").to_string(),
    });
    if status.is_server_error() {
        tracing::warn!(status = status.as_u16(), %message, "API request ended with an error");
    }
    let mut out = error_response(status, code_of(status), &message);
    // Keep headers such as `Allow` (405) and `WWW-Authenticate` (401).
    for (k, v) in parts.headers.iter() {
        if k != header::CONTENT_TYPE && k != header::CONTENT_LENGTH {
            out.headers_mut().insert(k.clone(), v.clone());
        }
    }
    out
}
