//! The real binary killed with SIGKILL in the middle of a load of readings that
//! raise and clear alerts, while the webhook receiver refuses them, then restarted
//! on the same database: every reading that was answered 201 is there, each with
//! the prediction it led to, and every alert event on record reaches the receiver,
//! signed, those still pending at the kill included.

use std::collections::{HashMap, HashSet};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use crate::helpers::eventually;
use crate::helpers::processes::{
    NO_DEMO, engineer_token, get, load_reading, serve_retrying_fast, site_with_webhook,
};
use crate::helpers::receiver::{Received, Receiver, Reply};
use caisson_watch::domain::alert::AlertEvent;
use caisson_watch::domain::alert::Alerts;
use caisson_watch::domain::alert::Change;
use caisson_watch::domain::webhook::Delivery;
use caisson_watch::domain::webhook::DeliveryStatus;
use serde_json::Value;
use tokio::sync::Mutex;

const ADMIN: &str = "crash-admin-token";
const SECRET: &str = "whsec_Y3Jhc2gtdGVzdC1jcmFzaC10ZXN0LWNyYXNoLXRlc3Q=";
const SITES: usize = 4;
const POSTERS_PER_SITE: usize = 2;
/// Alert events the receiver takes before it starts refusing them all, and events
/// it must have refused (and not taken) by the kill.
const ACCEPTED_BEFORE_REFUSING: usize = 8;
const REFUSED_BEFORE_KILL: usize = 8;
/// Deliveries the receiver holds unanswered at the kill, and for how long it holds.
const IN_FLIGHT_AT_KILL: usize = 2;
const HOLD: Duration = Duration::from_secs(5);
/// Long enough for a debug build on a busy machine.
const WAIT: Duration = Duration::from_secs(20);

/// The `webhook-id`s the receiver answered with a 2xx at least once.
fn accepted(got: &[Received]) -> HashSet<String> {
    got.iter()
        .filter(|r| (200..300).contains(&r.answered))
        .map(|r| r.webhook_id.clone())
        .collect()
}

