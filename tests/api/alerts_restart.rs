//! The outbox survives a crash: the service as a real process, killed while the
//! receiver is down, and started again on the same database file.

use std::io::{BufRead, BufReader};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use crate::helpers::processes::{BIN, NO_DEMO, json_of};
use crate::helpers::receiver::Receiver;
use crate::helpers::*;
use caisson_watch::domain::alert::AlertEvent;
use caisson_watch::domain::alert::{AlertKind, Change};
use caisson_watch::domain::reading::NewReading;
use caisson_watch::domain::webhook::Delivery;
use caisson_watch::domain::webhook::DeliveryStatus;
use reqwest::{Method, StatusCode};
use serde_json::{Value, json};

const SECRET: &str = "whsec_cmVzdGFydC10ZXN0LXJlc3RhcnQtdGVzdC1yZXN0YXI=";

/// `caisson-watch serve` on a free port, with the production retry schedule.
struct Service {
    child: Child,
    base: String,
}

impl Service {
    fn start(db: &std::path::Path) -> Self {
        let mut child = Command::new(BIN)
            .args([
                "serve",
                "--addr",
                "127.0.0.1:0",
                "--log-format",
                "json",
                "--db",
            ])
            .arg(db)
            .env("CAISSON_WATCH_ADMIN_TOKEN", ADMIN)
            // The receiver is on loopback.
            .env("CAISSON_WATCH_WEBHOOK_ALLOW_PRIVATE", "true")
            .env_remove("CAISSON_WATCH_WEBHOOK_RETRY_S")
            .envs([NO_DEMO])
            .stdout(Stdio::null())
            .stderr(Stdio::piped())
            .spawn()
            .unwrap();
        let mut logs = BufReader::new(child.stderr.take().unwrap()).lines();
        let addr = logs
            .by_ref()
            .map(|line| serde_json::from_str::<Value>(&line.unwrap()).unwrap_or_default())
            .find(|log| log["fields"]["message"] == "listening")
            .expect("a `listening` log line")["fields"]["addr"]
            .as_str()
            .unwrap()
            .to_string();
        // Keep reading, so that a full pipe never blocks the service.
        std::thread::spawn(move || logs.for_each(drop));
        Self {
            child,
            base: format!("http://{addr}/api/v1"),
        }
    }

    /// The answer to `method path`, after checking that it is `status`.
    async fn call(
        &self,
        method: Method,
        path: &str,
        body: Option<Value>,
        status: StatusCode,
    ) -> Value {
        let mut request = reqwest::Client::new()
            .request(method, format!("{}{path}", self.base))
            .bearer_auth(ADMIN);
        if let Some(body) = body {
            request = request.json(&body);
        }
        json_of(request.send().await.unwrap(), status).await
    }

    async fn deliveries(&self) -> Vec<Delivery> {
        let list = self
            .call(
                Method::GET,
                &format!("/sites/{SITE}/deliveries"),
                None,
                StatusCode::OK,
            )
            .await;
        serde_json::from_value(list).unwrap()
    }

    /// SIGKILL: no graceful shutdown, nothing flushed that was not committed.
    fn crash(mut self) {
        self.child.kill().unwrap();
        self.child.wait().unwrap();
    }
}

impl Drop for Service {
    fn drop(&mut self) {
        self.child.kill().ok();
        self.child.wait().ok();
    }
}

#[tokio::test]
async fn an_alert_queued_while_the_receiver_is_down_arrives_after_the_service_is_killed_and_restarted()
 {
    let dir = tempfile::tempdir().unwrap();
    let db = dir.path().join("caisson-watch.db");
    // A port with nobody on it yet: the receiver is down.
    let port = std::net::TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap();

    let service = Service::start(&db);
    let config = serde_json::to_value(site_config()).unwrap();
    service
        .call(
            Method::POST,
            &format!("/sites?id={SITE}"),
            Some(config),
            StatusCode::CREATED,
        )
        .await;
    let webhook = json!({"url": format!("http://{port}/hook"), "secret": SECRET});
    service
        .call(
            Method::POST,
            &format!("/sites/{SITE}/webhooks"),
            Some(webhook),
            StatusCode::CREATED,
        )
        .await;
    // Tilted 0.2°: a tilt alert, whose first try is refused.
    let tilted = tilted_reading(0.2);
    service
        .call(
            Method::POST,
            &format!("/sites/{SITE}/readings"),
            Some(tilted),
            StatusCode::CREATED,
        )
        .await;
    let failed = eventually(Duration::from_secs(20), "a refused first try", || async {
        let all = service.deliveries().await;
        all.into_iter().find(|d| !d.attempts.is_empty())
    })
    .await;
    assert_eq!(failed.status, DeliveryStatus::Pending);
    assert_eq!(failed.attempts[0].status_code, None);
    service.crash();

    let receiver = Receiver::start_on(port, SECRET).await;
    let restarted_at = Instant::now();
    let service = Service::start(&db);
    let got = receiver.accepted_at_least(1, Duration::from_secs(30)).await;
    let resumed_after = restarted_at.elapsed();
    eprintln!("delivered {resumed_after:?} after the restart");
    assert!(resumed_after < Duration::from_secs(10), "{resumed_after:?}");
    let event: AlertEvent = serde_json::from_value(got[0].clone()).unwrap();
    assert_eq!(
        (event.change, event.kind),
        (Change::Raised, AlertKind::Tilt)
    );
    assert_eq!(event.id, failed.event_id);
    assert_eq!(receiver.received()[0].webhook_id, failed.event_id);
    let delivered = eventually(Duration::from_secs(10), "marked delivered", || async {
        let all = service.deliveries().await;
        all.into_iter()
            .find(|d| d.status == DeliveryStatus::Delivered)
    })
    .await;
    assert_eq!(delivered.attempts.last().unwrap().status_code, Some(204));
}

/// A reading taken now at 5 m, tilted north, as JSON.
fn tilted_reading(tilt_ns_deg: f64) -> Value {
    let tilted = NewReading {
        tilt_ns_deg,
        tilt_ew_deg: 0.0,
        chambers: all_chambers(0.0),
        ..reading(hours_ago(0.0), 5.0)
    };
    serde_json::to_value(tilted).unwrap()
}
