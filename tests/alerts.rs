//! Alert states and their signed webhooks, end to end: the service on port 0 with
//! its own SQLite file, and a receiver that verifies every signature.

mod common;

use std::time::Duration;

use chrono::Utc;
use common::receiver::{Receiver, Reply};
use common::{TestApp, sb_site};
use reqwest::{Method, StatusCode};
use serde_json::{Value, json};

const SECRET: &str = "whsec_test-secret-of-the-site";
const SITE: &str = "east-shaft";
/// Long enough for a debug build on a busy machine.
const WAIT: Duration = Duration::from_secs(20);

/// The SB site with these alert limits.
fn site_with(alerts: Value) -> Value {
    let mut site = sb_site();
    site["alerts"] = alerts;
    site
}

/// A reading taken now, every chamber at `volume_m3`.
fn reading(depth_m: f64, volume_m3: f64, tilt_ns_deg: f64) -> Value {
    let chambers: Vec<Value> = sb_site()["chambers"]
        .as_array()
        .unwrap()
        .iter()
        .map(|c| json!({"id": c["id"], "excavated_m3": volume_m3}))
        .collect();
    json!({"taken_at": Utc::now().to_rfc3339(), "depth_m": depth_m,
           "tilt_ns_deg": tilt_ns_deg, "tilt_ew_deg": 0.0, "chambers": chambers})
}

/// The app with `alerts` limits on `SITE` and a receiver registered for it.
async fn site_and_receiver(app: &TestApp, alerts: Value) -> Receiver {
    app.create_site(SITE, &site_with(alerts)).await;
    let receiver = Receiver::start(SECRET).await;
    register(app, &receiver, None).await;
    receiver
}

async fn register(app: &TestApp, receiver: &Receiver, kinds: Option<Value>) -> String {
    let mut body = json!({"url": receiver.url(), "secret": SECRET});
    if let Some(kinds) = kinds {
        body["kinds"] = kinds;
    }
    let path = format!("/sites/{SITE}/webhooks");
    let created = app.post(&path, &body, StatusCode::CREATED).await;
    created["id"].as_str().unwrap().to_string()
}

/// Posts a reading; answers the K_s the service assessed at it.
async fn post_reading(app: &TestApp, reading: &Value) -> f64 {
    let path = format!("/sites/{SITE}/readings");
    let recorded = app.post(&path, reading, StatusCode::CREATED).await;
    recorded["prediction"]["current"]["ks"].as_f64().unwrap()
}

/// `(type, kind)` of each event.
fn events(bodies: &[Value]) -> Vec<(String, String)> {
    bodies
        .iter()
        .map(|b| (b["type"].as_str().unwrap().into(), b["kind"].as_str().unwrap().into()))
        .collect()
}

fn event(change: &str, kind: &str) -> (String, String) {
    (change.into(), kind.into())
}

async fn deliveries(app: &TestApp) -> Vec<Value> {
    let list = app.get(&format!("/sites/{SITE}/deliveries")).await;
    list.as_array().unwrap().clone()
}

/// The outbox is written with the reading, so once the readings are in, these are
/// all the events there will be.
async fn queued_events(app: &TestApp) -> Vec<(String, String)> {
    let mut all = deliveries(app).await;
    all.reverse();
    all.iter()
        .map(|d| event(d["type"].as_str().unwrap(), d["kind"].as_str().unwrap()))
        .collect()
}

#[tokio::test]
async fn ks_hovering_at_the_limit_raises_once_and_clears_only_below_the_hysteresis() {
    let app = TestApp::start().await;
    let receiver = site_and_receiver(&app, json!({"ks_high": 0.55})).await;
    // Depths found with `caisson-watch simulate` at 100 m³ a chamber, stuck (no
    // digging planned, so the shift keeps the reading's K_s).
    for (depth, expect) in [
        (5.10, "at or above 0.55: raised"),
        (5.15, "in 0.53..0.55: holds"),
        (5.10, "above again: still the same state"),
        (5.15, "holds"),
        (5.25, "below 0.53: cleared"),
    ] {
        let ks = post_reading(&app, &reading(depth, 100.0, 0.0)).await;
        let in_band = (0.53..0.55).contains(&ks);
        match expect.split(':').next().unwrap() {
            "at or above 0.55" | "above again" => assert!(ks >= 0.55, "{ks} {expect}"),
            "in 0.53..0.55" | "holds" => assert!(in_band, "{ks} {expect}"),
            _ => assert!(ks < 0.53, "{ks} {expect}"),
        }
    }
    let expected = [event("alert.raised", "ks_high"), event("alert.cleared", "ks_high")];
    assert_eq!(queued_events(&app).await, expected);
    let got = receiver.accepted_at_least(2, WAIT).await;
    assert_eq!(events(&got), expected);
    let (raised, cleared) = (&got[0], &got[1]);
    assert_eq!(raised["site"], SITE);
    assert_eq!(raised["limit"], 0.55);
    assert!(raised["value"].as_f64().unwrap() >= 0.55);
    assert!(cleared["value"].as_f64().unwrap() < 0.53);
    assert_eq!(raised["alert_id"], cleared["alert_id"]);
    assert_ne!(raised["id"], cleared["id"]);

    let alerts = app.get(&format!("/sites/{SITE}/alerts")).await;
    assert_eq!(alerts["open"], json!([]));
    assert_eq!(alerts["recent"].as_array().unwrap().len(), 1);
    assert_eq!(alerts["recent"][0]["kind"], "ks_high");
    assert_eq!(alerts["recent"][0]["open"], false);
}

