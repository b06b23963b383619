//! Alert states and their signed webhooks, end to end: the service on port 0 with
//! its own SQLite file, and a receiver that verifies every signature.

use std::time::Duration;

use crate::helpers::receiver::{Receiver, Reply};
use crate::helpers::*;
use caisson_watch::config::Config;
use caisson_watch::domain::access::Role;
use caisson_watch::domain::alert::AlertEvent;
use caisson_watch::domain::alert::Alerts;
use caisson_watch::domain::alert::{AlertKind, Change};
use caisson_watch::domain::prediction::Prediction;
use caisson_watch::domain::reading::NewReading;
use caisson_watch::domain::webhook::DeliveryStatus;
use caisson_watch::domain::webhook::{Delivery, Webhook};
use caisson_watch::model::SiteConfig;
use reqwest::StatusCode;
use serde_json::{Value, json};

const SECRET: &str = "whsec_dGVzdC1zZWNyZXQtb2YtdGhlLXNpdGUtdGVzdC1zZWM=";
/// Long enough for a debug build on a busy machine.
const WAIT: Duration = Duration::from_secs(20);

/// A reading taken now, every chamber at `volume_m3`.
fn survey(depth_m: f64, volume_m3: f64, tilt_ns_deg: f64) -> NewReading {
    NewReading {
        tilt_ns_deg,
        tilt_ew_deg: 0.0,
        chambers: all_chambers(volume_m3),
        ..reading(hours_ago(0.0), depth_m)
    }
}

/// `SITE` with its alert limits changed by `limits`, and a receiver for all kinds.
async fn site_and_receiver(app: &TestApp, limits: impl FnOnce(&mut SiteConfig)) -> Receiver {
    let mut config = site_config();
    limits(&mut config);
    app.create_site_with(&config).await;
    let receiver = Receiver::start(SECRET).await;
    register(app, &receiver, None).await;
    receiver
}

async fn register(app: &TestApp, receiver: &Receiver, kinds: Option<Value>) -> Webhook {
    let mut body = json!({"url": receiver.url(), "secret": SECRET});
    if let Some(kinds) = kinds {
        body["kinds"] = kinds;
    }
    app.post(ADMIN, &webhooks_path(), &body)
        .await
        .expect(StatusCode::CREATED)
}

fn webhooks_path() -> String {
    format!("/api/v1/sites/{SITE}/webhooks")
}

/// Posts a reading; answers the K_s the service assessed at it.
async fn post(app: &TestApp, reading: &NewReading) -> f64 {
    app.record(reading).await.prediction.current.ks
}

fn events(got: &[AlertEvent]) -> Vec<(Change, AlertKind)> {
    got.iter().map(|e| (e.change, e.kind)).collect()
}

async fn accepted(receiver: &Receiver, n: usize) -> Vec<AlertEvent> {
    let bodies = receiver.accepted_at_least(n, WAIT).await;
    bodies
        .into_iter()
        .map(|b| serde_json::from_value(b).unwrap())
        .collect()
}

/// Newest first.
async fn deliveries(app: &TestApp) -> Vec<Delivery> {
    app.get(ADMIN, &format!("/api/v1/sites/{SITE}/deliveries"))
        .await
        .expect(StatusCode::OK)
}

/// The outbox is written with the reading, so once the readings are in, these are
/// all the events there will be.
async fn queued(app: &TestApp) -> Vec<(Change, AlertKind)> {
    let mut all = deliveries(app).await;
    all.reverse();
    all.iter().map(|d| (d.change, d.kind)).collect()
}

async fn alerts(app: &TestApp) -> Alerts {
    app.get(ADMIN, &format!("/api/v1/sites/{SITE}/alerts"))
        .await
        .expect(StatusCode::OK)
}

