//! The real `caisson-watch` binary as a child process, for the crash test and the
//! load tool (`examples/load.rs` includes this file by path). Logs are JSON on
//! stderr; the `listening` line gives the address, the rest is kept in memory.

#![allow(dead_code)] // the load tool (examples/load.rs) uses what the tests do not

use std::io::{BufRead, BufReader};
use std::net::SocketAddr;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::mpsc;
use std::sync::{Arc, Mutex};
use std::time::Duration;

pub struct Server {
    pub child: Child,
    pub addr: SocketAddr,
    /// Every log line the server wrote after `listening`.
    pub logs: Arc<Mutex<Vec<String>>>,
}

impl Server {
    /// Starts `bin serve` on `db`, listening on `addr` (port 0 picks one), with
    /// `admin_token` as `CAISSON_WATCH_ADMIN_TOKEN`; waits until it listens.
    pub fn start(bin: &Path, db: &Path, addr: &str, admin_token: &str) -> Self {
        Self::start_with(bin, db, addr, admin_token, &[])
    }

    pub fn start_with(
        bin: &Path,
        db: &Path,
        addr: &str,
        admin_token: &str,
        env: &[(&str, &str)],
    ) -> Self {
        let mut child = Command::new(bin)
            .arg("serve")
            .arg("--addr")
            .arg(addr)
            .arg("--db")
            .arg(db)
            .env("CAISSON_WATCH_ADMIN_TOKEN", admin_token)
            .env("CAISSON_WATCH_LOG_FORMAT", "json")
            // Receivers of tests and of the load tool are on loopback.
            .env("CAISSON_WATCH_WEBHOOK_ALLOW_PRIVATE", "true")
            .envs(env.iter().copied())
            .stdin(Stdio::null())
            .stdout(Stdio::null())
            .stderr(Stdio::piped())
            .spawn()
            .unwrap_or_else(|e| panic!("cannot start {}: {e}", bin.display()));
        let stderr = BufReader::new(child.stderr.take().expect("stderr is piped"));
        let logs = Arc::new(Mutex::new(Vec::new()));
        let (found, listening) = mpsc::channel::<SocketAddr>();
        let kept = logs.clone();
        // Drains stderr for the server's whole life, so it never blocks on a full pipe.
        std::thread::spawn(move || {
            let mut found = Some(found);
            for line in stderr.lines() {
                let Ok(line) = line else { break };
                if let Some(tx) = &found
                    && let Some(addr) = listening_addr(&line)
                {
                    tx.send(addr).ok();
                    found = None;
                }
                kept.lock().unwrap().push(line);
            }
        });
        match listening.recv_timeout(Duration::from_secs(60)) {
            Ok(addr) => Self { child, addr, logs },
            Err(_) => {
                child.kill().ok();
                child.wait().ok();
                std::thread::sleep(Duration::from_millis(100));
                panic!(
                    "the server did not listen; its logs:\n{}",
                    logs.lock().unwrap().join("\n")
                );
            }
        }
    }

    pub fn url(&self, path: &str) -> String {
        format!("http://{}{path}", self.addr)
    }

    pub fn pid(&self) -> u32 {
        self.child.id()
    }

    /// SIGKILL (what `Child::kill` sends on unix): no shutdown code runs.
    pub fn kill(&mut self) {
        self.child.kill().ok();
        self.child.wait().ok();
    }

    /// SIGTERM, then waits for the graceful exit.
    pub fn stop(&mut self) -> std::process::ExitStatus {
        Command::new("kill")
            .args(["-TERM", &self.child.id().to_string()])
            .status()
            .expect("kill runs");
        self.child.wait().expect("the server exits")
    }

    /// The server's memory (`VmHWM`, `VmRSS` of /proc/PID/status) in KiB.
    pub fn memory_kib(&self) -> Option<Memory> {
        Memory::of(self.child.id())
    }

    /// `/metrics` read with `token`.
    pub async fn metrics(&self, client: &reqwest::Client, token: &str) -> String {
        let reply = client.get(self.url("/metrics")).bearer_auth(token).send();
        reply.await.unwrap().text().await.unwrap()
    }

