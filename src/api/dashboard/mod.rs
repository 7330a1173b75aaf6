//! The operator dashboard (issue 5): a few static pages of HTML, CSS and JavaScript compiled into
//! the binary and served from the API's own router at `/`, so a control room needs nothing but the
//! daemon's port and a browser — no separate server, no files on disk, nothing from a CDN.
//!
//! The page is a single document with hash routes (`#/overview`, `#/vehicles`, `#/vehicles/42`,
//! `#/indicators`, `#/alarms`); it reads the JSON API (`/api/v1/...`) every few seconds and draws
//! with the vendored uPlot (`assets/vendor/`). No physics is done in JavaScript: every derived
//! number (regressions, histograms, frequency fits) comes from an endpoint that calls the
//! monitor's own functions. See `docs/dashboard.md`.

use axum::Router;
use axum::extract::Path;
use axum::http::{HeaderMap, HeaderValue, StatusCode, header};
use axum::response::{IntoResponse, Redirect, Response};
use axum::routing::get;

use crate::api::ApiError;

/// One compiled-in file.
struct Asset {
    name: &'static str,
    content_type: &'static str,
    body: &'static [u8],
}

/// Every asset the page loads, by the name under `/dashboard/`.
const ASSETS: &[Asset] = &[
    Asset {
        name: "index.html",
        content_type: "text/html; charset=utf-8",
        body: include_bytes!("assets/index.html"),
    },
    Asset {
        name: "app.css",
        content_type: "text/css; charset=utf-8",
        body: include_bytes!("assets/app.css"),
    },
    Asset {
        name: "app.js",
        content_type: "text/javascript; charset=utf-8",
        body: include_bytes!("assets/app.js"),
    },
    Asset {
        name: "vendor/uPlot.iife.min.js",
        content_type: "text/javascript; charset=utf-8",
        body: include_bytes!("assets/vendor/uPlot.iife.min.js"),
    },
    Asset {
        name: "vendor/uPlot.min.css",
        content_type: "text/css; charset=utf-8",
        body: include_bytes!("assets/vendor/uPlot.min.css"),
    },
    Asset {
        name: "favicon.svg",
        content_type: "image/svg+xml",
        body: include_bytes!("assets/favicon.svg"),
    },
];

/// 64-bit FNV-1a: a strong enough validator for files that only change with the binary.
const fn fnv1a(bytes: &[u8]) -> u64 {
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    let mut i = 0;
    while i < bytes.len() {
        h ^= bytes[i] as u64;
        h = h.wrapping_mul(0x0000_0100_0000_01b3);
        i += 1;
    }
    h
}

/// The strong ETag of an asset: its content hash, quoted.
fn etag(a: &Asset) -> String {
    format!("\"{:016x}\"", fnv1a(a.body))
}

/// Serves `a`, or 304 when the client's `If-None-Match` already names its ETag. `no-cache` makes
/// the browser revalidate each time (a new binary shows at once); the 304 keeps that cheap.
fn serve(a: &Asset, headers: &HeaderMap) -> Response {
    let tag = etag(a);
    let matches = headers
        .get(header::IF_NONE_MATCH)
        .and_then(|v| v.to_str().ok())
        .is_some_and(|v| v.split(',').any(|t| t.trim() == tag || t.trim() == "*"));
    let mut resp = if matches {
        StatusCode::NOT_MODIFIED.into_response()
    } else {
        ([(header::CONTENT_TYPE, a.content_type)], a.body).into_response()
    };
    let h = resp.headers_mut();
    if let Ok(v) = HeaderValue::from_str(&tag) {
        h.insert(header::ETAG, v);
    }
    h.insert(header::CACHE_CONTROL, HeaderValue::from_static("no-cache"));
    h.insert(
        header::X_CONTENT_TYPE_OPTIONS,
        HeaderValue::from_static("nosniff"),
    );
    // Everything is same-origin: no inline script, no remote resource, no framing.
    h.insert(
        header::CONTENT_SECURITY_POLICY,
        HeaderValue::from_static(
            "default-src 'self'; img-src 'self' data:; style-src 'self' 'unsafe-inline'; \
             frame-ancestors 'none'",
        ),
    );
    resp
}

fn find(name: &str) -> Option<&'static Asset> {
    ASSETS.iter().find(|a| a.name == name)
}

async fn index(headers: HeaderMap) -> Response {
    match find("index.html") {
        Some(a) => serve(a, &headers),
        None => ApiError::Internal("index.html is not compiled in".into()).into_response(),
    }
}

async fn asset(Path(name): Path<String>, headers: HeaderMap) -> Response {
    match find(&name) {
        Some(a) => serve(a, &headers),
        None => ApiError::NotFound(format!("no dashboard asset {name}")).into_response(),
    }
}

/// The dashboard's routes: `/` (the page), `/dashboard` (→ `/`) and `/dashboard/{*file}`
/// (its assets). They need no state, so they merge into any router.
pub(crate) fn routes<S: Clone + Send + Sync + 'static>() -> Router<S> {
    Router::new()
        .route("/", get(index))
        .route("/dashboard", get(|| async { Redirect::permanent("/") }))
        .route("/dashboard/", get(|| async { Redirect::permanent("/") }))
        .route("/dashboard/{*file}", get(asset))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn fnv1a_matches_the_published_test_vectors() {
        // Reference values of 64-bit FNV-1a from the FNV authors' test suite
        // (http://www.isthe.com/chongo/src/fnv/test_fnv.c): "" and "a".
        assert_eq!(fnv1a(b""), 0xcbf2_9ce4_8422_2325);
        assert_eq!(fnv1a(b"a"), 0xaf63_dc4c_8601_ec8c);
        assert_eq!(fnv1a(b"foobar"), 0x8594_4171_f739_67e8);
    }

    #[test]
    fn every_asset_the_page_names_is_compiled_in() {
        let html = std::str::from_utf8(find("index.html").unwrap().body).unwrap();
        for a in ASSETS.iter().filter(|a| a.name != "index.html") {
            assert!(
                html.contains(&format!("/dashboard/{}", a.name)),
                "index.html does not load {}",
                a.name
            );
        }
        // And the page loads nothing from elsewhere.
        assert!(!html.contains("http://") && !html.contains("https://"));
    }
}
