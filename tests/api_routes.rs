//! The HTTP API against a real store in a temp dir: every route's happy path, paging, CSV,
//! the JSON error contract (400/401/403/404/409/413/422/503), the acknowledge and calibration
//! flows through a stand-in for the daemon's command loop, `/openapi.json` against the router,
//! and `/metrics`.

use std::collections::{BTreeMap, BTreeSet};
use std::sync::Arc;
use std::time::Duration;

use axum::Router;
use axum::body::{Body, to_bytes};
use axum::http::{Method, Request, StatusCode, header};
use serde_json::{Value, json};
use tokio::sync::mpsc;
use tower::ServiceExt;

use bridgewatch::alert::{AlertConfig, Dispatcher, Receiver};
use bridgewatch::api::{
    self, ApiConfig, AppState, CommandError, ControlCommand, IngestStatus, Live, Metrics,
};
use bridgewatch::config::monitor::Statistic;
use bridgewatch::config::{Config, Site};
use bridgewatch::model::time::now_ns;
use bridgewatch::model::{
    EventSignals, RejectReason, RejectedEvent, VehicleRecord, WarningFlags, WeighResult,
};
use bridgewatch::monitor::{
    BinIndicators, Counters, IndicatorSnapshot, Phase, StatisticSnapshot as StatSnap, Summary,
};
use bridgewatch::store::{AlarmStatus, AlertNotice, NewOutbox, Store};
use bridgewatch::wim::InfluenceLine;
use bridgewatch::wim::calibrate::{
    Calibration, CalibrationMethod, FORMAT_VERSION, LaneCalibration,
};

const TOKEN: &str = "s3cret-token";
/// 2026-12-01T00:00:00Z = 1_796_083_200 s after the epoch (20_788 days × 86_400 s).
const DEC1_NS: i64 = 1_796_083_200 * 1_000_000_000;
const S: i64 = 1_000_000_000;

/// Vehicle `i`: lanes alternate 1, 2; one every 7 s; 2–5 axles of 40 + (a + i mod 7) kN.
fn record(i: usize) -> VehicleRecord {
    let axles = 2 + i % 4;
    let loads: Vec<f64> = (0..axles)
        .map(|a| 40_000.0 + 1_000.0 * (a + i % 7) as f64)
        .collect();
    VehicleRecord {
        time_ns: DEC1_NS + i as i64 * 7 * S,
        lane: (i % 2) as u8 + 1,
        speed_mps: 20.0 + (i % 9) as f64,
        spacings_m: (1..axles).map(|a| 1.0 + a as f64).collect(),
        class: ["11", "12", "22", "113"][axles - 2].to_string(),
        temperature_c: Some(12.5),
        strain: WeighResult {
            gvw_n: loads.iter().sum(),
            axle_loads_n: loads.clone(),
            reduced_chi2: 1.1,
            condition_number: 12.5,
            regularisation: 0.0,
        },
        acceleration: (!i.is_multiple_of(4)).then(|| WeighResult {
            gvw_n: loads.iter().sum::<f64>() * 0.9,
            axle_loads_n: loads.iter().map(|l| l * 0.9).collect(),
            reduced_chi2: f64::NAN,
            condition_number: 3.0,
            regularisation: 0.0,
        }),
        free_vibration_hz: None,
        flags: WarningFlags(if i.is_multiple_of(10) {
            WarningFlags::OVERLOAD
        } else {
            0
        }),
        truth_id: None,
    }
}

fn signals(i: usize) -> EventSignals {
    EventSignals {
        start_ns: record(i).time_ns - S / 2,
        sample_rate_hz: 512,
        weighing_sum: vec![1e-5; 64],
        weighing_fit: vec![0.9e-5; 64],
        acceleration: vec![],
        acceleration_fit: vec![],
        fad: [vec![1.0; 8], vec![2.0; 8]],
        axle_samples: vec![10.5, 30.25],
    }
}

const N_VEHICLES: usize = 237;

struct Fx {
    _dir: tempfile::TempDir,
    store: Store,
    live: Arc<Live>,
    metrics: Arc<Metrics>,
    site: Arc<Site>,
    state: AppState,
    app: Router,
}

/// How the stand-in daemon answers commands.
#[derive(Clone, Copy, PartialEq)]
enum Daemon {
    /// Applies commands to the store like the daemon does.
    Answers,
    /// Takes commands and never answers.
    Silent,
}

async fn fixture(token: Option<&str>, daemon: Daemon, config: ApiConfig) -> Fx {
    let dir = tempfile::tempdir().unwrap();
    let store = Store::open_path(&dir.path().join("bw.db")).await.unwrap();
    let rows: Vec<_> = (0..N_VEHICLES)
        .map(|i| (record(i), (i < 3).then(|| signals(i))))
        .collect();
    store.insert_vehicles(&rows).await.unwrap();
    let (tx, mut rx) = mpsc::channel::<ControlCommand>(8);
    let s2 = store.clone();
    tokio::spawn(async move {
        let mut parked = Vec::new();
        while let Some(cmd) = rx.recv().await {
            if daemon == Daemon::Silent {
                parked.push(cmd);
                continue;
            }
            match cmd {
                ControlCommand::Acknowledge {
                    alarm_id,
                    by,
                    reply,
                } => {
                    let r = s2
                        .acknowledge_alarm(alarm_id, &by, now_ns())
                        .await
                        .map_err(CommandError::from);
                    let _ = reply.send(r);
                }
                ControlCommand::ActivateCalibration { id, reply } => {
                    let r = s2
                        .activate_calibration(id)
                        .await
                        .map_err(CommandError::from);
                    let _ = reply.send(r);
                }
            }
        }
    });
    let site = Arc::new(Site::default_site());
    let live = Arc::new(Live::default());
    let metrics = Arc::new(Metrics::new());
    let state = AppState {
        store: store.clone(),
        site: site.clone(),
        published_site: Arc::new(Config::default_config().published_site()),
        live: live.clone(),
        config: Arc::new(ApiConfig {
            token: token.map(str::to_string),
            ..config
        }),
        metrics: metrics.clone(),
        commands: tx,
        dispatcher: None,
    };
    Fx {
        _dir: dir,
        store,
        live,
        metrics,
        site,
        app: api::router(state.clone()),
        state,
    }
}

async fn fx() -> Fx {
    fixture(Some(TOKEN), Daemon::Answers, ApiConfig::default()).await
}

struct Resp {
    status: StatusCode,
    content_type: String,
    headers: axum::http::HeaderMap,
    text: String,
}

impl Resp {
    fn json(&self) -> Value {
        serde_json::from_str(&self.text).unwrap_or_else(|e| panic!("not JSON ({e}): {}", self.text))
    }

    /// Asserts the JSON error contract and returns the code.
    fn error(&self, status: StatusCode) -> String {
        assert_eq!(self.status, status, "{}", self.text);
        assert!(
            self.content_type.starts_with("application/json"),
            "{}",
            self.content_type
        );
        let v = self.json();
        let msg = v["error"]["message"].as_str().expect("error.message");
        assert!(!msg.is_empty());
        v["error"]["code"].as_str().expect("error.code").to_string()
    }
}

async fn send(app: &Router, req: Request<Body>) -> Resp {
    let resp = app.clone().oneshot(req).await.unwrap();
    let status = resp.status();
    let headers = resp.headers().clone();
    let content_type = headers
        .get(header::CONTENT_TYPE)
        .map(|v| v.to_str().unwrap().to_string())
        .unwrap_or_default();
    let bytes = to_bytes(resp.into_body(), 64 << 20).await.unwrap();
    Resp {
        status,
        content_type,
        headers,
        text: String::from_utf8(bytes.to_vec()).unwrap(),
    }
}

async fn get(app: &Router, uri: &str) -> Resp {
    send(app, Request::get(uri).body(Body::empty()).unwrap()).await
}

async fn post(app: &Router, uri: &str, token: Option<&str>, body: impl Into<Body>) -> Resp {
    let mut b = Request::post(uri).header(header::CONTENT_TYPE, "application/json");
    if let Some(t) = token {
        b = b.header(header::AUTHORIZATION, format!("Bearer {t}"));
    }
    send(app, b.body(body.into()).unwrap()).await
}

/// Every route the router serves: (method, path as in the OpenAPI document).
const ROUTES: &[(&str, &str)] = &[
    ("get", "/api/v1/health"),
    ("get", "/api/v1/ready"),
    ("get", "/api/v1/site"),
    ("get", "/api/v1/status"),
    ("get", "/api/v1/vehicles"),
    ("get", "/api/v1/vehicles/counts"),
    ("get", "/api/v1/vehicles/{id}"),
    ("get", "/api/v1/vehicles/{id}/analysis"),
    ("get", "/api/v1/rejected"),
    ("get", "/api/v1/indicators"),
    ("get", "/api/v1/indicators/history"),
    ("get", "/api/v1/bins"),
    ("get", "/api/v1/baselines"),
    ("get", "/api/v1/alarms"),
    ("get", "/api/v1/alarms/{id}"),
    ("post", "/api/v1/alarms/{id}/ack"),
    ("get", "/api/v1/calibration"),
    ("get", "/api/v1/calibration/selfcal"),
    ("get", "/api/v1/calibrations"),
    ("post", "/api/v1/calibrations"),
    ("get", "/api/v1/calibrations/{id}"),
    ("post", "/api/v1/calibrations/{id}/activate"),
    ("get", "/metrics"),
    ("get", "/openapi.json"),
    ("get", "/api/v1/vehicles/histogram"),
    ("get", "/api/v1/vehicles/frequencies"),
    ("get", "/api/v1/indicators/series"),
];