    /// `caisson_feed_messages_total{feed, outcome}` (0 before the first).
    pub async fn feed_messages(
        &self,
        client: &reqwest::Client,
        token: &str,
        feed: &str,
        outcome: &str,
    ) -> u64 {
        let line = format!("caisson_feed_messages_total{{feed=\"{feed}\",outcome=\"{outcome}\"}} ");
        self.metrics(client, token)
            .await
            .lines()
            .find_map(|l| l.strip_prefix(&line)?.parse().ok())
            .unwrap_or(0)
    }

    pub fn log_text(&self) -> String {
        self.logs.lock().unwrap().join("\n")
    }
}

impl Drop for Server {
    fn drop(&mut self) {
        if let Ok(None) = self.child.try_wait() {
            self.kill();
        }
    }
}

#[derive(Debug, Clone, Copy)]
pub struct Memory {
    /// Peak resident set size since the process started.
    pub peak_kib: u64,
    pub now_kib: u64,
}

impl Memory {
    pub fn of(pid: u32) -> Option<Self> {
        let status = std::fs::read_to_string(format!("/proc/{pid}/status")).ok()?;
        let field = |name: &str| -> Option<u64> {
            status
                .lines()
                .find(|l| l.starts_with(name))?
                .split_whitespace()
                .nth(1)?
                .parse()
                .ok()
        };
        Some(Self {
            peak_kib: field("VmHWM:")?,
            now_kib: field("VmRSS:")?,
        })
    }
}

/// The address of a JSON log line `{"fields": {"message": "listening", "addr": ...}}`.
fn listening_addr(line: &str) -> Option<SocketAddr> {
    let v: serde_json::Value = serde_json::from_str(line).ok()?;
    let fields = v.get("fields")?;
    if fields.get("message")?.as_str()? != "listening" {
        return None;
    }
    fields.get("addr")?.as_str()?.parse().ok()
}

/// A port free now on 127.0.0.1, for a server that must come back on the same one.
pub fn free_port() -> u16 {
    std::net::TcpListener::bind("127.0.0.1:0")
        .and_then(|l| l.local_addr())
        .map(|a| a.port())
        .expect("a free port")
}

/// `given`, else the release `caisson-watch` beside the running example's folder
/// (`target/release/examples/..`); refused when it is not built.
pub fn release_binary(given: Option<PathBuf>) -> PathBuf {
    let bin = given.unwrap_or_else(|| {
        let exe = std::env::current_exe().unwrap();
        exe.parent()
            .and_then(|examples| examples.parent())
            .unwrap()
            .join("caisson-watch")
    });
    assert!(
        bin.exists(),
        "{} is not built: run `cargo build --release` first",
        bin.display()
    );
    bin
}

/// A new, empty database of the PostgreSQL cluster at `cluster` (a URL of a
/// user that may create databases), as a URL; it is left behind with the
/// throwaway cluster.
pub async fn fresh_pg_database(cluster: &str) -> String {
    use sqlx::Connection;
    let name = format!("cw_test_{}", uuid::Uuid::new_v4().simple());
    let mut admin = sqlx::PgConnection::connect(cluster)
        .await
        .unwrap_or_else(|e| panic!("cannot connect to {cluster}: {e}"));
    sqlx::raw_sql(sqlx::AssertSqlSafe(format!("CREATE DATABASE {name}")))
        .execute(&mut admin)
        .await
        .unwrap();
    admin.close().await.ok();
    let mut url = url::Url::parse(cluster).unwrap();
    url.set_path(&name);
    url.to_string()
}

/// The median of `times` (not empty), sorting them.
pub fn median(times: &mut [f64]) -> f64 {
    times.sort_by(f64::total_cmp);
    times[times.len() / 2]
}

/// Headless Chromium's flags, as the page tests and the history benchmark start
/// it: without the networking ones it hangs on a closed network, reaching for
/// Google's services.
pub const CHROMIUM_FLAGS: [&str; 8] = [
    "--headless",
    "--no-sandbox",
    "--disable-gpu",
    "--disable-quic",
    "--no-first-run",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
];
