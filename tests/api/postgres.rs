//! What PostgreSQL adds to the backend's seam, between two services on one
//! database (API.md, "Backup, PostgreSQL, copying"): a site held by one keeps the
//! other's writers waiting, a token revoked on one is refused by the other at
//! once (not after its cache's second), and a site created on both at once is
//! created once. Where no cluster is given (`CAISSON_WATCH_TEST_PG`), they say so
//! and pass.

use std::path::Path;
use std::time::{Duration, Instant};

use caisson_watch::domain::access::CreatedToken;
use caisson_watch::domain::reading::NewReading;
use reqwest::StatusCode;
use serde_json::{Value, json};

use crate::helpers::binary::Server;
use crate::helpers::{
    ADMIN, SITE, TEST_PG, TestApp, all_chambers, fresh_pg_database, hours_ago, reading,
    site_config, test_pg,
};

const BIN: &str = env!("CARGO_BIN_EXE_caisson-watch");

/// A fresh database of the cluster, or `None` (said) when the run has none.
async fn database() -> Option<String> {
    let Some(cluster) = test_pg() else {
        eprintln!("not run: {TEST_PG} names no PostgreSQL cluster");
        return None;
    };
    Some(fresh_pg_database(&cluster).await)
}

#[tokio::test]
async fn a_site_held_by_one_process_keeps_the_writers_of_another_waiting() {
    let Some(db) = database().await else { return };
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
    tokio::time::sleep(Duration::from_millis(700)).await;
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
async fn a_token_revoked_on_one_process_is_refused_by_another_at_once() {
    let Some(db) = database().await else { return };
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
async fn one_site_created_on_two_processes_at_once_is_created_once_and_refused_once() {
    let Some(db) = database().await else { return };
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