#[tokio::test]
async fn openapi_documents_exactly_the_routes_the_router_serves() {
    let f = fx().await;
    let doc = get(&f.app, "/openapi.json").await.json();
    assert_eq!(doc["openapi"], "3.1.0");
    let documented: BTreeSet<(String, String)> = doc["paths"]
        .as_object()
        .unwrap()
        .iter()
        .flat_map(|(p, ops)| {
            ops.as_object()
                .unwrap()
                .keys()
                .map(|m| (m.clone(), p.clone()))
                .collect::<Vec<_>>()
        })
        .collect();
    let listed: BTreeSet<(String, String)> = ROUTES
        .iter()
        .map(|(m, p)| (m.to_string(), p.to_string()))
        .collect();
    assert_eq!(documented, listed);
    // Each listed route is really served: neither the router's fallback ("no route") nor 405.
    for (m, p) in ROUTES {
        let uri = p.replace("{id}", "1");
        let method = Method::from_bytes(m.to_uppercase().as_bytes()).unwrap();
        let r = send(
            &f.app,
            Request::builder()
                .method(method)
                .uri(&uri)
                .body(Body::empty())
                .unwrap(),
        )
        .await;
        assert_ne!(r.status, StatusCode::METHOD_NOT_ALLOWED, "{m} {uri}");
        assert!(!r.text.contains("no route"), "{m} {uri}: {}", r.text);
        // Every route has the standard error answers documented when it can fail on input.
        let op = &doc["paths"][*p][*m];
        assert!(op["responses"]["200"].is_object() || op["responses"]["201"].is_object());
        if *m == "post" {
            assert!(op["responses"]["401"].is_object() && op["responses"]["403"].is_object());
        }
    }
    // And a path that is not listed is the fallback's JSON 404.
    let r = get(&f.app, "/api/v1/nothing-here").await;
    assert_eq!(r.error(StatusCode::NOT_FOUND), "not_found");
    assert!(r.text.contains("no route"));
}

#[tokio::test]
async fn health_ready_site_status() {
    let f = fx().await;
    let h = get(&f.app, "/api/v1/health").await;
    assert_eq!(h.status, StatusCode::OK);
    assert_eq!(h.json()["status"], "ok");

    // Not ready until the daemon says so; the message is passed through.
    f.live
        .update_ingest(|s| s.message = Some("waiting for the first block".into()));
    let r = get(&f.app, "/api/v1/ready").await;
    assert_eq!(r.error(StatusCode::SERVICE_UNAVAILABLE), "not_ready");
    assert!(r.text.contains("waiting for the first block"));
    f.live.update_ingest(|s| {
        *s = IngestStatus {
            source: "simulator".into(),
            speed_factor: Some(60.0),
            started_ns: DEC1_NS,
            blocks: 42,
            vehicles: 7,
            ready: true,
            message: Some("simulator running 60x accelerated".into()),
            ..IngestStatus::default()
        }
    });
    let r = get(&f.app, "/api/v1/ready").await;
    assert_eq!(r.status, StatusCode::OK);
    assert_eq!(r.json()["ready"], true);

    let site = get(&f.app, "/api/v1/site").await.json();
    assert_eq!(site["name"], f.site.name.as_str());
    assert_eq!(site["lanes"].as_array().unwrap().len(), f.site.lanes.len());

    let st = get(&f.app, "/api/v1/status").await.json();
    assert_eq!(st["ingest"]["source"], "simulator");
    assert_eq!(st["ingest"]["speed_factor"], 60.0);
    assert_eq!(st["ingest"]["blocks"], 42);
    assert_eq!(st["open_alarms"], 0);
    assert_eq!(st["stored_vehicles"], N_VEHICLES as i64);
    // The newest vehicle is the last inserted.
    assert_eq!(
        st["last_vehicle"]["time_ns"],
        record(N_VEHICLES - 1).time_ns
    );
}

async fn all_pages(app: &Router, query: &str) -> (Vec<i64>, usize) {
    let mut ids = Vec::new();
    let mut pages = 0;
    let mut cursor: Option<String> = None;
    loop {
        let uri = match &cursor {
            Some(c) => format!("/api/v1/vehicles?{query}&cursor={c}"),
            None => format!("/api/v1/vehicles?{query}"),
        };
        let r = get(app, &uri).await;
        assert_eq!(r.status, StatusCode::OK, "{uri}: {}", r.text);
        let v = r.json();
        pages += 1;
        ids.extend(
            v["items"]
                .as_array()
                .unwrap()
                .iter()
                .map(|x| x["id"].as_i64().unwrap()),
        );
        match v["next_cursor"].as_str() {
            Some(c) => cursor = Some(c.to_string()),
            None => break,
        }
        assert!(pages < 100, "paging does not end");
    }
    (ids, pages)
}

#[tokio::test]
async fn paging_returns_every_matching_row_once_in_order() {
    let f = fx().await;
    // All rows, both orders, 50 per page: ⌈237 / 50⌉ = 5 pages.
    let (asc, pages) = all_pages(&f.app, "limit=50&order=asc").await;
    assert_eq!(pages, 5);
    assert_eq!(asc.len(), N_VEHICLES);
    assert_eq!(asc.iter().collect::<BTreeSet<_>>().len(), N_VEHICLES);
    let (mut desc, _) = all_pages(&f.app, "limit=50").await;
    desc.reverse();
    assert_eq!(asc, desc, "the default order is newest first");

    // Filters: lane 2, 5-axle (class 113) trucks, GVW ≥ 220 kN (210 + 5·(i mod 7) kN by
    // construction, so about 5 in 7 pass), in the first 1000 s, given as
    // RFC 3339 and as ns. Expected set by the same rules applied to the generator.
    let expected: Vec<usize> = (0..N_VEHICLES)
        .filter(|&i| {
            let r = record(i);
            r.lane == 2
                && r.class == "113"
                && r.strain.gvw_n >= 220_000.0
                && r.time_ns < DEC1_NS + 1000 * S
        })
        .collect();
    assert!(!expected.is_empty());
    let q = format!(
        "lane=2&class=113&min_gvw_kn=220&from=2026-12-01T00:00:00Z&to_ns={}&limit=3&order=asc",
        DEC1_NS + 1000 * S
    );
    let (ids, pages) = all_pages(&f.app, &q).await;
    assert_eq!(ids.len(), expected.len());
    assert_eq!(pages, expected.len().div_ceil(3));
    // ids are insertion order + 1 (fresh table, one batch).
    let exp_ids: Vec<i64> = expected.iter().map(|&i| i as i64 + 1).collect();
    assert_eq!(ids, exp_ids);

    // max_gvw_kn: 2-axle trucks weigh 80–92 kN by construction, the others ≥ 123 kN.
    let (light, _) = all_pages(&f.app, "max_gvw_kn=100&limit=1000").await;
    let n2 = (0..N_VEHICLES).filter(|i| i % 4 == 0).count();
    assert_eq!(light.len(), n2);
}

#[tokio::test]
async fn csv_export_has_units_in_the_header_and_one_row_per_vehicle() {
    let f = fx().await;
    let r = get(&f.app, "/api/v1/vehicles?format=csv&limit=40&order=asc").await;
    assert_eq!(r.status, StatusCode::OK);
    assert!(r.content_type.starts_with("text/csv"));
    let lines: Vec<&str> = r.text.split("\r\n").filter(|l| !l.is_empty()).collect();
    assert_eq!(lines.len(), 41);
    assert_eq!(
        lines[0],
        "id,time_ns,time_utc,lane,class,axle_count,speed_mps,speed_kmh,temperature_c,\
         strain_gvw_kn,strain_axle_loads_kn,acc_gvw_kn,acc_axle_loads_kn,spacings_m,\
         strain_reduced_chi2,free_vibration_hz,flags,selfcal_factor,reported_gvw_kn,\
         reported_axle_loads_kn"
    );
    let cols = lines[0].split(',').count();
    for l in &lines[1..] {
        assert_eq!(l.split(',').count(), cols, "{l}");
    }
    // Vehicle 1 (second row): lane 2, 3 axles of 41, 42, 43 kN → 126 kN; acceleration × 0.9
    // = 113.4 kN; speed 21 m/s = 75.6 km/h; spacings 2;3 m; no flags; NaN χ² is empty only for
    // acceleration, the strain χ² is 1.1.
    let f1: Vec<&str> = lines[2].split(',').collect();
    assert_eq!(f1[1], (DEC1_NS + 7 * S).to_string());
    assert_eq!(f1[2], "2026-12-01T00:00:07.000Z");
    assert_eq!(f1[3], "2");
    assert_eq!(f1[4], "12");
    assert_eq!(f1[5], "3");
    assert_eq!(f1[6], "21");
    assert!((f1[7].parse::<f64>().unwrap() - 75.6).abs() < 1e-9);
    assert_eq!(f1[9], "126");
    assert_eq!(f1[10], "41;42;43");
    assert!((f1[11].parse::<f64>().unwrap() - 113.4).abs() < 1e-9);
    assert_eq!(f1[13], "2;3");
    assert_eq!(f1[14], "1.1");
    assert_eq!(f1[16], "");
    // No self-calibration factor stored: reported = strain.
    assert_eq!(&f1[17..], ["1", "126", "41;42;43"]);
    // Vehicle 0: overload flag, no acceleration result.
    let f0: Vec<&str> = lines[1].split(',').collect();
    assert_eq!(f0[11], "");
    assert_eq!(f0[16], "overload");
    // The next page's cursor is in a header; Accept: text/csv selects CSV too.
    let cursor = r.headers["x-next-cursor"].to_str().unwrap().to_string();
    let r2 = send(
        &f.app,
        Request::get(format!(
            "/api/v1/vehicles?limit=40&order=asc&cursor={cursor}"
        ))
        .header(header::ACCEPT, "text/csv")
        .body(Body::empty())
        .unwrap(),
    )
    .await;
    assert!(r2.content_type.starts_with("text/csv"));
    assert!(r2.text.split("\r\n").nth(1).unwrap().starts_with("41,"));
}

