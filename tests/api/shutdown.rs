//! SIGTERM has a deadline: a client that stops reading a large answer does not
//! keep the process alive (its listener closed, so the service down) past
//! `--shutdown-timeout-s`; its connection is dropped then.

use std::path::Path;
use std::process::Command;
use std::time::{Duration, Instant};

use tokio::io::{AsyncReadExt, AsyncWriteExt};

use crate::helpers::binary::Server;
use crate::helpers::processes::{BIN, NO_DEMO};
use crate::helpers::{ADMIN, sb_case};

/// A simulation whose answer is about 100,000 samples (megabytes of JSON).
fn large_simulation() -> String {
    let case = sb_case();
    let horizon_h: f64 = case["replay_plan"]["steps"]
        .as_array()
        .unwrap()
        .iter()
        .map(|s| s["hours"].as_f64().unwrap())
        .sum();
    serde_json::json!({
        "site": case["site"],
        "state": case["start_state"],
        "plan": case["replay_plan"],
        "output_interval_min": horizon_h * 60.0 / 99_000.0,
    })
    .to_string()
}

#[tokio::test]
async fn sigterm_drops_a_client_that_stopped_reading_at_the_shutdown_deadline() {
    let dir = tempfile::tempdir().unwrap();
    let db = dir.path().join("t.db");
    let mut server = tokio::task::spawn_blocking(move || {
        Server::start_with(
            Path::new(BIN),
            &db,
            "127.0.0.1:0",
            ADMIN,
            &[("CAISSON_WATCH_SHUTDOWN_TIMEOUT_S", "1"), NO_DEMO],
        )
    })
    .await
    .unwrap();
    // A small receive window, so the answer backs up in the server at once.
    let socket = tokio::net::TcpSocket::new_v4().unwrap();
    socket.set_recv_buffer_size(4096).unwrap();
    let mut stream = socket.connect(server.addr).await.unwrap();
    let body = large_simulation();
    let request = format!(
        "POST /api/v1/simulate HTTP/1.1\r\nHost: x\r\nAuthorization: Bearer {ADMIN}\r\n\
         Content-Type: application/json\r\nContent-Length: {}\r\n\r\n{body}",
        body.len()
    );
    stream.write_all(request.as_bytes()).await.unwrap();
    let mut head = [0u8; 512];
    let n = tokio::time::timeout(Duration::from_secs(60), stream.read(&mut head))
        .await
        .expect("the answer begins")
        .unwrap();
    let head = String::from_utf8_lossy(&head[..n]);
    assert!(head.starts_with("HTTP/1.1 200"), "{head}");
    // From here on the client reads nothing.

    let term = Instant::now();
    Command::new("kill")
        .args(["-TERM", &server.pid().to_string()])
        .status()
        .unwrap();
    let exited = loop {
        if let Some(status) = server.child.try_wait().unwrap() {
            break Some(status);
        }
        if term.elapsed() > Duration::from_secs(10) {
            break None;
        }
        tokio::time::sleep(Duration::from_millis(50)).await;
    };
    let took = term.elapsed();
    eprintln!("exited {took:?} after SIGTERM");
    let status = exited.unwrap_or_else(|| panic!("still running 10 s after SIGTERM"));
    assert!(status.success(), "{status}: {}", server.log_text());
    assert!(took < Duration::from_secs(4), "took {took:?}");
    assert!(
        server.log_text().contains("dropped"),
        "{}",
        server.log_text()
    );
    drop(stream);
}