/// The newest delivery once `done` holds for it.
async fn newest_delivery_once(app: &TestApp, done: impl Fn(&Delivery) -> bool) -> Delivery {
    eventually(WAIT, "the newest delivery to get there", || async {
        deliveries(app).await.into_iter().next().filter(|d| done(d))
    })
    .await
}

const RAISED_KS: (Change, AlertKind) = (Change::Raised, AlertKind::KsHigh);
const CLEARED_KS: (Change, AlertKind) = (Change::Cleared, AlertKind::KsHigh);
const RAISED_TILT: (Change, AlertKind) = (Change::Raised, AlertKind::Tilt);

#[tokio::test]
async fn ks_hovering_at_the_limit_raises_once_and_clears_only_below_the_hysteresis() {
    let app = TestApp::start().await;
    let receiver = site_and_receiver(&app, |s| s.alerts.ks_high = 0.55).await;
    // Depths found with `caisson-watch simulate` at 100 m³ a chamber, where the
    // caisson is stuck and, with nothing more dug, the shift keeps the reading's K_s.
    let (above, in_band, below) = (0.55..10.0, 0.53..0.55, 0.0..0.53);
    for (depth, expect) in [
        (5.10, &above),
        (5.15, &in_band),
        (5.10, &above),
        (5.15, &in_band),
        (5.25, &below),
    ] {
        let ks = post(&app, &survey(depth, 100.0, 0.0)).await;
        assert!(
            expect.contains(&ks),
            "K_s {ks} at {depth} m, not in {expect:?}"
        );
    }
    assert_eq!(queued(&app).await, [RAISED_KS, CLEARED_KS]);
    let got = accepted(&receiver, 2).await;
    assert_eq!(events(&got), [RAISED_KS, CLEARED_KS]);
    let (raised, cleared) = (&got[0], &got[1]);
    assert_eq!(raised.site, SITE);
    assert_eq!(raised.limit, 0.55);
    assert!(raised.value >= 0.55 && cleared.value < 0.53);
    assert_eq!(raised.alert_id, cleared.alert_id);
    assert_ne!(raised.id, cleared.id);

    let alerts = alerts(&app).await;
    assert!(alerts.open.is_empty());
    assert_eq!(alerts.recent.len(), 1);
    assert_eq!(alerts.recent[0].kind, AlertKind::KsHigh);
    assert_eq!(alerts.recent[0].cleared_value, Some(cleared.value));
}

#[tokio::test]
async fn ks_high_is_raised_by_the_predicted_shift_before_the_reading_reaches_it() {
    let app = TestApp::start().await;
    let receiver = site_and_receiver(&app, |s| s.alerts.ks_high = 0.52).await;
    let ks = post(&app, &survey(5.0, 60.0, 0.0)).await;
    assert!(ks < 0.52, "{ks}");
    assert_eq!(queued(&app).await, []);
    // Digging 2 m³/h a chamber for the shift brings K_s to about 0.55.
    let rates: serde_json::Map<String, Value> = all_chambers(0.0)
        .into_iter()
        .map(|c| (c.id, json!(2.0)))
        .collect();
    let plan = json!({"steps": [{"hours": 12, "rates_m3_per_h": rates}]});
    let prediction: Prediction = app
        .put(ADMIN, &format!("/api/v1/sites/{SITE}/plan"), &plan)
        .await
        .expect(StatusCode::OK);
    let got = accepted(&receiver, 1).await;
    assert_eq!(events(&got), [RAISED_KS]);
    assert!(got[0].value >= 0.52);
    assert_eq!(got[0].reading_id, Some(prediction.reading_id));
}

