//! Issue 30: the MQTT feed (API.md, "Feeds") with Debian's mosquitto and its
//! `mosquitto_pub`: every publish the broker acknowledged stored once, through a
//! restart of the broker and a SIGKILL of the service; what cannot be stored
//! kept as rejected.

use std::path::Path;
use std::time::Duration;

use crate::helpers::binary::Server;
use crate::helpers::broker::Broker;
use crate::helpers::pg_cluster::OwnCluster;
use crate::helpers::processes::{BIN, NO_DEMO, get};
use crate::helpers::*;
use caisson_watch::domain::feed::{FeedSource, Rejected};
use caisson_watch::domain::reading::{NewReading, Reading};
use reqwest::StatusCode;

const TOPIC: &str = "caisson/test-site/readings";

/// Publishes from a blocking thread (`mosquitto_pub` waits for its PUBACK),
/// again while the broker is away: `true` once acknowledged.
async fn published(broker: &Broker, payload: String) -> bool {
    let port = broker.port;
    tokio::task::spawn_blocking(move || {
        (0..50).any(|_| {
            let acked = Broker::publish_to(port, TOPIC, &payload);
            if !acked {
                std::thread::sleep(Duration::from_millis(100));
            }
            acked
        })
    })
    .await
    .unwrap()
}

fn json(value: &impl serde::Serialize) -> String {
    serde_json::to_string(value).unwrap()
}

/// The SB replay, 20 minutes apart, every other reading without a `client_id`.
fn stream(n: usize) -> Vec<NewReading> {
    let mut readings = histories::history_every(1.3, 0.8, n, 1.0 / 3.0);
    for (k, r) in readings.iter_mut().enumerate() {
        r.client_id = (k % 2 == 0).then(|| format!("logger-{k}"));
    }
    readings
}

#[tokio::test]
async fn messages_over_tls_with_a_password_are_stored_once_and_those_refused_are_kept_as_rejected()
{
    let broker = Broker::start();
    let app = TestApp::start_with(|c| {
        c.mqtt.url = Some(broker.tls_url().parse().unwrap());
        c.mqtt.ca = Some(broker.ca());
    })
    .await;
    app.create_site().await;
    let health = || async { app.get(ADMIN, "/api/v1/health").await.body };
    subscribed(health).await;
    let readings = stream(12);

    // One reading, an array, the first again (a redelivery), then two refused.
    let mut bad = readings[11].clone();
    bad.depth_m = 99.0;
    let mut first = readings[0].clone();
    first.client_id = None;
    for payload in [
        json(&first),
        json(&readings[1..11].to_vec()),
        json(&first),
        "{\"taken_at\": ".to_string(),
        json(&bad),
    ] {
        assert!(published(&broker, payload).await, "{}", broker.log());
    }
    let rejected: Vec<Rejected> = eventually(Duration::from_secs(20), "two rejected", || async {
        let rejected: Vec<Rejected> = app
            .get(ADMIN, &format!("/api/v1/sites/{SITE}/rejected"))
            .await
            .expect(StatusCode::OK);
        (rejected.len() == 2).then_some(rejected)
    })
    .await;

    let stored = app.readings().await;
    assert_eq!(stored.len(), 11, "each reading once");
    assert_eq!(stored[0].recorded_by, "feed:mqtt");
    let utc = first.taken_at.with_timezone(&chrono::Utc);
    assert_eq!(
        stored[0].client_id.as_deref(),
        Some(format!("mqtt:{}", utc.format("%Y-%m-%dT%H:%M:%S%.f+00:00")).as_str()),
        "a reading without a client_id is known by its time"
    );
    let (newest, malformed) = (&rejected[0], &rejected[1]);
    assert_eq!(
        (newest.source, newest.origin.as_str()),
        (FeedSource::Mqtt, TOPIC)
    );
    assert_eq!(newest.error["field"], "depth_m", "{:?}", newest.error);
    assert_eq!(newest.payload, json(&bad));
    assert_eq!(malformed.error["code"], "invalid", "{:?}", malformed.error);
    assert_eq!(malformed.payload, "{\"taken_at\": ");

    let health: serde_json::Value = app
        .get(ADMIN, "/api/v1/health")
        .await
        .expect(StatusCode::OK);
    assert_eq!(health["feeds"]["mqtt"]["connected"], true, "{health}");
    let metrics = app.get(ADMIN, "/metrics").await.body;
    for (outcome, n) in [("stored", 3), ("rejected", 2)] {
        let line =
            format!("caisson_feed_messages_total{{feed=\"mqtt\",outcome=\"{outcome}\"}} {n}");
        assert!(metrics.lines().any(|l| l == line), "{line} in:\n{metrics}");
    }
}

