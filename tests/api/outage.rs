//! A PostgreSQL outage, on a cluster of the test's own stopped and started within
//! it: `/health` and writes answer 503 within seconds while it is down and recover
//! by themselves, a reading, a token or a webhook answered with an error is never
//! stored when the database comes back, and a webhook try whose record failed is
//! recorded, not sent again; posts queued to one site answer within 6 s however
//! long it lasts. Run in the PostgreSQL pass (`CAISSON_WATCH_TEST_PG` set), like
//! `postgres`; in any pass, a start on an unreachable database says why at once,
//! and on a healthy one a post waits its turn behind a long write, outage or not.

use std::time::{Duration, Instant};

use base64::Engine;
use base64::engine::general_purpose::STANDARD;
use caisson_watch::config::Config;
use caisson_watch::domain::reading::NewReading;
use caisson_watch::domain::webhook::{Delivery, DeliveryStatus};
use caisson_watch::startup;
use reqwest::StatusCode;
use serde_json::json;

use crate::helpers::binary::free_port;
use crate::helpers::pg_cluster::OwnCluster;
use crate::helpers::receiver::{Receiver, Reply};
use crate::helpers::{
    ADMIN, Reply as Answer, SITE, TestApp, all_chambers, eventually, hours_ago, reading,
};

/// A cluster of this test's own, which it may stop and start.
fn own_cluster() -> OwnCluster {
    OwnCluster::start()
}

/// The `i`th of a run of readings, each later and deeper dug than the one before.
fn nth_reading(i: u32) -> NewReading {
    NewReading {
        chambers: all_chambers(100.0 + f64::from(i)),
        client_id: Some(format!("outage-{i}")),
        ..reading(
            hours_ago(3.0 - f64::from(i) * 0.05),
            5.0 + f64::from(i) * 0.01,
        )
    }
}

async fn timed(answer: impl Future<Output = Answer>) -> (Answer, Duration) {
    let started = Instant::now();
    let answer = answer.await;
    (answer, started.elapsed())
}

/// An app on `cluster` whose writes have 1.5 s to commit, and which waits
/// `db_timeout_s` for a connection.
async fn with_write_deadline(cluster: &OwnCluster, db_timeout_s: f64) -> std::sync::Arc<TestApp> {
    let app = TestApp::start_on(&cluster.url(), |c| {
        c.db_timeout_s = db_timeout_s;
        c.write_timeout_s = Some(1.5);
    })
    .await;
    std::sync::Arc::new(app)
}

/// Runs `f` off the test's runtime: the cluster's commands block.
async fn blocking(f: impl FnOnce() + Send + 'static) {
    tokio::task::spawn_blocking(f).await.unwrap();
}

#[tokio::test]
#[ignore = "needs a PostgreSQL cluster in CAISSON_WATCH_TEST_PG: .ci/run's PostgreSQL pass runs it"]
async fn during_a_postgresql_outage_health_and_writes_answer_503_within_seconds_and_recover_by_themselves()
 {
    let cluster = own_cluster();
    let cluster = std::sync::Arc::new(cluster);
    let app = TestApp::start_on(&cluster.url(), |c| c.db_timeout_s = 2.0).await;
    down_after_a_reading(&app, &cluster).await;
    let (health, took) =
        timed(app.send(reqwest::Method::GET, "/api/v1/health", None, None, None)).await;
    eprintln!("/health while down: {} in {took:?}", health.status);
    assert_eq!(
        health.error(StatusCode::SERVICE_UNAVAILABLE).code,
        "database_unavailable"
    );
    assert!(took < Duration::from_secs(2), "/health took {took:?}");
    let (posted, took) = timed(app.post_reading(ADMIN, &nth_reading(1))).await;
    eprintln!("a reading while down: {} in {took:?}", posted.status);
    assert_eq!(
        posted.error(StatusCode::SERVICE_UNAVAILABLE).code,
        "database_unavailable"
    );
    assert!(took < Duration::from_secs(4), "the write took {took:?}");

    let starting = cluster.clone();
    blocking(move || starting.start_again()).await;
    let back = Instant::now();
    eventually(Duration::from_secs(10), "/health back to 200", || async {
        let health = app
            .send(reqwest::Method::GET, "/api/v1/health", None, None, None)
            .await;
        (health.status == StatusCode::OK).then_some(())
    })
    .await;
    eprintln!("/health 200 again {:?} after the database", back.elapsed());
    // The reading refused while it was down is not stored; sent again, it is.
    assert_eq!(app.readings().await.len(), 1);
    app.record(&nth_reading(1)).await;
    assert_eq!(app.readings().await.len(), 2);
}