#[tokio::test]
async fn tilt_is_raised_by_the_level_difference_across_the_diameter_and_cleared_when_level() {
    let app = TestApp::start().await;
    let receiver = site_and_receiver(&app, |_| {}).await;
    // 0.2° across 52.4 m is 0.18 m, above the default 0.10 m.
    for tilt in [0.2, 0.19, 0.01] {
        post(&app, &survey(5.0, 0.0, tilt)).await;
    }
    let cleared = (Change::Cleared, AlertKind::Tilt);
    assert_eq!(queued(&app).await, [RAISED_TILT, cleared]);
    let got = accepted(&receiver, 2).await;
    assert_eq!(events(&got), [RAISED_TILT, cleared]);
    let expected = 52.4 * 0.2_f64.to_radians().sin();
    assert!((got[0].value - expected).abs() < 0.01, "{}", got[0].value);
    assert_eq!(got[0].limit, 0.10);
}

#[tokio::test]
async fn a_predicted_sudden_sinking_is_raised_and_cleared_once_the_caisson_has_settled() {
    let app = TestApp::start().await;
    let receiver = site_and_receiver(&app, |_| {}).await;
    // At 3 m with nothing dug K_s is 1.11: it slips about 0.26 m at once.
    post(&app, &survey(3.0, 0.0, 0.0)).await;
    post(&app, &survey(3.26, 0.0, 0.0)).await;
    let expected = [
        (Change::Raised, AlertKind::SuddenSinking),
        (Change::Cleared, AlertKind::SuddenSinking),
    ];
    assert_eq!(queued(&app).await, expected);
    let got = accepted(&receiver, 2).await;
    assert_eq!(events(&got), expected);
    assert!(got[0].value >= 0.10 && got[1].value < 0.10);
}

#[tokio::test]
async fn a_silent_site_goes_stale_by_the_clock_and_its_next_reading_clears_it() {
    let app = TestApp::start_with(|c| c.alerts.stale_check_s = 0.2).await;
    // Stale after 1.8 s without a reading.
    let receiver = site_and_receiver(&app, |s| s.alerts.stale_after_h = 0.0005).await;
    post(&app, &survey(5.0, 0.0, 0.0)).await;
    let got = accepted(&receiver, 1).await;
    assert_eq!(events(&got), [(Change::Raised, AlertKind::Stale)]);
    assert!(got[0].value >= 0.0005);
    assert_eq!(alerts(&app).await.open[0].kind, AlertKind::Stale);

    post(&app, &survey(5.0, 0.0, 0.0)).await;
    let got = accepted(&receiver, 2).await;
    assert_eq!(events(&got[1..]), [(Change::Cleared, AlertKind::Stale)]);
}

/// A fast retry schedule, so that retries take moments, not minutes.
fn fast_retries(waits_s: &[f64]) -> impl FnOnce(&mut Config) {
    let waits = waits_s.to_vec();
    move |c| c.alerts.webhook_retry_s = waits
}

#[tokio::test]
async fn a_receiver_that_fails_twice_still_gets_the_alert() {
    let app = TestApp::start_with(fast_retries(&[0.2, 0.2, 0.2])).await;
    let receiver = site_and_receiver(&app, |_| {}).await;
    receiver.script([Reply::Status(500), Reply::Status(503)]);
    post(&app, &survey(5.0, 0.0, 0.2)).await;
    let got = accepted(&receiver, 1).await;
    assert_eq!(events(&got), [RAISED_TILT]);
    let tries = receiver.received();
    assert_eq!(tries.len(), 3);
    assert!(tries.iter().all(|t| t.webhook_id == got[0].id));

    let delivery = newest_delivery_once(&app, |d| d.status == DeliveryStatus::Delivered).await;
    let codes: Vec<Option<u16>> = delivery.attempts.iter().map(|a| a.status_code).collect();
    assert_eq!(codes, [Some(500), Some(503), Some(204)]);
}

#[tokio::test]
async fn a_receiver_asking_to_retry_after_a_second_is_not_tried_sooner() {
    let app = TestApp::start_with(fast_retries(&[0.1])).await;
    let receiver = site_and_receiver(&app, |_| {}).await;
    receiver.script([Reply::RetryAfter(429, 1)]);
    post(&app, &survey(5.0, 0.0, 0.2)).await;
    accepted(&receiver, 1).await;
    let tries = receiver.received();
    assert_eq!(tries.len(), 2);
    let gap = tries[1].at - tries[0].at;
    assert!(gap >= Duration::from_millis(950), "{gap:?}");
}

