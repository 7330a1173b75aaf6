//! Logs and signals of the real daemon (issue 15, item 11):
//! - SIGHUP no longer kills it: the handler logs that the signal is ignored and the daemon keeps
//!   serving, then stops cleanly on SIGTERM;
//! - stderr that is not a terminal (journald, a pipe) carries no ANSI colour codes;
//! - "HTTP API listening" is logged once;
//! - a failing webhook receiver is logged at WARN, and so is its circuit breaker opening.

use std::io::Read;
use std::net::TcpListener;
use std::process::{Command, Stdio};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use bridgewatch::alert::{AlertConfig, Dispatcher, Receiver};
use bridgewatch::store::{NewOutbox, Store};

fn free_port() -> u16 {
    TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port()
}

fn status_ok(port: u16) -> bool {
    let rt = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .unwrap();
    rt.block_on(async {
        reqwest::get(format!("http://127.0.0.1:{port}/api/v1/status"))
            .await
            .is_ok_and(|r| r.status().is_success())
    })
}

#[test]
fn sighup_is_handled_and_logs_are_plain_text() {
    let dir = tempfile::tempdir().unwrap();
    let mut text =
        std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/config/default.toml"))
            .unwrap();
    text.push_str("\n[daemon]\ncalibration_trucks = 0\n");
    let config = dir.path().join("site.toml");
    std::fs::write(&config, text).unwrap();
    let port = free_port();
    let mut child = Command::new(env!("CARGO_BIN_EXE_bridgewatch"))
        .arg("run")
        .args(["--config", config.to_str().unwrap()])
        .args(["--db", dir.path().join("bw.db").to_str().unwrap()])
        .args(["--listen", &format!("127.0.0.1:{port}")])
        .args(["--speed", "60"])
        .env("RUST_LOG", "info")
        .env_remove("NO_COLOR")
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let pid = child.id().to_string();
    let t0 = Instant::now();
    while !status_ok(port) {
        assert!(child.try_wait().unwrap().is_none(), "the daemon exited");
        assert!(
            t0.elapsed() < Duration::from_secs(60),
            "the API never came up"
        );
        std::thread::sleep(Duration::from_millis(100));
    }
    for _ in 0..2 {
        Command::new("kill").args(["-HUP", &pid]).status().unwrap();
        std::thread::sleep(Duration::from_millis(500));
        assert!(
            child.try_wait().unwrap().is_none(),
            "SIGHUP killed the daemon"
        );
        assert!(status_ok(port), "the API stopped serving after SIGHUP");
    }
    Command::new("kill").args(["-TERM", &pid]).status().unwrap();
    let status = child.wait().unwrap();
    let mut err = String::new();
    child
        .stderr
        .take()
        .unwrap()
        .read_to_string(&mut err)
        .unwrap();
    assert_eq!(status.code(), Some(0), "{err}");
    assert!(err.contains("stopped cleanly"), "{err}");
    assert_eq!(
        err.matches("SIGHUP received and ignored").count(),
        2,
        "each SIGHUP is logged: {err}"
    );
    assert!(
        !err.contains('\x1b'),
        "ANSI escape codes on a pipe: {err:?}"
    );
    assert_eq!(
        err.matches("API listening").count(),
        1,
        "'API listening' once: {err}"
    );
}

/// Collects formatted log lines.
#[derive(Clone, Default)]
struct Buf(Arc<Mutex<Vec<u8>>>);

impl std::io::Write for Buf {
    fn write(&mut self, b: &[u8]) -> std::io::Result<usize> {
        self.0.lock().unwrap().extend_from_slice(b);
        Ok(b.len())
    }
    fn flush(&mut self) -> std::io::Result<()> {
        Ok(())
    }
}

#[tokio::test]
async fn webhook_failures_and_the_breaker_opening_are_warnings() {
    let buf = Buf::default();
    let b2 = buf.clone();
    tracing_subscriber::fmt()
        .with_writer(move || b2.clone())
        .with_ansi(false)
        .with_max_level(tracing::Level::WARN)
        .init();

    let dir = tempfile::tempdir().unwrap();
    let store = Store::open_path(&dir.path().join("bw.db")).await.unwrap();
    // Nothing listens on this port: every attempt is a connection error.
    let dead = free_port();
    let config = AlertConfig {
        receivers: vec![Receiver {
            name: "down".into(),
            url: format!("http://127.0.0.1:{dead}/hook"),
            secret: None,
            timeout_ms: 500,
            backoff_initial_ms: 10,
            backoff_max_ms: 20,
            max_retry_after_ms: 1_000,
            breaker_failures: 2,
            breaker_cooldown_ms: 60_000,
        }],
        ..AlertConfig::default()
    };
    store
        .enqueue_outbox(&[NewOutbox {
            receiver: "down".into(),
            fingerprint: "f".into(),
            payload: "{}".into(),
        }])
        .await
        .unwrap();
    let d = Dispatcher::new(store.clone(), config).unwrap();
    let (stop_tx, stop_rx) = tokio::sync::watch::channel(false);
    let task = d.spawn(stop_rx);
    let t0 = Instant::now();
    let text = loop {
        let text = String::from_utf8(buf.0.lock().unwrap().clone()).unwrap();
        if text.contains("circuit breaker open") || t0.elapsed() > Duration::from_secs(10) {
            break text;
        }
        tokio::time::sleep(Duration::from_millis(20)).await;
    };
    stop_tx.send(true).unwrap();
    task.await.unwrap();
    let failed: Vec<&str> = text
        .lines()
        .filter(|l| l.contains("webhook attempt failed"))
        .collect();
    assert!(failed.len() >= 2, "failures not logged at WARN: {text}");
    assert!(failed.iter().all(|l| l.contains("WARN")), "{text}");
    assert!(
        text.lines()
            .any(|l| l.contains("WARN") && l.contains("circuit breaker open")),
        "breaker opening not logged at WARN: {text}"
    );
}