#[tokio::test]
async fn ks_high_is_raised_by_the_predicted_shift_before_the_reading_reaches_it() {
    let app = TestApp::start().await;
    let receiver = site_and_receiver(&app, json!({"ks_high": 0.52})).await;
    let ks = post_reading(&app, &reading(5.0, 60.0, 0.0)).await;
    assert!(ks < 0.52, "{ks}");
    assert_eq!(queued_events(&app).await, []);
    // Digging 2 m³/h a chamber for the shift brings K_s to about 0.55.
    let rates: serde_json::Map<String, Value> = sb_site()["chambers"]
        .as_array()
        .unwrap()
        .iter()
        .map(|c| (c["id"].as_str().unwrap().to_string(), json!(2.0)))
        .collect();
    let plan = json!({"steps": [{"hours": 12, "rates_m3_per_h": rates}]});
    let (status, prediction) = app
        .call(Method::PUT, &format!("/sites/{SITE}/plan"), Some(&plan))
        .await;
    assert_eq!(status, StatusCode::OK, "{prediction}");
    let got = receiver.accepted_at_least(1, WAIT).await;
    assert_eq!(events(&got), [event("alert.raised", "ks_high")]);
    assert!(got[0]["value"].as_f64().unwrap() >= 0.52);
    assert_eq!(got[0]["reading_id"], prediction["reading_id"]);
}

#[tokio::test]
async fn tilt_is_raised_by_the_level_difference_across_the_diameter_and_cleared_when_level() {
    let app = TestApp::start().await;
    let receiver = site_and_receiver(&app, json!({})).await;
    // 0.2° across 52.4 m is 0.18 m, above the default 0.10 m.
    post_reading(&app, &reading(5.0, 0.0, 0.2)).await;
    post_reading(&app, &reading(5.0, 0.0, 0.19)).await;
    post_reading(&app, &reading(5.0, 0.0, 0.01)).await;
    let expected = [event("alert.raised", "tilt"), event("alert.cleared", "tilt")];
    assert_eq!(queued_events(&app).await, expected);
    let got = receiver.accepted_at_least(2, WAIT).await;
    assert_eq!(events(&got), expected);
    let raised = got[0]["value"].as_f64().unwrap();
    assert!((raised - 52.4 * 0.2_f64.to_radians().sin()).abs() < 0.01, "{raised}");
    assert_eq!(got[0]["limit"], 0.10);
}

#[tokio::test]
async fn a_predicted_sudden_sinking_is_raised_and_cleared_once_the_caisson_has_settled() {
    let app = TestApp::start().await;
    let receiver = site_and_receiver(&app, json!({})).await;
    // At 3 m with nothing dug K_s is 1.11: it slips about 0.26 m at once.
    post_reading(&app, &reading(3.0, 0.0, 0.0)).await;
    post_reading(&app, &reading(3.26, 0.0, 0.0)).await;
    let expected = [
        event("alert.raised", "sudden_sinking"),
        event("alert.cleared", "sudden_sinking"),
    ];
    assert_eq!(queued_events(&app).await, expected);
    let got = receiver.accepted_at_least(2, WAIT).await;
    assert_eq!(events(&got), expected);
    assert!(got[0]["value"].as_f64().unwrap() >= 0.10);
    assert!(got[1]["value"].as_f64().unwrap() < 0.10);
}

#[tokio::test]
async fn a_silent_site_goes_stale_by_the_clock_and_its_next_reading_clears_it() {
    let app = TestApp::start_with(|c| c.alerts.stale_check_s = 0.2).await;
    // Stale after 1.8 s without a reading.
    let receiver = site_and_receiver(&app, json!({"stale_after_h": 0.0005})).await;
    post_reading(&app, &reading(5.0, 0.0, 0.0)).await;
    let got = receiver.accepted_at_least(1, WAIT).await;
    assert_eq!(events(&got), [event("alert.raised", "stale")]);
    assert!(got[0]["value"].as_f64().unwrap() >= 0.0005);
    let open = app.get(&format!("/sites/{SITE}/alerts")).await["open"].clone();
    assert_eq!(open[0]["kind"], "stale");

    post_reading(&app, &reading(5.0, 0.0, 0.0)).await;
    let got = receiver.accepted_at_least(2, WAIT).await;
    assert_eq!(events(&got[1..2]), [event("alert.cleared", "stale")]);
}