#[tokio::test]
async fn a_receiver_that_does_not_answer_in_time_is_tried_again() {
    let app = TestApp::start_with(|c| {
        c.alerts.webhook_timeout_s = 0.3;
        c.alerts.webhook_retry_s = vec![0.1];
    })
    .await;
    let receiver = site_and_receiver(&app, |_| {}).await;
    receiver.script([Reply::Slow(Duration::from_secs(2))]);
    post(&app, &survey(5.0, 0.0, 0.2)).await;
    let delivery = newest_delivery_once(&app, |d| d.status == DeliveryStatus::Delivered).await;
    let [timed_out, answered] = &delivery.attempts[..] else {
        panic!("{:?}", delivery.attempts);
    };
    assert_eq!(timed_out.status_code, None);
    let error = timed_out.error.as_deref().unwrap();
    assert!(error.contains("no answer within 0.3 s"), "{error}");
    assert_eq!(answered.status_code, Some(204));
}

#[tokio::test]
async fn a_receiver_that_always_fails_is_marked_failed_after_the_last_try() {
    let app = TestApp::start_with(fast_retries(&[0.1, 0.1])).await;
    let receiver = site_and_receiver(&app, |_| {}).await;
    receiver.script([Reply::Status(500); 5]);
    post(&app, &survey(5.0, 0.0, 0.2)).await;
    let delivery = newest_delivery_once(&app, |d| d.status == DeliveryStatus::Failed).await;
    assert_eq!(delivery.attempts.len(), 3);
    assert_eq!(delivery.next_attempt_at, None);
    let finished = delivery.finished_at.expect("finished, failed for good");
    assert!(finished >= delivery.attempts[2].at, "after its last try");
    assert_eq!(receiver.received().len(), 3);
}

#[tokio::test]
async fn a_webhook_gets_only_the_kinds_it_asked_for() {
    let app = TestApp::start().await;
    let everything = site_and_receiver(&app, |_| {}).await;
    let tilt_only = Receiver::start(SECRET).await;
    let webhook = register(&app, &tilt_only, Some(json!(["tilt"]))).await;
    assert_eq!(webhook.kinds, Some(vec![AlertKind::Tilt]));
    // Tilted and about to slip: tilt and sudden_sinking at once.
    post(&app, &survey(3.0, 0.0, 0.2)).await;
    let mut all = events(&accepted(&everything, 2).await);
    all.sort();
    assert_eq!(
        all,
        [(Change::Raised, AlertKind::SuddenSinking), RAISED_TILT]
    );
    assert_eq!(events(&accepted(&tilt_only, 1).await), [RAISED_TILT]);
    assert_eq!(deliveries(&app).await.len(), 3);
}

#[tokio::test]
async fn webhook_urls_must_be_http_or_https_without_credentials() {
    let app = TestApp::start().await;
    app.create_site().await;
    for (body, field) in [
        (
            json!({"url": "ftp://example.com/hook", "secret": SECRET}),
            "url",
        ),
        (
            json!({"url": "https://user:pw@example.com/hook", "secret": SECRET}),
            "url",
        ),
        (
            json!({"url": "https://token@example.com/hook", "secret": SECRET}),
            "url",
        ),
        (json!({"url": "example.com/hook", "secret": SECRET}), "url"),
        (
            json!({"url": "https://example.com/hook", "secret": ""}),
            "secret",
        ),
        (
            json!({"url": "https://example.com/hook", "secret": SECRET, "kinds": []}),
            "kinds",
        ),
        (
            json!({"url": "https://example.com/hook", "secret": SECRET, "kinds": ["spin"]}),
            "kinds[0]",
        ),
    ] {
        let error = app
            .post(ADMIN, &webhooks_path(), &body)
            .await
            .error(StatusCode::UNPROCESSABLE_ENTITY);
        assert_eq!(error.field.as_deref(), Some(field), "{body}: {error:?}");
    }
    let listed: Vec<Webhook> = app
        .get(ADMIN, &webhooks_path())
        .await
        .expect(StatusCode::OK);
    assert!(listed.is_empty());
}

