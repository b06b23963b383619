//! Alarm practice (issue 13) end to end: amber and red levels with their deadbands,
//! acknowledgement, reminders across a restart, and silences, each event received
//! signed by a real receiver.

use std::time::Duration;

use crate::helpers::receiver::Receiver;
use crate::helpers::*;
use caisson_watch::domain::access::Role;
use caisson_watch::domain::alert::{Alert, AlertEvent, AlertKind, Alerts, Change, Level};
use caisson_watch::domain::audit::{Action, AuditEntry};
use caisson_watch::domain::reading::NewReading;
use caisson_watch::domain::report::ShiftReport;
use caisson_watch::domain::silence::Silence;
use caisson_watch::domain::time::Clock;
use caisson_watch::domain::webhook::{Delivery, DeliveryStatus};
use caisson_watch::model::SiteConfig;
use caisson_watch::worker::timers;
use chrono::TimeDelta;
use reqwest::StatusCode;
use serde_json::{Value, json};

const SECRET: &str = "whsec_YWxhcm0tcHJhY3RpY2UtYWxhcm0tcHJhY3RpY2UtYWw=";
/// Long enough for a debug build on a busy machine.
const WAIT: Duration = Duration::from_secs(20);

/// A reading taken now at 5 m with nothing dug (no other kind is near a level
/// there) whose level difference across the diameter is `level_diff_m`.
pub(crate) fn tilted(level_diff_m: f64) -> NewReading {
    let diameter = site_config().caisson.outer_diameter_m;
    NewReading {
        tilt_ns_deg: (level_diff_m / diameter).asin().to_degrees(),
        tilt_ew_deg: 0.0,
        chambers: all_chambers(0.0),
        ..reading(hours_ago(0.0), 5.0)
    }
}

/// `SITE` with its alert settings changed by `alerts`, and a receiver of every kind.
pub(crate) async fn site_and_receiver(
    app: &TestApp,
    alerts: impl FnOnce(&mut SiteConfig),
) -> Receiver {
    let mut config = site_config();
    alerts(&mut config);
    app.create_site_with(&config).await;
    let receiver = Receiver::start(SECRET).await;
    let body = json!({"url": receiver.url(), "secret": SECRET});
    let reply = app
        .post(ADMIN, &format!("/api/v1/sites/{SITE}/webhooks"), &body)
        .await;
    assert_eq!(reply.status, StatusCode::CREATED, "{}", reply.body);
    receiver
}

/// Amber tilt at 5 cm beside the red 10 cm, reminders every `remind_after_min`.
fn amber_tilt(remind_after_min: f64) -> impl FnOnce(&mut SiteConfig) {
    move |s| {
        s.alerts.amber.tilt = Some(0.05);
        s.alerts.remind_after_min = remind_after_min;
    }
}

/// Waits for the `n`th event and answers them all, each checked signed (the
/// receiver refuses a bad signature) and of the contract's shape.
pub(crate) async fn received(receiver: &Receiver, n: usize) -> Vec<AlertEvent> {
    let bodies = receiver.accepted_at_least(n, WAIT).await;
    for body in &bodies {
        for field in [
            "id",
            "type",
            "site",
            "kind",
            "value",
            "limit",
            "reading_id",
            "at",
            "alert_id",
            "level",
        ] {
            assert!(body.get(field).is_some(), "no {field} in {body}");
        }
    }
    bodies
        .into_iter()
        .map(|b| serde_json::from_value(b).unwrap())
        .collect()
}

fn changes(events: &[AlertEvent]) -> Vec<(Change, Level)> {
    events.iter().map(|e| (e.change, e.level)).collect()
}

async fn alerts(app: &TestApp) -> Alerts {
    app.get(ADMIN, &format!("/api/v1/sites/{SITE}/alerts"))
        .await
        .expect(StatusCode::OK)
}

/// Oldest first.
async fn deliveries(app: &TestApp) -> Vec<Delivery> {
    let mut all: Vec<Delivery> = app
        .get(ADMIN, &format!("/api/v1/sites/{SITE}/deliveries"))
        .await
        .expect(StatusCode::OK);
    all.reverse();
    all
}

