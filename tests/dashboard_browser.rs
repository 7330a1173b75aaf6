//! The operator dashboard (issue 5) in a real browser: `bridgewatch run` as a child process on
//! the simulator at full speed with a stiffness loss that raises an alarm, and headless Chromium
//! driven over WebDriver (chromedriver) loading each page.
//!
//! Checks: every page loads with no browser console error and no uncaught script error; the
//! charts hold data (each chart container carries `data-points`, the number of finite values the
//! page handed to uPlot); the vehicle detail draws the strain trace and the derived acceleration
//! with the axle markers (`data-axles` = the record's axle count); the Indicators page draws the
//! per-bin history, std against temperature with the regression's R², the GVW histogram and the
//! frequency scatter; an alarm acknowledged through the page with a wrong token shows an error
//! and stays firing, with the right token turns acknowledged (and `GET /api/v1/alarms/{id}`
//! agrees); the overview has no horizontal overflow at a tablet's 768 px.
//!
//! Test artefact: a PNG screenshot of each page in `target/dashboard-screenshots/`.
//!
//! Without `chromium` and `chromedriver` the test prints a loud SKIPPED line and passes, unless
//! the environment variable `CI` is set: then it fails (`.ci/run` installs both).
//!
//! The site is the default site with 5-axle trucks only (20,000 a day) and a small monitor:
//! strain-B-WIM GVW and the first natural frequency in three fixed deck-temperature bins
//! (edges 7.0 and 7.6 °C). The simulator's default January day starts at 8.7 °C and cools to
//! 6.7 °C over the first 4 h, so the bins fill one after the other — the warm bin first. A 50 %
//! loss of EI from 300 s doubles the strain, so the warm bin's GVW mean shifts by well over the
//! 0.8 baseline std of its alarm rule, and the alarm stays firing once the deck has cooled out
//! of that bin (no more evaluations), which keeps the acknowledge step deterministic. The other
//! two bins learn their baselines on the damaged bridge and stay quiet.
//!
//! WebDriver is spoken directly over HTTP with `reqwest` (a dozen W3C endpoints and
//! chromedriver's log endpoint), which keeps the test free of a browser-automation crate.

use std::io::Write as _;
use std::net::TcpListener;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::Arc;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::time::{Duration, Instant};

use base64::Engine as _;
use serde_json::{Value, json};

const TOKEN: &str = "t0ken";

const EXTRA: &str = r#"
[simulator.traffic]
vehicles_per_day = 20000
only_class = "113"
single_presence = true
hourly_profile = [1,1,1,1,1,1,1,1,1,1,1,1,1,1,1,1,1,1,1,1,1,1,1,1]

[monitor]
statistics = ["strain_gvw", "first_frequency"]
window_vehicles = 40
snapshot_every = 5

[monitor.population]
classes = ["113"]
single_presence = false
reject_poor_fit = false

[monitor.frequency_population]
classes = ["113"]
single_presence = false
reject_poor_fit = false

[monitor.bins]
mode = "fixed"
edges_c = [-60.0, 7.0, 7.6, 80.0]

[monitor.baseline]
mode = "vehicles"
per_bin = 30

[[monitor.alarm]]
name = "strain_gvw_mean_shift"
statistic = "strain_gvw"
kind = "mean_shift"
threshold = 0.8
clear_threshold = 0.4
min_samples = 20
persistence = 3

# The steer-axle self-calibration's drift alarm is tested in tests/daemon_selfcal.rs. Here its
# reference window straddles the 50 % EI loss, so its drift can sit at its 5 % bound and the
# alarm fire and resolve while the page is driven: the acknowledge step, which takes the first
# open alarm, must find the mean-shift alarm only.
[monitor.selfcal]
enabled = false
"#;

fn free_port() -> u16 {
    TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port()
}

fn runtime() -> tokio::runtime::Runtime {
    tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .unwrap()
}

/// A child process killed when dropped (also when an assertion fails).
struct Kid(Child);