/// A fast retry schedule, so that retries take moments, not minutes.
fn fast_retries(waits_s: &[f64]) -> impl FnOnce(&mut caisson_watch::config::Config) {
    let waits = waits_s.to_vec();
    move |c| c.alerts.webhook_retry_s = waits
}

#[tokio::test]
async fn a_receiver_that_fails_twice_still_gets_the_alert() {
    let app = TestApp::start_with(fast_retries(&[0.2, 0.2, 0.2])).await;
    let receiver = site_and_receiver(&app, json!({})).await;
    receiver.script([Reply::Status(500), Reply::Status(503)]);
    post_reading(&app, &reading(5.0, 0.0, 0.2)).await;
    let got = receiver.accepted_at_least(1, WAIT).await;
    assert_eq!(events(&got), [event("alert.raised", "tilt")]);
    let tries = receiver.received();
    assert_eq!(tries.len(), 3);
    assert!(tries.iter().all(|t| t.webhook_id == tries[0].webhook_id));
    assert_eq!(tries[0].webhook_id, got[0]["id"].as_str().unwrap());

    let delivered = common::eventually(WAIT, "the delivery marked delivered", || async {
        let all = deliveries(&app).await;
        (all[0]["status"] == "delivered").then(|| all[0].clone())
    })
    .await;
    let codes: Vec<&Value> = delivered["attempts"]
        .as_array()
        .unwrap()
        .iter()
        .map(|a| &a["status_code"])
        .collect();
    assert_eq!(codes, [&json!(500), &json!(503), &json!(204)]);
}

#[tokio::test]
async fn a_receiver_asking_to_retry_after_a_second_is_not_tried_sooner() {
    let app = TestApp::start_with(fast_retries(&[0.1])).await;
    let receiver = site_and_receiver(&app, json!({})).await;
    receiver.script([Reply::RetryAfter(429, 1)]);
    post_reading(&app, &reading(5.0, 0.0, 0.2)).await;
    receiver.accepted_at_least(1, WAIT).await;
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
    let receiver = site_and_receiver(&app, json!({})).await;
    receiver.script([Reply::Slow(Duration::from_secs(2))]);
    post_reading(&app, &reading(5.0, 0.0, 0.2)).await;
    let delivered = common::eventually(WAIT, "a delivery after a timeout", || async {
        let all = deliveries(&app).await;
        (all[0]["status"] == "delivered").then(|| all[0].clone())
    })
    .await;
    let attempts = delivered["attempts"].as_array().unwrap();
    assert_eq!(attempts.len(), 2);
    assert_eq!(attempts[0]["status_code"], Value::Null);
    assert!(attempts[0]["error"].as_str().unwrap().contains("no answer within 0.3 s"));
    assert_eq!(attempts[1]["status_code"], 204);
}

#[tokio::test]
async fn a_receiver_that_always_fails_is_marked_failed_after_the_last_try() {
    let app = TestApp::start_with(fast_retries(&[0.1, 0.1])).await;
    let receiver = site_and_receiver(&app, json!({})).await;
    receiver.script([Reply::Status(500); 5]);
    post_reading(&app, &reading(5.0, 0.0, 0.2)).await;
    let failed = common::eventually(WAIT, "the delivery marked failed", || async {
        let all = deliveries(&app).await;
        (all[0]["status"] == "failed").then(|| all[0].clone())
    })
    .await;
    assert_eq!(failed["attempts"].as_array().unwrap().len(), 3);
    assert_eq!(failed["next_attempt_at"], Value::Null);
    assert_eq!(receiver.received().len(), 3);
}

#[tokio::test]
async fn a_webhook_gets_only_the_kinds_it_asked_for() {
    let app = TestApp::start().await;
    let everything = site_and_receiver(&app, json!({})).await;
    let tilt_only = Receiver::start(SECRET).await;
    register(&app, &tilt_only, Some(json!(["tilt"]))).await;
    // Tilted and about to slip: tilt and sudden_sinking at once.
    post_reading(&app, &reading(3.0, 0.0, 0.2)).await;
    let mut all = events(&everything.accepted_at_least(2, WAIT).await);
    all.sort();
    assert_eq!(
        all,
        [event("alert.raised", "sudden_sinking"), event("alert.raised", "tilt")]
    );
    assert_eq!(
        events(&tilt_only.accepted_at_least(1, WAIT).await),
        [event("alert.raised", "tilt")]
    );
    assert_eq!(deliveries(&app).await.len(), 3);
}