/// The `webhook-id`s the receiver got but only ever refused.
fn only_refused(got: &[Received]) -> HashSet<String> {
    let accepted = accepted(got);
    got.iter()
        .map(|r| r.webhook_id.clone())
        .filter(|id| !accepted.contains(id))
        .collect()
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn every_acknowledged_reading_and_every_queued_alert_survive_a_sigkill_in_the_middle_of_the_load()
 {
    let dir = tempfile::tempdir().unwrap();
    let db = dir.path().join("crash.db");
    let receiver = Receiver::start(SECRET).await;
    let mut server = serve_retrying_fast(&db, ADMIN, &[NO_DEMO]);
    let client = reqwest::Client::new();
    let base = server.url("");
    let engineer = engineer_token(&client, &base, ADMIN).await;
    let sites: Vec<String> = (0..SITES).map(|i| format!("crash-{i}")).collect();
    for site in &sites {
        site_with_webhook(&client, &base, ADMIN, site, &receiver.url(), SECRET).await;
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
                        .json(&load_reading(k, &site))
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

    // The receiver takes the first alerts; then it refuses every one, then holds
    // every one unanswered, so that at the kill some are pending after refused
    // tries and some tries are in flight; all while the posters keep posting.
    let deadline = Instant::now() + WAIT;
    let until = async |readings: usize, enough: &dyn Fn() -> bool| {
        while (acked.lock().await.len() < readings || !enough()) && Instant::now() < deadline {
            tokio::time::sleep(Duration::from_millis(20)).await;
        }
    };
    until(20, &|| {
        accepted(&receiver.received()).len() >= ACCEPTED_BEFORE_REFUSING
    })
    .await;
    receiver.otherwise(Reply::Status(500));
    until(40, &|| {
        only_refused(&receiver.received()).len() >= REFUSED_BEFORE_KILL
    })
    .await;
    receiver.otherwise(Reply::Slow(HOLD));
    until(60, &|| receiver.holding() >= IN_FLIGHT_AT_KILL).await;
    let in_flight_at_kill = receiver.holding();
    server.kill();
    let killed = Instant::now();
    let killed_at = chrono::Utc::now();
    let before_kill = receiver.received();
    receiver.otherwise(Reply::Status(204));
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
    let accepted_before_kill = accepted(&before_kill);
    let refused_before_kill = only_refused(&before_kill);
    assert!(
        accepted_before_kill.len() >= ACCEPTED_BEFORE_REFUSING
            && refused_before_kill.len() >= REFUSED_BEFORE_KILL
            && in_flight_at_kill >= IN_FLIGHT_AT_KILL,
        "the load raised and cleared too few alerts to test: {} delivered before the \
         receiver refused them, {} refused by the kill, {in_flight_at_kill} in flight at it",
        accepted_before_kill.len(),
        refused_before_kill.len(),
    );

    let server = serve_retrying_fast(&db, ADMIN, &[NO_DEMO]);
    let restarted_at = Instant::now();
    let base = server.url("");
    let mut stored = HashSet::new();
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
        // The reading and its prediction were committed together.
        let latest = readings.last().unwrap();
        let prediction: Value = get(
            &client,
            format!("{base}/api/v1/sites/{site}/prediction"),
            &engineer,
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

    // The alert events on record, as the deliveries to each site's one webhook; the
    // alerts list says how many there must be: one per raise and one per clear.
    let mut on_record: Vec<Delivery> = Vec::new();
    for site in &sites {
        let deliveries: Vec<Delivery> = get(
            &client,
            format!("{base}/api/v1/sites/{site}/deliveries?limit=1000"),
            &engineer,
        )
        .await;
        let alerts: Alerts = get(
            &client,
            format!("{base}/api/v1/sites/{site}/alerts?limit=1000"),
            &engineer,
        )
        .await;
        assert!(deliveries.len() < 1000 && alerts.recent.len() < 1000);
        assert_eq!(
            deliveries.len(),
            alerts.open.len() + 2 * alerts.recent.len(),
            "{site}: an event for every raise and every clear"
        );
        on_record.extend(deliveries);
    }
    let queued_before_kill = on_record
        .iter()
        .filter(|d| d.created_at < killed_at)
        .count();
    let queued_last_second = on_record
        .iter()
        .filter(|d| d.created_at > killed_at - chrono::TimeDelta::seconds(1))
        .count();
    let cleared = on_record
        .iter()
        .filter(|d| d.change == Change::Cleared)
        .count();
    assert!(cleared > 0, "no alert was cleared under the load");
    let ids: HashSet<&str> = on_record.iter().map(|d| d.event_id.as_str()).collect();
    let lost: Vec<&String> = before_kill
        .iter()
        .map(|r| &r.webhook_id)
        .filter(|id| !ids.contains(id.as_str()))
        .collect();
    assert!(
        lost.is_empty(),
        "alert events the receiver got before the kill are not on record: {lost:?}"
    );

    // Every one arrives, signed (the receiver checks each signature): taken before
    // the kill, or sent by the restarted server. At least once: one held in flight
    // at the kill, or taken just before it with no time for the server to record
    // so, comes again under the same `webhook-id`, which is what receivers
    // deduplicate by; so a duplicate is no failure.
    let deadline = Instant::now() + WAIT;
    let got = loop {
        let got = receiver.received();
        let since_kill: Vec<Received> = got.iter().filter(|r| r.at > killed).cloned().collect();
        let delivered_since = accepted(&since_kill);
        let missing: Vec<(&str, DeliveryStatus)> = on_record
            .iter()
            .filter(|d| {
                !accepted_before_kill.contains(&d.event_id)
                    && !delivered_since.contains(&d.event_id)
            })
            .map(|d| (d.event_id.as_str(), d.status))
            .collect();
        if missing.is_empty() {
            break got;
        }
        assert!(
            Instant::now() < deadline,
            "{} of {} queued alert events never arrived (status at the restart): {missing:?}",
            missing.len(),
            on_record.len()
        );
        tokio::time::sleep(Duration::from_millis(50)).await;
    };
    let redelivered_in = restarted_at.elapsed();
    // Whatever arrived is an event on record, as recorded.
    let by_id: HashMap<&str, &Delivery> =
        on_record.iter().map(|d| (d.event_id.as_str(), d)).collect();
    for r in &got {
        let event: AlertEvent = serde_json::from_value(r.body.clone()).unwrap();
        assert_eq!(event.id, r.webhook_id, "the payload's id is the webhook-id");
        let d = by_id
            .get(event.id.as_str())
            .unwrap_or_else(|| panic!("{} arrived but is not on record", event.id));
        assert_eq!(
            (event.change, event.kind, event.alert_id),
            (d.change, d.kind, d.alert_id),
            "{} as sent and as on record",
            event.id
        );
    }
    let after_restart = on_record
        .iter()
        .filter(|d| !accepted_before_kill.contains(&d.event_id))
        .count();
    assert!(
        after_restart >= REFUSED_BEFORE_KILL,
        "only {after_restart} alert events were delivered after the restart alone"
    );
    let taken = got
        .iter()
        .filter(|r| (200..300).contains(&r.answered))
        .count();
    eprintln!(
        "{} readings acknowledged; {} alert events on record ({cleared} clears), \
         {queued_before_kill} queued before the kill ({queued_last_second} in its last \
         second); {} delivered before it, \
         {after_restart} only after the restart ({} refused before the kill, \
         {in_flight_at_kill} tries in flight at it), all {redelivered_in:?} after it \
         started; {} duplicates",
        acked.len(),
        on_record.len(),
        accepted_before_kill.len(),
        refused_before_kill.len(),
        taken - accepted(&got).len()
    );

    // And the restarted server knows they were delivered.
    eventually(WAIT, "every delivery marked delivered", || async {
        for site in &sites {
            let deliveries: Vec<Delivery> = get(
                &client,
                format!("{base}/api/v1/sites/{site}/deliveries?limit=1000"),
                &engineer,
            )
            .await;
            if deliveries
                .iter()
                .any(|d| d.status != DeliveryStatus::Delivered)
            {
                return None;
            }
        }
        Some(())
    })
    .await;

    // And the restarted server takes the next reading.
    let next = client
        .post(format!("{base}/api/v1/sites/{}/readings", sites[0]))
        .bearer_auth(&engineer)
        .json(&load_reading(1000, &sites[0]))
        .send()
        .await
        .unwrap();
    assert_eq!(next.status(), 201);
}