impl Drop for Kid {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

/// `bridgewatch run` on the simulator (copied from tests/daemon_e2e.rs, trimmed).
struct Daemon {
    _child: Kid,
    port: u16,
    rt: tokio::runtime::Runtime,
}

/// A webhook receiver on a thread that answers 200 to every POST and counts them (after
/// tests/daemon_e2e.rs).
fn receiver() -> (u16, Arc<AtomicUsize>) {
    let hits = Arc::new(AtomicUsize::new(0));
    let listener = TcpListener::bind("127.0.0.1:0").unwrap();
    let port = listener.local_addr().unwrap().port();
    let h = hits.clone();
    std::thread::spawn(move || {
        runtime().block_on(async move {
            listener.set_nonblocking(true).unwrap();
            let listener = tokio::net::TcpListener::from_std(listener).unwrap();
            let app = axum::Router::new().route(
                "/hook",
                axum::routing::post(move || {
                    let h = h.clone();
                    async move {
                        h.fetch_add(1, Ordering::SeqCst);
                        "ok"
                    }
                }),
            );
            axum::serve(listener, app).await.unwrap();
        });
    });
    (port, hits)
}

impl Daemon {
    fn start(dir: &Path, hook: u16) -> Daemon {
        let mut text =
            std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/config/default.toml"))
                .unwrap();
        text.push_str(EXTRA);
        text.push_str(&format!(
            "\n[[alert.receivers]]\nname = \"ops\"\nurl = \"http://127.0.0.1:{hook}/hook\"\nbackoff_initial_ms = 50\n"
        ));
        let config = dir.join("site.toml");
        std::fs::write(&config, text).unwrap();
        let port = free_port();
        let child = Command::new(env!("CARGO_BIN_EXE_bridgewatch"))
            .arg("run")
            .args(["--config", config.to_str().unwrap()])
            .args(["--db", dir.join("bw.db").to_str().unwrap()])
            .args(["--listen", &format!("127.0.0.1:{port}")])
            .args(["--speed", "max"])
            .args(["--damage", "global:50%@300s"])
            .env("RUST_LOG", "warn")
            .env("BRIDGEWATCH_TOKEN", TOKEN)
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .spawn()
            .expect("start bridgewatch run");
        Daemon {
            _child: Kid(child),
            port,
            rt: runtime(),
        }
    }

    fn url(&self, path: &str) -> String {
        format!("http://127.0.0.1:{}{path}", self.port)
    }

    fn get(&self, path: &str) -> Option<Value> {
        let url = self.url(path);
        self.rt.block_on(async {
            let r = reqwest::get(&url).await.ok()?;
            if !r.status().is_success() {
                return None;
            }
            r.json().await.ok()
        })
    }

    /// Waits until `f` holds, polling every 250 ms up to `limit`.
    fn wait_for(&self, what: &str, limit: Duration, f: impl Fn(&Daemon) -> bool) {
        let t0 = Instant::now();
        while !f(self) {
            assert!(
                t0.elapsed() < limit,
                "timed out after {limit:?} waiting for {what}; status {:?}",
                self.get("/api/v1/status")
            );
            std::thread::sleep(Duration::from_millis(250));
        }
    }
}

/// Where Chromium and chromedriver are, if on the `PATH`.
fn browser() -> Option<(PathBuf, PathBuf)> {
    let which = |names: &[&str]| -> Option<PathBuf> {
        let path = std::env::var_os("PATH").unwrap_or_default();
        for dir in std::env::split_paths(&path) {
            for n in names {
                let p = dir.join(n);
                if p.is_file() {
                    return Some(p);
                }
            }
        }
        None
    };
    Some((
        which(&["chromium", "chromium-browser"])?,
        which(&["chromedriver"])?,
    ))
}

const ELEMENT: &str = "element-6066-11e4-a52e-4f735466cecf";

/// A W3C WebDriver session on chromedriver.
struct Browser {
    _driver: Kid,
    _profile: tempfile::TempDir,
    base: String,
    client: reqwest::Client,
    rt: tokio::runtime::Runtime,
}

impl Browser {
    fn start(chromium: &Path, chromedriver: &Path) -> Browser {
        let port = free_port();
        let driver = Kid(Command::new(chromedriver)
            .arg(format!("--port={port}"))
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .spawn()
            .expect("start chromedriver"));
        let profile = tempfile::tempdir().unwrap();
        let rt = runtime();
        let client = reqwest::Client::builder()
            .timeout(Duration::from_secs(60))
            .build()
            .unwrap();
        let root = format!("http://127.0.0.1:{port}");
        // chromedriver answers /status once it listens.
        let t0 = Instant::now();
        loop {
            let ok = rt.block_on(async {
                match client.get(format!("{root}/status")).send().await {
                    Ok(r) => r.json::<Value>().await.ok(),
                    Err(_) => None,
                }
            });
            if ok.is_some_and(|v| v["value"]["ready"] == true) {
                break;
            }
            assert!(
                t0.elapsed() < Duration::from_secs(20),
                "chromedriver did not start"
            );
            std::thread::sleep(Duration::from_millis(100));
        }
        // The network of a CI box may be closed: without these flags Chromium waits on refused
        // connections (component updates, sync, QUIC probes).
        let args = [
            "--headless=new",
            "--no-sandbox",
            "--disable-gpu",
            "--disable-dev-shm-usage",
            "--disable-quic",
            "--no-first-run",
            "--no-default-browser-check",
            "--disable-background-networking",
            "--disable-component-update",
            "--disable-sync",
            "--disable-extensions",
            "--hide-scrollbars",
            "--window-size=1366,1000",
            &format!("--user-data-dir={}", profile.path().display()),
        ];
        let caps = json!({"capabilities": {"alwaysMatch": {
            "browserName": "chrome",
            "goog:chromeOptions": {"binary": chromium.to_str().unwrap(), "args": args},
            "goog:loggingPrefs": {"browser": "ALL"},
        }}});
        let created: Value = rt.block_on(async {
            client
                .post(format!("{root}/session"))
                .json(&caps)
                .send()
                .await
                .expect("new session")
                .json()
                .await
                .unwrap()
        });
        let id = created["value"]["sessionId"]
            .as_str()
            .unwrap_or_else(|| panic!("no session: {created}"))
            .to_string();
        Browser {
            _driver: driver,
            _profile: profile,
            base: format!("{root}/session/{id}"),
            client,
            rt,
        }
    }