/// Once every delivery is on record as delivered, so that a stop does not cut one
/// short (which the next start would send again, under the same `webhook-id`).
async fn all_delivered(app: &TestApp) {
    eventually(WAIT, "every delivery marked delivered", || async {
        let all = deliveries(app).await;
        all.iter()
            .all(|d| d.status == DeliveryStatus::Delivered)
            .then_some(())
    })
    .await;
}

fn ack_path(alert_id: i64) -> String {
    format!("/api/v1/sites/{SITE}/alerts/{alert_id}/ack")
}

fn silences_path() -> String {
    format!("/api/v1/sites/{SITE}/silences")
}

async fn audit(app: &TestApp) -> Vec<AuditEntry> {
    app.get(ADMIN, &format!("/api/v1/sites/{SITE}/audit"))
        .await
        .expect(StatusCode::OK)
}

#[tokio::test]
async fn a_noisy_level_difference_hovering_about_its_limit_raises_once_not_on_every_crossing() {
    let app = TestApp::start().await;
    // The defaults: red at 0.10 m, left only below 0.09 m.
    let receiver = site_and_receiver(&app, |_| {}).await;
    // GNSS scatter of about a centimetre either side of the limit, three crossings
    // up, then the caisson put level.
    for diff in [0.097, 0.104, 0.095, 0.103, 0.093, 0.106, 0.096, 0.02] {
        app.record(&tilted(diff)).await;
    }
    let queued: Vec<Change> = deliveries(&app).await.iter().map(|d| d.change).collect();
    assert_eq!(queued, [Change::Raised, Change::Cleared]);
    let got = received(&receiver, 2).await;
    assert_eq!(
        changes(&got),
        [(Change::Raised, Level::Red), (Change::Cleared, Level::Red)]
    );
    assert!((got[0].value - 0.104).abs() < 1e-6, "{}", got[0].value);
    assert_eq!(got[0].alert_id, got[1].alert_id);
}

#[tokio::test]
async fn amber_red_acknowledged_deescalated_and_cleared_arrive_signed_in_that_order_without_a_reminder()
 {
    let app = TestApp::start().await;
    // A reminder would be due 3 s after the escalation.
    let receiver = site_and_receiver(&app, amber_tilt(0.05)).await;
    let engineer = app.created_token(Role::Engineer).await;

    app.record(&tilted(0.07)).await;
    received(&receiver, 1).await;
    app.record(&tilted(0.12)).await;
    received(&receiver, 2).await;
    let open = alerts(&app).await.open;
    assert_eq!(open.len(), 1);
    let red = &open[0];
    assert_eq!(
        (red.kind, red.level, red.limit),
        (AlertKind::Tilt, Level::Red, 0.10)
    );
    assert_eq!(red.acknowledged, None);
    let reminder = red
        .next_reminder_at
        .expect("a reminder, red and not acknowledged");
    let after_s = (reminder - red.level_since).as_seconds_f64();
    assert!(
        (after_s - 3.0).abs() < 1e-3,
        "due {after_s} s after it turned red, not 3 s"
    );

    let body = json!({"comment": "jacks set on the south side"});
    let acked: Alert = app
        .post(&engineer.token, &ack_path(red.id), &body)
        .await
        .expect(StatusCode::OK);
    let ack = acked.acknowledged.clone().expect("acknowledged");
    assert_eq!(ack.comment, "jacks set on the south side");
    assert_eq!(ack.by, engineer.id);
    assert_eq!(acked.next_reminder_at, None);
    let got = received(&receiver, 3).await;
    assert_eq!(got[2].by.as_deref(), Some(ack.by.as_str()));
    assert_eq!(
        got[2].comment.as_deref(),
        Some("jacks set on the south side")
    );

    // Past the reminder's time: nothing, since someone has it in hand.
    app.clock.turn(Duration::from_secs(5)).await;
    assert_eq!(deliveries(&app).await.len(), 3);
    assert_eq!(receiver.received().len(), 3);

    app.record(&tilted(0.085)).await;
    received(&receiver, 4).await;
    app.record(&tilted(0.01)).await;
    let got = received(&receiver, 5).await;
    assert_eq!(
        changes(&got),
        [
            (Change::Raised, Level::Amber),
            (Change::Escalated, Level::Red),
            (Change::Acknowledged, Level::Red),
            (Change::Deescalated, Level::Amber),
            (Change::Cleared, Level::Amber),
        ]
    );
    assert!(got.iter().all(|e| e.alert_id == red.id && e.site == SITE));
    assert_eq!(
        got.iter().map(|e| e.limit).collect::<Vec<_>>(),
        [0.05, 0.10, 0.10, 0.05, 0.05]
    );
    let ids: std::collections::BTreeSet<_> = got.iter().map(|e| &e.id).collect();
    assert_eq!(ids.len(), 5);

    // The acknowledgement is kept and shown, and in the audit trail.
    let cleared = &alerts(&app).await.recent[0];
    assert_eq!(cleared.acknowledged.as_ref(), Some(&ack));
    let entry = audit(&app)
        .await
        .into_iter()
        .find(|e| e.action == Action::AlertAcknowledged)
        .expect("an audit entry");
    assert_eq!(
        (entry.by.as_str(), entry.target),
        (ack.by.as_str(), red.id.to_string())
    );
    // And in the hand-over of the shift that began an hour ago.
    let start = hours_ago(1.0)
        .with_timezone(&chrono::Utc)
        .format("%Y-%m-%dT%H:%M:%SZ");
    let report: ShiftReport = app
        .get(ADMIN, &format!("/api/v1/sites/{SITE}/report?shift={start}"))
        .await
        .expect(StatusCode::OK);
    let acked: Vec<_> = report
        .alerts_acknowledged
        .iter()
        .map(|a| (a.id, &a.acknowledged))
        .collect();
    assert_eq!(acked, [(red.id, &Some(ack.clone()))]);
    // A cleared alert is past acknowledging.
    let again = app.post(&engineer.token, &ack_path(red.id), &body).await;
    assert_eq!(again.error(StatusCode::CONFLICT).code, "conflict");
}

