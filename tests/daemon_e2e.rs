//! `bridgewatch run` end to end, as a child process on the simulator at full speed:
//! - a 30 % stiffness loss injected part-way raises the configured alarm and a webhook receiver
//!   gets the Alertmanager-style notification; on a healthy bridge, no alarm and no webhook;
//! - SIGTERM drains the pipeline and exits 0;
//! - `kill -9` loses no committed vehicle, and a restart continues after the checkpoint.
//!
//! The site is the default site with 5-axle trucks only, single presence, 20,000 trucks/day,
//! and a small monitor: strain-B-WIM GVW in one temperature bin, a baseline of 60 trucks, a
//! window of 40. A 30 % loss of EI raises strain by 1/0.7 − 1 = 43 %, so the weights inferred
//! with the healthy lines rise by about 43 % of the mean GVW — more than one baseline std of the
//! (bimodal, loaded/empty) GVW population — and the alarm threshold is 0.8 baseline stds.

use std::io::Read;
use std::net::TcpListener;
use std::process::{Child, Command, Stdio};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

const EXTRA: &str = r#"
[simulator.traffic]
vehicles_per_day = 20000
only_class = "113"
single_presence = true
hourly_profile = [1,1,1,1,1,1,1,1,1,1,1,1,1,1,1,1,1,1,1,1,1,1,1,1]

[monitor]
statistics = ["strain_gvw"]
window_vehicles = 40
snapshot_every = 5

[monitor.population]
classes = ["113"]
single_presence = false
reject_poor_fit = false

[monitor.bins]
mode = "fixed"
edges_c = [-60.0, 80.0]

[monitor.baseline]
mode = "vehicles"
per_bin = 60

[[monitor.alarm]]
name = "strain_gvw_mean_shift"
statistic = "strain_gvw"
kind = "mean_shift"
threshold = 0.8
clear_threshold = 0.4
min_samples = 30
persistence = 3
"#;

fn free_port() -> u16 {
    TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port()
}

/// The default site plus the test's sections, and `[alert]` pointing at `hook` if given.
fn site_file(dir: &std::path::Path, name: &str, hook: Option<u16>) -> std::path::PathBuf {
    let mut text =
        std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/config/default.toml"))
            .unwrap();
    text.push_str(EXTRA);
    if let Some(port) = hook {
        text.push_str(&format!(
            "\n[[alert.receivers]]\nname = \"test\"\nurl = \"http://127.0.0.1:{port}/hook\"\nsecret = \"s3cret\"\nbackoff_initial_ms = 50\n"
        ));
    }
    let path = dir.join(name);
    std::fs::write(&path, text).unwrap();
    path
}

struct Daemon {
    child: Child,
    port: u16,
}

impl Daemon {
    fn start(config: &std::path::Path, db: &std::path::Path, extra: &[&str]) -> Daemon {
        let port = free_port();
        let child = Command::new(env!("CARGO_BIN_EXE_bridgewatch"))
            .arg("run")
            .args(["--config", config.to_str().unwrap()])
            .args(["--db", db.to_str().unwrap()])
            .args(["--listen", &format!("127.0.0.1:{port}")])
            .args(["--speed", "max"])
            .args(extra)
            .env("RUST_LOG", "info")
            .env("BRIDGEWATCH_TOKEN", "t0ken")
            .stdout(Stdio::null())
            .stderr(Stdio::piped())
            .spawn()
            .expect("start bridgewatch run");
        Daemon { child, port }
    }

    fn get(&self, path: &str) -> Option<serde_json::Value> {
        let url = format!("http://127.0.0.1:{}{path}", self.port);
        let rt = tokio::runtime::Builder::new_current_thread()
            .enable_all()
            .build()
            .unwrap();
        rt.block_on(async {
            let r = reqwest::get(&url).await.ok()?;
            r.json().await.ok()
        })
    }

    fn status(&self) -> Option<serde_json::Value> {
        self.get("/api/v1/status")
    }

    /// Waits until `/status` satisfies `f`, up to `limit`.
    fn wait_for(&self, what: &str, limit: Duration, f: impl Fn(&serde_json::Value) -> bool) {
        let t0 = Instant::now();
        loop {
            if let Some(s) = self.status()
                && f(&s)
            {
                return;
            }
            assert!(
                t0.elapsed() < limit,
                "timed out waiting for {what}: {:?}",
                self.status()
            );
            std::thread::sleep(Duration::from_millis(200));
        }
    }

    fn stop(mut self, signal: &str) -> (Option<i32>, String) {
        let _ = Command::new("kill")
            .args([signal, &self.child.id().to_string()])
            .status();
        let status = self.child.wait().unwrap();
        let mut err = String::new();
        if let Some(mut e) = self.child.stderr.take() {
            let _ = e.read_to_string(&mut err);
        }
        (status.code(), err)
    }
}

fn vehicles(status: &serde_json::Value) -> u64 {
    status["ingest"]["vehicles"].as_u64().unwrap_or(0)
}

/// What the test receiver got: (signature header, JSON body) per POST.
type Hits = Arc<Mutex<Vec<(String, serde_json::Value)>>>;