    fn call(&self, method: reqwest::Method, path: &str, body: Option<Value>) -> Value {
        let url = format!("{}{path}", self.base);
        let v: Value = self.rt.block_on(async {
            let mut req = self.client.request(method, &url);
            if let Some(b) = body {
                req = req.json(&b);
            }
            req.send()
                .await
                .unwrap_or_else(|e| panic!("{url}: {e}"))
                .json()
                .await
                .unwrap()
        });
        if let Some(err) = v["value"]["error"].as_str() {
            panic!("WebDriver {path}: {err}: {}", v["value"]["message"]);
        }
        v["value"].clone()
    }

    fn post(&self, path: &str, body: Value) -> Value {
        self.call(reqwest::Method::POST, path, Some(body))
    }

    fn goto(&self, url: &str) {
        self.post("/url", json!({ "url": url }));
    }

    /// Runs `script` (a function body) in the page and returns its value.
    fn js(&self, script: &str) -> Value {
        self.post("/execute/sync", json!({ "script": script, "args": [] }))
    }

    /// Polls `script` until it returns a truthy value, up to `limit`; returns that value.
    fn wait_js(&self, what: &str, limit: Duration, script: &str) -> Value {
        let t0 = Instant::now();
        loop {
            let v = self.js(script);
            let truthy = match &v {
                Value::Null => false,
                Value::Bool(b) => *b,
                Value::Number(n) => n.as_f64().unwrap_or(0.0) != 0.0,
                Value::String(s) => !s.is_empty(),
                _ => true,
            };
            if truthy {
                return v;
            }
            if t0.elapsed() > limit {
                let dump = self.js(
                    "return {hash: location.hash, loaded: document.body.dataset.loaded, \
                     banner: document.getElementById('banner').textContent, errors: window.__bwErrors};",
                );
                panic!("timed out waiting for {what}: {dump}");
            }
            std::thread::sleep(Duration::from_millis(200));
        }
    }

    fn find(&self, css: &str) -> String {
        let v = self.post("/element", json!({ "using": "css selector", "value": css }));
        v[ELEMENT]
            .as_str()
            .unwrap_or_else(|| panic!("find {css}: {v}"))
            .to_string()
    }

    fn click(&self, css: &str) {
        let e = self.find(css);
        self.post(&format!("/element/{e}/click"), json!({}));
    }

    fn type_into(&self, css: &str, text: &str) {
        let e = self.find(css);
        self.post(&format!("/element/{e}/clear"), json!({}));
        self.post(&format!("/element/{e}/value"), json!({ "text": text }));
    }

