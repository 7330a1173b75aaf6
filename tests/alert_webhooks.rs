//! Webhook delivery end to end against a test receiver on 127.0.0.1 (axum): payload shape and
//! signature, Retry-After, outage then recovery, circuit breaker, dispatcher restart.

use std::collections::{BTreeMap, VecDeque};
use std::net::SocketAddr;
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use axum::Router;
use axum::body::Bytes;
use axum::extract::State;
use axum::http::{HeaderMap, HeaderValue, StatusCode};
use axum::response::{IntoResponse, Response};
use axum::routing::post;
use bridgewatch::alert::{
    AlarmStatus, AlertConfig, AlertNotice, Alerter, BreakerState, Dispatcher, Receiver, ZERO_TIME,
    fingerprint, rfc3339,
};
use bridgewatch::store::Store;
use hmac::{Hmac, KeyInit, Mac};
use sha2::Sha256;
use tokio::sync::watch;

struct Hit {
    at: Instant,
    status: u16,
    headers: HeaderMap,
    body: Bytes,
}

#[derive(Default)]
struct RxState {
    /// Responses to give, in order; `default` once exhausted.
    script: VecDeque<(u16, Option<&'static str>)>,
    default: u16,
    hits: Vec<Hit>,
}

#[derive(Clone, Default)]
struct Rx(Arc<Mutex<RxState>>);

impl Rx {
    fn with_default(status: u16) -> Rx {
        let rx = Rx::default();
        rx.0.lock().unwrap().default = status;
        rx
    }
    fn set_default(&self, status: u16) {
        self.0.lock().unwrap().default = status;
    }
    fn count(&self) -> usize {
        self.0.lock().unwrap().hits.len()
    }
    fn ok_count(&self) -> usize {
        self.0
            .lock()
            .unwrap()
            .hits
            .iter()
            .filter(|h| h.status == 200)
            .count()
    }
}

async fn handle(State(rx): State<Rx>, headers: HeaderMap, body: Bytes) -> Response {
    let mut st = rx.0.lock().unwrap();
    let (status, retry_after) = st.script.pop_front().unwrap_or((st.default, None));
    st.hits.push(Hit {
        at: Instant::now(),
        status,
        headers,
        body,
    });
    let mut resp = StatusCode::from_u16(status).unwrap().into_response();
    if let Some(ra) = retry_after {
        resp.headers_mut()
            .insert("retry-after", HeaderValue::from_static(ra));
    }
    resp
}

async fn serve_on(listener: tokio::net::TcpListener, rx: Rx) {
    let app = Router::new().route("/hook", post(handle)).with_state(rx);
    axum::serve(listener, app).await.unwrap();
}

async fn start_receiver(rx: Rx) -> SocketAddr {
    let listener = tokio::net::TcpListener::bind("127.0.0.1:0").await.unwrap();
    let addr = listener.local_addr().unwrap();
    tokio::spawn(serve_on(listener, rx));
    addr
}

fn fast_receiver(name: &str, addr: SocketAddr) -> Receiver {
    let mut r = Receiver::new(name, format!("http://{addr}/hook"));
    r.secret = Some("s3cret".into());
    r.timeout_ms = 2_000;
    r.backoff_initial_ms = 10;
    r.backoff_max_ms = 50;
    r.breaker_failures = 1_000;
    r
}

fn config(receivers: Vec<Receiver>) -> AlertConfig {
    AlertConfig {
        receivers,
        external_url: "http://127.0.0.1:8080".into(),
        poll_interval_ms: 50,
    }
}

fn notice(rule: &str, state: AlarmStatus, at_ns: i64) -> AlertNotice {
    let mut labels = BTreeMap::new();
    labels.insert("severity".to_string(), "warning".to_string());
    labels.insert("indicator".to_string(), "acc_steer_std_ratio".to_string());
    let mut annotations = BTreeMap::new();
    annotations.insert(
        "summary".to_string(),
        format!("{rule} crossed its threshold"),
    );
    AlertNotice {
        alarm_id: None,
        rule: rule.to_string(),
        bin: Some(2),
        state,
        value: 1.31,
        threshold: 1.2,
        labels,
        annotations,
        at_ns,
        by: None,
    }
}

async fn wait_for(what: &str, timeout: Duration, mut cond: impl FnMut() -> bool) {
    let t0 = Instant::now();
    while !cond() {
        assert!(t0.elapsed() < timeout, "timed out waiting for {what}");
        tokio::time::sleep(Duration::from_millis(10)).await;
    }
}

async fn store_in(dir: &tempfile::TempDir) -> Store {
    Store::open_path(&dir.path().join("alerts.db"))
        .await
        .unwrap()
}

fn keys(v: &serde_json::Value) -> Vec<String> {
    let mut k: Vec<String> = v.as_object().unwrap().keys().cloned().collect();
    k.sort();
    k
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn payload_has_alertmanager_shape_and_a_verifiable_signature() {
    let dir = tempfile::tempdir().unwrap();
    let store = store_in(&dir).await;
    let rx = Rx::with_default(200);
    let addr = start_receiver(rx.clone()).await;
    let cfg = config(vec![fast_receiver("ops", addr)]);
    let dispatcher = Dispatcher::new(store.clone(), cfg.clone()).unwrap();
    let alerter = Alerter::new(store.clone(), cfg, Some(dispatcher.handle()));
    let (stop, stop_rx) = watch::channel(false);
    let task = dispatcher.spawn(stop_rx);

    let t_fire = 1_796_083_200_123_000_000; // 2026-12-01T00:00:00.123Z
    let t_res = t_fire + 3_600_000_000_000;
    let fired = alerter
        .notify(&notice("std_ratio_high", AlarmStatus::Firing, t_fire))
        .await
        .unwrap();
    assert_eq!(fired.outbox_ids.len(), 1);
    wait_for("firing webhook", Duration::from_secs(10), || {
        rx.count() >= 1
    })
    .await;
    alerter
        .notify(&notice("std_ratio_high", AlarmStatus::Resolved, t_res))
        .await
        .unwrap();
    wait_for("resolved webhook", Duration::from_secs(10), || {
        rx.count() >= 2
    })
    .await;
    stop.send(true).unwrap();
    task.await.unwrap();

    let st = rx.0.lock().unwrap();
    let mut fps = Vec::new();
    for (hit, status, ends_at) in [
        (&st.hits[0], "firing", ZERO_TIME.to_string()),
        (
            &st.hits[1],
            "resolved",
            "2026-12-01T01:00:00.123Z".to_string(),
        ),
    ] {
        // Signature recomputed here with hmac directly: HMAC-SHA256("s3cret", "<ts>.<body>").
        let ts = hit.headers["x-bridgewatch-timestamp"].to_str().unwrap();
        let mut mac = Hmac::<Sha256>::new_from_slice(b"s3cret").unwrap();
        mac.update(format!("{ts}.").as_bytes());
        mac.update(&hit.body);
        let want = format!("sha256={}", hex::encode(mac.finalize().into_bytes()));
        assert_eq!(
            hit.headers["x-bridgewatch-signature"].to_str().unwrap(),
            want
        );
        let age = std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .unwrap()
            .as_secs() as i64
            - ts.parse::<i64>().unwrap();
        assert!((0..60).contains(&age), "timestamp is current");
        assert_eq!(hit.headers["content-type"], "application/json");

        let v: serde_json::Value = serde_json::from_slice(&hit.body).unwrap();
        // Golden keys of Alertmanager's webhook version 4.
        assert_eq!(
            keys(&v),
            [
                "alerts",
                "commonAnnotations",
                "commonLabels",
                "externalURL",
                "groupKey",
                "groupLabels",
                "receiver",
                "status",
                "truncatedAlerts",
                "version"
            ]
        );
        assert_eq!(v["version"], "4");
        assert_eq!(v["status"], status);
        assert_eq!(v["receiver"], "ops");
        assert_eq!(v["truncatedAlerts"], 0);
        assert_eq!(
            v["groupKey"],
            "{}:{alertname=\"std_ratio_high\", bin=\"2\"}"
        );
        let a = &v["alerts"][0];
        assert_eq!(
            keys(a),
            [
                "annotations",
                "endsAt",
                "fingerprint",
                "generatorURL",
                "labels",
                "startsAt",
                "status"
            ]
        );
        assert_eq!(a["status"], status);
        assert_eq!(a["startsAt"], "2026-12-01T00:00:00.123Z");
        assert_eq!(a["startsAt"], rfc3339(t_fire));
        assert_eq!(a["endsAt"], ends_at.as_str());
        assert_eq!(a["labels"]["alertname"], "std_ratio_high");
        assert_eq!(a["labels"]["bin"], "2");
        assert_eq!(a["labels"]["severity"], "warning");
        assert_eq!(a["annotations"]["threshold"], "1.2");
        let labels: BTreeMap<String, String> = serde_json::from_value(a["labels"].clone()).unwrap();
        assert_eq!(a["fingerprint"], fingerprint(&labels).as_str());
        assert_eq!(
            a["generatorURL"],
            format!("http://127.0.0.1:8080/api/v1/alarms/{}", fired.alarm.id)
        );
        fps.push(a["fingerprint"].as_str().unwrap().to_string());
    }
    // Firing and resolved of one alarm carry the same fingerprint, as Alertmanager's do.
    assert_eq!(fps[0], fps[1]);
    assert_eq!(fps[0].len(), 16);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn status_429_with_retry_after_is_honoured() {
    let dir = tempfile::tempdir().unwrap();
    let store = store_in(&dir).await;
    let rx = Rx::with_default(200);
    rx.0.lock().unwrap().script.push_back((429, Some("1")));
    rx.0.lock().unwrap().script.push_back((503, Some("1")));
    let addr = start_receiver(rx.clone()).await;
    let cfg = config(vec![fast_receiver("ops", addr)]);
    let dispatcher = Dispatcher::new(store.clone(), cfg.clone()).unwrap();
    let handle = dispatcher.handle();
    let alerter = Alerter::new(store.clone(), cfg, Some(dispatcher.handle()));
    let (stop, stop_rx) = watch::channel(false);
    let task = dispatcher.spawn(stop_rx);
    alerter
        .notify(&notice("r", AlarmStatus::Firing, 1))
        .await
        .unwrap();
    wait_for("third attempt", Duration::from_secs(10), || rx.count() >= 3).await;
    stop.send(true).unwrap();
    task.await.unwrap();
    let st = rx.0.lock().unwrap();
    // Without Retry-After the backoff would be at most 10–20 ms (backoff_initial_ms = 10).
    for k in 1..3 {
        let gap = st.hits[k].at - st.hits[k - 1].at;
        assert!(
            gap >= Duration::from_millis(1_000) && gap < Duration::from_millis(1_900),
            "gap {k}: {gap:?} (Retry-After: 1)"
        );
    }
    assert_eq!(st.hits[2].status, 200);
    let m = &handle.metrics()[0];
    assert_eq!((m.delivered, m.failed, m.throttled), (1, 2, 1));
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn receiver_down_then_up_gets_every_notice_once_in_order() {
    let dir = tempfile::tempdir().unwrap();
    let store = store_in(&dir).await;
    // Reserve a port, then close it: the receiver is down (connection refused).
    let addr = {
        let l = std::net::TcpListener::bind("127.0.0.1:0").unwrap();
        l.local_addr().unwrap()
    };
    let cfg = config(vec![fast_receiver("ops", addr)]);
    let dispatcher = Dispatcher::new(store.clone(), cfg.clone()).unwrap();
    let handle = dispatcher.handle();
    let alerter = Alerter::new(store.clone(), cfg, Some(dispatcher.handle()));
    let (stop, stop_rx) = watch::channel(false);
    let task = dispatcher.spawn(stop_rx);
    let n = 20;
    for k in 0..n {
        alerter
            .notify(&notice(&format!("rule{k:02}"), AlarmStatus::Firing, k))
            .await
            .unwrap();
    }
    wait_for("failed attempts", Duration::from_secs(10), || {
        handle.metrics()[0].failed >= 5
    })
    .await;
    assert_eq!(handle.metrics()[0].delivered, 0);

    let rx = Rx::with_default(200);
    let listener = tokio::net::TcpListener::bind(addr).await.unwrap();
    tokio::spawn(serve_on(listener, rx.clone()));
    wait_for("all deliveries", Duration::from_secs(15), || {
        rx.ok_count() >= n as usize
    })
    .await;
    // Give a duplicate a chance to show up before stopping.
    tokio::time::sleep(Duration::from_millis(200)).await;
    stop.send(true).unwrap();
    task.await.unwrap();

    let (rules, ids) = {
        let st = rx.0.lock().unwrap();
        let rules: Vec<String> = st
            .hits
            .iter()
            .map(|h| {
                let v: serde_json::Value = serde_json::from_slice(&h.body).unwrap();
                v["alerts"][0]["labels"]["alertname"]
                    .as_str()
                    .unwrap()
                    .to_string()
            })
            .collect();
        let ids: Vec<i64> = st
            .hits
            .iter()
            .map(|h| {
                h.headers["x-bridgewatch-delivery"]
                    .to_str()
                    .unwrap()
                    .parse()
                    .unwrap()
            })
            .collect();
        (rules, ids)
    };
    let want: Vec<String> = (0..n).map(|k| format!("rule{k:02}")).collect();
    assert_eq!(rules, want, "every notice exactly once, oldest first");
    assert!(ids.windows(2).all(|w| w[0] < w[1]));
    let stats = store.outbox_stats().await.unwrap();
    assert_eq!((stats[0].pending, stats[0].delivered), (0, n));
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn circuit_breaker_opens_and_recovers() {
    let dir = tempfile::tempdir().unwrap();
    let store = store_in(&dir).await;
    let rx = Rx::with_default(500);
    let addr = start_receiver(rx.clone()).await;
    let mut r = fast_receiver("ops", addr);
    r.backoff_initial_ms = 1;
    r.backoff_max_ms = 5;
    r.breaker_failures = 3;
    r.breaker_cooldown_ms = 600;
    let cfg = config(vec![r]);
    let dispatcher = Dispatcher::new(store.clone(), cfg.clone()).unwrap();
    let handle = dispatcher.handle();
    let alerter = Alerter::new(store.clone(), cfg, Some(dispatcher.handle()));
    let (stop, stop_rx) = watch::channel(false);
    let task = dispatcher.spawn(stop_rx);
    alerter
        .notify(&notice("r", AlarmStatus::Firing, 1))
        .await
        .unwrap();

    wait_for("3 failures", Duration::from_secs(10), || rx.count() >= 3).await;
    tokio::time::sleep(Duration::from_millis(100)).await;
    assert_eq!(rx.count(), 3, "no request while the breaker is open");
    assert_eq!(handle.metrics()[0].breaker_state, BreakerState::Open);
    // The half-open probe fails: open again for another cool-down.
    wait_for("probe 1", Duration::from_secs(10), || rx.count() >= 4).await;
    rx.set_default(200);
    wait_for("probe 2 succeeds", Duration::from_secs(10), || {
        rx.ok_count() >= 1
    })
    .await;
    tokio::time::sleep(Duration::from_millis(50)).await;
    stop.send(true).unwrap();
    task.await.unwrap();

    let st = rx.0.lock().unwrap();
    assert_eq!(st.hits.len(), 5);
    let gap = |k: usize| st.hits[k].at - st.hits[k - 1].at;
    // Backoff ≤ 5 ms between the first three; the cool-down (600 ms) before each probe.
    assert!(gap(1) < Duration::from_millis(300) && gap(2) < Duration::from_millis(300));
    for k in [3, 4] {
        assert!(
            gap(k) >= Duration::from_millis(600) && gap(k) < Duration::from_millis(1_500),
            "probe {k} after {:?}",
            gap(k)
        );
    }
    let m = &handle.metrics()[0];
    assert_eq!(
        (m.breaker_opened, m.breaker_state, m.delivered, m.failed),
        (2, BreakerState::Closed, 1, 4)
    );
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_restarted_dispatcher_resumes_from_the_outbox() {
    let dir = tempfile::tempdir().unwrap();
    let rx = Rx::with_default(503);
    for _ in 0..3 {
        rx.0.lock().unwrap().script.push_back((200, None));
    }
    let addr = start_receiver(rx.clone()).await;
    let cfg = config(vec![fast_receiver("ops", addr)]);
    {
        let store = store_in(&dir).await;
        let dispatcher = Dispatcher::new(store.clone(), cfg.clone()).unwrap();
        let alerter = Alerter::new(store.clone(), cfg.clone(), Some(dispatcher.handle()));
        for k in 0..6 {
            alerter
                .notify(&notice(&format!("rule{k}"), AlarmStatus::Firing, k))
                .await
                .unwrap();
        }
        let (stop, stop_rx) = watch::channel(false);
        let task = dispatcher.spawn(stop_rx);
        wait_for("3 ok + failures", Duration::from_secs(10), || {
            rx.count() >= 6
        })
        .await;
        stop.send(true).unwrap();
        task.await.unwrap();
        store.close().await;
    }
    assert_eq!(rx.ok_count(), 3);
    rx.set_default(200);
    let store = store_in(&dir).await;
    let stats = store.outbox_stats().await.unwrap();
    assert_eq!(
        (stats[0].pending, stats[0].delivered, stats[0].last_status),
        (3, 3, Some(503))
    );
    let dispatcher = Dispatcher::new(store.clone(), cfg).unwrap();
    let (stop, stop_rx) = watch::channel(false);
    let task = dispatcher.spawn(stop_rx);
    wait_for("the rest", Duration::from_secs(10), || rx.ok_count() >= 6).await;
    tokio::time::sleep(Duration::from_millis(100)).await;
    stop.send(true).unwrap();
    task.await.unwrap();

    let delivered: Vec<String> =
        rx.0.lock()
            .unwrap()
            .hits
            .iter()
            .filter(|h| h.status == 200)
            .map(|h| {
                let v: serde_json::Value = serde_json::from_slice(&h.body).unwrap();
                v["alerts"][0]["labels"]["alertname"]
                    .as_str()
                    .unwrap()
                    .to_string()
            })
            .collect();
    assert_eq!(
        delivered,
        (0..6).map(|k| format!("rule{k}")).collect::<Vec<_>>()
    );
    assert_eq!(store.outbox_stats().await.unwrap()[0].pending, 0);
}

#[tokio::test]
async fn alarm_lifecycle_is_recorded_and_ack_is_not_notified() {
    let store = Store::open("sqlite::memory:").await.unwrap();
    let cfg = config(vec![
        Receiver::new("a", "http://127.0.0.1:9/"),
        Receiver::new("b", "http://127.0.0.1:9/"),
    ]);
    let alerter = Alerter::new(store.clone(), cfg, None);
    let t = alerter
        .notify(&notice("x", AlarmStatus::Firing, 100))
        .await
        .unwrap();
    assert_eq!(t.outbox_ids.len(), 2, "one row per receiver");
    // A repeated firing refreshes the value but queues nothing.
    let again = alerter
        .notify(&notice("x", AlarmStatus::Firing, 150))
        .await
        .unwrap();
    assert!(!again.changed && again.outbox_ids.is_empty());
    let acked = store
        .acknowledge_alarm(t.alarm.id, "operator", 200)
        .await
        .unwrap();
    assert_eq!(
        (acked.state, acked.acked_by.as_deref()),
        (AlarmStatus::Acknowledged, Some("operator"))
    );
    assert_eq!(
        store.outbox_rows("a").await.unwrap().len(),
        1,
        "ack sends nothing"
    );
    let res = alerter
        .notify(&notice("x", AlarmStatus::Resolved, 300))
        .await
        .unwrap();
    assert_eq!(
        (res.alarm.state, res.alarm.resolved_ns, res.outbox_ids.len()),
        (AlarmStatus::Resolved, Some(300), 2)
    );
    let ev: Vec<String> = store
        .alarm_events(t.alarm.id)
        .await
        .unwrap()
        .into_iter()
        .map(|e| e.state)
        .collect();
    assert_eq!(ev, ["firing", "acknowledged", "resolved"]);
    assert!(
        alerter
            .notify(&notice("x", AlarmStatus::Resolved, 400))
            .await
            .is_err()
    );
    assert_eq!(
        store
            .alarms(bridgewatch::store::AlarmFilter::Open, 10)
            .await
            .unwrap()
            .len(),
        0
    );
    assert_eq!(
        store
            .alarms(bridgewatch::store::AlarmFilter::Past, 10)
            .await
            .unwrap()
            .len(),
        1
    );
    // Bad receiver configs are refused.
    let bad = config(vec![Receiver::new("a", "ftp://127.0.0.1/")]);
    assert!(Dispatcher::new(store.clone(), bad).is_err());
    let dup = config(vec![
        Receiver::new("a", "http://127.0.0.1/"),
        Receiver::new("a", "http://127.0.0.1/"),
    ]);
    assert!(Dispatcher::new(store, dup).is_err());
}
