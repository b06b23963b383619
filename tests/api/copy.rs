//! `caisson-watch copy --from … --to …` (API.md, "Backup, PostgreSQL, copying"):
//! everything of one database into an empty one, so that the copy answers every
//! list as the original does.

use std::time::Duration;

use reqwest::StatusCode;
use serde_json::{Value, json};

use crate::helpers::processes::BIN;
use crate::helpers::{
    ADMIN, SITE, TestApp, all_chambers, eventually, fresh_pg_database, hours_ago, reading,
    site_config, sqlite_url, test_pg,
};

const SECRET: &str = "whsec_dGVzdC1zZWNyZXQtb2YtdGhlLXNpdGUtdGVzdC1zZWM=";

/// Runs `caisson-watch copy`; answers its exit status and what it printed.
async fn copy(from: &str, to: &str) -> std::process::Output {
    let (from, to) = (from.to_string(), to.to_string());
    tokio::task::spawn_blocking(move || {
        std::process::Command::new(BIN)
            .args(["copy", "--from", &from, "--to", &to])
            .output()
            .unwrap()
    })
    .await
    .unwrap()
}

/// Every list answer of every site, and the tokens, by path.
async fn every_list(app: &TestApp) -> Vec<(String, Value)> {
    let mut paths = vec!["/api/v1/sites".to_string(), "/api/v1/tokens".to_string()];
    let sites: Vec<Value> = app.get(ADMIN, "/api/v1/sites").await.expect(StatusCode::OK);
    for site in &sites {
        let id = site["id"].as_str().unwrap();
        for tail in [
            "",
            "/revisions",
            "/readings",
            "/prediction",
            "/alerts",
            "/webhooks",
            "/deliveries",
            "/audit",
            "/silences",
        ] {
            paths.push(format!("/api/v1/sites/{id}{tail}"));
        }
    }
    let mut answers = Vec::new();
    for path in paths {
        let answer: Value = app.get(ADMIN, &path).await.expect(StatusCode::OK);
        answers.push((path, answer));
    }
    answers
}

#[tokio::test]
async fn a_copy_of_the_demo_and_a_site_with_a_pending_delivery_answers_every_list_alike() {
    // A receiver that never answers: its delivery stays pending, next tried in an hour.
    let app = TestApp::start_with(|c| {
        c.alerts.webhook_retry_s = vec![3600.0];
        c.no_demo = false;
    })
    .await;
    let mut config = site_config();
    config.alerts.ks_high = 0.55;
    app.create_site_with(&config).await;
    let dead = format!(
        "http://127.0.0.1:{}/hook",
        crate::helpers::binary::free_port()
    );
    app.post(
        ADMIN,
        &format!("/api/v1/sites/{SITE}/webhooks"),
        &json!({"url": dead, "secret": SECRET}),
    )
    .await
    .expect::<Value>(StatusCode::CREATED);
    for (h, volume) in [(2.0, 100.0), (1.0, 400.0)] {
        let r = caisson_watch::domain::reading::NewReading {
            chambers: all_chambers(volume),
            ..reading(hours_ago(h), 4.0 + volume / 1000.0)
        };
        app.record(&r).await;
    }
    app.post(
        ADMIN,
        "/api/v1/tokens",
        &json!({"name": "tablet", "role": "engineer", "sites": [SITE]}),
    )
    .await
    .expect::<Value>(StatusCode::CREATED);
    // Set through a token of a user: the copy names them as the original does.
    let wang = crate::people::user(&app, "wang", json!({"*": "engineer"})).await;
    let owned = crate::people::owned_token(&app, &wang, "engineer").await;
    let until = (chrono::Utc::now() + chrono::TimeDelta::days(1)).to_rfc3339();
    let silence = json!({"until": until, "kinds": ["tilt"], "reason": "jacking the east side"});
    let set: Value = app
        .post(
            &owned.token,
            &format!("/api/v1/sites/{SITE}/silences"),
            &silence,
        )
        .await
        .expect(StatusCode::CREATED);
    assert_eq!(set["user"]["name"], "wang");
    app.post(ADMIN, "/api/v1/sites/sb-pump-station/calibrate", &json!({}))
        .await
        .expect::<Value>(StatusCode::OK);
    eventually(Duration::from_secs(20), "the first try failed", || async {
        let deliveries: Vec<Value> = app
            .get(ADMIN, &format!("/api/v1/sites/{SITE}/deliveries"))
            .await
            .expect(StatusCode::OK);
        (!deliveries.is_empty()
            && deliveries
                .iter()
                .all(|d| d["attempts"].as_array().is_some_and(|a| !a.is_empty())))
        .then_some(())
    })
    .await;
    let original = every_list(&app).await;
    let pending = original
        .iter()
        .find(|(p, _)| p.ends_with(&format!("{SITE}/deliveries")))
        .unwrap();
    assert!(
        pending.1.to_string().contains("\"pending\""),
        "{}",
        pending.1
    );

    // Into a SQLite file, and from there, where a cluster is given, into a fresh
    // PostgreSQL database: on a PostgreSQL run both ways between the two.
    let dir = tempfile::tempdir().unwrap();
    let mut into = vec![sqlite_url(&dir.path().join("copy.db"))];
    if let Some(cluster) = test_pg() {
        into.push(fresh_pg_database(&cluster).await);
    }
    let mut from = app.config.db.clone();
    let mut copies = Vec::new();
    for to in into {
        let copied = copy(&from, &to).await;
        assert!(
            copied.status.success(),
            "{from} to {to}: {}",
            String::from_utf8_lossy(&copied.stderr)
        );
        let copy_app = TestApp::start_on(&to, |c| c.alerts.webhook_retry_s = vec![3600.0]).await;
        let answers = every_list(&copy_app).await;
        assert_eq!(answers.len(), original.len());
        for ((path, want), (_, got)) in original.iter().zip(&answers) {
            assert_eq!(got, want, "{path} copied from {from} to {to}");
        }
        from = to;
        copies.push(copy_app);
    }
    let copy_app = copies.pop().unwrap();
    // The copy is a database of its own, which takes readings on.
    copy_app.record(&reading(hours_ago(0.5), 4.5)).await;
}