#[tokio::test]
async fn an_escalation_clears_the_acknowledgement_of_the_amber_alert() {
    let app = TestApp::start().await;
    let receiver = site_and_receiver(&app, amber_tilt(30.0)).await;
    app.record(&tilted(0.07)).await;
    let id = alerts(&app).await.open[0].id;
    let body = json!({"comment": "watching it"});
    let reply = app.post(ADMIN, &ack_path(id), &body).await;
    assert_eq!(reply.status, StatusCode::OK, "{}", reply.body);
    app.record(&tilted(0.12)).await;
    let got = received(&receiver, 3).await;
    assert_eq!(
        changes(&got),
        [
            (Change::Raised, Level::Amber),
            (Change::Acknowledged, Level::Amber),
            (Change::Escalated, Level::Red),
        ]
    );
    let red = &alerts(&app).await.open[0];
    assert_eq!((red.id, red.level), (id, Level::Red));
    assert_eq!(red.acknowledged, None);
}

#[tokio::test]
async fn acknowledging_needs_an_engineer_a_comment_and_an_alert_of_the_site() {
    let app = TestApp::start().await;
    site_and_receiver(&app, |_| {}).await;
    app.record(&tilted(0.12)).await;
    let id = alerts(&app).await.open[0].id;
    let viewer = app.token(Role::Viewer).await;
    let comment = json!({"comment": "seen"});
    let reply = app.post(&viewer, &ack_path(id), &comment).await;
    assert_eq!(reply.status, StatusCode::FORBIDDEN);
    for blank in [
        json!({"comment": "  "}),
        json!({"comment": "x".repeat(501)}),
    ] {
        let refused = app.post(ADMIN, &ack_path(id), &blank).await;
        assert_eq!(
            refused
                .error(StatusCode::UNPROCESSABLE_ENTITY)
                .field
                .as_deref(),
            Some("comment")
        );
    }
    let missing = app.post(ADMIN, &ack_path(id + 1000), &comment).await;
    assert_eq!(missing.status, StatusCode::NOT_FOUND);
    // Nothing of that changed the alert.
    assert_eq!(alerts(&app).await.open[0].acknowledged, None);
}