/// The site made with its first reading on `app`, then `cluster` stopped.
async fn down_after_a_reading(app: &TestApp, cluster: &std::sync::Arc<OwnCluster>) {
    app.create_site().await;
    app.record(&nth_reading(0)).await;
    let stopping = cluster.clone();
    blocking(move || stopping.stop()).await;
}

/// The `client_id`s of the site's stored readings, oldest first.
async fn stored_client_ids(app: &TestApp) -> Vec<String> {
    let readings = app.readings().await;
    readings.into_iter().filter_map(|r| r.client_id).collect()
}

/// How long the queued posts' server waits for a connection: 5 s by default,
/// shorter here so the posts that outlast it take seconds fewer.
const CONNECTION_WAIT_S: f64 = 1.0;

/// What the longest wait through an outage may be: the connection's wait and a
/// second (issue 35: 6 s with the default 5 s). Posts queued behind each other's
/// waits would take one wait each, 6 s for the 6 posts below.
const ANSWERED_WITHIN: Duration = Duration::from_secs(2);

#[tokio::test]
#[ignore = "needs a PostgreSQL cluster in CAISSON_WATCH_TEST_PG: .ci/run's PostgreSQL pass runs it"]
async fn through_an_outage_posts_queued_to_one_site_and_reads_beside_them_each_answer_a_second_past_the_connection_wait_and_writes_come_back_within_5_s()
 {
    let cluster = std::sync::Arc::new(own_cluster());
    // 27 s for a write, as served by default.
    let app = TestApp::start_on(&cluster.url(), |c| c.db_timeout_s = CONNECTION_WAIT_S).await;
    let app = std::sync::Arc::new(app);
    down_after_a_reading(&app, &cluster).await;
    // Readings at about 7 a second for longer than a connection is waited for, so they queue
    // behind the site's turn; the readings and the prediction read beside them.
    let mut asked = Vec::new();
    for i in 1..=10 {
        let app = app.clone();
        asked.push(tokio::spawn(async move {
            let (answer, took) = match i % 5 {
                0 => timed(app.get(ADMIN, &format!("/api/v1/sites/{SITE}/readings"))).await,
                4 => timed(app.prediction()).await,
                _ => timed(app.post_reading(ADMIN, &nth_reading(i))).await,
            };
            (i, answer, took)
        }));
        tokio::time::sleep(Duration::from_millis(150)).await;
    }
    let mut refused = 0;
    for asked in asked {
        let (i, answer, took) = asked.await.unwrap();
        assert!(
            took < ANSWERED_WITHIN,
            "request {i} answered after {took:?}"
        );
        if i % 5 == 4 {
            // A prediction polled before is answered from memory.
            assert!(
                [StatusCode::OK, StatusCode::SERVICE_UNAVAILABLE].contains(&answer.status),
                "{} {}",
                answer.status,
                answer.body
            );
        } else {
            assert_eq!(
                answer.error(StatusCode::SERVICE_UNAVAILABLE).code,
                "database_unavailable",
                "request {i}"
            );
            refused += 1;
        }
    }
    assert_eq!(refused, 8);

    let starting = cluster.clone();
    blocking(move || starting.start_again()).await;
    let back = Instant::now();
    eventually(Duration::from_secs(5), "a reading stored again", || async {
        let posted = app.post_reading(ADMIN, &nth_reading(11)).await;
        (posted.status == StatusCode::CREATED).then_some(())
    })
    .await;
    let took = back.elapsed();
    eprintln!("a reading stored {took:?} after the database was back");
    assert!(took < Duration::from_secs(5), "stored again after {took:?}");
    let stored = stored_client_ids(&app).await;
    assert_eq!(stored, ["outage-0", "outage-11"]);
}