/// The test site on the server at `server`.
async fn create_site_on(client: &reqwest::Client, server: &Server) {
    let created = client
        .post(server.url(&format!("/api/v1/sites?id={SITE}")))
        .bearer_auth(ADMIN)
        .json(&site_config())
        .send()
        .await
        .unwrap();
    assert_eq!(created.status(), StatusCode::CREATED);
}

/// Waits until `/health` (read by `health`) says the feed is subscribed: what is
/// published before the first subscription is not kept for it.
async fn subscribed<F, Fut>(health: F)
where
    F: Fn() -> Fut,
    Fut: Future<Output = String>,
{
    eventually(Duration::from_secs(10), "the feed subscribed", || async {
        let health: serde_json::Value = serde_json::from_str(&health().await).ok()?;
        (health["feeds"]["mqtt"]["connected"] == true).then_some(())
    })
    .await;
}

/// How many readings the server at `server` has stored of the test site.
async fn stored(client: &reqwest::Client, server: &Server) -> Vec<Reading> {
    get(
        client,
        server.url(&format!("/api/v1/sites/{SITE}/readings")),
        ADMIN,
    )
    .await
}

#[tokio::test]
async fn every_acknowledged_publish_is_stored_once_through_a_broker_restart_and_a_killed_service() {
    let mut broker = Broker::start();
    let dir = tempfile::tempdir().unwrap();
    let db = match test_pg() {
        Some(cluster) => fresh_pg_database(&cluster).await,
        None => dir.path().join("mqtt.db").display().to_string(),
    };
    let url = broker.url();
    let env = [NO_DEMO, ("CAISSON_WATCH_MQTT_URL", url.as_str())];
    let serve = || Server::start_with(Path::new(BIN), Path::new(&db), "127.0.0.1:0", ADMIN, &env);
    let mut server = serve();
    let client = reqwest::Client::new();
    create_site_on(&client, &server).await;
    let health = || async {
        let reply = client.get(server.url("/api/v1/health")).send().await;
        reply.unwrap().text().await.unwrap()
    };
    subscribed(health).await;
    let readings = stream(24);

    for (k, reading) in readings.iter().enumerate() {
        match k {
            8 => broker.restart(),
            // Some of those before are still being stored, unacknowledged.
            14 => server.kill(),
            // Queued by the broker for the service's session meanwhile.
            19 => server = serve(),
            _ => {}
        }
        assert!(
            published(&broker, json(reading)).await,
            "publish {k}: {}",
            broker.log()
        );
    }

    let all = eventually(Duration::from_secs(30), "every reading stored", || async {
        let all = stored(&client, &server).await;
        (all.len() >= readings.len()).then_some(all)
    })
    .await;
    let mut times: Vec<_> = all.iter().map(|r| r.taken_at).collect();
    times.dedup();
    assert_eq!(times.len(), readings.len(), "each stored once");
    assert_eq!(all.len(), readings.len(), "each stored once");
}

#[tokio::test]
#[ignore = "needs PostgreSQL (CAISSON_WATCH_TEST_PG): several processes on one database"]
async fn processes_sharing_the_subscription_take_each_message_once() {
    let cluster = test_pg().unwrap_or_else(|| panic!("{TEST_PG} names no PostgreSQL cluster"));
    let db = fresh_pg_database(&cluster).await;
    let broker = Broker::start();
    let url = broker.url();
    let servers: Vec<Server> = ["one", "two"]
        .iter()
        .map(|id| {
            let env = [
                NO_DEMO,
                ("CAISSON_WATCH_MQTT_URL", url.as_str()),
                ("CAISSON_WATCH_MQTT_SHARE", "caisson-watch"),
                ("CAISSON_WATCH_MQTT_CLIENT_ID", id),
            ];
            Server::start_with(Path::new(BIN), Path::new(&db), "127.0.0.1:0", ADMIN, &env)
        })
        .collect();
    let client = reqwest::Client::new();
    create_site_on(&client, &servers[0]).await;
    for server in &servers {
        let health = || async {
            let reply = client.get(server.url("/api/v1/health")).send().await;
            reply.unwrap().text().await.unwrap()
        };
        subscribed(health).await;
    }
    let readings = stream(16);
    for reading in &readings {
        assert!(published(&broker, json(reading)).await, "{}", broker.log());
    }
    let all = eventually(Duration::from_secs(30), "every reading stored", || async {
        let all = stored(&client, &servers[0]).await;
        (all.len() >= readings.len()).then_some(all)
    })
    .await;
    assert_eq!(all.len(), readings.len());
    let mut taken = Vec::new();
    for server in &servers {
        taken.push(server.feed_messages(&client, ADMIN, "mqtt", "stored").await);
    }
    assert_eq!(
        taken.iter().sum::<u64>(),
        readings.len() as u64,
        "each message taken by one of them: {taken:?}"
    );
}

