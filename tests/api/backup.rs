//! `caisson-watch backup DEST` while readings are being posted (API.md, "Backup"):
//! the copy opens, passes SQLite's integrity check, holds every reading
//! acknowledged before the backup began, and serves as it is.

use std::collections::HashSet;
use std::sync::{Arc, Mutex};
use std::time::Duration;

use caisson_watch::domain::reading::{NewReading, Reading};
use reqwest::StatusCode;

use crate::helpers::processes::BIN;
use crate::helpers::{ADMIN, SITE, TestApp, all_chambers, hours_ago, reading};

/// The `n`-th reading of poster `poster`: a minute apart in `taken_at`, digging on.
fn nth(poster: usize, n: usize) -> NewReading {
    NewReading {
        client_id: Some(format!("poster-{poster}-{n}")),
        chambers: all_chambers(10.0 * n as f64),
        ..reading(hours_ago(20.0 - n as f64 / 60.0), 3.0)
    }
}

#[tokio::test]
async fn a_backup_taken_while_readings_are_posted_holds_every_reading_acknowledged_before_it() {
    let app = Arc::new(TestApp::start_sqlite_with(|_| {}).await);
    app.create_site().await;
    let acknowledged: Arc<Mutex<HashSet<String>>> = Arc::default();
    let posting = Arc::new(std::sync::atomic::AtomicBool::new(true));
    // One poster, so the site's volumes rise in order.
    let poster = {
        let (app, acknowledged, posting) = (app.clone(), acknowledged.clone(), posting.clone());
        tokio::spawn(async move {
            let mut n = 0;
            while posting.load(std::sync::atomic::Ordering::Relaxed) {
                let r = nth(0, n);
                if app.post_reading(ADMIN, &r).await.status == StatusCode::CREATED {
                    acknowledged.lock().unwrap().insert(r.client_id.unwrap());
                }
                n += 1;
            }
            n
        })
    };
    // Counted, not timed: a loaded machine posts slower.
    let acknowledged_at_least = |n: usize| {
        let acknowledged = acknowledged.clone();
        async move {
            let deadline = tokio::time::Instant::now() + Duration::from_secs(30);
            while acknowledged.lock().unwrap().len() < n {
                assert!(
                    tokio::time::Instant::now() < deadline,
                    "fewer than {n} posts in 30 s"
                );
                tokio::time::sleep(Duration::from_millis(20)).await;
            }
        }
    };
    acknowledged_at_least(3).await;
    let before: HashSet<String> = acknowledged.lock().unwrap().clone();
    let dir = tempfile::tempdir().unwrap();
    let copy = dir.path().join("copy.db");
    let db = app.db_file();
    let backed_up = {
        let copy = copy.clone();
        tokio::task::spawn_blocking(move || {
            std::process::Command::new(BIN)
                .arg("backup")
                .arg(&copy)
                .arg("--db")
                .arg(&db)
                .output()
                .unwrap()
        })
        .await
        .unwrap()
    };
    acknowledged_at_least(before.len() + 2).await;
    posting.store(false, std::sync::atomic::Ordering::Relaxed);
    let posted = poster.await.unwrap();
    assert!(
        backed_up.status.success(),
        "{}",
        String::from_utf8_lossy(&backed_up.stderr)
    );
    assert!(
        posted > before.len(),
        "readings were posted during the backup too"
    );

    let conn = sqlx::SqlitePool::connect(&format!("sqlite://{}", copy.display()))
        .await
        .unwrap();
    let check: String = sqlx::query_scalar("PRAGMA integrity_check")
        .fetch_one(&conn)
        .await
        .unwrap();
    assert_eq!(check, "ok");
    conn.close().await;

    // The copy serves as it is.
    let restored = TestApp::start_on(&format!("sqlite://{}", copy.display()), |_| {}).await;
    let readings: Vec<Reading> = restored
        .get(ADMIN, &format!("/api/v1/sites/{SITE}/readings"))
        .await
        .expect(StatusCode::OK);
    let in_copy: HashSet<String> = readings.into_iter().filter_map(|r| r.client_id).collect();
    let missing: Vec<&String> = before.difference(&in_copy).collect();
    assert!(
        missing.is_empty(),
        "acknowledged but not in the backup: {missing:?}"
    );
    restored
        .prediction()
        .await
        .expect::<serde_json::Value>(StatusCode::OK);

    // A backup never overwrites.
    let again = std::process::Command::new(BIN)
        .arg("backup")
        .arg(&copy)
        .arg("--db")
        .arg(app.db_file())
        .output()
        .unwrap();
    assert!(!again.status.success());
    assert!(String::from_utf8_lossy(&again.stderr).contains("exists already"));
}
