//! One instance per database (issue 15, item 9): a second `bridgewatch run` — or a `replay` —
//! on a database a running daemon holds exits at once with code 4, naming the lock file and the
//! holder's PID; the first daemon is unharmed, and once it has stopped the database opens again.
//! Real processes on one SQLite file.

use std::io::Read;
use std::net::TcpListener;
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

fn free_port() -> u16 {
    TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port()
}

fn site_file(dir: &std::path::Path) -> std::path::PathBuf {
    let mut text =
        std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/config/default.toml"))
            .unwrap();
    // No simulated calibration run: the daemon is up in well under a second.
    text.push_str("\n[daemon]\ncalibration_trucks = 0\n");
    let path = dir.join("site.toml");
    std::fs::write(&path, text).unwrap();
    path
}

fn run_cmd(config: &std::path::Path, db: &std::path::Path) -> Command {
    let mut c = Command::new(env!("CARGO_BIN_EXE_bridgewatch"));
    c.arg("run")
        .args(["--config", config.to_str().unwrap()])
        .args(["--db", db.to_str().unwrap()])
        .args(["--listen", &format!("127.0.0.1:{}", free_port())])
        .args(["--speed", "60"])
        .env("RUST_LOG", "info")
        .stdout(Stdio::null())
        .stderr(Stdio::piped());
    c
}

/// Runs `c` to its end (at most 30 s): exit code and stderr.
fn finish(mut c: Command) -> (Option<i32>, String) {
    let mut child = c.spawn().unwrap();
    let t0 = Instant::now();
    loop {
        if let Some(status) = child.try_wait().unwrap() {
            let mut err = String::new();
            child
                .stderr
                .take()
                .unwrap()
                .read_to_string(&mut err)
                .unwrap();
            return (status.code(), err);
        }
        if t0.elapsed() > Duration::from_secs(30) {
            let _ = child.kill();
            panic!("the second instance did not exit within 30 s (it ran beside the first)");
        }
        std::thread::sleep(Duration::from_millis(50));
    }
}

#[test]
fn a_second_instance_on_one_database_exits_with_a_clear_error() {
    let dir = tempfile::tempdir().unwrap();
    let config = site_file(dir.path());
    let db = dir.path().join("data/bw.db");
    let lock = dir.path().join("data/bw.db.lock");

    let mut first = run_cmd(&config, &db).spawn().unwrap();
    let pid = first.id();
    // The holder writes its PID into the lock file once the lock is taken.
    let t0 = Instant::now();
    while std::fs::read_to_string(&lock)
        .ok()
        .map(|s| s.trim().to_string())
        != Some(pid.to_string())
    {
        assert!(
            first.try_wait().unwrap().is_none(),
            "the first daemon exited early"
        );
        assert!(
            t0.elapsed() < Duration::from_secs(30),
            "no lock file {} with pid {pid}",
            lock.display()
        );
        std::thread::sleep(Duration::from_millis(50));
    }

    let (code, err) = finish(run_cmd(&config, &db));
    assert_eq!(code, Some(4), "second `run`: {err}");
    assert!(
        err.contains(lock.to_str().unwrap()),
        "names the lock file: {err}"
    );
    assert!(
        err.contains(&format!("pid {pid}")),
        "names the holder: {err}"
    );

    let mut replay = Command::new(env!("CARGO_BIN_EXE_bridgewatch"));
    replay
        .arg("replay")
        .arg(dir.path().join("none.mcap"))
        .args(["--config", config.to_str().unwrap()])
        .args(["--db", db.to_str().unwrap()])
        .stdout(Stdio::null())
        .stderr(Stdio::piped());
    let (code, err) = finish(replay);
    assert_eq!(code, Some(4), "`replay` beside the daemon: {err}");
    assert!(err.contains(&format!("pid {pid}")), "{err}");

    // The first daemon was not disturbed; its lock goes with it.
    assert!(first.try_wait().unwrap().is_none(), "the first daemon died");
    Command::new("kill")
        .args(["-TERM", &pid.to_string()])
        .status()
        .unwrap();
    let status = first.wait().unwrap();
    assert_eq!(status.code(), Some(0));

    // Released: a new instance takes the database (and is stopped at once).
    let mut again = run_cmd(&config, &db).spawn().unwrap();
    let pid2 = again.id();
    let t0 = Instant::now();
    while std::fs::read_to_string(&lock)
        .ok()
        .map(|s| s.trim().to_string())
        != Some(pid2.to_string())
    {
        assert!(
            again.try_wait().unwrap().is_none(),
            "the restarted daemon exited"
        );
        assert!(
            t0.elapsed() < Duration::from_secs(30),
            "no lock after a clean stop"
        );
        std::thread::sleep(Duration::from_millis(50));
    }
    Command::new("kill")
        .args(["-TERM", &pid2.to_string()])
        .status()
        .unwrap();
    assert_eq!(again.wait().unwrap().code(), Some(0));
}
