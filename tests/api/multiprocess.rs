//! Three real `caisson-watch serve` processes on one PostgreSQL database (API.md,
//! "Backup, PostgreSQL, copying"): readings posted to each in turn, each polled
//! from another process, one process SIGKILLed in the middle of the load while
//! webhook tries are in its hands; then every reading answered 201 is stored, and
//! every alert event on record reaches the receiver, signed, under its
//! `webhook-id`, never twice while the process that sent it lived.
//!
//! Runs where a PostgreSQL cluster is given (`CAISSON_WATCH_TEST_PG`; `.ci/run`
//! always gives one); elsewhere it is ignored, saying so.

use std::collections::{HashMap, HashSet};
use std::path::Path;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use caisson_watch::domain::webhook::{Delivery, DeliveryStatus};
use serde_json::Value;
use tokio::sync::Mutex;

use crate::helpers::binary::Server;
use crate::helpers::processes::{
    engineer_token, get, load_reading, serve_retrying_fast, site_with_webhook,
};
use crate::helpers::receiver::{Receiver, Reply};
use crate::helpers::{TEST_PG, fresh_pg_database, test_pg};

const ADMIN: &str = "multiprocess-admin-token";
const SECRET: &str = "whsec_bXVsdGlwcm9jZXNzLXRlc3QtbXVsdGlwcm9jZXNzLXQ=";
const PROCESSES: usize = 3;
const SITES: usize = 3;
/// The process killed.
const KILLED: usize = 2;
/// API.md: a reading posted to one is in the prediction polled from another
/// within this.
const FRESH: Duration = Duration::from_secs(1);
/// Webhook tries the receiver holds unanswered at the kill, and how long it holds.
const IN_FLIGHT_AT_KILL: usize = 2;
const HOLD: Duration = Duration::from_secs(3);
/// A killed process's claims expire after 15 s; then they are retried.
const WAIT: Duration = Duration::from_secs(90);

/// The name the webhook worker of `server` gives its claims (its start's log line).
fn claimant_of(server: &Server) -> String {
    let logs = server.log_text();
    logs.lines()
        .filter_map(|line| serde_json::from_str::<Value>(line).ok())
        .find_map(|v| Some(v["fields"]["claimant"].as_str()?.to_string()))
        .unwrap_or_else(|| panic!("no claimant in the logs:\n{logs}"))
}