#[tokio::test]
async fn webhooks_are_for_admins_and_alerts_and_deliveries_for_every_role() {
    let app = TestApp::start().await;
    app.create_site().await;
    let viewer = app.token(Role::Viewer).await;
    let engineer = app.token(Role::Engineer).await;
    let body = json!({"url": "https://example.com/hook", "secret": SECRET});
    let refused = app.post(&engineer, &webhooks_path(), &body).await;
    assert_eq!(refused.error(StatusCode::FORBIDDEN).code, "forbidden");
    let refused = app.get(&viewer, &webhooks_path()).await;
    assert_eq!(refused.error(StatusCode::FORBIDDEN).code, "forbidden");
    let refused = app.get("nope", &webhooks_path()).await;
    assert_eq!(refused.error(StatusCode::UNAUTHORIZED).code, "unauthorized");
    let _: Alerts = app
        .get(&viewer, &format!("/api/v1/sites/{SITE}/alerts"))
        .await
        .expect(StatusCode::OK);
    let _: Vec<Delivery> = app
        .get(&viewer, &format!("/api/v1/sites/{SITE}/deliveries"))
        .await
        .expect(StatusCode::OK);
    let missing = app.get(ADMIN, "/api/v1/sites/nowhere/alerts").await;
    assert_eq!(missing.error(StatusCode::NOT_FOUND).code, "not_found");
}

#[tokio::test]
async fn a_deleted_webhook_is_no_longer_listed_nor_sent_to() {
    let app = TestApp::start_with(fast_retries(&[30.0])).await;
    let receiver = site_and_receiver(&app, |_| {}).await;
    let listed: Vec<Webhook> = app
        .get(ADMIN, &webhooks_path())
        .await
        .expect(StatusCode::OK);
    let path = format!("{}/{}", webhooks_path(), listed[0].id);
    // Fails once, so that the delivery is still pending when the webhook goes.
    receiver.script([Reply::Status(500)]);
    post(&app, &survey(5.0, 0.0, 0.2)).await;
    newest_delivery_once(&app, |d| !d.attempts.is_empty()).await;
    let deleted = app.delete(ADMIN, &path).await;
    assert_eq!(deleted.status, StatusCode::NO_CONTENT);
    let again = app.delete(ADMIN, &path).await;
    assert_eq!(again.error(StatusCode::NOT_FOUND).code, "not_found");
    let listed: Vec<Webhook> = app
        .get(ADMIN, &webhooks_path())
        .await
        .expect(StatusCode::OK);
    assert!(listed.is_empty());
    assert_eq!(deliveries(&app).await[0].status, DeliveryStatus::Cancelled);
    post(&app, &survey(5.0, 0.0, 0.0)).await;
    assert_eq!(deliveries(&app).await.len(), 1, "the clear went nowhere");
}

#[tokio::test]
async fn the_openapi_document_describes_alerts_webhooks_and_deliveries() {
    let app = TestApp::start().await;
    let doc: Value = app
        .get(ADMIN, "/api/v1/openapi.json")
        .await
        .expect(StatusCode::OK);
    for path in [
        "/api/v1/sites/{site}/alerts",
        "/api/v1/sites/{site}/webhooks",
        "/api/v1/sites/{site}/webhooks/{id}",
        "/api/v1/sites/{site}/deliveries",
    ] {
        assert!(
            doc["paths"][path].is_object(),
            "{path} is not in the document"
        );
    }
}
