//! Issue 30: two real `caisson-watch serve` processes on one PostgreSQL database
//! watching one drop folder (API.md, "Feeds"): each file is imported by one of
//! them, once, and moved to `done/` once; none is left.
//!
//! Runs where a PostgreSQL cluster is given (`CAISSON_WATCH_TEST_PG`; `.ci/run`
//! always gives one); elsewhere it is ignored, saying so.

use std::path::Path;
use std::time::Duration;

use serde_json::Value;

use crate::feeds::csv_of;
use crate::helpers::binary::Server;
use crate::helpers::processes::{BIN, NO_DEMO, get, json_of, load_reading};
use crate::helpers::{TEST_PG, eventually, fresh_pg_database, site_config, test_pg};
use caisson_watch::domain::reading::NewReading;

const ADMIN: &str = "drop-processes-admin-token";
const SITE: &str = "dropped";
const FILES: usize = 6;
/// Enough for a file's import to outlast the other process's next look at the
/// folder (every 0.5 s), so that both reach for the same files.
const ROWS_PER_FILE: u64 = 200;

/// What both processes counted of dropped files with `outcome`.
async fn counted(servers: &[Server], client: &reqwest::Client, outcome: &str) -> u64 {
    let mut n = 0;
    for server in servers {
        n += server.feed_messages(client, ADMIN, "file", outcome).await;
    }
    n
}

/// The names of the files in `folder` (none when it is absent), sorted.
fn names_in(folder: &Path) -> Vec<String> {
    let mut names: Vec<String> = std::fs::read_dir(folder)
        .map(|entries| {
            entries
                .filter_map(|e| Some(e.ok()?.file_name().to_str()?.to_string()))
                .collect()
        })
        .unwrap_or_default();
    names.sort();
    names
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
#[ignore = "needs a PostgreSQL cluster in CAISSON_WATCH_TEST_PG: .ci/run's PostgreSQL pass runs it"]
async fn two_processes_watching_one_drop_folder_import_each_file_once() {
    let cluster = test_pg().unwrap_or_else(|| panic!("{TEST_PG} names no PostgreSQL cluster"));
    let db = fresh_pg_database(&cluster).await;
    let drop = tempfile::tempdir().unwrap();
    let drop_dir = drop.path().display().to_string();
    let env = [NO_DEMO, ("CAISSON_WATCH_DROP_DIR", drop_dir.as_str())];
    // The first one migrates; the other finds it done.
    let servers: Vec<Server> = (0..2)
        .map(|_| Server::start_with(Path::new(BIN), Path::new(&db), "127.0.0.1:0", ADMIN, &env))
        .collect();
    let client = reqwest::Client::new();
    let created = client
        .post(servers[0].url(&format!("/api/v1/sites?id={SITE}")))
        .bearer_auth(ADMIN)
        .json(&site_config())
        .send()
        .await
        .unwrap();
    json_of(created, reqwest::StatusCode::CREATED).await;

    // Written as parts and renamed at once, once both have looked at the folder:
    // both take every file at their next look.
    let folder = drop.path().join(SITE);
    std::fs::create_dir(&folder).unwrap();
    let names: Vec<String> = (0..FILES).map(|i| format!("logger-{i}.csv")).collect();
    for (i, name) in names.iter().enumerate() {
        let rows: Vec<NewReading> = (0..ROWS_PER_FILE)
            .map(|k| {
                let k = i as u64 * ROWS_PER_FILE + k;
                serde_json::from_value(load_reading(k, SITE)).unwrap()
            })
            .collect();
        std::fs::write(folder.join(format!("{name}.part")), csv_of(&rows)).unwrap();
    }
    tokio::time::sleep(Duration::from_secs(1)).await;
    for name in &names {
        std::fs::rename(folder.join(format!("{name}.part")), folder.join(name)).unwrap();
    }

    let done = folder.join("done");
    eventually(Duration::from_secs(60), "every file in done/", || async {
        (names_in(&done).len() == FILES).then_some(())
    })
    .await;
    // Neither process has a file still in hand.
    for server in &servers {
        eventually(Duration::from_secs(10), "nothing pending", || async {
            let health: Value = get(&client, server.url("/api/v1/health"), ADMIN).await;
            (health["feeds"]["drop_dir"]["pending"] == 0).then_some(())
        })
        .await;
    }
    assert_eq!(names_in(&done), names, "each file moved to done/ once");
    assert_eq!(names_in(&folder), ["done"], "none left, none failed");
    assert_eq!(
        counted(&servers, &client, "stored").await,
        FILES as u64,
        "each file imported once, by one process"
    );
    assert_eq!(counted(&servers, &client, "rejected").await, 0);
    let readings: Vec<Value> = get(
        &client,
        servers[1].url(&format!("/api/v1/sites/{SITE}/readings")),
        ADMIN,
    )
    .await;
    assert_eq!(readings.len(), FILES * ROWS_PER_FILE as usize);
    for server in &servers {
        let logs = server.log_text();
        assert!(!logs.contains("cannot be moved"), "{logs}");
    }
}