/// What a poster saw of one reading.
struct Acked {
    client_id: String,
    /// How long until another process's poll had it (`None`: not polled, that
    /// process being the killed one).
    seen_after: Option<Duration>,
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
#[ignore = "needs a PostgreSQL cluster in CAISSON_WATCH_TEST_PG: .ci/run's PostgreSQL pass runs it"]
async fn three_processes_on_one_database_share_readings_polls_and_alerts_and_survive_a_sigkill() {
    let cluster = test_pg().unwrap_or_else(|| panic!("{TEST_PG} names no PostgreSQL cluster"));
    let db = fresh_pg_database(&cluster).await;
    let receiver = Receiver::start(SECRET).await;
    // The first one migrates and seeds the demo; the others find it done.
    let mut servers: Vec<Server> = (0..PROCESSES)
        .map(|_| serve_retrying_fast(Path::new(&db), ADMIN, &[]))
        .collect();
    let bases: Vec<String> = servers.iter().map(|s| s.url("")).collect();
    let client = reqwest::Client::new();
    let engineer = engineer_token(&client, &bases[0], ADMIN).await;
    let sites: Vec<String> = (0..SITES).map(|i| format!("multi-{i}")).collect();
    for (i, site) in sites.iter().enumerate() {
        // Each made on another process.
        let base = &bases[i % PROCESSES];
        site_with_webhook(&client, base, ADMIN, site, &receiver.url(), SECRET).await;
    }

    // One poster per site, so its readings are in `taken_at` order and the
    // prediction is of the last one posted; reading k goes to process k mod 3,
    // then another process is polled until its prediction is of that reading.
    let acked: Arc<Mutex<Vec<Acked>>> = Arc::default();
    let killed = Arc::new(AtomicBool::new(false));
    let stop = Arc::new(AtomicBool::new(false));
    let mut posters = Vec::new();
    for (s, site) in sites.iter().enumerate() {
        let (client, bases, token, site) = (
            client.clone(),
            bases.clone(),
            engineer.clone(),
            site.clone(),
        );
        let (acked, killed, stop) = (acked.clone(), killed.clone(), stop.clone());
        posters.push(tokio::spawn(async move {
            let alive = |p: usize| !(killed.load(Ordering::SeqCst) && p == KILLED);
            let mut k = 0u64;
            while !stop.load(Ordering::SeqCst) {
                let to = (k as usize + s) % PROCESSES;
                if !alive(to) {
                    k += 1;
                    continue;
                }
                let res = client
                    .post(format!("{}/api/v1/sites/{site}/readings", bases[to]))
                    .bearer_auth(&token)
                    .json(&load_reading(k, &site))
                    .timeout(Duration::from_secs(10))
                    .send()
                    .await;
                let answer = match res {
                    Ok(r) if r.status() == 201 => r.json::<Value>().await.ok(),
                    Ok(r) => panic!("reading {k} of {site}: {}", r.status()),
                    // The killed process's connection, cut.
                    Err(_) => None,
                };
                if let Some(answer) = answer {
                    let id = answer["reading"]["id"].as_i64().unwrap();
                    let from = (to + 1) % PROCESSES;
                    let seen_after = if alive(from) {
                        let posted = Instant::now();
                        let path = format!("{}/api/v1/sites/{site}/prediction", bases[from]);
                        loop {
                            let polled: Option<Value> =
                                match client.get(&path).bearer_auth(&token).send().await {
                                    Ok(r) if r.status() == 200 => r.json().await.ok(),
                                    _ => None,
                                };
                            let of = polled.and_then(|p| p["reading_id"].as_i64());
                            if of.is_some_and(|of| of >= id) || !alive(from) {
                                break;
                            }
                            tokio::time::sleep(Duration::from_millis(20)).await;
                        }
                        alive(from).then(|| posted.elapsed())
                    } else {
                        None
                    };
                    acked.lock().await.push(Acked {
                        client_id: format!("{site}-{k}"),
                        seen_after,
                    });
                }
                k += 1;
            }
        }));
    }

    let until = async |n: usize, more: &dyn Fn() -> bool| {
        let deadline = Instant::now() + WAIT;
        while (acked.lock().await.len() < n || !more()) && Instant::now() < deadline {
            tokio::time::sleep(Duration::from_millis(20)).await;
        }
    };
    until(30, &|| receiver.received().len() >= 6).await;
    // Tries held unanswered, some of them by the process about to be killed.
    receiver.otherwise(Reply::Slow(HOLD));
    until(45, &|| receiver.holding() >= IN_FLIGHT_AT_KILL).await;
    // And the kill comes while the process to be killed holds a claim.
    let claimant = claimant_of(&servers[KILLED]);
    let pg = sqlx::PgPool::connect(&db).await.unwrap();
    let held_by_killed = async || -> Vec<String> {
        sqlx::query_scalar(
            "SELECT event_id FROM deliveries WHERE claim_id = $1 AND status = 'pending'",
        )
        .bind(&claimant)
        .fetch_all(&pg)
        .await
        .unwrap()
    };
    let deadline = Instant::now() + WAIT;
    let held = loop {
        let held = held_by_killed().await;
        if !held.is_empty() || Instant::now() > deadline {
            break held;
        }
        tokio::time::sleep(Duration::from_millis(5)).await;
    };
    assert!(
        !held.is_empty(),
        "the process to kill never held a delivery"
    );
    killed.store(true, Ordering::SeqCst);
    servers[KILLED].kill();
    let killed_at = Instant::now();
    receiver.otherwise(Reply::Status(204));
    let acked_at_kill = acked.lock().await.len();
    until(acked_at_kill + 30, &|| true).await;
    stop.store(true, Ordering::SeqCst);
    for p in posters {
        p.await.unwrap();
    }
    let acked = acked.lock().await;
    assert!(
        acked.len() >= acked_at_kill + 30 && acked_at_kill >= 45,
        "too few readings to test: {acked_at_kill} before the kill, {} in all",
        acked.len()
    );
    let slowest = acked.iter().filter_map(|a| a.seen_after).max().unwrap();
    assert!(
        slowest <= FRESH,
        "a reading took {slowest:?} to be polled from another process"
    );

    let base = &bases[0];
    let mut stored = HashSet::new();
    let mut on_record: Vec<Delivery> = Vec::new();
    for site in &sites {
        let readings: Vec<Value> = get(
            &client,
            format!("{base}/api/v1/sites/{site}/readings"),
            &engineer,
        )
        .await;
        stored.extend(
            readings
                .iter()
                .map(|r| r["client_id"].as_str().unwrap().to_string()),
        );
        let deliveries: Vec<Delivery> = get(
            &client,
            format!("{base}/api/v1/sites/{site}/deliveries?limit=1000"),
            &engineer,
        )
        .await;
        on_record.extend(deliveries);
    }
    let missing: Vec<&str> = acked
        .iter()
        .map(|a| a.client_id.as_str())
        .filter(|id| !stored.contains(*id))
        .collect();
    assert!(
        missing.is_empty(),
        "acknowledged but not stored: {missing:?}"
    );
    assert!(
        on_record.len() >= 10,
        "only {} alert events",
        on_record.len()
    );

    // Every event on record arrives, signed (the receiver checks), and the
    // survivors record it delivered: those the killed process held too, once its
    // claims have expired.
    let deadline = Instant::now() + WAIT;
    loop {
        let accepted: HashSet<String> = receiver
            .received()
            .into_iter()
            .filter(|r| (200..300).contains(&r.answered))
            .map(|r| r.webhook_id)
            .collect();
        let mut undelivered = Vec::new();
        for site in &sites {
            let deliveries: Vec<Delivery> = get(
                &client,
                format!("{base}/api/v1/sites/{site}/deliveries?limit=1000"),
                &engineer,
            )
            .await;
            undelivered.extend(deliveries.into_iter().filter(|d| {
                d.status != DeliveryStatus::Delivered || !accepted.contains(&d.event_id)
            }));
        }
        if undelivered.is_empty() {
            break;
        }
        assert!(
            Instant::now() < deadline,
            "{} alert events not delivered: {:?}",
            undelivered.len(),
            undelivered
                .iter()
                .map(|d| (&d.event_id, d.status))
                .collect::<Vec<_>>()
        );
        tokio::time::sleep(Duration::from_millis(200)).await;
    }

    // What the killed process held was sent by another after its claims expired.
    let accepted_after_kill: HashSet<String> = receiver
        .received()
        .into_iter()
        .filter(|r| r.at > killed_at && (200..300).contains(&r.answered))
        .map(|r| r.webhook_id)
        .collect();
    assert!(
        held.iter().all(|id| accepted_after_kill.contains(id)),
        "held by the killed process: {held:?}"
    );

    // Twice only across the kill: a try the killed process had sent (or held)
    // and not recorded is another process's to send again; among live processes
    // each event is sent once.
    let mut arrivals: HashMap<String, (usize, usize)> = HashMap::new();
    let got = receiver.received();
    for r in got.iter().filter(|r| (200..300).contains(&r.answered)) {
        let (before, after) = arrivals.entry(r.webhook_id.clone()).or_default();
        if r.at < killed_at {
            *before += 1;
        } else {
            *after += 1;
        }
    }
    let twice: Vec<_> = arrivals
        .iter()
        .filter(|(_, (before, after))| *before > 1 || *after > 1)
        .collect();
    assert!(
        twice.is_empty(),
        "sent twice among live processes: {twice:?}"
    );
    let ids: HashSet<&str> = on_record.iter().map(|d| d.event_id.as_str()).collect();
    assert!(
        got.iter().all(|r| ids.contains(r.webhook_id.as_str())),
        "the receiver got an event that is not on record"
    );
    eprintln!(
        "{} readings acknowledged ({acked_at_kill} before the kill), slowest seen from \
         another process after {slowest:?}; {} alert events, {} held by the killed \
         process, {} sent again after the kill",
        acked.len(),
        on_record.len(),
        held.len(),
        arrivals.values().filter(|(b, a)| *b > 0 && *a > 0).count()
    );
    for (i, s) in servers.iter_mut().enumerate() {
        if i != KILLED {
            assert!(s.stop().success(), "a survivor stops gracefully");
        }
    }
}