    /// The browser console entries since the last call (chromedriver's log endpoint).
    fn console(&self) -> Vec<Value> {
        self.post("/se/log", json!({ "type": "browser" }))
            .as_array()
            .cloned()
            .unwrap_or_default()
    }

    /// Asserts no console error and no uncaught script error so far.
    fn assert_clean(&self, page: &str) {
        let severe: Vec<Value> = self
            .console()
            .into_iter()
            .filter(|e| e["level"] == "SEVERE")
            .collect();
        assert!(severe.is_empty(), "{page}: console errors {severe:?}");
        let errs = self.js("return window.__bwErrors;");
        assert_eq!(errs, json!([]), "{page}: uncaught script errors");
    }

    fn set_size(&self, width: u32, height: u32) {
        self.post("/window/rect", json!({ "width": width, "height": height }));
    }

    /// Saves a PNG of the viewport, the page's full height (up to 4,000 px) made visible first.
    fn screenshot(&self, path: &Path, width: u32) {
        let h = self
            .js("return Math.ceil(document.documentElement.scrollHeight);")
            .as_u64()
            .unwrap_or(1000)
            .clamp(600, 4000) as u32;
        self.set_size(width, h + 100);
        std::thread::sleep(Duration::from_millis(400)); // charts re-layout on resize
        let b64 = self.call(reqwest::Method::GET, "/screenshot", None);
        let png = base64::engine::general_purpose::STANDARD
            .decode(b64.as_str().unwrap())
            .unwrap();
        assert_eq!(&png[1..4], b"PNG");
        std::fs::write(path, png).unwrap();
        self.set_size(width, 1000);
    }
}

impl Drop for Browser {
    fn drop(&mut self) {
        let url = self.base.clone();
        let _ = self
            .rt
            .block_on(async { self.client.delete(&url).send().await });
    }
}

/// `data-points` of the chart `id` (0 when absent).
fn points(b: &Browser, id: &str) -> Value {
    b.js(&format!(
        "const e = document.getElementById('{id}'); \
         return e ? Number(e.getAttribute('data-points') || 0) : 0;"
    ))
}

#[test]
fn dashboard_pages_load_draw_data_and_acknowledge_an_alarm() {
    let Some((chromium, chromedriver)) = browser() else {
        assert!(
            std::env::var_os("CI").is_none(),
            "CI is set but chromium/chromedriver are missing: install the Debian packages \
             `chromium chromium-driver` (.ci/run does)"
        );
        // Straight to the process's stderr: the test harness captures `eprintln!` of a passing
        // test, and this line must be seen.
        let _ = writeln!(
            std::io::stderr(),
            "\n*** SKIPPED dashboard_browser: install chromium chromium-driver \
             (apt-get install chromium chromium-driver) to run the browser test ***\n"
        );
        return;
    };
    let shots = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("target/dashboard-screenshots");
    std::fs::create_dir_all(&shots).unwrap();

    let dir = tempfile::tempdir().unwrap();
    let (hook, hits) = receiver();
    let d = Daemon::start(dir.path(), hook);
    // Data for every chart: a firing alarm (the warm bin), a regression over the three bins'
    // current windows, and at least two stored snapshots for the history charts.
    d.wait_for("a firing alarm", Duration::from_secs(90), |d| {
        d.get("/api/v1/alarms?state=open").is_some_and(|a| {
            a["items"]
                .as_array()
                .is_some_and(|l| l.iter().any(|x| x["state"] == "firing"))
        })
    });
    d.wait_for(
        "a std-temperature regression over three bins",
        Duration::from_secs(90),
        |d| {
            d.get("/api/v1/bins").is_some_and(|b| {
                b["statistics"][0]["current_regression"]["fit"]["n"]
                    .as_u64()
                    .is_some_and(|n| n >= 3)
            })
        },
    );
    d.wait_for("two stored snapshots", Duration::from_secs(60), |d| {
        d.get("/api/v1/indicators/series?statistic=strain_gvw")
            .is_some_and(|s| s["snapshots"].as_u64().unwrap_or(0) >= 2)
    });

    let b = Browser::start(&chromium, &chromedriver);
    let limit = Duration::from_secs(20);
    let page = |name: &str| {
        b.goto(&d.url(&format!("/#/{name}")));
        b.wait_js(
            &format!("page {name} loaded"),
            limit,
            &format!("return document.body.dataset.loaded === '{name}';"),
        );
    };

    // Overview: the site, the live ingest badge, traffic per day, the indicator table with the
    // firing bin coloured.
    page("overview");
    b.wait_js(
        "traffic chart",
        limit,
        "return Number(document.getElementById('ch-counts').dataset.points || 0) > 0;",
    );
    let ov = b.js("return {
        site: document.getElementById('site-name').textContent,
        badge: document.getElementById('ingest-badge').className,
        rows: document.querySelectorAll('#ov-indicators tbody tr').length,
        firing: document.querySelectorAll('#ov-indicators tr[data-state=firing]').length,
        canvas: document.querySelectorAll('#ch-counts canvas').length };");
    assert!(ov["site"].as_str().unwrap().contains("Šentvid"), "{ov}");
    assert!(ov["badge"].as_str().unwrap().contains("live"), "{ov}");
    // Two statistics × three bins.
    assert_eq!(ov["rows"], 6, "{ov}");
    assert!(ov["firing"].as_u64().unwrap() >= 1, "{ov}");
    assert_eq!(ov["canvas"], 1, "{ov}");
    b.assert_clean("overview");
    b.screenshot(&shots.join("overview.png"), 1366);

    // Vehicles: the live list, a filter, then one vehicle's detail.
    page("vehicles");
    let rows = b
        .wait_js(
            "vehicle rows",
            limit,
            "return document.querySelectorAll('#veh-table tbody tr').length;",
        )
        .as_u64()
        .unwrap();
    assert_eq!(rows, 50, "the list shows a page of 50");
    // Lane 2 and at least 500 kN (the loaded trucks of the bimodal population): every row
    // shown satisfies both, and there are some.
    b.click("#veh-filter select[name=lane] option[value='2']");
    b.type_into("#veh-filter input[name=min_gvw_kn]", "500");
    b.click("#veh-filter button[type=submit]");
    let filtered = b.wait_js(
        "filtered list",
        limit,
        "if (!document.getElementById('veh-hint').textContent.includes('filtered')) return null; \
         const rows = [...document.querySelectorAll('#veh-table tbody tr')]; \
         return rows.length ? rows.map((r) => [r.children[2].textContent, \
           Number(r.children[6].textContent)]) : null;",
    );
    for r in filtered.as_array().unwrap() {
        assert_eq!(r[0], "2", "{filtered}");
        assert!(r[1].as_f64().unwrap() >= 500.0, "{filtered}");
    }
    b.click("#veh-filter button[type=reset]");
    b.wait_js(
        "unfiltered list",
        limit,
        "return document.querySelectorAll('#veh-table tbody tr').length === 50;",
    );
    b.assert_clean("vehicles");
    b.screenshot(&shots.join("vehicles.png"), 1366);
    b.click("#veh-table tbody tr:nth-child(3)");
    b.wait_js(
        "vehicle detail",
        limit,
        "return /^#\\/vehicles\\/\\d+$/.test(location.hash) \
         && document.body.dataset.loaded === 'vehicles' \
         && Number(document.getElementById('ch-strain').dataset.points || 0) > 0;",
    );
    let id: i64 = b
        .js("return location.hash.split('/')[2];")
        .as_str()
        .unwrap()
        .parse()
        .unwrap();
    let v = d.get(&format!("/api/v1/vehicles/{id}")).unwrap();
    let n_samples = v["signals"]["weighing_sum"].as_array().unwrap().len() as u64;
    let axles = v["vehicle"]["axle_count"].as_u64().unwrap();
    let det = b.js(
        "const g = (id) => document.getElementById(id).dataset; return {
        strain: Number(g('ch-strain').points), strain_axles: Number(g('ch-strain').axles),
        acc: Number(g('ch-acc').points), acc_axles: Number(g('ch-acc').axles),
        fad: Number(g('ch-fad').points),
        flags: document.querySelectorAll('#veh-flags .flag').length,
        canvases: document.querySelectorAll('#veh-detail-view canvas').length,
        title: document.getElementById('veh-title').textContent };",
    );
    // Measured and fitted strain: two values per sample; one marker per detected axle.
    assert_eq!(det["strain"].as_u64().unwrap(), 2 * n_samples, "{det}");
    assert_eq!(det["strain_axles"].as_u64().unwrap(), axles, "{det}");
    assert_eq!(det["acc_axles"].as_u64().unwrap(), axles, "{det}");
    assert!(det["acc"].as_u64().unwrap() > 0, "{det}");
    assert!(det["fad"].as_u64().unwrap() > 0, "{det}");
    assert_eq!(det["canvases"], 3, "{det}");
    assert!(det["flags"].as_u64().unwrap() >= 1, "{det}");
    assert!(
        det["title"].as_str().unwrap().contains(&format!("{id}")),
        "{det}"
    );
    b.assert_clean("vehicle detail");
    b.screenshot(&shots.join("vehicle-detail.png"), 1366);

