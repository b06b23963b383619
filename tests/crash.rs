//! The real binary killed with SIGKILL in the middle of a load of readings, then
//! restarted on the same database: every reading that was answered 201 is there,
//! each with the prediction it led to.

mod common;

use std::collections::HashSet;
use std::path::Path;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use common::binary::Server;
use common::{all_chambers, hours_ago, site_config};
use serde_json::{Value, json};
use tokio::sync::Mutex;

const BIN: &str = env!("CARGO_BIN_EXE_caisson-watch");
const ADMIN: &str = "crash-admin-token";
const SITES: usize = 4;
const POSTERS_PER_SITE: usize = 2;

/// The `k`-th reading of a site: readings a minute apart, volumes growing.
fn reading(k: u64, site: &str) -> Value {
    let taken_at = hours_ago(20.0) + chrono::TimeDelta::minutes(k as i64);
    json!({
        "taken_at": taken_at.to_rfc3339(),
        "depth_m": 3.0 + 1e-3 * k as f64,
        "tilt_ns_deg": 0.0,
        "tilt_ew_deg": 0.0,
        "chambers": all_chambers(k as f64),
        "client_id": format!("{site}-{k}"),
    })
}

async fn json_of(res: reqwest::Response) -> Value {
    let status = res.status();
    let text = res.text().await.unwrap();
    assert!(status.is_success(), "{status}: {text}");
    serde_json::from_str(&text).unwrap()
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn every_acknowledged_reading_survives_a_sigkill_in_the_middle_of_the_load() {
    let dir = tempfile::tempdir().unwrap();
    let db = dir.path().join("crash.db");
    let mut server = Server::start(Path::new(BIN), &db, "127.0.0.1:0", ADMIN);
    let client = reqwest::Client::new();
    let base = server.url("");
    let engineer = json_of(
        client
            .post(format!("{base}/api/v1/tokens"))
            .bearer_auth(ADMIN)
            .json(&json!({"name": "tablets", "role": "engineer"}))
            .send()
            .await
            .unwrap(),
    )
    .await["token"]
        .as_str()
        .unwrap()
        .to_string();
    let sites: Vec<String> = (0..SITES).map(|i| format!("crash-{i}")).collect();
    for site in &sites {
        json_of(
            client
                .post(format!("{base}/api/v1/sites?id={site}"))
                .bearer_auth(ADMIN)
                .json(&site_config())
                .send()
                .await
                .unwrap(),
        )
        .await;
    }

    // Posters, each on its own share of a site's readings, until the server dies.
    let acked: Arc<Mutex<Vec<String>>> = Arc::default();
    let refused = Arc::new(AtomicBool::new(false));
    let mut posters = Vec::new();
    for site in &sites {
        for p in 0..POSTERS_PER_SITE {
            let (client, base, token, site) =
                (client.clone(), base.clone(), engineer.clone(), site.clone());
            let (acked, refused) = (acked.clone(), refused.clone());
            posters.push(tokio::spawn(async move {
                let mut k = p as u64;
                loop {
                    let res = client
                        .post(format!("{base}/api/v1/sites/{site}/readings"))
                        .bearer_auth(&token)
                        .json(&reading(k, &site))
                        .timeout(Duration::from_secs(10))
                        .send()
                        .await;
                    match res {
                        Ok(r) if r.status() == 201 => {
                            // Acknowledged only once the whole answer has arrived.
                            if r.bytes().await.is_ok() {
                                acked.lock().await.push(format!("{site}-{k}"));
                            }
                        }
                        Ok(r) => panic!("reading {k} of {site}: {}", r.status()),
                        Err(_) => {
                            refused.store(true, Ordering::Relaxed);
                            return;
                        }
                    }
                    k += POSTERS_PER_SITE as u64;
                }
            }));
        }
    }

    // Kill once a good share of readings is in, while the posters keep posting.
    let began = Instant::now();
    while acked.lock().await.len() < 60 && began.elapsed() < Duration::from_secs(20) {
        tokio::time::sleep(Duration::from_millis(20)).await;
    }
    server.kill();
    for p in posters {
        p.await.unwrap();
    }
    let acked = acked.lock().await.clone();
    assert!(
        acked.len() >= 60,
        "only {} readings acknowledged before the kill",
        acked.len()
    );
    assert!(
        refused.load(Ordering::Relaxed),
        "the posters were still posting when the server was killed"
    );

    let server = Server::start(Path::new(BIN), &db, "127.0.0.1:0", ADMIN);
    let base = server.url("");
    let mut stored = HashSet::new();
    for site in &sites {
        let readings = json_of(
            client
                .get(format!("{base}/api/v1/sites/{site}/readings"))
                .bearer_auth(&engineer)
                .send()
                .await
                .unwrap(),
        )
        .await;
        let readings = readings.as_array().unwrap();
        stored.extend(
            readings
                .iter()
                .map(|r| r["client_id"].as_str().unwrap().to_string()),
        );
        // The reading and its prediction were committed together.
        let latest = readings.last().unwrap();
        let prediction = json_of(
            client
                .get(format!("{base}/api/v1/sites/{site}/prediction"))
                .bearer_auth(&engineer)
                .send()
                .await
                .unwrap(),
        )
        .await;
        assert_eq!(
            prediction["reading_id"], latest["id"],
            "{site}'s prediction"
        );
    }
    let missing: Vec<&String> = acked.iter().filter(|id| !stored.contains(*id)).collect();
    assert!(
        missing.is_empty(),
        "{} of {} acknowledged readings are lost: {missing:?}",
        missing.len(),
        acked.len()
    );

    // And the restarted server takes the next reading.
    let next = client
        .post(format!("{base}/api/v1/sites/{}/readings", sites[0]))
        .bearer_auth(&engineer)
        .json(&reading(1000, &sites[0]))
        .send()
        .await
        .unwrap();
    assert_eq!(next.status(), 201);
}
