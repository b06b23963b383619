//! What PostgreSQL adds to the backend's seam, between two services on one
//! database (API.md, "Backup, PostgreSQL, copying"): a site held by one keeps the
//! other's writers waiting, a token revoked on one is refused by the other at
//! once (not after its cache's second), a site created on both at once is created
//! once, their stale timers raise a silent site once; and the same writes answer
//! the same bytes on SQLite and PostgreSQL, times apart. Where no cluster is given
//! (`CAISSON_WATCH_TEST_PG`), they say so and pass.

use std::path::Path;
use std::time::{Duration, Instant};

use caisson_watch::domain::access::CreatedToken;
use caisson_watch::domain::alert::{AlertKind, Alerts};
use caisson_watch::domain::reading::NewReading;
use reqwest::StatusCode;
use serde_json::{Value, json};

use crate::helpers::binary::Server;
use crate::helpers::processes::BIN;
use crate::helpers::receiver::Receiver;
use crate::helpers::{
    ADMIN, SITE, TEST_PG, TestApp, all_chambers, eventually, fresh_pg_database, hours_ago, reading,
    site_config, test_pg,
};

const SECRET: &str = "whsec_cG9zdGdyZXMtdGVzdC1wb3N0Z3Jlcy10ZXN0LXBvc3Q=";

/// A fresh database of the run's cluster.
async fn database() -> String {
    let cluster = test_pg().unwrap_or_else(|| panic!("{TEST_PG} names no PostgreSQL cluster"));
    fresh_pg_database(&cluster).await
}

#[tokio::test]
#[ignore = "needs a PostgreSQL cluster in CAISSON_WATCH_TEST_PG: .ci/run's PostgreSQL pass runs it"]
async fn a_site_held_by_one_process_keeps_the_writers_of_another_waiting() {
    let db = database().await;
    let app = TestApp::start_on(&db, |_| {}).await;
    app.create_site().await;
    // Another process: the real binary on the same database. Waited for off this
    // runtime, which must go on running the first one meanwhile.
    let other = {
        let db = db.clone();
        tokio::task::spawn_blocking(move || {
            Server::start(Path::new(BIN), Path::new(&db), "127.0.0.1:0", ADMIN)
        })
        .await
        .unwrap()
    };
    let first = NewReading {
        chambers: all_chambers(100.0),
        ..reading(hours_ago(2.0), 5.0)
    };

    let turn = app.hold_site_turn().await;
    let post = tokio::spawn(
        reqwest::Client::new()
            .post(other.url(&format!("/api/v1/sites/{SITE}/readings")))
            .bearer_auth(ADMIN)
            .json(&first)
            .send(),
    );
    // The other process waits for the site's lock in the database.
    let locks = sqlx::PgPool::connect(&db).await.unwrap();
    eventually(
        Duration::from_secs(10),
        "the other process waiting",
        || async {
            let waiting: i64 = sqlx::query_scalar(
                "SELECT count(*) FROM pg_locks WHERE locktype = 'advisory' AND NOT granted \
             AND database = (SELECT oid FROM pg_database WHERE datname = current_database())",
            )
            .fetch_one(&locks)
            .await
            .ok()?;
            (waiting > 0).then_some(())
        },
    )
    .await;
    locks.close().await;
    assert!(!post.is_finished(), "the other process wrote the held site");
    assert!(app.readings().await.is_empty());
    drop(turn);
    let posted = tokio::time::timeout(Duration::from_secs(10), post)
        .await
        .expect("the other process writes once the site is let go")
        .unwrap()
        .unwrap();
    assert_eq!(posted.status(), StatusCode::CREATED);
    assert_eq!(app.readings().await.len(), 1);
}