#[tokio::test]
async fn one_vehicle_counts_and_rejects() {
    let f = fx().await;
    let v = get(&f.app, "/api/v1/vehicles/1").await.json();
    assert_eq!(v["vehicle"]["id"], 1);
    assert_eq!(v["vehicle"]["lane"], 1);
    assert_eq!(v["vehicle"]["axle_count"], 2);
    assert_eq!(v["vehicle"]["flag_names"], json!(["overload"]));
    assert_eq!(v["vehicle"]["strain"]["gvw_n"], 81_000.0);
    assert_eq!(v["signals"]["axle_samples"], json!([10.5, 30.25]));
    assert_eq!(v["signals"]["weighing_sum"].as_array().unwrap().len(), 64);
    // Vehicle 10 has no stored signals.
    assert!(get(&f.app, "/api/v1/vehicles/10").await.json()["signals"].is_null());

    // 237 vehicles 7 s apart from midnight span 1652 s: all on 2026-12-01.
    let c = get(&f.app, "/api/v1/vehicles/counts").await.json();
    assert_eq!(
        c["days"],
        json!([{"day": "2026-12-01", "count": N_VEHICLES}])
    );
    assert_eq!(c["total"], N_VEHICLES);
    let c = get(
        &f.app,
        &format!("/api/v1/vehicles/counts?from={}", DEC1_NS + 700 * S),
    )
    .await
    .json();
    // Vehicles at 7·i s ≥ 700 s: i = 100..236 → 137.
    assert_eq!(c["total"], 137);

    f.store
        .insert_rejected(&[
            RejectedEvent {
                start_ns: DEC1_NS,
                end_ns: DEC1_NS + S,
                lane: Some(1),
                reason: RejectReason::NoAxles,
                detail: "no FAD peaks".into(),
            },
            RejectedEvent {
                start_ns: DEC1_NS + 5 * S,
                end_ns: DEC1_NS + 6 * S,
                lane: None,
                reason: RejectReason::TooShort,
                detail: "0.1 s".into(),
            },
        ])
        .await
        .unwrap();
    let r = get(&f.app, "/api/v1/rejected").await.json();
    assert_eq!(r["items"].as_array().unwrap().len(), 2);
    assert_eq!(
        r["counts"],
        json!([{"reason": "no_axles", "count": 1}, {"reason": "too_short", "count": 1}])
    );
    let r = get(&f.app, &format!("/api/v1/rejected?from={}", DEC1_NS + S))
        .await
        .json();
    assert_eq!(r["items"][0]["reason"], "too_short");
}

#[tokio::test]
async fn bad_input_gets_a_4xx_json_error() {
    let f = fx().await;
    let cases: &[(&str, StatusCode, &str)] = &[
        (
            "/api/v1/vehicles?lane=x",
            StatusCode::BAD_REQUEST,
            "bad_request",
        ),
        (
            "/api/v1/vehicles?lane=300",
            StatusCode::BAD_REQUEST,
            "bad_request",
        ),
        (
            "/api/v1/vehicles?cursor=garbage",
            StatusCode::BAD_REQUEST,
            "bad_cursor",
        ),
        (
            "/api/v1/vehicles?limit=0",
            StatusCode::BAD_REQUEST,
            "bad_parameter",
        ),
        (
            "/api/v1/vehicles?limit=1001",
            StatusCode::BAD_REQUEST,
            "bad_parameter",
        ),
        (
            "/api/v1/vehicles?lanes=1",
            StatusCode::BAD_REQUEST,
            "bad_request",
        ),
        (
            "/api/v1/vehicles?order=sideways",
            StatusCode::BAD_REQUEST,
            "bad_request",
        ),
        (
            "/api/v1/vehicles?format=xml",
            StatusCode::BAD_REQUEST,
            "bad_request",
        ),
        (
            "/api/v1/vehicles?from=yesterday",
            StatusCode::BAD_REQUEST,
            "bad_time",
        ),
        (
            "/api/v1/vehicles?from=20&to=10",
            StatusCode::BAD_REQUEST,
            "bad_time_range",
        ),
        (
            "/api/v1/vehicles?min_gvw_kn=NaN",
            StatusCode::BAD_REQUEST,
            "bad_parameter",
        ),
        (
            "/api/v1/vehicles?min_gvw_kn=300&max_gvw_kn=100",
            StatusCode::BAD_REQUEST,
            "bad_parameter",
        ),
        (
            "/api/v1/vehicles/abc",
            StatusCode::BAD_REQUEST,
            "bad_request",
        ),
        (
            "/api/v1/vehicles/999999",
            StatusCode::NOT_FOUND,
            "not_found",
        ),
        (
            "/api/v1/vehicles/counts?to=2026-13-01T00:00:00Z",
            StatusCode::BAD_REQUEST,
            "bad_time",
        ),
        (
            "/api/v1/rejected?limit=20000",
            StatusCode::BAD_REQUEST,
            "bad_parameter",
        ),
        ("/api/v1/indicators", StatusCode::NOT_FOUND, "not_found"),
        (
            "/api/v1/indicators/history?from=x",
            StatusCode::BAD_REQUEST,
            "bad_time",
        ),
        ("/api/v1/bins", StatusCode::NOT_FOUND, "not_found"),
        ("/api/v1/baselines", StatusCode::NOT_FOUND, "not_found"),
        (
            "/api/v1/alarms?state=bogus",
            StatusCode::BAD_REQUEST,
            "bad_request",
        ),
        ("/api/v1/alarms/999", StatusCode::NOT_FOUND, "not_found"),
        ("/api/v1/alarms/-1", StatusCode::NOT_FOUND, "not_found"),
        ("/api/v1/calibration", StatusCode::NOT_FOUND, "not_found"),
        ("/api/v1/calibrations/7", StatusCode::NOT_FOUND, "not_found"),
        (
            "/api/v1/calibrations/x",
            StatusCode::BAD_REQUEST,
            "bad_request",
        ),
        ("/api/v1/alarms/abc", StatusCode::BAD_REQUEST, "bad_request"),
        (
            "/api/v1/alarms?limit=0",
            StatusCode::BAD_REQUEST,
            "bad_parameter",
        ),
        (
            "/api/v1/indicators/history?limit=0",
            StatusCode::BAD_REQUEST,
            "bad_parameter",
        ),
        (
            "/api/v1/vehicles/counts?limit=5",
            StatusCode::BAD_REQUEST,
            "bad_parameter",
        ),
        // Larger than i64: a bad id, not a missing one.
        (
            "/api/v1/vehicles/99999999999999999999",
            StatusCode::BAD_REQUEST,
            "bad_request",
        ),
    ];
    for (uri, status, code) in cases {
        let r = get(&f.app, uri).await;
        assert_eq!(&r.error(*status), code, "{uri}: {}", r.text);
    }
    // Wrong method: 405 with the JSON body and the Allow header kept.
    let r = send(
        &f.app,
        Request::delete("/api/v1/vehicles")
            .body(Body::empty())
            .unwrap(),
    )
    .await;
    assert_eq!(
        r.error(StatusCode::METHOD_NOT_ALLOWED),
        "method_not_allowed"
    );
    assert!(r.headers.contains_key(header::ALLOW));

    // State-changing routes: 401 without or with a wrong token (checked before the body).
    for uri in [
        "/api/v1/alarms/1/ack",
        "/api/v1/calibrations",
        "/api/v1/calibrations/1/activate",
    ] {
        let r = post(&f.app, uri, None, "{").await;
        assert_eq!(r.error(StatusCode::UNAUTHORIZED), "unauthorized", "{uri}");
        assert_eq!(r.headers[header::WWW_AUTHENTICATE], "Bearer");
        let r = post(&f.app, uri, Some("wrong"), "{").await;
        assert_eq!(r.error(StatusCode::UNAUTHORIZED), "unauthorized", "{uri}");
    }
    // Right token, bad bodies.
    let r = post(&f.app, "/api/v1/alarms/1/ack", Some(TOKEN), "{").await;
    assert_eq!(r.error(StatusCode::BAD_REQUEST), "bad_json");
    let r = post(
        &f.app,
        "/api/v1/alarms/1/ack",
        Some(TOKEN),
        r#"{"who": "x"}"#,
    )
    .await;
    assert_eq!(r.error(StatusCode::BAD_REQUEST), "bad_json");
    let r = post(&f.app, "/api/v1/alarms/1/ack", Some(TOKEN), "").await;
    assert_eq!(r.error(StatusCode::NOT_FOUND), "not_found");
    let r = post(&f.app, "/api/v1/calibrations", Some(TOKEN), "not json").await;
    assert_eq!(r.error(StatusCode::BAD_REQUEST), "bad_json");
    let r = post(
        &f.app,
        "/api/v1/calibrations?activate=maybe",
        Some(TOKEN),
        "{}",
    )
    .await;
    assert_eq!(r.error(StatusCode::BAD_REQUEST), "bad_request");
    for uri in [
        "/api/v1/alarms/abc/ack",
        "/api/v1/calibrations/abc/activate",
    ] {
        let r = post(&f.app, uri, Some(TOKEN), "").await;
        assert_eq!(r.error(StatusCode::BAD_REQUEST), "bad_request", "{uri}");
    }
    let r = post(
        &f.app,
        "/api/v1/calibrations?activat=true",
        Some(TOKEN),
        "{}",
    )
    .await;
    assert_eq!(r.error(StatusCode::BAD_REQUEST), "bad_request");
    let r = post(
        &f.app,
        "/api/v1/calibrations",
        Some(TOKEN),
        vec![0xffu8, 0xfe],
    )
    .await;
    assert_eq!(r.error(StatusCode::BAD_REQUEST), "bad_body");
    let r = post(&f.app, "/api/v1/calibrations", Some(TOKEN), "").await;
    assert_eq!(r.error(StatusCode::BAD_REQUEST), "bad_body");
    let r = post(&f.app, "/api/v1/calibrations/99/activate", Some(TOKEN), "").await;
    assert_eq!(r.error(StatusCode::NOT_FOUND), "not_found");

    // No token configured: state-changing requests are refused with 403 saying how to fix it.
    let ro = fixture(None, Daemon::Answers, ApiConfig::default()).await;
    let r = post(&ro.app, "/api/v1/alarms/1/ack", Some(TOKEN), "").await;
    assert_eq!(r.error(StatusCode::FORBIDDEN), "forbidden");
    // It names the setting that exists (`[daemon] token_env`, the environment variable), not an
    // `[api] token` setting that does not.
    let msg = r.json()["error"]["message"].as_str().unwrap().to_string();
    assert!(
        msg.contains("token_env") && msg.contains("BRIDGEWATCH_TOKEN"),
        "{msg}"
    );
    assert!(!msg.contains("[api]"), "{msg}");
}