#[tokio::test]
#[ignore = "needs a PostgreSQL cluster in CAISSON_WATCH_TEST_PG: .ci/run's PostgreSQL pass runs it"]
async fn a_reading_answered_503_during_an_outage_is_never_stored_when_the_database_comes_back() {
    let cluster = std::sync::Arc::new(own_cluster());
    // A connection is waited for longer than a write may take, so writes that
    // wait through the outage reach their commit after their deadline.
    let app = with_write_deadline(&cluster, 4.0).await;
    down_after_a_reading(&app, &cluster).await;
    let mut posts = Vec::new();
    for i in 1..=6 {
        let app = app.clone();
        posts.push(tokio::spawn(async move {
            let answer = app.post_reading(ADMIN, &nth_reading(i)).await;
            (i, answer.status, answer.body)
        }));
        tokio::time::sleep(Duration::from_millis(100)).await;
    }
    let starting = cluster.clone();
    blocking(move || starting.start_again()).await;
    let mut answered_201 = vec![0];
    let mut refused = 0;
    for post in posts {
        let (i, status, body) = post.await.unwrap();
        eprintln!("reading {i}: {status} {body}");
        match status {
            StatusCode::CREATED => answered_201.push(i),
            StatusCode::SERVICE_UNAVAILABLE => {
                assert!(body.contains("database_unavailable"), "{body}");
                refused += 1;
            }
            other => panic!("reading {i}: {other} {body}"),
        }
    }
    assert!(
        refused > 0,
        "no write was refused: the outage proved nothing"
    );
    // Every write ended, past its deadline or its connection's timeout, and the
    // service has seen the database back.
    app.writes_ended(Duration::from_secs(15)).await;
    app.database_seen_back().await;
    let stored = stored_client_ids(&app).await;
    let expected: Vec<String> = answered_201.iter().map(|i| format!("outage-{i}")).collect();
    assert_eq!(
        stored, expected,
        "stored readings are those answered 201, no others"
    );
}

#[tokio::test]
#[ignore = "needs a PostgreSQL cluster in CAISSON_WATCH_TEST_PG: .ci/run's PostgreSQL pass runs it"]
async fn a_webhook_try_whose_record_fails_in_an_outage_is_recorded_once_the_database_is_back_and_not_sent_twice()
 {
    let cluster = own_cluster();
    let cluster = std::sync::Arc::new(cluster);
    let app = TestApp::start_on(&cluster.url(), |c| {
        c.db_timeout_s = 1.0;
        c.alerts.webhook_retry_s = vec![0.2, 0.2, 0.2];
    })
    .await;
    app.create_site().await;
    let secret = format!("whsec_{}", STANDARD.encode([7u8; 32]));
    let receiver = Receiver::start(&secret).await;
    receiver.script([Reply::Slow(Duration::from_millis(1500))]);
    app.post(
        ADMIN,
        &format!("/api/v1/sites/{SITE}/webhooks"),
        &json!({"url": receiver.url(), "secret": secret}),
    )
    .await
    .expect::<serde_json::Value>(StatusCode::CREATED);
    // A tilt past its limit raises an alert: one event to deliver.
    app.record(&NewReading {
        tilt_ns_deg: 0.2,
        chambers: all_chambers(0.0),
        ..reading(hours_ago(0.0), 5.0)
    })
    .await;
    eventually(
        Duration::from_secs(10),
        "the try held by the receiver",
        || async { (receiver.holding() == 1).then_some(()) },
    )
    .await;
    // Down while the receiver answers, so the try cannot be recorded then.
    let stopping = cluster.clone();
    blocking(move || stopping.stop()).await;
    receiver.accepted_at_least(1, Duration::from_secs(5)).await;
    app.database_seen_down().await;
    let starting = cluster.clone();
    blocking(move || starting.start_again()).await;
    let delivered = eventually(Duration::from_secs(20), "the try recorded", || async {
        let tried = app
            .get(ADMIN, &format!("/api/v1/sites/{SITE}/deliveries"))
            .await;
        // 503 until the service has seen the database back (within 250 ms).
        (tried.status == StatusCode::OK).then_some(())?;
        tried
            .expect::<Vec<Delivery>>(StatusCode::OK)
            .into_iter()
            .find(|d| d.status == DeliveryStatus::Delivered)
    })
    .await;
    assert_eq!(delivered.attempts.len(), 1, "{delivered:?}");
    // The outbox looked at again.
    app.clock.turn(Duration::from_secs(2)).await;
    assert_eq!(receiver.received().len(), 1, "the event was sent again");
    let metrics = app.get(ADMIN, "/metrics").await;
    assert!(
        metrics
            .body
            .contains("caisson_webhook_unrecorded_tries_total 0"),
        "{}",
        metrics.body
    );
}