#[tokio::test]
#[ignore = "needs a PostgreSQL cluster in CAISSON_WATCH_TEST_PG: .ci/run's PostgreSQL pass runs it"]
async fn a_token_revoked_on_one_process_is_refused_by_another_at_once() {
    let db = database().await;
    let one = TestApp::start_on(&db, |_| {}).await;
    let other = TestApp::start_on(&db, |_| {}).await;
    let created: CreatedToken = one
        .post(
            ADMIN,
            "/api/v1/tokens",
            &json!({"name": "tablet 1", "role": "engineer"}),
        )
        .await
        .expect(StatusCode::CREATED);
    // Accepted by the other, which now keeps it in its cache.
    other
        .get(&created.token, "/api/v1/sites")
        .await
        .expect::<Value>(StatusCode::OK);

    let revoked = one
        .delete(ADMIN, &format!("/api/v1/tokens/{}", created.id))
        .await;
    assert_eq!(revoked.status, StatusCode::NO_CONTENT);
    let since = Instant::now();
    // Its cache alone would accept it for up to a second more.
    while other.get(&created.token, "/api/v1/sites").await.status != StatusCode::UNAUTHORIZED {
        assert!(
            since.elapsed() < Duration::from_millis(300),
            "the revoked token is still accepted by the other process"
        );
        tokio::time::sleep(Duration::from_millis(10)).await;
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
#[ignore = "needs a PostgreSQL cluster in CAISSON_WATCH_TEST_PG: .ci/run's PostgreSQL pass runs it"]
async fn one_site_created_on_two_processes_at_once_is_created_once_and_refused_once() {
    let db = database().await;
    let one = TestApp::start_on(&db, |_| {}).await;
    let other = TestApp::start_on(&db, |_| {}).await;
    for n in 0..5 {
        let path = format!("/api/v1/sites?id=twice-{n}");
        let config = site_config();
        let (a, b) = tokio::join!(
            one.post(ADMIN, &path, &config),
            other.post(ADMIN, &path, &config)
        );
        let mut statuses = [a.status, b.status];
        statuses.sort();
        assert_eq!(
            statuses,
            [StatusCode::CREATED, StatusCode::CONFLICT],
            "{}\n{}",
            a.body,
            b.body
        );
    }
}

/// `body` with every RFC 3339 time in it replaced by `<time>`: what may differ
/// between two databases seeded seconds apart.
fn without_times(body: &str) -> String {
    fn times(v: &Value, out: &mut Vec<String>) {
        match v {
            Value::String(s) if chrono::DateTime::parse_from_rfc3339(s).is_ok() => {
                out.push(s.clone())
            }
            Value::Array(a) => a.iter().for_each(|v| times(v, out)),
            Value::Object(o) => o.values().for_each(|v| times(v, out)),
            _ => {}
        }
    }
    let mut found = Vec::new();
    times(&serde_json::from_str(body).unwrap(), &mut found);
    found.sort_by_key(|t| std::cmp::Reverse(t.len()));
    found.iter().fold(body.to_string(), |text, t| {
        text.replace(&format!("\"{t}\""), "\"<time>\"")
    })
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
#[ignore = "needs a PostgreSQL cluster in CAISSON_WATCH_TEST_PG: .ci/run's PostgreSQL pass runs it"]
async fn the_same_writes_answer_the_same_bytes_on_sqlite_and_postgresql_but_times() {
    let db = database().await;
    let apps = [
        TestApp::start_sqlite_with(|_| {}).await,
        TestApp::start_on(&db, |_| {}).await,
    ];
    // Made once for both: their times are in the audit's text.
    let first = NewReading {
        chambers: all_chambers(100.0),
        client_id: Some("tablet-1".into()),
        note: Some("über \"quoted\" 0.1 + 0.2".into()),
        ..reading(hours_ago(3.0), 5.0)
    };
    let tilted = NewReading {
        chambers: all_chambers(112.5),
        tilt_ns_deg: 0.2,
        ..reading(hours_ago(1.0), 5.1)
    };
    let mut answers: Vec<Vec<String>> = vec![Vec::new(); 2];
    for (app, answers) in apps.iter().zip(&mut answers) {
        app.create_site().await;
        for r in [&first, &tilted] {
            answers.push(without_times(&app.post_reading(ADMIN, r).await.body));
        }
        for path in [
            "/api/v1/sites".to_string(),
            format!("/api/v1/sites/{SITE}/readings"),
            format!("/api/v1/sites/{SITE}/prediction"),
            format!("/api/v1/sites/{SITE}/revisions"),
            format!("/api/v1/sites/{SITE}/alerts"),
            format!("/api/v1/sites/{SITE}/audit"),
        ] {
            let reply = app.get(ADMIN, &path).await;
            assert_eq!(reply.status, StatusCode::OK, "{path}: {}", reply.body);
            answers.push(format!("{path}: {}", without_times(&reply.body)));
        }
    }
    assert_eq!(answers[0].len(), 8);
    assert!(
        answers[0][6].contains("tilt"),
        "the tilt alert: {}",
        answers[0][6]
    );
    for (sqlite, postgres) in answers[0].iter().zip(&answers[1]) {
        assert_eq!(sqlite, postgres);
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
#[ignore = "needs a PostgreSQL cluster in CAISSON_WATCH_TEST_PG: .ci/run's PostgreSQL pass runs it"]
async fn the_stale_timers_of_two_processes_raise_a_silent_site_once() {
    let db = database().await;
    let fast = |c: &mut caisson_watch::config::Config| c.alerts.stale_check_s = 0.1;
    let one = TestApp::start_on(&db, fast).await;
    let other = TestApp::start_on(&db, fast).await;
    let mut config = site_config();
    // Stale after 1.8 s without a reading.
    config.alerts.stale_after_h = 0.0005;
    one.create_site_with(&config).await;
    let receiver = Receiver::start(SECRET).await;
    one.post(
        ADMIN,
        &format!("/api/v1/sites/{SITE}/webhooks"),
        &json!({"url": receiver.url(), "secret": SECRET}),
    )
    .await
    .expect::<Value>(StatusCode::CREATED);
    one.record(&NewReading {
        chambers: all_chambers(100.0),
        ..reading(hours_ago(0.0), 5.0)
    })
    .await;
    receiver.accepted_at_least(1, Duration::from_secs(20)).await;
    // Many more ticks of both timers.
    for _ in 0..15 {
        one.clock.turn(Duration::from_millis(100)).await;
        other.clock.turn(Duration::from_millis(100)).await;
    }
    let alerts: Alerts = one
        .get(ADMIN, &format!("/api/v1/sites/{SITE}/alerts"))
        .await
        .expect(StatusCode::OK);
    assert_eq!(alerts.open.len(), 1);
    assert_eq!(alerts.open[0].kind, AlertKind::Stale);
    assert!(alerts.recent.is_empty());
    assert_eq!(receiver.received().len(), 1, "one event, delivered once");
}