#[tokio::test]
async fn webhook_urls_must_be_http_or_https_without_credentials() {
    let app = TestApp::start().await;
    app.create_site(SITE, &sb_site()).await;
    let path = format!("/sites/{SITE}/webhooks");
    for (body, field) in [
        (json!({"url": "ftp://example.com/hook", "secret": "s"}), "url"),
        (json!({"url": "https://user:pw@example.com/hook", "secret": "s"}), "url"),
        (json!({"url": "https://token@example.com/hook", "secret": "s"}), "url"),
        (json!({"url": "example.com/hook", "secret": "s"}), "url"),
        (json!({"url": "https://example.com/hook", "secret": ""}), "secret"),
        (json!({"url": "https://example.com/hook", "secret": "s", "kinds": []}), "kinds"),
    ] {
        let answer = app.post(&path, &body, StatusCode::UNPROCESSABLE_ENTITY).await;
        assert_eq!(answer["error"]["field"], field, "{body}: {answer}");
    }
    let answer = app
        .post(
            &path,
            &json!({"url": "https://x.example/h", "secret": "s", "kinds": ["spin"]}),
            StatusCode::UNPROCESSABLE_ENTITY,
        )
        .await;
    assert!(answer["error"]["field"].as_str().unwrap().starts_with("kinds"), "{answer}");
    assert!(app.get(&path).await.as_array().unwrap().is_empty());
}

#[tokio::test]
async fn webhooks_are_for_admins_and_alerts_and_deliveries_for_every_role() {
    let app = TestApp::start().await;
    app.create_site(SITE, &sb_site()).await;
    let issued = app
        .post("/tokens", &json!({"name": "v", "role": "viewer"}), StatusCode::CREATED)
        .await;
    let viewer = issued["token"].as_str().unwrap();
    let engineer = app.engineer_token().await;
    let body = json!({"url": "https://example.com/hook", "secret": "s"});
    let path = format!("/sites/{SITE}/webhooks");
    let (status, answer) = app.call_as(&engineer, Method::POST, &path, Some(&body)).await;
    assert_eq!(status, StatusCode::FORBIDDEN);
    assert_eq!(answer["error"]["code"], "forbidden");
    let (status, _) = app.call_as(viewer, Method::GET, &path, None).await;
    assert_eq!(status, StatusCode::FORBIDDEN);
    let (status, _) = app.call_as("nope", Method::GET, &path, None).await;
    assert_eq!(status, StatusCode::UNAUTHORIZED);
    for read in ["alerts", "deliveries"] {
        let (status, answer) = app
            .call_as(viewer, Method::GET, &format!("/sites/{SITE}/{read}"), None)
            .await;
        assert_eq!(status, StatusCode::OK, "{read}: {answer}");
    }
    let (status, answer) = app.call(Method::GET, "/sites/nowhere/alerts", None).await;
    assert_eq!(status, StatusCode::NOT_FOUND);
    assert_eq!(answer["error"]["code"], "not_found");
}

#[tokio::test]
async fn a_deleted_webhook_is_no_longer_listed_nor_sent_to() {
    let app = TestApp::start_with(fast_retries(&[30.0])).await;
    let receiver = site_and_receiver(&app, json!({})).await;
    let path = format!("/sites/{SITE}/webhooks");
    let id = app.get(&path).await[0]["id"].as_str().unwrap().to_string();
    // Fails once, so that the delivery is still pending when the webhook goes.
    receiver.script([Reply::Status(500)]);
    post_reading(&app, &reading(5.0, 0.0, 0.2)).await;
    common::eventually(WAIT, "a first failed try", || async {
        let all = deliveries(&app).await;
        (!all[0]["attempts"].as_array().unwrap().is_empty()).then_some(())
    })
    .await;
    let (status, _) = app.call(Method::DELETE, &format!("{path}/{id}"), None).await;
    assert_eq!(status, StatusCode::NO_CONTENT);
    let (status, _) = app.call(Method::DELETE, &format!("{path}/{id}"), None).await;
    assert_eq!(status, StatusCode::NOT_FOUND);
    assert!(app.get(&path).await.as_array().unwrap().is_empty());
    assert_eq!(deliveries(&app).await[0]["status"], "cancelled");
    post_reading(&app, &reading(5.0, 0.0, 0.0)).await;
    assert_eq!(deliveries(&app).await.len(), 1);
}

#[tokio::test]
async fn the_openapi_document_describes_alerts_webhooks_and_deliveries() {
    let app = TestApp::start().await;
    let doc = app.get("/openapi.json").await;
    for path in [
        "/api/v1/sites/{site}/alerts",
        "/api/v1/sites/{site}/webhooks",
        "/api/v1/sites/{site}/webhooks/{id}",
        "/api/v1/sites/{site}/deliveries",
    ] {
        assert!(doc["paths"][path].is_object(), "{path} is not in the document");
    }
}
