//! A full disk under the SQLite file, on a real small filesystem (a tmpfs the test
//! mounts; as root, as CI runs, and said and skipped elsewhere): a reading is
//! answered 503 `storage_full` and not stored, `/health` and `/metrics` say so, a
//! start on it says so, and once there is room again everything carries on.

use std::path::PathBuf;

use caisson_watch::domain::reading::NewReading;
use reqwest::{Method, StatusCode};

use crate::helpers::processes::BIN;
use crate::helpers::small_disk::SmallDisk;
use crate::helpers::{ADMIN, TestApp, all_chambers, hours_ago, reading, sqlite_url};

fn nth_reading(i: u32) -> NewReading {
    NewReading {
        chambers: all_chambers(100.0 + f64::from(i)),
        client_id: Some(format!("full-{i}")),
        ..reading(
            hours_ago(3.0 - f64::from(i) * 0.1),
            5.0 + f64::from(i) * 0.01,
        )
    }
}

async fn metric(app: &TestApp, name: &str) -> String {
    let text = app.get(ADMIN, "/metrics").await.body;
    text.lines()
        .find(|l| l.starts_with(name))
        .unwrap_or_else(|| panic!("no {name} in\n{text}"))
        .to_string()
}

/// A 32 MiB tmpfs, the SQLite file on it, and an app on that with a site and
/// its first reading.
async fn a_reading_on_a_small_disk() -> (SmallDisk, PathBuf, TestApp) {
    let disk = SmallDisk::mount(32).unwrap_or_else(|why| panic!("a 32 MiB tmpfs: {why}"));
    let db = disk.path().join("caisson-watch.db");
    let app = TestApp::start_on(&sqlite_url(&db), |_| {}).await;
    app.create_site().await;
    app.record(&nth_reading(0)).await;
    (disk, db, app)
}

async fn health_and_metrics_say_storage_full(app: &TestApp) {
    let health = app
        .send(Method::GET, "/api/v1/health", None, None, None)
        .await;
    assert_eq!(
        health.error(StatusCode::SERVICE_UNAVAILABLE).code,
        "storage_full"
    );
    assert_eq!(
        metric(app, "caisson_storage_full").await,
        "caisson_storage_full 1"
    );
}

#[tokio::test]
#[ignore = "mounts a tmpfs, which needs root: .ci/run's PostgreSQL pass runs it"]
async fn on_a_full_disk_a_reading_is_a_503_storage_full_that_health_and_metrics_show_until_there_is_room()
 {
    let (disk, db, app) = a_reading_on_a_small_disk().await;
    // Closed, the WAL is folded into the file and removed: the next writes must
    // grow a new one.
    let app = app.restart().await;

    disk.fill();
    let refused = app.post_reading(ADMIN, &nth_reading(1)).await;
    let error = refused.error(StatusCode::SERVICE_UNAVAILABLE);
    assert_eq!(error.code, "storage_full", "{}", error.message);
    health_and_metrics_say_storage_full(&app).await;
    assert_eq!(
        app.readings().await.len(),
        1,
        "the refused reading was stored"
    );

    // A start on the full disk says so (it cannot make the WAL's shared memory).
    // (The stop folded the WAL into the file and removed it, freeing its room.)
    let stopped = app.stop().await;
    disk.fill();
    let start = std::process::Command::new(BIN)
        .args(["serve", "--addr", "127.0.0.1:0", "--db"])
        .arg(&db)
        .env("CAISSON_WATCH_ADMIN_TOKEN", ADMIN)
        .output()
        .unwrap();
    let said = String::from_utf8_lossy(&start.stderr);
    assert!(!start.status.success(), "it started: {said}");
    assert!(
        said.contains("the disk under the database is full"),
        "{said}"
    );

    disk.free();
    let app = stopped.start_again().await;
    let health = app
        .send(Method::GET, "/api/v1/health", None, None, None)
        .await;
    assert_eq!(health.status, StatusCode::OK, "{}", health.body);
    app.record(&nth_reading(1)).await;
    assert_eq!(
        metric(&app, "caisson_storage_full").await,
        "caisson_storage_full 0"
    );
    assert_eq!(app.readings().await.len(), 2);
}

#[tokio::test]
#[ignore = "mounts a tmpfs, which needs root: .ci/run's PostgreSQL pass runs it"]
async fn on_a_disk_with_less_room_than_a_reading_needs_health_says_storage_full_until_a_write_succeeds()
 {
    let (disk, _, app) = a_reading_on_a_small_disk().await;

    // Room for a page or two, not for a reading's.
    disk.fill_leaving(64 << 10);
    let refused = app.post_reading(ADMIN, &nth_reading(1)).await;
    assert_eq!(
        refused.error(StatusCode::SERVICE_UNAVAILABLE).code,
        "storage_full"
    );
    // Asked again: a probe of its own does not clear it either.
    for _ in 0..2 {
        health_and_metrics_say_storage_full(&app).await;
    }

    disk.free();
    app.record(&nth_reading(1)).await;
    assert_eq!(
        metric(&app, "caisson_storage_full").await,
        "caisson_storage_full 0"
    );
    let health = app
        .send(Method::GET, "/api/v1/health", None, None, None)
        .await;
    assert_eq!(health.status, StatusCode::OK, "{}", health.body);
}