#[tokio::test]
#[ignore = "needs PostgreSQL (CAISSON_WATCH_TEST_PG): a cluster of its own, stopped and started"]
async fn a_message_that_arrives_while_the_database_is_down_is_stored_once_it_is_back() {
    let cluster = std::sync::Arc::new(OwnCluster::start());
    let broker = Broker::start();
    let app = TestApp::start_on(&cluster.url(), |c| {
        c.mqtt.url = Some(broker.url().parse().unwrap());
        c.db_timeout_s = 1.0;
    })
    .await;
    app.create_site().await;
    subscribed(|| async { app.get(ADMIN, "/api/v1/health").await.body }).await;
    let readings = stream(4);
    assert!(published(&broker, json(&readings[0])).await);
    eventually(Duration::from_secs(10), "the first stored", || async {
        (app.readings().await.len() == 1).then_some(())
    })
    .await;

    let down = cluster.clone();
    tokio::task::spawn_blocking(move || down.stop())
        .await
        .unwrap();
    assert!(published(&broker, json(&readings[1..].to_vec())).await);
    // Tried while the database is down (its retries are logged), not rejected:
    // the service has seen it down, and its retries have come round.
    app.database_seen_down().await;
    app.clock.turn(Duration::from_secs(1)).await;
    let up = cluster.clone();
    tokio::task::spawn_blocking(move || up.start_again())
        .await
        .unwrap();

    eventually(Duration::from_secs(20), "the array stored", || async {
        // 503 until the service sees the database back.
        let reply = app
            .get(ADMIN, &format!("/api/v1/sites/{SITE}/readings"))
            .await;
        let stored: Vec<Reading> = serde_json::from_str(&reply.body).ok()?;
        (stored.len() == readings.len()).then_some(())
    })
    .await;
    let rejected: Vec<Rejected> = app
        .get(ADMIN, &format!("/api/v1/sites/{SITE}/rejected"))
        .await
        .expect(StatusCode::OK);
    assert!(rejected.is_empty(), "{rejected:?}");
}

#[tokio::test]
async fn arrays_kept_while_the_service_was_down_are_stored_and_a_refused_one_is_kept_alone() {
    let broker = Broker::start();
    let app = TestApp::start_with(|c| c.mqtt.url = Some(broker.url().parse().unwrap())).await;
    app.create_site().await;
    subscribed(|| async { app.get(ADMIN, "/api/v1/health").await.body }).await;
    let stopped = app.stop().await;
    // Kept by the broker for the service's session, then sent at once when it is
    // back: the arrays arrive together, and are stored as one import.
    let readings = stream(30);
    let mut refused = readings[10..20].to_vec();
    refused[5].depth_m = 99.0;
    let arrays = [readings[..10].to_vec(), refused, readings[20..].to_vec()];
    for array in &arrays {
        assert!(published(&broker, json(array)).await, "{}", broker.log());
    }
    let app = stopped.start_again().await;
    let rejected: Vec<Rejected> = eventually(Duration::from_secs(20), "one rejected", || async {
        let rejected: Vec<Rejected> = app
            .get(ADMIN, &format!("/api/v1/sites/{SITE}/rejected"))
            .await
            .expect(StatusCode::OK);
        (rejected.len() == 1).then_some(rejected)
    })
    .await;
    assert_eq!(
        rejected[0].error["code"], "invalid",
        "{:?}",
        rejected[0].error
    );
    assert!(json(&arrays[1]).starts_with(&rejected[0].payload));
    let stored = eventually(Duration::from_secs(20), "20 readings", || async {
        let stored = app.readings().await;
        (stored.len() == 20).then_some(stored)
    })
    .await;
    let taken: Vec<_> = stored.iter().map(|r| r.taken_at).collect();
    let sent: Vec<_> = readings[..10]
        .iter()
        .chain(&readings[20..])
        .map(|r| r.taken_at)
        .collect();
    assert_eq!(taken, sent, "the arrays either side of the refused one");
}