#[tokio::test]
#[ignore = "needs a PostgreSQL cluster in CAISSON_WATCH_TEST_PG: .ci/run's PostgreSQL pass runs it"]
async fn a_token_and_a_webhook_written_in_an_outage_answer_503_by_their_deadline_and_are_never_stored_later()
 {
    let cluster = std::sync::Arc::new(own_cluster());
    // A connection is waited for well past a write's deadline (and its 2 s of
    // grace), so an answer by the deadline is the deadline's.
    let app = with_write_deadline(&cluster, 10.0).await;
    app.create_site().await;
    let webhooks = format!("/api/v1/sites/{SITE}/webhooks");

    let stopping = cluster.clone();
    blocking(move || stopping.stop()).await;
    let writes = [
        (
            "/api/v1/tokens".to_string(),
            json!({"name": "outage-dashboard", "role": "viewer"}),
        ),
        (
            webhooks.clone(),
            json!({"url": "http://127.0.0.1:9/outage-hook"}),
        ),
    ];
    let mut sent = Vec::new();
    for (path, body) in writes {
        let app = app.clone();
        sent.push(tokio::spawn(async move {
            let (answer, took) = timed(app.post(ADMIN, &path, &body)).await;
            (path, answer, took)
        }));
    }
    // Down past every write's deadline and grace (each is answered by then), back
    // before their connections' timeout: each write then gets its connection,
    // after its deadline.
    let mut answered = Vec::new();
    for write in sent {
        answered.push(write.await.unwrap());
    }
    let starting = cluster.clone();
    blocking(move || starting.start_again()).await;
    for (path, answer, took) in answered {
        eprintln!("{path} while down: {} in {took:?}", answer.status);
        assert_eq!(
            answer.error(StatusCode::SERVICE_UNAVAILABLE).code,
            "database_unavailable",
            "{path}"
        );
        assert!(
            took < Duration::from_secs(5),
            "{path} answered after {took:?}"
        );
    }
    // The writes still waiting have ended, and the service has seen the database
    // back (503 until then).
    app.writes_ended(Duration::from_secs(15)).await;
    app.database_seen_back().await;
    let tokens = app.get(ADMIN, "/api/v1/tokens").await;
    assert_eq!(tokens.status, StatusCode::OK, "{}", tokens.body);
    assert!(
        !tokens.body.contains("outage-dashboard"),
        "stored later: {}",
        tokens.body
    );
    let hooks: Vec<serde_json::Value> = app.get(ADMIN, &webhooks).await.expect(StatusCode::OK);
    assert_eq!(
        hooks,
        Vec::<serde_json::Value>::new(),
        "a webhook stored later"
    );
}

#[tokio::test]
async fn on_a_healthy_database_a_post_waits_its_turn_behind_a_long_write_of_its_site_past_the_connection_timeout()
 {
    // What the outage's short limit must not cut: a long import holds the site.
    let app = TestApp::start_with(|c| c.db_timeout_s = 0.25).await;
    app.create_site().await;
    let turn = app.hold_site_turn().await;
    let posted = {
        let (client, url) = (
            reqwest::Client::new(),
            app.url(&format!("/api/v1/sites/{SITE}/readings")),
        );
        tokio::spawn(
            client
                .post(url)
                .bearer_auth(ADMIN)
                .json(&nth_reading(0))
                .send(),
        )
    };
    // Twice the connection timeout.
    tokio::time::sleep(Duration::from_millis(500)).await;
    assert!(!posted.is_finished(), "the post did not wait for its turn");
    drop(turn);
    let posted = posted.await.unwrap().unwrap();
    assert_eq!(posted.status(), StatusCode::CREATED);
    assert_eq!(app.readings().await.len(), 1);
}

#[tokio::test]
async fn a_start_on_an_unreachable_postgresql_says_why_at_once() {
    let config = Config::with_db(format!(
        "postgres://postgres@127.0.0.1:{}/none",
        free_port()
    ));
    let started = Instant::now();
    let Err(e) = startup::prepare(&config).await else {
        panic!("started on a database that is not there")
    };
    let took = started.elapsed();
    let message = format!("{e:#}");
    assert!(took < Duration::from_secs(2), "took {took:?}: {message}");
    assert!(message.to_lowercase().contains("refused"), "{message}");
    assert!(!message.contains("pool timed out"), "{message}");
}