    // Indicators: the history per bin, std against temperature with R², the GVW histogram and
    // the frequency scatter.
    page("indicators");
    b.wait_js(
        "indicator charts",
        limit * 3,
        // The per-bin history too: on a loaded machine the first stored snapshots may hold no
        // value for a bin yet, and the page's next poll (12 s) draws the later ones.
        "return ['ch-stdtemp','ch-hist','ch-freq','ch-bin-0-mean','ch-bin-0-std','ch-bin-1-mean', \
         'ch-bin-1-std','ch-bin-2-mean','ch-bin-2-std'].every((id) => \
         Number((document.getElementById(id) || {dataset: {}}).dataset.points || 0) > 0);",
    );
    for bin in 0..3 {
        for kind in ["mean", "std"] {
            let n = points(&b, &format!("ch-bin-{bin}-{kind}"));
            assert!(n.as_u64().unwrap() > 0, "bin {bin} {kind}: {n}");
        }
    }
    // The R² the page prints (from the API's regression) is that of the points it draws:
    // recomputed here from the chart's own data, ordinary least squares (R² = Sxy² / (Sxx·Syy)).
    let (text, drawn) = {
        let v = b.js("const u = window.__bwCharts.get('ch-stdtemp'); \
             return [document.getElementById('ind-reg').textContent, u.data[0], u.data[1]];");
        let xs: Vec<Option<f64>> = serde_json::from_value(v[1].clone()).unwrap();
        let ys: Vec<Option<f64>> = serde_json::from_value(v[2].clone()).unwrap();
        let pts: Vec<(f64, f64)> = xs
            .into_iter()
            .zip(ys)
            .filter_map(|(x, y)| Some((x?, y?)))
            .collect();
        (v[0].as_str().unwrap().to_string(), pts)
    };
    assert!(drawn.len() >= 3, "{drawn:?}");
    let n = drawn.len() as f64;
    let (mx, my) = (
        drawn.iter().map(|p| p.0).sum::<f64>() / n,
        drawn.iter().map(|p| p.1).sum::<f64>() / n,
    );
    let sxx: f64 = drawn.iter().map(|p| (p.0 - mx).powi(2)).sum();
    let syy: f64 = drawn.iter().map(|p| (p.1 - my).powi(2)).sum();
    let sxy: f64 = drawn.iter().map(|p| (p.0 - mx) * (p.1 - my)).sum();
    let r2 = sxy * sxy / (sxx * syy);
    let shown: f64 = text
        .split("R² = ")
        .nth(1)
        .unwrap_or_else(|| panic!("no R² in {text:?}"))
        .split(',')
        .next()
        .unwrap()
        .trim()
        .parse()
        .unwrap();
    // Printed with three decimals.
    assert!(
        (shown - r2).abs() <= 0.0006,
        "page R² {shown}, points give {r2}: {text}"
    );
    // Histogram: the page's bars hold every stored vehicle counted by the API at load.
    let hist_points = points(&b, "ch-hist").as_u64().unwrap();
    assert!(hist_points >= 10, "{hist_points} histogram bars");
    b.assert_clean("indicators");
    b.screenshot(&shots.join("indicators.png"), 1366);
    // The frequency statistic: the same charts in Hz.
    b.click("#ind-stat option[value='first_frequency']");
    b.wait_js(
        "first_frequency history",
        limit,
        "const u = window.__bwCharts.get('ch-bin-0-mean'); \
         return u && u.series[1].label.endsWith('Hz') \
           && Number(document.getElementById('ch-bin-0-mean').dataset.points || 0) > 0 \
           && document.getElementById('ind-reg').textContent.includes('Hz/°C');",
    );
    b.assert_clean("indicators (first_frequency)");
    b.screenshot(&shots.join("indicators-frequency.png"), 1366);