/// A webhook receiver on a thread: records every POST body.
fn receiver() -> (u16, Hits) {
    let hits = Arc::new(Mutex::new(Vec::new()));
    let listener = TcpListener::bind("127.0.0.1:0").unwrap();
    let port = listener.local_addr().unwrap().port();
    let h = hits.clone();
    std::thread::spawn(move || {
        let rt = tokio::runtime::Builder::new_current_thread()
            .enable_all()
            .build()
            .unwrap();
        rt.block_on(async move {
            listener.set_nonblocking(true).unwrap();
            let listener = tokio::net::TcpListener::from_std(listener).unwrap();
            let app = axum::Router::new().route(
                "/hook",
                axum::routing::post(
                    move |headers: axum::http::HeaderMap, body: axum::body::Bytes| {
                        let h = h.clone();
                        async move {
                            let sig = headers
                                .get("x-bridgewatch-signature")
                                .and_then(|v| v.to_str().ok())
                                .unwrap_or("")
                                .to_string();
                            if let Ok(v) = serde_json::from_slice(&body) {
                                h.lock().unwrap().push((sig, v));
                            }
                            "ok"
                        }
                    },
                ),
            );
            axum::serve(listener, app).await.unwrap();
        });
    });
    (port, hits)
}

#[test]
fn stiffness_loss_raises_an_alarm_and_a_webhook_healthy_does_not() {
    let dir = tempfile::tempdir().unwrap();
    let (hook_port, hits) = receiver();
    let (healthy_hook, healthy_hits) = receiver();
    let damaged_cfg = site_file(dir.path(), "damaged.toml", Some(hook_port));
    let healthy_cfg = site_file(dir.path(), "healthy.toml", Some(healthy_hook));
    // Baseline: 60 trucks ≈ 260 s at 20,000/day; the loss starts at 900 s of data.
    let damaged = Daemon::start(
        &damaged_cfg,
        &dir.path().join("damaged.db"),
        &["--damage", "global:30%@900s"],
    );
    let healthy = Daemon::start(&healthy_cfg, &dir.path().join("healthy.db"), &[]);

    let t0 = Instant::now();
    let firing = loop {
        let got = hits
            .lock()
            .unwrap()
            .iter()
            .find(|(_, v)| v["status"] == "firing")
            .cloned();
        if let Some(g) = got {
            break g;
        }
        assert!(
            t0.elapsed() < Duration::from_secs(240),
            "no webhook after 240 s; status {:?}, alarms {:?}",
            damaged.status(),
            damaged.get("/api/v1/alarms")
        );
        std::thread::sleep(Duration::from_millis(250));
    };
    let (sig, body) = firing;
    assert_eq!(body["version"], "4");
    assert_eq!(
        body["alerts"][0]["labels"]["alertname"],
        "strain_gvw_mean_shift"
    );
    assert!(
        !sig.is_empty(),
        "the receiver has a secret: the webhook is signed"
    );
    // The alarm is in the API, and the data time of the firing is after the onset.
    let alarms = damaged.get("/api/v1/alarms?state=open").unwrap();
    let list = alarms["items"]
        .as_array()
        .or(alarms.as_array())
        .cloned()
        .unwrap_or_default();
    assert!(!list.is_empty(), "{alarms}");
    let started = list[0]["started_ns"].as_i64().unwrap();
    let origin = 1_388_534_400_i64 * 1_000_000_000;
    assert!(
        started > origin + 900 * 1_000_000_000,
        "fired at {} s",
        (started - origin) / 1_000_000_000
    );

    // An operator acknowledges it through the API (bearer token), which the daemon applies to
    // the monitor and the store; without the token it is refused.
    let id = list[0]["id"].as_i64().unwrap();
    let post = |token: Option<&str>| {
        let url = format!("http://127.0.0.1:{}/api/v1/alarms/{id}/ack", damaged.port);
        let rt = tokio::runtime::Builder::new_current_thread()
            .enable_all()
            .build()
            .unwrap();
        rt.block_on(async {
            let mut req = reqwest::Client::new()
                .post(&url)
                .header("content-type", "application/json")
                .body(r#"{"by": "e2e operator"}"#);
            if let Some(t) = token {
                req = req.bearer_auth(t);
            }
            let r = req.send().await.unwrap();
            let status = r.status().as_u16();
            (status, r.json::<serde_json::Value>().await.unwrap())
        })
    };
    assert_eq!(post(None).0, 401);
    let (status, row) = post(Some("t0ken"));
    assert_eq!(status, 200, "{row}");
    assert_eq!(row["state"], "acknowledged", "{row}");
    assert_eq!(row["acked_by"], "e2e operator");

    // The healthy daemon, over at least as many trucks, raised nothing.
    let n_damaged = vehicles(&damaged.status().unwrap());
    healthy.wait_for("healthy trucks", Duration::from_secs(240), |s| {
        vehicles(s) >= n_damaged
    });
    let h_alarms = healthy.get("/api/v1/alarms?state=all").unwrap();
    let h_list = h_alarms["items"]
        .as_array()
        .or(h_alarms.as_array())
        .cloned()
        .unwrap_or_default();
    assert!(h_list.is_empty(), "healthy bridge raised {h_alarms}");
    assert!(healthy_hits.lock().unwrap().is_empty());

    // SIGTERM: a clean, drained stop.
    for d in [damaged, healthy] {
        let (code, err) = d.stop("-TERM");
        assert_eq!(code, Some(0), "{err}");
        assert!(err.contains("stopped cleanly"), "{err}");
    }
}

#[test]
fn kill_minus_nine_loses_nothing_and_restart_continues() {
    let dir = tempfile::tempdir().unwrap();
    let cfg = site_file(dir.path(), "site.toml", None);
    let db = dir.path().join("bw.db");
    let raw = dir.path().join("raw");
    let d = Daemon::start(&cfg, &db, &["--record", raw.to_str().unwrap()]);
    d.wait_for("40 trucks", Duration::from_secs(180), |s| vehicles(s) >= 40);
    let metrics = {
        let rt = tokio::runtime::Builder::new_current_thread()
            .enable_all()
            .build()
            .unwrap();
        let url = format!("http://127.0.0.1:{}/metrics", d.port);
        rt.block_on(async { reqwest::get(&url).await.unwrap().text().await.unwrap() })
    };
    assert!(
        metrics.contains("bridgewatch_queue_depth{queue=\"batches\"}"),
        "{metrics}"
    );
    // Committed before the kill: what the API reads back from the store.
    let before = d.get("/api/v1/vehicles?limit=1000&order=asc").unwrap();
    let before: Vec<(i64, i64)> = before["items"]
        .as_array()
        .unwrap()
        .iter()
        .map(|v| (v["time_ns"].as_i64().unwrap(), v["lane"].as_i64().unwrap()))
        .collect();
    assert!(before.len() >= 30, "{} stored", before.len());
    let (code, _) = d.stop("-KILL");
    assert_eq!(code, None, "killed by a signal");

    let d = Daemon::start(&cfg, &db, &[]);
    d.wait_for(
        "new trucks after the restart",
        Duration::from_secs(180),
        |s| vehicles(s) >= 20,
    );
    let after = d.get("/api/v1/vehicles?limit=1000&order=asc").unwrap();
    let after: Vec<(i64, i64)> = after["items"]
        .as_array()
        .unwrap()
        .iter()
        .map(|v| (v["time_ns"].as_i64().unwrap(), v["lane"].as_i64().unwrap()))
        .collect();
    for k in &before {
        assert!(after.contains(k), "vehicle {k:?} lost by kill -9");
    }
    let mut uniq = after.clone();
    uniq.sort();
    uniq.dedup();
    assert_eq!(uniq.len(), after.len(), "duplicates after the restart");
    // The restart continued in data time after the last committed vehicle.
    let last_before = before.iter().map(|k| k.0).max().unwrap();
    assert!(after.iter().any(|k| k.0 > last_before));
    let (code, err) = d.stop("-TERM");
    assert_eq!(code, Some(0), "{err}");

    // The raw recording (--record): hourly MCAP files that read back as blocks, the file cut by
    // the kill included (truncated, read up to the cut).
    let mut blocks = 0;
    let files: Vec<_> = std::fs::read_dir(&raw)
        .unwrap()
        .map(|e| e.unwrap().path())
        .collect();
    assert!(!files.is_empty());
    for f in &files {
        for item in bridgewatch::ingest::mcap::McapSource::open(f).unwrap() {
            if let Ok(bridgewatch::model::SourceItem::Block(_)) = item {
                blocks += 1;
            }
        }
    }
    assert!(blocks > 100, "{blocks} blocks recorded in {files:?}");
}

#[test]
fn the_daemon_weighs_a_live_tcp_feed_from_a_simulated_logger() {
    let dir = tempfile::tempdir().unwrap();
    let cfg = site_file(dir.path(), "site.toml", None);
    let feed = free_port();
    let mut logger = Command::new(env!("CARGO_BIN_EXE_bridgewatch"))
        .args(["simulate", "--config", cfg.to_str().unwrap()])
        .args([
            "--tcp",
            &format!("127.0.0.1:{feed}"),
            "--speed",
            "0",
            "--duration",
            "20min",
        ])
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    // The daemon retries until the logger listens.
    let d = Daemon::start(
        &cfg,
        &dir.path().join("bw.db"),
        &["--tcp", &format!("127.0.0.1:{feed}")],
    );
    d.wait_for("trucks from the feed", Duration::from_secs(120), |s| {
        s["ingest"]["source"] == "tcp" && vehicles(s) >= 10
    });
    let s = d.status().unwrap();
    assert_eq!(
        s["ingest"]["speed_factor"],
        serde_json::Value::Null,
        "a feed is real time"
    );
    assert_eq!(s["ingest"]["dropped"], 0);
    let (code, err) = d.stop("-TERM");
    assert_eq!(code, Some(0), "{err}");
    let _ = logger.kill();
    let _ = logger.wait();
}