#[tokio::test]
async fn body_over_the_limit_is_413_json() {
    let f = fixture(
        Some(TOKEN),
        Daemon::Answers,
        ApiConfig {
            body_limit_bytes: 1000,
            ..ApiConfig::default()
        },
    )
    .await;
    let big = format!("{{\"pad\": \"{}\"}}", "x".repeat(2000));
    // Without a Content-Length header the limit is hit while the handler reads the body.
    let r = post(&f.app, "/api/v1/calibrations", Some(TOKEN), big.clone()).await;
    assert_eq!(r.error(StatusCode::PAYLOAD_TOO_LARGE), "payload_too_large");
    // With one, the limit layer refuses before any handler runs.
    let req = Request::post("/api/v1/alarms/1/ack")
        .header(header::AUTHORIZATION, format!("Bearer {TOKEN}"))
        .header(header::CONTENT_LENGTH, big.len())
        .body(Body::from(big))
        .unwrap();
    let r = send(&f.app, req).await;
    assert_eq!(r.error(StatusCode::PAYLOAD_TOO_LARGE), "payload_too_large");
    // A body under the limit passes (and meets the next check: no such alarm).
    let r = post(
        &f.app,
        "/api/v1/alarms/1/ack",
        Some(TOKEN),
        r#"{"by": "ops"}"#,
    )
    .await;
    assert_eq!(r.error(StatusCode::NOT_FOUND), "not_found");
}

fn notice(rule: &str, state: AlarmStatus, at_ns: i64) -> AlertNotice {
    AlertNotice {
        alarm_id: None,
        rule: rule.into(),
        bin: Some(2),
        state,
        value: 1.6,
        threshold: 1.3,
        labels: BTreeMap::from([("indicator".to_string(), "std_ratio".to_string())]),
        annotations: BTreeMap::new(),
        at_ns,
        by: None,
    }
}

/// Fires alarm `rule` with one queued webhook for receiver "ops"; returns its id.
async fn fire(store: &Store, rule: &str, at_ns: i64) -> i64 {
    store
        .apply_alarm_transition(&notice(rule, AlarmStatus::Firing, at_ns), |_| {
            vec![NewOutbox {
                receiver: "ops".into(),
                fingerprint: "fp".into(),
                payload: "{}".into(),
            }]
        })
        .await
        .unwrap()
        .alarm
        .id
}

#[tokio::test]
async fn alarms_list_detail_and_acknowledge_through_the_daemon() {
    let f = fx().await;
    let a = fire(&f.store, "std_ratio_high", DEC1_NS).await;
    let b = fire(&f.store, "mean_shift", DEC1_NS + S).await;
    f.store
        .apply_alarm_transition(
            &notice("mean_shift", AlarmStatus::Resolved, DEC1_NS + 2 * S),
            |_| vec![],
        )
        .await
        .unwrap();

    let ids = |v: Value| -> Vec<i64> {
        v["items"]
            .as_array()
            .unwrap()
            .iter()
            .map(|x| x["id"].as_i64().unwrap())
            .collect()
    };
    assert_eq!(ids(get(&f.app, "/api/v1/alarms").await.json()), vec![a]);
    assert_eq!(
        ids(get(&f.app, "/api/v1/alarms?state=past").await.json()),
        vec![b]
    );
    assert_eq!(
        ids(get(&f.app, "/api/v1/alarms?state=all").await.json()),
        vec![b, a]
    );
    assert_eq!(get(&f.app, "/api/v1/status").await.json()["open_alarms"], 1);

    // Acknowledge with a name: the stand-in daemon applies it to the store.
    let r = post(
        &f.app,
        &format!("/api/v1/alarms/{a}/ack"),
        Some(TOKEN),
        r#"{"by": "jana"}"#,
    )
    .await;
    assert_eq!(r.status, StatusCode::OK, "{}", r.text);
    let v = r.json();
    assert_eq!(v["state"], "acknowledged");
    assert_eq!(v["acked_by"], "jana");
    // Detail: history firing → acknowledged, the queued webhook's delivery status.
    let d = get(&f.app, &format!("/api/v1/alarms/{a}")).await.json();
    assert_eq!(d["alarm"]["state"], "acknowledged");
    let states: Vec<&str> = d["events"]
        .as_array()
        .unwrap()
        .iter()
        .map(|e| e["state"].as_str().unwrap())
        .collect();
    assert_eq!(states, ["firing", "acknowledged"]);
    assert_eq!(d["events"][1]["by"], "jana");
    assert_eq!(d["deliveries"].as_array().unwrap().len(), 1);
    assert_eq!(d["deliveries"][0]["receiver"], "ops");
    assert!(d["deliveries"][0]["delivered_ns"].is_null());
    assert!(d["deliveries"][0].get("payload").is_none());

    // An empty body acknowledges as "api"; acknowledging twice is accepted (idempotent).
    let r = post(&f.app, &format!("/api/v1/alarms/{a}/ack"), Some(TOKEN), "").await;
    assert_eq!(r.status, StatusCode::OK, "{}", r.text);
    // A resolved alarm cannot be acknowledged: 409.
    let r = post(&f.app, &format!("/api/v1/alarms/{b}/ack"), Some(TOKEN), "").await;
    assert_eq!(r.error(StatusCode::CONFLICT), "conflict");
    // A bad name: 422.
    let r = post(
        &f.app,
        &format!("/api/v1/alarms/{a}/ack"),
        Some(TOKEN),
        r#"{"by": ""}"#,
    )
    .await;
    assert_eq!(r.error(StatusCode::UNPROCESSABLE_ENTITY), "unprocessable");
}

#[tokio::test]
async fn a_daemon_that_does_not_answer_gives_503_in_time() {
    // Request timeout 500 ms → the command wait is 0.8 × 500 = 400 ms.
    let f = fixture(
        Some(TOKEN),
        Daemon::Silent,
        ApiConfig {
            request_timeout: Duration::from_millis(500),
            ..ApiConfig::default()
        },
    )
    .await;
    let a = fire(&f.store, "r", DEC1_NS).await;
    let t0 = std::time::Instant::now();
    let r = post(&f.app, &format!("/api/v1/alarms/{a}/ack"), Some(TOKEN), "").await;
    let took = t0.elapsed();
    assert_eq!(r.error(StatusCode::SERVICE_UNAVAILABLE), "unavailable");
    assert!(r.text.contains("400 ms"), "{}", r.text);
    assert!(
        took >= Duration::from_millis(400) && took < Duration::from_millis(3000),
        "{took:?}"
    );
    // Nothing changed in the store.
    assert_eq!(
        f.store.alarm(a).await.unwrap().unwrap().state,
        AlarmStatus::Firing
    );
}

fn calibration(site: &Site) -> Calibration {
    Calibration {
        format_version: FORMAT_VERSION,
        site: site.name.clone(),
        created: "2026-12-01T10:00:00Z".into(),
        method: CalibrationMethod::Matrix,
        lanes: site
            .lanes
            .iter()
            .map(|l| LaneCalibration {
                lane: l.id,
                weighing_channels: l.weighing_channels.clone(),
                strain: InfluenceLine {
                    x0_m: 0.0,
                    dx_m: 0.1,
                    ordinates: (0..61).map(|k| 1e-9 * (k as f64 * 0.05).sin()).collect(),
                },
                acceleration_channel: None,
                acceleration: None,
                trucks: 10,
                temperature_range_c: [12.0, 18.0],
                speed_range_mps: [20.0, 25.0],
                fad_distance_m: None,
                acceleration_bands: Vec::new(),
                factor: None,
                transverse: Vec::new(),
                cross_talk: Vec::new(),
            })
            .collect(),
    }
}

#[tokio::test]
async fn calibration_upload_validates_stores_and_activates() {
    let f = fx().await;
    let good = calibration(&f.site);

    // Invalid for this site: lane 1 calibrated on other channels → 422 with the reason.
    let mut other = good.clone();
    other.lanes[0].weighing_channels = vec![99];
    let r = post(&f.app, "/api/v1/calibrations", Some(TOKEN), other.to_json()).await;
    assert_eq!(r.error(StatusCode::UNPROCESSABLE_ENTITY), "unprocessable");
    assert!(r.text.contains("[99]"), "{}", r.text);
    // An unknown lane, a malformed line and another format version: 422.
    let mut lane9 = good.clone();
    lane9.lanes[0].lane = 9;
    let mut flat = good.clone();
    flat.lanes[0].strain.ordinates = vec![0.0];
    let mut v2: Value = serde_json::from_str(&good.to_json()).unwrap();
    v2["format_version"] = json!(FORMAT_VERSION + 1);
    for body in [
        lane9.to_json(),
        flat.to_json(),
        v2.to_string(),
        "{}".to_string(),
    ] {
        let r = post(&f.app, "/api/v1/calibrations", Some(TOKEN), body).await;
        assert_eq!(r.error(StatusCode::UNPROCESSABLE_ENTITY), "unprocessable");
    }
    assert!(f.store.list_calibrations().await.unwrap().is_empty());

    // Valid: stored (201), not active.
    let r = post(
        &f.app,
        "/api/v1/calibrations?label=first",
        Some(TOKEN),
        good.to_json(),
    )
    .await;
    assert_eq!(r.status, StatusCode::CREATED, "{}", r.text);
    let first = r.json()["id"].as_i64().unwrap();
    assert_eq!(r.json()["active"], false);
    assert_eq!(r.json()["metadata"]["lanes"][0]["trucks"], 10);
    assert_eq!(
        get(&f.app, "/api/v1/calibration")
            .await
            .error(StatusCode::NOT_FOUND),
        "not_found"
    );
    // The stored data reads back as the same calibration.
    let one = get(&f.app, &format!("/api/v1/calibrations/{first}"))
        .await
        .json();
    let back: Calibration = serde_json::from_value(one["data"].clone()).unwrap();
    assert_eq!(back, good);

    // Valid with activate=true: stored and activated through the daemon.
    let r = post(
        &f.app,
        "/api/v1/calibrations?activate=true",
        Some(TOKEN),
        good.to_json(),
    )
    .await;
    assert_eq!(r.status, StatusCode::CREATED, "{}", r.text);
    let second = r.json()["id"].as_i64().unwrap();
    let active = get(&f.app, "/api/v1/calibration").await.json();
    assert_eq!(active["id"], second);
    assert_eq!(active["active"], true);
    let list = get(&f.app, "/api/v1/calibrations").await.json();
    let ids: Vec<i64> = list["items"]
        .as_array()
        .unwrap()
        .iter()
        .map(|x| x["id"].as_i64().unwrap())
        .collect();
    assert_eq!(ids, vec![second, first]);

    // Re-activate the first one explicitly.
    let r = post(
        &f.app,
        &format!("/api/v1/calibrations/{first}/activate"),
        Some(TOKEN),
        "",
    )
    .await;
    assert_eq!(r.status, StatusCode::OK, "{}", r.text);
    assert_eq!(get(&f.app, "/api/v1/calibration").await.json()["id"], first);
}