    // Alarms: acknowledge the firing alarm through the page, first with a wrong token.
    page("alarms");
    let alarm_id = b
        .wait_js(
            "an acknowledge button",
            limit,
            "const e = document.querySelector('#alarms-open button.ack'); \
             return e ? e.dataset.id : null;",
        )
        .as_str()
        .unwrap()
        .parse::<i64>()
        .unwrap();
    // Webhook status column: the firing notification was delivered to the receiver.
    let hooks = b.wait_js(
        "the webhook delivery status",
        limit,
        &format!(
            "const c = document.querySelector('#alarms-open tr[data-id=\"{alarm_id}\"] td:nth-child(9)'); \
             return c && /^(\\d+)\\/\\1 delivered/.test(c.textContent) ? c.textContent : null;"
        ),
    );
    let detail = d.get(&format!("/api/v1/alarms/{alarm_id}")).unwrap();
    let delivered = detail["deliveries"]
        .as_array()
        .unwrap()
        .iter()
        .filter(|x| !x["delivered_ns"].is_null())
        .count();
    assert!(delivered >= 1, "{detail}");
    assert!(
        hooks.as_str().unwrap().contains("delivered"),
        "{hooks} vs {detail}"
    );
    assert!(hits.load(Ordering::SeqCst) >= 1);
    b.type_into("#ack-token", "wrong-token");
    b.type_into("#ack-by", "browser operator");
    b.click("#ack-form button[type=submit]");
    b.click(&format!("#alarms-open button.ack[data-id=\"{alarm_id}\"]"));
    let err = b.wait_js(
        "the wrong-token error",
        limit,
        "const e = document.getElementById('ack-error'); return e.hidden ? null : e.textContent;",
    );
    assert!(err.as_str().unwrap().contains("token was refused"), "{err}");
    let a = d.get(&format!("/api/v1/alarms/{alarm_id}")).unwrap();
    assert_eq!(a["alarm"]["state"], "firing", "{a}");
    // The console shows the refused request (a 401 is logged by Chromium as a network error):
    // drain it so the check below sees only what follows.
    let logged = b.console();
    assert!(
        logged
            .iter()
            .all(|e| e["level"] != "SEVERE" || e["message"].as_str().unwrap_or("").contains("401")),
        "{logged:?}"
    );
    b.screenshot(&shots.join("alarms-wrong-token.png"), 1366);
    b.type_into("#ack-token", TOKEN);
    b.click("#ack-form button[type=submit]");
    b.click(&format!("#alarms-open button.ack[data-id=\"{alarm_id}\"]"));
    b.wait_js(
        "the acknowledged row",
        limit,
        &format!(
            "const r = document.querySelector('#alarms-open tr[data-id=\"{alarm_id}\"]'); \
             return r && r.dataset.state === 'acknowledged';"
        ),
    );
    let a = d.get(&format!("/api/v1/alarms/{alarm_id}")).unwrap();
    assert_eq!(a["alarm"]["state"], "acknowledged", "{a}");
    assert_eq!(a["alarm"]["acked_by"], "browser operator", "{a}");
    let ok = b.js("return document.getElementById('ack-ok').textContent;");
    assert!(ok.as_str().unwrap().contains("acknowledged"), "{ok}");
    b.assert_clean("alarms");
    b.screenshot(&shots.join("alarms.png"), 1366);

    // A tablet: 768 px wide, nothing wider than the screen.
    b.set_size(768, 1024);
    page("overview");
    b.wait_js(
        "overview on a tablet",
        limit,
        "return Number(document.getElementById('ch-counts').dataset.points || 0) > 0;",
    );
    std::thread::sleep(Duration::from_millis(400));
    let widths = b.js("return [document.documentElement.scrollWidth, window.innerWidth];");
    assert!(
        widths[0].as_u64().unwrap() <= widths[1].as_u64().unwrap(),
        "horizontal overflow at 768 px: {widths}"
    );
    b.assert_clean("overview (tablet)");
    b.screenshot(&shots.join("overview-tablet.png"), 768);
    eprintln!("dashboard screenshots in {}", shots.display());
}
