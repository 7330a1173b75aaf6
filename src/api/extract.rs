//! Extractors that turn every rejection into an [`ApiError`], the bearer-token guard, and the
//! parsing of time parameters (integer ns or RFC 3339).
//!
//! axum's own extractors answer a bad query string or path with a plain-text body; wrapping them
//! here keeps the one JSON error format without repeating `map_err` in every handler.

use axum::body::Bytes;
use axum::extract::{FromRequest, FromRequestParts, Path, Query, Request};
use axum::http::header;
use axum::http::request::Parts;
use serde::de::DeserializeOwned;

use super::error::ApiError;
use super::state::AppState;

/// `Query<T>` whose rejection is an [`ApiError`] (400).
#[derive(Debug)]
pub(crate) struct ApiQuery<T>(pub T);

impl<T: DeserializeOwned + Send, S: Send + Sync> FromRequestParts<S> for ApiQuery<T> {
    type Rejection = ApiError;

    async fn from_request_parts(parts: &mut Parts, state: &S) -> Result<Self, Self::Rejection> {
        let Query(v) = Query::<T>::from_request_parts(parts, state).await?;
        Ok(ApiQuery(v))
    }
}

/// `Path<T>` whose rejection is an [`ApiError`] (400).
#[derive(Debug)]
pub(crate) struct ApiPath<T>(pub T);

impl<T: DeserializeOwned + Send, S: Send + Sync> FromRequestParts<S> for ApiPath<T> {
    type Rejection = ApiError;

    async fn from_request_parts(parts: &mut Parts, state: &S) -> Result<Self, Self::Rejection> {
        let Path(v) = Path::<T>::from_request_parts(parts, state).await?;
        Ok(ApiPath(v))
    }
}

/// The raw body (`Bytes`) whose rejection is an [`ApiError`]: 413 over the limit, 408 when the
/// body stops arriving.
#[derive(Debug)]
pub(crate) struct ApiBody(pub Bytes);

impl<S: Send + Sync> FromRequest<S> for ApiBody {
    type Rejection = ApiError;

    async fn from_request(req: Request, state: &S) -> Result<Self, Self::Rejection> {
        Ok(ApiBody(Bytes::from_request(req, state).await?))
    }
}

/// Proof that the request carried the configured bearer token. Put it first among a handler's
/// arguments so that an unauthenticated request is refused before its body is read.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Authorized;

impl FromRequestParts<AppState> for Authorized {
    type Rejection = ApiError;

    async fn from_request_parts(
        parts: &mut Parts,
        state: &AppState,
    ) -> Result<Self, Self::Rejection> {
        let Some(expected) = state.config.token.as_deref().filter(|t| !t.is_empty()) else {
            return Err(ApiError::Forbidden(
                "state-changing requests are disabled because no API token is configured; start \
                 the daemon with the token in the environment variable named by `[daemon] \
                 token_env` in the site file (default BRIDGEWATCH_TOKEN) and send it as \
                 `Authorization: Bearer <token>`"
                    .into(),
            ));
        };
        let given = parts
            .headers
            .get(header::AUTHORIZATION)
            .and_then(|v| v.to_str().ok())
            .and_then(|v| {
                let (scheme, token) = v.trim().split_once(' ')?;
                scheme.eq_ignore_ascii_case("bearer").then(|| token.trim())
            });
        match given {
            Some(t) if constant_time_eq(t.as_bytes(), expected.as_bytes()) => Ok(Authorized),
            _ => Err(ApiError::Unauthorized),
        }
    }
}

/// Compares without an early exit on the first differing byte (the length may leak).
fn constant_time_eq(a: &[u8], b: &[u8]) -> bool {
    a.len() == b.len() && a.iter().zip(b).fold(0u8, |acc, (x, y)| acc | (x ^ y)) == 0
}

/// Parses a time parameter: an integer (ns since the Unix epoch) or an RFC 3339 timestamp
/// (`2026-12-13T08:00:00Z`, `2026-12-13T10:00:00.5+02:00`).
pub(crate) fn parse_time(name: &str, value: &str) -> Result<i64, ApiError> {
    let v = value.trim();
    if let Ok(ns) = v.parse::<i64>() {
        return Ok(ns);
    }
    crate::model::time::parse_rfc3339(v).ok_or_else(|| {
        ApiError::bad_request(
            "bad_time",
            format!(
                "{name}={value:?} is neither an integer (ns since the Unix epoch) nor an RFC 3339 \
                 timestamp such as 2026-12-13T08:00:00Z"
            ),
        )
    })
}

/// An optional time parameter.
pub(crate) fn opt_time(name: &str, value: Option<&str>) -> Result<Option<i64>, ApiError> {
    value.map(|v| parse_time(name, v)).transpose()
}

/// A time range `[from, to)`; `from` must be before `to` when both are given.
pub(crate) fn time_range(
    from: Option<&str>,
    to: Option<&str>,
) -> Result<(Option<i64>, Option<i64>), ApiError> {
    let from = opt_time("from", from)?;
    let to = opt_time("to", to)?;
    if let (Some(a), Some(b)) = (from, to)
        && a >= b
    {
        return Err(ApiError::bad_request(
            "bad_time_range",
            format!("from ({a} ns) must be before to ({b} ns)"),
        ));
    }
    Ok((from, to))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn time_parameters() {
        assert_eq!(parse_time("from", "42").unwrap(), 42);
        assert!(parse_time("from", "soon").is_err());
    }

    #[test]
    fn token_comparison() {
        assert!(constant_time_eq(b"secret", b"secret"));
        assert!(!constant_time_eq(b"secret", b"secreT"));
        assert!(!constant_time_eq(b"secret", b"secret2"));
    }
}