#[tokio::test]
async fn a_copy_into_a_database_that_is_not_empty_is_refused_and_changes_nothing() {
    let app = TestApp::start().await;
    let other = TestApp::start().await;
    let before = every_list(&other).await;
    let refused = copy(&app.config.db, &other.config.db).await;
    assert!(!refused.status.success());
    let said = String::from_utf8_lossy(&refused.stderr);
    assert!(said.contains("not empty"), "{said}");
    assert_eq!(every_list(&other).await, before);
}

#[tokio::test]
#[ignore = "needs a PostgreSQL cluster in CAISSON_WATCH_TEST_PG: .ci/run's PostgreSQL pass runs it"]
async fn a_copy_to_postgresql_of_a_text_holding_nul_names_its_table_row_and_column() {
    let cluster = test_pg()
        .unwrap_or_else(|| panic!("{} names no PostgreSQL cluster", crate::helpers::TEST_PG));
    let app = TestApp::start_sqlite_with(|_| {}).await;
    app.create_site().await;
    let stored = app
        .record(&caisson_watch::domain::reading::NewReading {
            chambers: all_chambers(100.0),
            note: Some("kept".into()),
            ..reading(hours_ago(1.0), 5.0)
        })
        .await
        .reading;
    let file = app.db_file();
    let stopped = app.stop().await;
    // As a file written before control characters were refused may hold it.
    {
        use sqlx::Connection;
        let mut conn = sqlx::SqliteConnection::connect(&sqlite_url(&file))
            .await
            .unwrap();
        sqlx::query("UPDATE readings SET note = 'a' || char(0) || 'b' WHERE id = ?")
            .bind(stored.id)
            .execute(&mut conn)
            .await
            .unwrap();
        conn.close().await.unwrap();
    }
    let out = copy(&sqlite_url(&file), &fresh_pg_database(&cluster).await).await;
    drop(stopped);
    let said = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success(), "{said}");
    // Rows are read in id order, from 1: its row is its id.
    let named = format!("table readings, row {0} (id {0}), column note", stored.id);
    assert!(said.contains(&named), "{said}");
}
