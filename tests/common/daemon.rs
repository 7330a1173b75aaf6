//! The real daemon binary as a child process: start it on a free port, poll its status API,
//! stop it with a real signal (`kill -TERM` / `kill -KILL`), and read what it logged. Shared by
//! the restart and operations tests (`daemon_restart*`, `ops_*`).

use std::io::Read;
use std::net::TcpListener;
use std::path::Path;
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

pub const BIN: &str = env!("CARGO_BIN_EXE_bridgewatch");
pub const CONFIG: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/config/default.toml");

/// A port nobody listens on (bound, then freed).
pub fn free_port() -> u16 {
    TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port()
}

/// A small deterministic generator (xorshift64*), so a failing sequence can be rerun.
pub struct Rng(pub u64);

impl Rng {
    pub fn next(&mut self) -> u64 {
        self.0 ^= self.0 >> 12;
        self.0 ^= self.0 << 25;
        self.0 ^= self.0 >> 27;
        self.0.wrapping_mul(0x2545_F491_4F6C_DD1D)
    }
    pub fn below(&mut self, n: u64) -> u64 {
        self.next() % n
    }
}

/// `kill <signal> <pid>` (`-TERM`, `-KILL`, `-HUP`).
pub fn signal(child: &Child, signal: &str) {
    let _ = Command::new("kill")
        .args([signal, &child.id().to_string()])
        .status();
}

/// A running `bridgewatch run`.
pub struct Daemon {
    pub child: Child,
    pub port: u16,
}

impl Daemon {
    /// `bridgewatch run --config config/default.toml --db DB <source…> --listen 127.0.0.1:PORT`,
    /// stderr kept for [`Daemon::stop`].
    pub fn start_with(db: &Path, source: &[&str]) -> Daemon {
        let mut args = vec!["--config", CONFIG, "--db", db.to_str().unwrap()];
        args.extend_from_slice(source);
        Daemon::spawn(&args, &[])
    }

    /// `bridgewatch run ARGS… --listen 127.0.0.1:PORT` with `envs` set (the caller names the
    /// config, the database and the source), stderr kept for [`Daemon::stop`].
    pub fn spawn(args: &[&str], envs: &[(&str, &str)]) -> Daemon {
        let port = free_port();
        let child = Command::new(BIN)
            .arg("run")
            .args(args)
            .args(["--listen", &format!("127.0.0.1:{port}")])
            .env("RUST_LOG", "info")
            .envs(envs.iter().copied())
            .stdout(Stdio::null())
            .stderr(Stdio::piped())
            .spawn()
            .expect("start bridgewatch run");
        Daemon { child, port }
    }

    /// `GET /api/v1/status`, `None` while the API does not answer.
    pub fn status(&self) -> Option<serde_json::Value> {
        status(self.port)
    }

    /// `GET path` as text, `None` while the API does not answer.
    pub fn get_text(&self, path: &str) -> Option<String> {
        let url = format!("http://127.0.0.1:{}{path}", self.port);
        let rt = tokio::runtime::Builder::new_current_thread()
            .enable_all()
            .build()
            .unwrap();
        rt.block_on(async { reqwest::get(&url).await.ok()?.text().await.ok() })
    }

    /// `GET path` as JSON.
    pub fn get(&self, path: &str) -> Option<serde_json::Value> {
        serde_json::from_str(&self.get_text(path)?).ok()
    }

    /// Polls `GET path` until `f` holds and returns that answer; panics if the daemon exits or
    /// `limit` passes.
    pub fn wait_on(
        &mut self,
        what: &str,
        path: &str,
        limit: Duration,
        f: impl Fn(&serde_json::Value) -> bool,
    ) -> serde_json::Value {
        let t0 = Instant::now();
        loop {
            if let Some(s) = self.get(path)
                && f(&s)
            {
                return s;
            }
            if let Ok(Some(st)) = self.child.try_wait() {
                panic!("the daemon exited ({st}) while waiting for {what}");
            }
            assert!(
                t0.elapsed() < limit,
                "timed out waiting for {what}: {:?}",
                self.get(path)
            );
            std::thread::sleep(Duration::from_millis(50));
        }
    }

    /// Polls the status until `f` holds; panics if the daemon exits or `limit` passes.
    pub fn wait_for(
        &mut self,
        what: &str,
        limit: Duration,
        f: impl Fn(&serde_json::Value) -> bool,
    ) {
        let t0 = Instant::now();
        loop {
            if let Some(s) = self.status()
                && f(&s)
            {
                return;
            }
            if let Ok(Some(st)) = self.child.try_wait() {
                panic!("the daemon exited ({st}) while waiting for {what}");
            }
            assert!(t0.elapsed() < limit, "timed out waiting for {what}");
            std::thread::sleep(Duration::from_millis(50));
        }
    }

    /// Sends `signal` (`-TERM`, `-KILL`); exit code and stderr.
    pub fn stop(mut self, sig: &str) -> (Option<i32>, String) {
        signal(&self.child, sig);
        let status = self.child.wait().unwrap();
        let mut err = String::new();
        if let Some(mut e) = self.child.stderr.take() {
            let _ = e.read_to_string(&mut err);
        }
        (status.code(), err)
    }
}

/// `GET /api/v1/status` of a daemon on `port`.
pub fn status(port: u16) -> Option<serde_json::Value> {
    let url = format!("http://127.0.0.1:{port}/api/v1/status");
    let rt = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .unwrap();
    rt.block_on(async { reqwest::get(&url).await.ok()?.json().await.ok() })
}