fn summary(n: usize, mean: f64, std: f64) -> Summary {
    Summary { n, mean, std }
}

fn snapshot(at_ns: i64) -> IndicatorSnapshot {
    let bin = |b: usize, lo: f64, hi: f64, frozen: bool| BinIndicators {
        bin: b,
        lower_c: lo,
        upper_c: hi,
        current: summary(50, 101_000.0, 9_000.0),
        current_mean_temperature_c: Some((lo + hi) / 2.0),
        baseline: summary(868, 100_000.0, 6_000.0),
        baseline_mean_temperature_c: Some((lo + hi) / 2.0 + 0.1),
        baseline_frozen: frozen,
        std_ratio: Some(1.5),
        variance_test: None,
        robust_variance_test: None,
        mean_shift_sigma: Some(1.0 / 6.0),
        relative_mean_shift: Some(0.01),
        mean_test: None,
        histogram: None,
    };
    IndicatorSnapshot {
        at_ns: Some(at_ns),
        phase: Phase::Monitoring,
        bin_edges_c: Some(vec![6.5, 22.0, 25.0]),
        held: 0,
        counters: Counters::default(),
        statistics: vec![StatSnap {
            statistic: Statistic::AccelerationSteerAxle,
            unit: "N".into(),
            accepted: 918,
            rejected: BTreeMap::new(),
            bins: vec![bin(0, 6.5, 22.0, true), bin(1, 22.0, 25.0, false)],
            current_regression: None,
            baseline_regression: None,
        }],
        alarms: vec![],
    }
}

#[tokio::test]
async fn indicators_bins_baselines_and_history() {
    let f = fx().await;
    // Before the daemon has a snapshot, the newest stored one is served.
    let stored = snapshot(DEC1_NS + 10 * S);
    f.store
        .insert_snapshot(DEC1_NS + 10 * S, &serde_json::to_value(&stored).unwrap())
        .await
        .unwrap();
    f.store
        .insert_snapshot(
            DEC1_NS + 20 * S,
            &serde_json::to_value(snapshot(DEC1_NS + 20 * S)).unwrap(),
        )
        .await
        .unwrap();
    assert_eq!(
        get(&f.app, "/api/v1/indicators").await.json()["at_ns"],
        DEC1_NS + 20 * S
    );
    f.live.set_snapshot(Some(snapshot(DEC1_NS + 30 * S)));
    let s = get(&f.app, "/api/v1/indicators").await.json();
    assert_eq!(s["at_ns"], DEC1_NS + 30 * S);
    assert_eq!(s["phase"], "monitoring");
    assert_eq!(s["statistics"][0]["bins"][0]["std_ratio"], 1.5);

    let b = get(&f.app, "/api/v1/bins").await.json();
    assert_eq!(
        b["bins"],
        json!([{"bin": 0, "lower_c": 6.5, "upper_c": 22.0}, {"bin": 1, "lower_c": 22.0, "upper_c": 25.0}])
    );
    assert_eq!(b["statistics"][0]["statistic"], "acceleration_steer_axle");
    assert_eq!(b["statistics"][0]["bins"][1]["current"]["n"], 50);

    let bl = get(&f.app, "/api/v1/baselines").await.json();
    assert_eq!(bl["statistics"][0]["bins"][0]["baseline"]["n"], 868);
    assert_eq!(bl["statistics"][0]["bins"][0]["frozen"], true);
    assert_eq!(bl["all_frozen"], false, "bin 1 is not frozen");

    let h = get(
        &f.app,
        &format!(
            "/api/v1/indicators/history?from={}&to={}",
            DEC1_NS,
            DEC1_NS + 15 * S
        ),
    )
    .await
    .json();
    assert_eq!(h["items"].as_array().unwrap().len(), 1);
    assert_eq!(h["items"][0]["time_ns"], DEC1_NS + 10 * S);
    assert_eq!(h["items"][0]["data"]["statistics"][0]["accepted"], 918);
    let h = get(&f.app, "/api/v1/indicators/history?limit=1")
        .await
        .json();
    assert_eq!(h["items"].as_array().unwrap().len(), 1);
}

#[tokio::test]
async fn metrics_show_the_counters_the_daemon_increments() {
    let f = fx().await;
    let m = &f.metrics;
    m.inc_blocks(3);
    m.inc_blocks(2);
    m.inc_events(4);
    m.inc_vehicle(1);
    m.inc_vehicle(1);
    m.inc_vehicle(2);
    m.inc_rejected("no_axles");
    m.inc_dropped("store");
    m.set_queue_depth("weigh", 7);
    m.set_ingest_lag_seconds(0.25);
    fire(&f.store, "r", DEC1_NS).await;
    let r = get(&f.app, "/metrics").await;
    assert_eq!(r.status, StatusCode::OK);
    assert!(r.content_type.starts_with("application/openmetrics-text"));
    for line in [
        "bridgewatch_blocks_total 5",
        "bridgewatch_events_total 4",
        "bridgewatch_vehicles_total{lane=\"1\"} 2",
        "bridgewatch_vehicles_total{lane=\"2\"} 1",
        "bridgewatch_rejected_total{reason=\"no_axles\"} 1",
        "bridgewatch_dropped_total{stage=\"store\"} 1",
        "bridgewatch_queue_depth{queue=\"weigh\"} 7",
        "bridgewatch_ingest_lag_seconds 0.25",
        "bridgewatch_open_alarms 1",
        "bridgewatch_ready 0",
        // One notification queued for "ops" by `fire`, read from the outbox at scrape time.
        "bridgewatch_webhook_pending{receiver=\"ops\"} 1",
    ] {
        assert!(
            r.text.lines().any(|l| l == line),
            "missing {line:?} in\n{}",
            r.text
        );
    }
    assert!(r.text.trim_end().ends_with("# EOF"));
}

#[tokio::test]
async fn webhook_deliveries_show_in_metrics_and_alarm_detail() {
    let f = fx().await;
    // A receiver that accepts everything.
    let rx_listener = tokio::net::TcpListener::bind("127.0.0.1:0").await.unwrap();
    let rx_addr = rx_listener.local_addr().unwrap();
    let receiver = Router::new().route("/hook", axum::routing::post(|| async { "ok" }));
    tokio::spawn(async move { axum::serve(rx_listener, receiver).await });
    let config = AlertConfig {
        receivers: vec![Receiver::new("ops", format!("http://{rx_addr}/hook"))],
        ..AlertConfig::default()
    };
    let dispatcher = Dispatcher::new(f.store.clone(), config).unwrap();
    let handle = dispatcher.handle();
    let (_stop, stop_rx) = tokio::sync::watch::channel(false);
    dispatcher.spawn(stop_rx);
    let id = fire(&f.store, "std_ratio_high", DEC1_NS).await;
    handle.wake();
    let t0 = std::time::Instant::now();
    while f.store.outbox_head("ops").await.unwrap().is_some() {
        assert!(
            t0.elapsed() < Duration::from_secs(5),
            "webhook not delivered"
        );
        tokio::time::sleep(Duration::from_millis(20)).await;
    }
    let app = api::router(AppState {
        dispatcher: Some(handle),
        ..f.state.clone()
    });
    let m = get(&app, "/metrics").await.text;
    for line in [
        "bridgewatch_webhook_deliveries_total{receiver=\"ops\",outcome=\"delivered\"} 1",
        "bridgewatch_webhook_deliveries_total{receiver=\"ops\",outcome=\"failed\"} 0",
        "bridgewatch_webhook_pending{receiver=\"ops\"} 0",
        "bridgewatch_webhook_breaker_open{receiver=\"ops\"} 0",
    ] {
        assert!(m.lines().any(|l| l == line), "missing {line:?} in\n{m}");
    }
    let d = get(&app, &format!("/api/v1/alarms/{id}")).await.json();
    assert_eq!(d["deliveries"][0]["last_status"], 200);
    assert!(d["deliveries"][0]["delivered_ns"].is_i64());
    assert_eq!(d["receivers"][0]["receiver"], "ops");
    assert_eq!(d["receivers"][0]["delivered"], 1);
}

#[tokio::test]
async fn serve_answers_over_tcp_and_shuts_down() {
    let f = fx().await;
    let listener = tokio::net::TcpListener::bind("127.0.0.1:0").await.unwrap();
    let addr = listener.local_addr().unwrap();
    let (stop, stopped) = tokio::sync::oneshot::channel::<()>();
    let server = tokio::spawn(api::serve(listener, f.state.clone(), async {
        let _ = stopped.await;
    }));
    let body: Value = reqwest::get(format!("http://{addr}/api/v1/vehicles?limit=2"))
        .await
        .unwrap()
        .json()
        .await
        .unwrap();
    assert_eq!(body["items"].as_array().unwrap().len(), 2);
    stop.send(()).unwrap();
    tokio::time::timeout(Duration::from_secs(5), server)
        .await
        .expect("server stops after shutdown")
        .unwrap()
        .unwrap();
}