#[tokio::test]
async fn a_red_alert_nobody_acknowledged_is_reminded_once_across_a_restart() {
    let app = TestApp::start().await;
    // Reminded 12 s after it turns red, and every 12 s after the last reminder (long
    // enough for the second restart below on a busy machine).
    let receiver = site_and_receiver(&app, amber_tilt(0.2)).await;
    app.record(&tilted(0.12)).await;
    let raised = received(&receiver, 1).await;
    all_delivered(&app).await;
    let stopped = app.stop().await;
    // The reminder falls due while the service is down.
    stopped.clock.turn(Duration::from_secs(13)).await;
    let app = stopped.start_again().await;
    let got = received(&receiver, 2).await;
    all_delivered(&app).await;
    // Started again at once: the new process does not send the reminder again,
    // however often its timers look before the next is due.
    let app = app.restart().await;
    for _ in 0..3 {
        app.clock.turn(timers::POLL).await;
    }
    assert_eq!(deliveries(&app).await.len(), 2);
    assert_eq!(
        changes(&got),
        [(Change::Raised, Level::Red), (Change::Reminder, Level::Red)]
    );
    assert_eq!(receiver.received().len(), 2);
    assert_eq!(got[1].alert_id, raised[0].alert_id);
    assert_eq!(got[1].value, raised[0].value);
    // The next one is due from the reminder, not from the restart.
    let next = alerts(&app).await.open[0]
        .next_reminder_at
        .expect("a next reminder");
    let sent = got[1].at;
    // (to the microsecond it is stored at)
    let off = (next - sent - TimeDelta::seconds(12)).abs();
    assert!(off < TimeDelta::milliseconds(1), "{next} after {sent}");
}

#[tokio::test]
async fn a_silence_holds_back_a_red_alert_and_sends_it_once_when_it_ends() {
    let app = TestApp::start().await;
    let receiver = site_and_receiver(&app, |_| {}).await;
    let until = hours_ago(0.0) + TimeDelta::seconds(4);
    let body = json!({"until": until, "kinds": ["tilt"], "reason": "jacking the north side"});
    let silence: Silence = app
        .post(ADMIN, &silences_path(), &body)
        .await
        .expect(StatusCode::CREATED);
    assert_eq!(
        (silence.until, silence.kinds.clone()),
        (until, Some(vec![AlertKind::Tilt]))
    );
    assert_eq!(silence.by, "admin-env");
    let listed: Vec<Silence> = app
        .get(ADMIN, &silences_path())
        .await
        .expect(StatusCode::OK);
    assert_eq!(listed, std::slice::from_ref(&silence));

    app.record(&tilted(0.12)).await;
    let alert = alerts(&app).await.open[0].clone();
    assert_eq!(alert.level, Level::Red);
    let held = deliveries(&app).await;
    assert_eq!(held.len(), 1);
    assert_eq!(
        (held[0].change, held[0].status),
        (Change::Raised, DeliveryStatus::Silenced)
    );
    assert!(receiver.received().is_empty());

    // Past its end.
    app.clock.turn(Duration::from_secs(4)).await;
    let got = received(&receiver, 1).await;
    assert_eq!(changes(&got), [(Change::Reminder, Level::Red)]);
    assert_eq!(got[0].alert_id, alert.id);
    assert!(app.clock.now() >= until);
    // Once: the end's timer is claimed.
    app.clock.turn(Duration::from_secs(2)).await;
    assert_eq!(receiver.received().len(), 1);
    let listed: Vec<Silence> = app
        .get(ADMIN, &silences_path())
        .await
        .expect(StatusCode::OK);
    assert!(listed.is_empty());
    let statuses: Vec<_> = deliveries(&app).await.iter().map(|d| d.status).collect();
    assert_eq!(
        statuses,
        [DeliveryStatus::Silenced, DeliveryStatus::Delivered]
    );
}

