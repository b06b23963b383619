//! A loopback TCP proxy in front of PostgreSQL, as if the database were on
//! another machine: each packet is held `delay` each way (pipelined, as a network
//! does, not one at a time), and the client's turns are counted: a turn is what
//! the client sends after the database has answered, so a round trip that it
//! waits for is one turn, and statements sent together are one. A turn that
//! sends a statement to run is counted apart too: not the pool's checks of a
//! connection (a bare `Sync`) nor the preparing of a statement new to its
//! connection (a `Parse`, once a connection). The history benchmark
//! (`examples/history.rs`, by path) and the round-trip test use it.

#![allow(dead_code)] // the benchmark uses what the tests do not, and back

use std::net::SocketAddr;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{Arc, Mutex};
use std::time::Duration;

use tokio::io::{AsyncReadExt, AsyncWriteExt};
use tokio::net::tcp::{OwnedReadHalf, OwnedWriteHalf};
use tokio::net::{TcpListener, TcpStream};
use tokio::sync::mpsc;
use tokio::time::Instant;

pub struct DbProxy {
    pub addr: SocketAddr,
    delay_us: Arc<AtomicU64>,
    turns: Arc<AtomicU64>,
    statements: Arc<AtomicU64>,
    /// Each connection's turns, in the order they were made.
    connections: Arc<Mutex<Vec<Arc<AtomicU64>>>>,
}

impl DbProxy {
    /// A proxy to the database of the `postgres://` URL `db`, with no delay yet.
    pub async fn start(db: &str) -> Self {
        let parsed = url::Url::parse(db).expect("a postgres:// URL");
        let host = parsed.host_str().expect("the URL names a host").to_string();
        let port = parsed.port().unwrap_or(5432);
        let upstream = tokio::net::lookup_host((host, port))
            .await
            .unwrap()
            .next()
            .expect("the database's host resolves");
        let listener = TcpListener::bind("127.0.0.1:0").await.unwrap();
        let addr = listener.local_addr().unwrap();
        let (delay_us, turns) = (Arc::new(AtomicU64::new(0)), Arc::new(AtomicU64::new(0)));
        let statements = Arc::new(AtomicU64::new(0));
        let connections = Arc::new(Mutex::new(Vec::new()));
        let (delay, counted, run, made) = (
            delay_us.clone(),
            turns.clone(),
            statements.clone(),
            connections.clone(),
        );
        tokio::spawn(async move {
            while let Ok((client, _)) = listener.accept().await {
                let (delay, counted, run) = (delay.clone(), counted.clone(), run.clone());
                let its_own = Arc::new(AtomicU64::new(0));
                made.lock().unwrap().push(its_own.clone());
                tokio::spawn(async move {
                    let Ok(server) = TcpStream::connect(upstream).await else {
                        return;
                    };
                    client.set_nodelay(true).ok();
                    server.set_nodelay(true).ok();
                    let (from_client, to_client) = client.into_split();
                    let (from_server, to_server) = server.into_split();
                    // The database spoke last: the client's next packet is a turn.
                    let answered = Arc::new(AtomicBool::new(true));
                    let asked = {
                        let (answered, counted) = (answered.clone(), counted.clone());
                        pass(from_client, to_server, delay.clone(), move |packet| {
                            if answered.swap(false, Ordering::Relaxed) {
                                counted.fetch_add(1, Ordering::Relaxed);
                                // A simple query, or the binding of a prepared one.
                                if matches!(packet.first(), Some(b'Q' | b'B')) {
                                    run.fetch_add(1, Ordering::Relaxed);
                                }
                                its_own.fetch_add(1, Ordering::Relaxed);
                            }
                        })
                    };
                    let answers = pass(from_server, to_client, delay, move |_| {
                        answered.store(true, Ordering::Relaxed)
                    });
                    tokio::select! {
                        () = asked => {}
                        () = answers => {}
                    }
                });
            }
        });
        Self {
            addr,
            delay_us,
            turns,
            statements,
            connections,
        }
    }

    /// `db` through this proxy: its host and port replaced by the proxy's.
    pub fn url(&self, db: &str) -> String {
        let mut url = url::Url::parse(db).unwrap();
        url.set_host(Some("127.0.0.1")).unwrap();
        url.set_port(Some(self.addr.port())).unwrap();
        url.to_string()
    }

    /// Holds each packet from now on for `delay` each way.
    pub fn set_delay(&self, delay: Duration) {
        self.delay_us
            .store(delay.as_micros() as u64, Ordering::Relaxed);
    }

    /// The clients' turns so far, on every connection.
    pub fn turns(&self) -> u64 {
        self.turns.load(Ordering::Relaxed)
    }

    /// The turns so far that sent a statement to run, on every connection.
    pub fn statements(&self) -> u64 {
        self.statements.load(Ordering::Relaxed)
    }

    /// Each connection's turns so far, in the order the connections were made.
    pub fn turns_by_connection(&self) -> Vec<u64> {
        let connections = self.connections.lock().unwrap();
        connections
            .iter()
            .map(|c| c.load(Ordering::Relaxed))
            .collect()
    }
}

/// Copies `from` to `to`, each packet `delay` after it arrived; `seen` is called
/// with each as it arrives.
async fn pass(
    mut from: OwnedReadHalf,
    mut to: OwnedWriteHalf,
    delay_us: Arc<AtomicU64>,
    seen: impl Fn(&[u8]),
) {
    let (held, mut due) = mpsc::unbounded_channel::<(Instant, Vec<u8>)>();
    let read = async move {
        let mut buf = vec![0; 64 * 1024];
        while let Ok(n @ 1..) = from.read(&mut buf).await {
            seen(&buf[..n]);
            let at = Instant::now() + Duration::from_micros(delay_us.load(Ordering::Relaxed));
            if held.send((at, buf[..n].to_vec())).is_err() {
                break;
            }
        }
    };
    let write = async move {
        while let Some((at, packet)) = due.recv().await {
            tokio::time::sleep_until(at).await;
            if to.write_all(&packet).await.is_err() {
                return;
            }
        }
        to.shutdown().await.ok();
    };
    // The writer goes on until what was read is sent, then ends the stream.
    tokio::join!(read, write);
}