#[tokio::test]
async fn a_stalled_request_body_gets_a_json_408() {
    use tokio::io::{AsyncReadExt, AsyncWriteExt};
    let f = fixture(
        Some(TOKEN),
        Daemon::Answers,
        ApiConfig {
            request_timeout: Duration::from_millis(300),
            ..ApiConfig::default()
        },
    )
    .await;
    let listener = tokio::net::TcpListener::bind("127.0.0.1:0").await.unwrap();
    let addr = listener.local_addr().unwrap();
    tokio::spawn(api::serve(
        listener,
        f.state.clone(),
        std::future::pending(),
    ));
    // A client that announces 100 bytes of body and sends one: the body timeout (half the
    // request timeout, 150 ms) ends the wait with 408, the client's fault, not a 5xx.
    let mut s = tokio::net::TcpStream::connect(addr).await.unwrap();
    s.write_all(
        format!(
            "POST /api/v1/calibrations HTTP/1.1\r\nHost: x\r\nAuthorization: Bearer {TOKEN}\r\n\
             Content-Type: application/json\r\nContent-Length: 100\r\n\r\n{{"
        )
        .as_bytes(),
    )
    .await
    .unwrap();
    let t0 = std::time::Instant::now();
    let mut buf = Vec::new();
    let mut chunk = [0u8; 4096];
    while !String::from_utf8_lossy(&buf).contains("}}") {
        let n = tokio::time::timeout(Duration::from_secs(5), s.read(&mut chunk))
            .await
            .expect("an answer within 5 s")
            .unwrap();
        if n == 0 {
            break;
        }
        buf.extend_from_slice(&chunk[..n]);
    }
    let text = String::from_utf8_lossy(&buf);
    assert!(text.starts_with("HTTP/1.1 408"), "{text}");
    assert!(text.contains("application/json"), "{text}");
    assert!(text.contains(r#""code":"timeout""#), "{text}");
    let took = t0.elapsed();
    assert!(
        took >= Duration::from_millis(120) && took < Duration::from_secs(3),
        "{took:?}"
    );
    assert!(f.store.list_calibrations().await.unwrap().is_empty());
}

#[tokio::test]
async fn gvw_histogram_counts_every_vehicle_in_its_bar() {
    let f = fx().await;
    // Vehicle i has 2 + i mod 4 axles of (40 + a + i mod 7) kN (a = 0..axles), so its GVW is
    // n·40 + n(n−1)/2 + n·(i mod 7) kN: 81…93, 123…141, 166…190, 210…240 kN. Expected bar of a
    // 20 kN histogram from 0: floor(gvw / 20).
    let gvw_kn = |i: usize| {
        let n = (2 + i % 4) as f64;
        n * 40.0 + n * (n - 1.0) / 2.0 + n * (i % 7) as f64
    };
    let h = get(&f.app, "/api/v1/vehicles/histogram?width_kn=20")
        .await
        .json();
    let mut want = vec![0u64; 13]; // heaviest 240 kN → edges 0..=260
    for i in 0..N_VEHICLES {
        want[(gvw_kn(i) / 20.0).floor() as usize] += 1;
    }
    let counts: Vec<u64> = serde_json::from_value(h["counts"].clone()).unwrap();
    assert_eq!(counts, want, "{h}");
    assert_eq!(h["edges_kn"].as_array().unwrap().len(), 14);
    assert_eq!(h["edges_kn"][13], 260.0);
    assert_eq!(h["vehicles"], N_VEHICLES);
    assert_eq!(h["truncated"], false);
    // Filters: lane 1 (even i), and the acceleration GVW (0.9 × strain, absent for i mod 4 = 0).
    let h = get(&f.app, "/api/v1/vehicles/histogram?width_kn=50&lane=1")
        .await
        .json();
    // Even i have 2 or 4 axles: the heaviest is 4 · 40 + 6 + 4 · 6 = 190 kN → edges 0..=200.
    let mut want = vec![0u64; 4];
    for i in (0..N_VEHICLES).step_by(2) {
        want[(gvw_kn(i) / 50.0).floor() as usize] += 1;
    }
    assert_eq!(
        serde_json::from_value::<Vec<u64>>(h["counts"].clone()).unwrap(),
        want
    );
    let h = get(&f.app, "/api/v1/vehicles/histogram?weight=acceleration")
        .await
        .json();
    // i = 0, 4, …, 236 have no acceleration result: 60 of 237.
    assert_eq!(h["vehicles"], N_VEHICLES - 60);
    let bad = get(&f.app, "/api/v1/vehicles/histogram?width_kn=0").await;
    assert_eq!(bad.error(StatusCode::BAD_REQUEST), "bad_parameter");
    let bad = get(&f.app, "/api/v1/vehicles/histogram?weight=tonnes").await;
    assert_eq!(bad.status, StatusCode::BAD_REQUEST);
}

#[tokio::test]
async fn frequencies_against_temperature_with_their_line_fit() {
    let f = fx().await;
    // The fixture's vehicles have no free-vibration frequency: nothing to plot.
    let r = get(&f.app, "/api/v1/vehicles/frequencies").await.json();
    assert_eq!(r["frequency_hz"], json!([]));
    assert!(r["fit"].is_null());
    // Five later vehicles on an exact line f = 20 Hz − 0.035 Hz/°C · T: the least-squares fit
    // must return that line with R² = 1 (to rounding).
    let later = DEC1_NS + 100_000 * S;
    let temps = [0.0, 5.0, 10.0, 15.0, 25.0];
    let rows: Vec<_> = temps
        .iter()
        .enumerate()
        .map(|(k, &t)| {
            let mut r = record(k);
            r.time_ns = later + k as i64 * S;
            r.temperature_c = Some(t);
            r.free_vibration_hz = Some(20.0 - 0.035 * t);
            (r, None)
        })
        .collect();
    f.store.insert_vehicles(&rows).await.unwrap();
    let r = get(&f.app, "/api/v1/vehicles/frequencies").await.json();
    assert_eq!(r["temperature_c"], json!(temps), "oldest first");
    let fit = &r["fit"];
    assert!(
        (fit["slope"].as_f64().unwrap() + 0.035).abs() < 1e-12,
        "{fit}"
    );
    assert!(
        (fit["intercept"].as_f64().unwrap() - 20.0).abs() < 1e-12,
        "{fit}"
    );
    assert!(
        (fit["r_squared"].as_f64().unwrap() - 1.0).abs() < 1e-12,
        "{fit}"
    );
    assert_eq!(fit["n"], 5);
    // `limit` counts the newest vehicles read: the two newest.
    let r = get(&f.app, "/api/v1/vehicles/frequencies?limit=2")
        .await
        .json();
    assert_eq!(r["temperature_c"], json!([15.0, 25.0]));
    // The monitor's first-frequency bins are passed through when it tracks that statistic.
    let mut s = snapshot(later);
    s.statistics[0].statistic = Statistic::FirstFrequency;
    s.statistics[0].unit = "Hz".into();
    f.live.set_snapshot(Some(s));
    let r = get(&f.app, "/api/v1/vehicles/frequencies").await.json();
    assert_eq!(r["bins"].as_array().unwrap().len(), 2, "{r}");
    assert_eq!(r["bins"][0]["current_temperature_c"], (6.5 + 22.0) / 2.0);
    assert_eq!(r["bins"][0]["current_mean_hz"], 101_000.0);
}

#[tokio::test]
async fn indicator_series_are_the_snapshots_columns() {
    let f = fx().await;
    let r = get(&f.app, "/api/v1/indicators/series").await.json();
    assert_eq!(r["snapshots"], 0);
    assert_eq!(r["bins"], json!([]));
    for k in 0..3i64 {
        let mut s = snapshot(DEC1_NS + (10 + k) * S);
        // The current window of bin 0 grows 9, 10, 11 kN std; its mean 101, 102, 103 kN.
        s.statistics[0].bins[0].current = summary(
            50,
            101_000.0 + 1_000.0 * k as f64,
            9_000.0 + 1_000.0 * k as f64,
        );
        if k == 0 {
            // Bin 1 has no current window yet in the first snapshot.
            s.statistics[0].bins[1].current = summary(1, 5.0, 0.0);
        }
        f.store
            .insert_snapshot(DEC1_NS + (10 + k) * S, &serde_json::to_value(&s).unwrap())
            .await
            .unwrap();
    }
    let r = get(
        &f.app,
        "/api/v1/indicators/series?statistic=acceleration_steer_axle",
    )
    .await
    .json();
    assert_eq!(r["snapshots"], 3);
    assert_eq!(r["unit"], "N");
    let b0 = &r["bins"][0];
    assert_eq!(
        b0["time_ns"],
        json!([DEC1_NS + 10 * S, DEC1_NS + 11 * S, DEC1_NS + 12 * S])
    );
    assert_eq!(b0["current_mean"], json!([101_000.0, 102_000.0, 103_000.0]));
    assert_eq!(b0["current_std"], json!([9_000.0, 10_000.0, 11_000.0]));
    assert_eq!(b0["baseline_std"], json!([6_000.0, 6_000.0, 6_000.0]));
    assert_eq!(b0["baseline_frozen"], json!([true, true, true]));
    let b1 = &r["bins"][1];
    assert_eq!(b1["current_mean"], json!([null, 101_000.0, 101_000.0]));
    assert_eq!(b1["current_n"], json!([1, 50, 50]));
    assert_eq!(b1["baseline_frozen"], json!([false, false, false]));
    // A statistic the snapshots do not have: no series; a range before them: none either.
    let r = get(&f.app, "/api/v1/indicators/series?statistic=strain_gvw")
        .await
        .json();
    assert_eq!(r["snapshots"], 0);
    let r = get(
        &f.app,
        &format!("/api/v1/indicators/series?to={}", DEC1_NS + 11 * S),
    )
    .await
    .json();
    assert_eq!(r["snapshots"], 1);
    let bad = get(&f.app, "/api/v1/indicators/series?statistic=nope").await;
    assert_eq!(bad.status, StatusCode::BAD_REQUEST);
}

#[tokio::test]
async fn dashboard_is_served_compiled_in_with_etags() {
    let f = fx().await;
    let page = get(&f.app, "/").await;
    assert_eq!(page.status, StatusCode::OK);
    assert!(
        page.content_type.starts_with("text/html"),
        "{}",
        page.content_type
    );
    assert!(page.text.contains("/dashboard/app.js"));
    let etag = page.headers[header::ETAG].to_str().unwrap().to_string();
    assert_eq!(page.headers[header::CACHE_CONTROL], "no-cache");
    // Revalidation: the same ETag → 304 with no body.
    let again = send(
        &f.app,
        Request::get("/")
            .header(header::IF_NONE_MATCH, &etag)
            .body(Body::empty())
            .unwrap(),
    )
    .await;
    assert_eq!(again.status, StatusCode::NOT_MODIFIED);
    assert!(again.text.is_empty());
    for (path, ty) in [
        ("/dashboard/app.js", "text/javascript"),
        ("/dashboard/app.css", "text/css"),
        ("/dashboard/vendor/uPlot.iife.min.js", "text/javascript"),
        ("/dashboard/vendor/uPlot.min.css", "text/css"),
        ("/dashboard/favicon.svg", "image/svg+xml"),
    ] {
        let r = get(&f.app, path).await;
        assert_eq!(r.status, StatusCode::OK, "{path}");
        assert!(r.content_type.starts_with(ty), "{path}: {}", r.content_type);
        assert!(r.headers.contains_key(header::ETAG), "{path}");
    }
    // uPlot as vendored: its version banner.
    assert!(
        get(&f.app, "/dashboard/vendor/uPlot.iife.min.js")
            .await
            .text
            .contains("1.6.32")
    );
    let missing = get(&f.app, "/dashboard/nope.js").await;
    assert_eq!(missing.error(StatusCode::NOT_FOUND), "not_found");
}

/// A small JSON-schema validator for the subset `/openapi.json` uses (`$ref`, `type` with
/// `null`, `const`, `enum`, `oneOf`, `properties`/`required`, `additionalProperties`, `items`,
/// `minimum`/`maximum`, `minLength`): every violation, with its JSON path.
fn violations(doc: &Value, schema: &Value, v: &Value, path: &str, out: &mut Vec<String>) {
    if let Some(r) = schema.get("$ref").and_then(Value::as_str) {
        let name = r.trim_start_matches("#/components/schemas/");
        let target = &doc["components"]["schemas"][name];
        assert!(!target.is_null(), "dangling $ref {r}");
        return violations(doc, target, v, path, out);
    }
    if let Some(c) = schema.get("const")
        && c != v
    {
        out.push(format!("{path}: {v} is not the constant {c}"));
    }
    if let Some(e) = schema.get("enum").and_then(Value::as_array)
        && !e.contains(v)
    {
        out.push(format!("{path}: {v} not in {e:?}"));
    }
    if let Some(alts) = schema.get("oneOf").and_then(Value::as_array) {
        let ok = alts
            .iter()
            .filter(|a| {
                let mut o = Vec::new();
                violations(doc, a, v, path, &mut o);
                o.is_empty()
            })
            .count();
        if ok != 1 {
            out.push(format!(
                "{path}: {v} matches {ok} of oneOf's {}",
                alts.len()
            ));
        }
    }
    if let Some(t) = schema.get("type") {
        let types: Vec<&str> = match t {
            Value::String(s) => vec![s.as_str()],
            Value::Array(a) => a.iter().filter_map(Value::as_str).collect(),
            _ => vec![],
        };
        let is = |t: &str| match t {
            "null" => v.is_null(),
            "boolean" => v.is_boolean(),
            "integer" => v.is_i64() || v.is_u64(),
            "number" => v.is_number(),
            "string" => v.is_string(),
            "array" => v.is_array(),
            "object" => v.is_object(),
            _ => false,
        };
        if !types.iter().any(|t| is(t)) {
            out.push(format!("{path}: {v} is not of type {types:?}"));
            return;
        }
    }
    if let Some(x) = v.as_f64() {
        if let Some(m) = schema.get("minimum").and_then(Value::as_f64)
            && x < m
        {
            out.push(format!("{path}: {x} < minimum {m}"));
        }
        if let Some(m) = schema.get("maximum").and_then(Value::as_f64)
            && x > m
        {
            out.push(format!("{path}: {x} > maximum {m}"));
        }
    }
    if let (Some(s), Some(m)) = (v.as_str(), schema.get("minLength").and_then(Value::as_u64))
        && (s.chars().count() as u64) < m
    {
        out.push(format!("{path}: {s:?} shorter than {m}"));
    }
    if let Some(o) = v.as_object() {
        for req in schema
            .get("required")
            .and_then(Value::as_array)
            .into_iter()
            .flatten()
        {
            let k = req.as_str().unwrap();
            if !o.contains_key(k) {
                out.push(format!("{path}: required property {k:?} missing"));
            }
        }
        let props = schema.get("properties").and_then(Value::as_object);
        for (k, x) in o {
            match props.and_then(|p| p.get(k)) {
                Some(s) => violations(doc, s, x, &format!("{path}.{k}"), out),
                None => match schema.get("additionalProperties") {
                    Some(Value::Bool(false)) => out.push(format!("{path}: unexpected {k:?}")),
                    Some(s @ Value::Object(_)) => {
                        violations(doc, s, x, &format!("{path}.{k}"), out)
                    }
                    _ => {}
                },
            }
        }
    }
    if let (Some(a), Some(items)) = (v.as_array(), schema.get("items")) {
        for (i, x) in a.iter().enumerate() {
            violations(doc, items, x, &format!("{path}[{i}]"), out);
        }
    }
}

#[test]
fn the_schema_validator_catches_what_it_should() {
    let doc = api::openapi::document("http://x");
    let vehicle = json!({"$ref": "#/components/schemas/Vehicle"});
    let mut out = Vec::new();
    violations(&doc, &vehicle, &json!({"id": "1"}), "$", &mut out);
    assert!(
        out.iter().any(|e| e.contains("required property \"lane\"")),
        "{out:?}"
    );
    assert!(out.iter().any(|e| e.contains("$.id")), "{out:?}");
    let mut out = Vec::new();
    let alarm_state = json!({"$ref": "#/components/schemas/Alarm"});
    violations(
        &doc,
        &alarm_state,
        &json!({"state": "exploded"}),
        "$",
        &mut out,
    );
    assert!(out.iter().any(|e| e.contains("not in")), "{out:?}");
    let mut out = Vec::new();
    violations(
        &doc,
        &json!({"oneOf": [{"type": "integer"}, {"type": "null"}]}),
        &json!(1.5),
        "$",
        &mut out,
    );
    assert_eq!(out.len(), 1, "{out:?}");
}

/// Values to try for a parameter of `schema`: valid ones, edges and garbage.
fn candidates(schema: &Value) -> Vec<String> {
    let mut v: Vec<String> = vec!["".into(), "x".into(), "-1".into(), "0".into()];
    if let Some(e) = schema.get("enum").and_then(Value::as_array) {
        v.extend(e.iter().filter_map(Value::as_str).map(str::to_string));
        v.push("bogus".into());
    }
    match schema.get("type").and_then(Value::as_str) {
        Some("integer") => v.extend(
            [
                "1",
                "2",
                "3",
                "100",
                "255",
                "256",
                "1001",
                "10000",
                "20001",
                "9223372036854775807",
                "9223372036854775808",
                "1.5",
                "1e3",
            ]
            .map(String::from),
        ),
        Some("number") => v.extend(
            [
                "1", "20", "50", "1000", "1001", "NaN", "inf", "1e400", "-0", "220.5",
            ]
            .map(String::from),
        ),
        Some("boolean") => v.extend(["true", "false", "yes"].map(String::from)),
        Some("string") => v.extend(
            [
                "113",
                "12",
                "1796083207000000000:2",
                ":",
                "1:",
                "a:b",
                "%00",
                "%C3%28",
                "ĺ",
            ]
            .map(String::from),
        ),
        _ => {}
    }
    if schema.get("oneOf").is_some() {
        v.extend(
            [
                "1796083200000000000",
                "1796083500000000000",
                "1796083200000000000.5",
                "2026-12-01T00:00:00Z",
                "2026-12-01T00:10:00%2B02:00",
                "2026-02-30T00:00:00Z",
                "9223372036854775807",
                "-9223372036854775808",
                "99999999999999999999",
            ]
            .map(String::from),
        );
    }
    v
}

/// The OpenAPI document walked as a property test (schemathesis' job, in `cargo test`): for
/// every GET operation, requests with pseudo-random combinations of its documented parameters
/// (valid values, edges, garbage, unknown parameters) against a populated store must never
/// answer 5xx (but a documented 503), must answer a status the operation documents, and a body
/// that validates against the schema it declares for that status.
#[tokio::test]
async fn every_response_matches_its_openapi_schema() {
    let f = fx().await;
    // Something in every table: a live and two stored snapshots, an alarm, a calibration.
    f.live.set_snapshot(Some(snapshot(DEC1_NS + 100 * S)));
    for k in 0..2 {
        let snap = serde_json::to_value(snapshot(DEC1_NS + k * 60 * S)).unwrap();
        f.store
            .insert_snapshot(DEC1_NS + k * 60 * S, &snap)
            .await
            .unwrap();
    }
    fire(&f.store, "std_ratio_high", DEC1_NS + 50 * S).await;
    let cal = calibration(&f.site);
    let r = post(&f.app, "/api/v1/calibrations", Some(TOKEN), cal.to_json()).await;
    assert_eq!(r.status, StatusCode::CREATED, "{}", r.text);

    let doc = get(&f.app, "/openapi.json").await.json();
    let mut seed: u64 = 0x9E37_79B9_7F4A_7C15;
    let mut rnd = move |n: usize| {
        seed ^= seed << 13;
        seed ^= seed >> 7;
        seed ^= seed << 17;
        (seed % n as u64) as usize
    };
    let mut requests = 0;
    let mut by_status: BTreeMap<u16, usize> = BTreeMap::new();
    let mut problems = Vec::new();
    for (path, item) in doc["paths"].as_object().unwrap() {
        let Some(op) = item.get("get") else { continue };
        if path == "/metrics" {
            continue;
        }
        let params: Vec<&Value> = op["parameters"].as_array().into_iter().flatten().collect();
        let path_params: Vec<&&Value> = params.iter().filter(|p| p["in"] == "path").collect();
        let query_params: Vec<&&Value> = params.iter().filter(|p| p["in"] == "query").collect();
        let rounds = if params.is_empty() { 1 } else { 60 };
        for round in 0..rounds {
            let mut uri = path.clone();
            for p in &path_params {
                let c = candidates(&p["schema"]);
                let value = if round % 3 == 0 {
                    "1".to_string()
                } else {
                    c[rnd(c.len())].clone()
                };
                let value = if value.is_empty() { "1".into() } else { value };
                uri = uri.replace(&format!("{{{}}}", p["name"].as_str().unwrap()), &value);
            }
            let mut query = Vec::new();
            if round > 0 {
                for p in &query_params {
                    if rnd(3) == 0 {
                        let c = candidates(&p["schema"]);
                        query.push(format!(
                            "{}={}",
                            p["name"].as_str().unwrap(),
                            c[rnd(c.len())]
                        ));
                    }
                }
                if rnd(15) == 0 {
                    query.push("unknown=1".into());
                }
            }
            if !query.is_empty() {
                uri = format!("{uri}?{}", query.join("&"));
            }
            let resp = get(&f.app, &uri).await;
            requests += 1;
            let code = resp.status.as_u16();
            *by_status.entry(code).or_default() += 1;
            let declared = &op["responses"][code.to_string()];
            if declared.is_null() {
                problems.push(format!(
                    "GET {uri}: undocumented status {code}: {}",
                    resp.text
                ));
                continue;
            }
            if resp.status.is_server_error() && code != 503 {
                problems.push(format!("GET {uri}: {code}: {}", resp.text));
            }
            if !resp.content_type.starts_with("application/json") {
                let documented_csv = resp.content_type.starts_with("text/csv")
                    && !declared["content"]["text/csv"].is_null();
                if !documented_csv {
                    problems.push(format!(
                        "GET {uri}: {code} with content type {}",
                        resp.content_type
                    ));
                }
                continue;
            }
            let schema = &declared["content"]["application/json"]["schema"];
            let mut out = Vec::new();
            violations(&doc, schema, &resp.json(), "$", &mut out);
            for o in out.into_iter().take(3) {
                problems.push(format!("GET {uri}: {code}: {o}"));
            }
        }
    }
    eprintln!("{requests} requests, statuses {by_status:?}");
    assert!(requests > 700, "{requests}");
    // Both success and refusal were exercised.
    assert!(
        by_status.get(&200).copied().unwrap_or(0) > 200,
        "{by_status:?}"
    );
    assert!(
        by_status.get(&400).copied().unwrap_or(0) > 200,
        "{by_status:?}"
    );
    assert!(
        problems.is_empty(),
        "{} problems:\n{}",
        problems.len(),
        problems.join("\n")
    );
}

#[tokio::test]
async fn a_dead_feed_turns_readiness_off() {
    // Threshold 30 s (the default): a block 5 s ago is ready, one 31 s ago is a dead feed.
    let f = fx().await;
    let set_last = |age_s: i64| {
        f.live.update_ingest(|s| {
            *s = IngestStatus {
                source: "tcp".into(),
                started_ns: now_ns() - 3600 * S,
                last_block_ns: Some(now_ns() - age_s * S),
                last_block_wall_ns: Some(now_ns() - age_s * S),
                blocks: 100,
                ready: true,
                message: Some("live TCP feed from logger:9000".into()),
                ..IngestStatus::default()
            }
        })
    };
    set_last(5);
    let r = get(&f.app, "/api/v1/ready").await;
    assert_eq!(r.status, StatusCode::OK, "{}", r.text);
    let st = get(&f.app, "/api/v1/status").await.json();
    let age = st["ingest"]["seconds_since_last_block"].as_f64().unwrap();
    assert!((5.0..6.0).contains(&age), "{age}");
    assert_eq!(st["ingest"]["stale_after_s"], 30.0);
    assert_eq!(st["ingest"]["ready"], true);
    let m = get(&f.app, "/metrics").await.text;
    assert!(m.contains("bridgewatch_ready 1"), "{m}");

    set_last(31);
    let r = get(&f.app, "/api/v1/ready").await;
    assert_eq!(r.error(StatusCode::SERVICE_UNAVAILABLE), "not_ready");
    assert!(r.text.contains("no data"), "{}", r.text);
    let st = get(&f.app, "/api/v1/status").await.json();
    assert_eq!(st["ingest"]["ready"], false);
    let m = get(&f.app, "/metrics").await.text;
    assert!(m.contains("bridgewatch_ready 0"), "{m}");
    let line = m
        .lines()
        .find(|l| l.starts_with("bridgewatch_seconds_since_last_block "))
        .expect("the staleness gauge");
    let v: f64 = line.split_whitespace().nth(1).unwrap().parse().unwrap();
    assert!((31.0..32.0).contains(&v), "{line}");

    // A configured threshold: 60 s keeps a 31-s-old block ready.
    let mut g = fixture(Some(TOKEN), Daemon::Answers, ApiConfig::default()).await;
    g.live = Arc::new(Live::new(Duration::from_secs(60)));
    g.state.live = g.live.clone();
    g.app = api::router(g.state.clone());
    g.live.update_ingest(|s| {
        s.source = "tcp".into();
        s.ready = true;
        s.last_block_wall_ns = Some(now_ns() - 31 * S);
    });
    let r = get(&g.app, "/api/v1/ready").await;
    assert_eq!(r.status, StatusCode::OK, "{}", r.text);
}

#[tokio::test]
async fn reported_weights_are_the_stored_ones_divided_by_the_selfcal_factor() {
    let f = fx().await;
    // Off (a daemon that never published a self-calibration): no lanes.
    let v = get(&f.app, "/api/v1/calibration/selfcal").await.json();
    assert_eq!(v["enabled"], false);
    assert_eq!(v["lanes"], json!([]));
    // A vehicle stored with a factor of 1.04: `strain` as stored, `reported` = strain ÷ 1.04.
    let mut r = record(3);
    r.time_ns += 1;
    let loads = r.strain.axle_loads_n.clone();
    let gvw = r.strain.gvw_n;
    let key = (r.lane, r.time_ns, 1.04);
    f.store
        .write_batch(bridgewatch::store::IngestBatch {
            vehicles: &[(r.clone(), None)],
            selfcal_factors: &[key],
            ..Default::default()
        })
        .await
        .unwrap();
    // Weighed again (a resumed stage): the first copy's factor stays.
    f.store
        .write_batch(bridgewatch::store::IngestBatch {
            vehicles: &[(r.clone(), None)],
            selfcal_factors: &[(r.lane, r.time_ns, 2.0)],
            ..Default::default()
        })
        .await
        .unwrap();
    let page = get(
        &f.app,
        &format!("/api/v1/vehicles?from={}&to={}", r.time_ns, r.time_ns + 1),
    )
    .await
    .json();
    let item = &page["items"][0];
    assert_eq!(item["selfcal_factor"], 1.04);
    assert_eq!(item["strain"]["gvw_n"], gvw);
    let rep = &item["reported"];
    assert_eq!(rep["selfcal_factor"], 1.04);
    assert!((rep["gvw_n"].as_f64().unwrap() - gvw / 1.04).abs() < 1e-9);
    for (got, want) in rep["axle_loads_n"].as_array().unwrap().iter().zip(&loads) {
        assert!((got.as_f64().unwrap() - want / 1.04).abs() < 1e-9);
    }
    // The CSV export carries the same: the factor, then strain ÷ 1.04 in kN.
    let csv = get(
        &f.app,
        &format!(
            "/api/v1/vehicles?format=csv&from={}&to={}",
            r.time_ns,
            r.time_ns + 1
        ),
    )
    .await;
    let row: Vec<&str> = csv.text.split("\r\n").nth(1).unwrap().split(',').collect();
    assert_eq!(row[9].parse::<f64>().unwrap(), gvw / 1000.0);
    assert_eq!(row[17], "1.04");
    assert!((row[18].parse::<f64>().unwrap() - gvw / 1.04 / 1000.0).abs() < 1e-9);
    let csv_loads: Vec<f64> = row[19].split(';').map(|x| x.parse().unwrap()).collect();
    assert_eq!(csv_loads.len(), loads.len());
    for (got, want) in csv_loads.iter().zip(&loads) {
        assert!((got - want / 1.04 / 1000.0).abs() < 1e-9);
    }
    // What the daemon publishes is what the route shows.
    f.live
        .set_selfcal(bridgewatch::daemon::status::SelfCalView {
            enabled: true,
            window: 200,
            max_correction: 0.05,
            calibration_id: Some(1),
            lanes: vec![bridgewatch::wim::selfcal::LaneStatus {
                lane: 1,
                correction: 1.05,
                drift: Some(0.12),
                drift_exceeded: true,
                median_n: Some(67.2e3),
                reference_n: Some(60e3),
                trucks_in_window: 200,
                window: 200,
                trucks_since_reset: 950,
            }],
        });
    let v = get(&f.app, "/api/v1/calibration/selfcal").await.json();
    assert_eq!(v["enabled"], true);
    assert_eq!(v["lanes"][0]["drift_exceeded"], true);
    assert_eq!(v["lanes"][0]["correction"], 1.05);
    assert_eq!(v["lanes"][0]["trucks_in_window"], 200);
}