#[tokio::test]
async fn a_silence_ended_early_sends_what_is_still_open_and_is_in_the_audit_trail() {
    let app = TestApp::start().await;
    let receiver = site_and_receiver(&app, |_| {}).await;
    let body = json!({"until": hours_ago(-2.0), "reason": "pouring the next lift"});
    let silence: Silence = app
        .post(ADMIN, &silences_path(), &body)
        .await
        .expect(StatusCode::CREATED);
    assert_eq!(silence.kinds, None);
    app.record(&tilted(0.12)).await;
    let path = format!("{}/{}", silences_path(), silence.id);
    let reply = app.delete(ADMIN, &path).await;
    assert_eq!(reply.status, StatusCode::NO_CONTENT, "{}", reply.body);
    let got = received(&receiver, 1).await;
    assert_eq!(changes(&got), [(Change::Reminder, Level::Red)]);
    assert_eq!(app.delete(ADMIN, &path).await.status, StatusCode::CONFLICT);
    let missing = format!("{}/sil_none", silences_path());
    assert_eq!(
        app.delete(ADMIN, &missing).await.status,
        StatusCode::NOT_FOUND
    );
    let actions: Vec<Action> = audit(&app).await.iter().map(|e| e.action).collect();
    assert!(
        actions.contains(&Action::SilenceCreated) && actions.contains(&Action::SilenceEnded),
        "{actions:?}"
    );
}

#[tokio::test]
async fn a_silence_must_end_within_a_week_name_its_kinds_and_say_why() {
    let app = TestApp::start().await;
    app.create_site().await;
    let soon = hours_ago(-1.0);
    for (body, field) in [
        (
            json!({"until": hours_ago(-24.0 * 7.0 - 1.0), "reason": "r"}),
            "until",
        ),
        (json!({"until": hours_ago(0.1), "reason": "r"}), "until"),
        (json!({"until": soon, "kinds": [], "reason": "r"}), "kinds"),
        (json!({"until": soon, "reason": " "}), "reason"),
        (
            json!({"until": soon, "kinds": ["wind"], "reason": "r"}),
            "kinds[0]",
        ),
    ] {
        let reply = app.post(ADMIN, &silences_path(), &body).await;
        let error = reply.error(StatusCode::UNPROCESSABLE_ENTITY);
        assert!(
            error.field.as_deref().is_some_and(|f| f.starts_with(field)),
            "{body}: {error:?}"
        );
    }
    let listed: Vec<Value> = app
        .get(ADMIN, &silences_path())
        .await
        .expect(StatusCode::OK);
    assert!(listed.is_empty());
    let viewer = app.token(Role::Viewer).await;
    let body = json!({"until": soon, "reason": "r"});
    assert_eq!(
        app.post(&viewer, &silences_path(), &body).await.status,
        StatusCode::FORBIDDEN
    );
}

#[tokio::test]
async fn an_amber_level_at_or_above_its_red_limit_is_refused_naming_it() {
    let app = TestApp::start().await;
    for (amber, field) in [
        (json!({"tilt": 0.10}), "alerts.amber.tilt"),
        (json!({"ks_high": 1.3}), "alerts.amber.ks_high"),
        (
            json!({"sudden_sinking": -0.1}),
            "alerts.amber.sudden_sinking",
        ),
    ] {
        let mut config = serde_json::to_value(site_config()).unwrap();
        config["alerts"]["amber"] = amber;
        let reply = app
            .post(ADMIN, &format!("/api/v1/sites?id={SITE}"), &config)
            .await;
        assert_eq!(
            reply
                .error(StatusCode::UNPROCESSABLE_ENTITY)
                .field
                .as_deref(),
            Some(field)
        );
    }
    let mut config = serde_json::to_value(site_config()).unwrap();
    config["alerts"]["remind_after_min"] = json!(-1);
    let reply = app
        .post(ADMIN, &format!("/api/v1/sites?id={SITE}"), &config)
        .await;
    assert_eq!(
        reply
            .error(StatusCode::UNPROCESSABLE_ENTITY)
            .field
            .as_deref(),
        Some("alerts.remind_after_min")
    );
    assert_eq!(
        app.get(ADMIN, &format!("/api/v1/sites/{SITE}"))
            .await
            .status,
        StatusCode::NOT_FOUND
    );
}
