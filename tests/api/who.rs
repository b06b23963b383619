//! Who did it (API.md, "People"): every acknowledgement, silence and void names
//! the person who acted, signed in or through a token they own, beside its `by`.

use caisson_watch::domain::alert::{Alert, Alerts};
use caisson_watch::domain::reading::{Reading, Voided};
use caisson_watch::domain::report::ShiftReport;
use caisson_watch::domain::silence::Silence;
use reqwest::{Method, StatusCode};
use serde_json::json;

use crate::alarms::{received, site_and_receiver, tilted};
use crate::helpers::{ADMIN, SITE, TestApp, hours_ago};
use crate::people::{owned_token, sign_in, user};

fn site_path(tail: &str) -> String {
    format!("/api/v1/sites/{SITE}{tail}")
}

fn named(user: &Option<caisson_watch::domain::people::UserRef>) -> Option<&str> {
    user.as_ref().map(|u| u.name.as_str())
}

#[tokio::test]
async fn each_act_names_the_person_signed_in_or_owning_the_token_and_by_says_how() {
    let app = TestApp::start().await;
    let receiver = site_and_receiver(&app, |_| {}).await;
    let wang = user(&app, "wang", json!({"*": "engineer"})).await;
    let session = sign_in(&app, "wang").await;
    let owned = owned_token(&app, &wang, "engineer").await;
    let (token, token_id) = (owned.token.as_str(), owned.id.as_str());
    // Two readings to void, then one tilted past its red limit.
    let mut earlier = Vec::new();
    for h in [3.0, 2.0] {
        let r = tilted(0.0);
        let r = caisson_watch::domain::reading::NewReading {
            taken_at: hours_ago(h),
            ..r
        };
        earlier.push(app.record(&r).await.reading.id);
    }
    app.record(&tilted(0.12)).await;
    let alerts: Alerts = app
        .get(ADMIN, &site_path("/alerts"))
        .await
        .expect(StatusCode::OK);
    let ack_path = site_path(&format!("/alerts/{}/ack", alerts.open[0].id));

    // Signed in: `by` is the session, `user` the person.
    let by_cookie: Alert = session
        .send(
            &app,
            Method::POST,
            &ack_path,
            Some(json!({"comment": "going to look"})),
        )
        .await
        .expect(StatusCode::OK);
    let ack = by_cookie.acknowledged.unwrap();
    assert_eq!(
        (ack.by.as_str(), named(&ack.user)),
        ("user:wang", Some("wang"))
    );
    // The webhook's event names them, and its message by their name.
    let sent = &received(&receiver, 2).await[1];
    assert_eq!(named(&sent.user), Some("wang"));
    assert!(
        sent.message.contains("acknowledged by wang"),
        "{}",
        sent.message
    );
    let voided: Voided = session
        .send(
            &app,
            Method::POST,
            &site_path(&format!("/readings/{}/void", earlier[0])),
            Some(json!({"reason": "typed on the wrong site"})),
        )
        .await
        .expect(StatusCode::OK);
    let void = voided.reading.void.unwrap();
    assert_eq!(
        (void.by.as_str(), named(&void.user)),
        ("user:wang", Some("wang"))
    );
    let until = (chrono::Utc::now() + chrono::TimeDelta::hours(2)).to_rfc3339();
    let silence = json!({"until": until, "kinds": ["tilt"], "reason": "jacking the north side"});
    let set: Silence = session
        .send(
            &app,
            Method::POST,
            &site_path("/silences"),
            Some(silence.clone()),
        )
        .await
        .expect(StatusCode::CREATED);
    assert_eq!(named(&set.user), Some("wang"));

    // Through a token: `by` is the token, `user` its owner.
    let by_token: Alert = app
        .post(token, &ack_path, &json!({"comment": "jacks ready"}))
        .await
        .expect(StatusCode::OK);
    let ack = by_token.acknowledged.unwrap();
    assert_eq!(
        (ack.by.as_str(), named(&ack.user)),
        (token_id, Some("wang"))
    );
    let voided: Voided = app
        .post(
            token,
            &site_path(&format!("/readings/{}/void", earlier[1])),
            &json!({"reason": "a test reading"}),
        )
        .await
        .expect(StatusCode::OK);
    assert_eq!(named(&voided.reading.void.unwrap().user), Some("wang"));
    app.post(token, &site_path("/silences"), &silence)
        .await
        .expect::<Silence>(StatusCode::CREATED);
    // The environment's admin token is no one's.
    app.post(ADMIN, &site_path("/silences"), &silence)
        .await
        .expect::<Silence>(StatusCode::CREATED);

    // Every list shows them: silences, readings, alerts open and cleared, the
    // shift report.
    let silences: Vec<Silence> = app
        .get(ADMIN, &site_path("/silences"))
        .await
        .expect(StatusCode::OK);
    let mut setters: Vec<_> = silences
        .iter()
        .map(|s| (s.by.as_str(), named(&s.user)))
        .collect();
    setters.sort();
    let mut want = vec![
        ("admin-env", None),
        ("user:wang", Some("wang")),
        (token_id, Some("wang")),
    ];
    want.sort();
    assert_eq!(setters, want);
    let readings: Vec<Reading> = app
        .get(ADMIN, &site_path("/readings"))
        .await
        .expect(StatusCode::OK);
    let voiders: Vec<_> = readings
        .iter()
        .filter_map(|r| r.void.as_ref())
        .map(|v| (v.by.as_str(), named(&v.user)))
        .collect();
    assert_eq!(
        voiders,
        [("user:wang", Some("wang")), (token_id, Some("wang"))]
    );
    // Rows imported void are their importer's voids too (two: PostgreSQL's bulk
    // path takes more than one).
    let csv = format!(
        "taken_at,depth_m,tilt_ns_deg,tilt_ew_deg,void_reason\n\
         {},4.0,0,0,typed twice\n{},4.0,0,0,typed twice\n",
        hours_ago(0.3).to_rfc3339(),
        hours_ago(0.2).to_rfc3339()
    );
    let imported = app.post_csv(token, &site_path("/readings"), &csv).await;
    assert_eq!(imported.status, StatusCode::CREATED, "{}", imported.body);
    let readings: Vec<Reading> = app
        .get(ADMIN, &site_path("/readings"))
        .await
        .expect(StatusCode::OK);
    let imported_voids: Vec<_> = readings
        .iter()
        .filter_map(|r| r.void.as_ref())
        .filter(|v| v.reason == "typed twice")
        .map(|v| (v.by.as_str(), named(&v.user)))
        .collect();
    assert_eq!(imported_voids, [(token_id, Some("wang")); 2]);
    app.record(&tilted(0.0)).await;
    let alerts: Alerts = app
        .get(ADMIN, &site_path("/alerts"))
        .await
        .expect(StatusCode::OK);
    let cleared = alerts.recent[0].acknowledged.as_ref().unwrap();
    assert_eq!(
        (cleared.by.as_str(), named(&cleared.user)),
        (token_id, Some("wang"))
    );
    let start = hours_ago(1.0)
        .with_timezone(&chrono::Utc)
        .format("%Y-%m-%dT%H:%M:%SZ");
    let report: ShiftReport = app
        .get(ADMIN, &site_path(&format!("/report?shift={start}")))
        .await
        .expect(StatusCode::OK);
    let acknowledged = report.alerts_acknowledged[0].acknowledged.as_ref().unwrap();
    assert_eq!(named(&acknowledged.user), Some("wang"));

    // Removed, they are still named on what they did.
    let removed = app
        .delete(ADMIN, &format!("/api/v1/users/{}", wang.id))
        .await;
    assert_eq!(removed.status, StatusCode::NO_CONTENT, "{}", removed.body);
    let readings: Vec<Reading> = app
        .get(ADMIN, &site_path("/readings"))
        .await
        .expect(StatusCode::OK);
    let void = readings.iter().find_map(|r| r.void.as_ref()).unwrap();
    assert_eq!(named(&void.user), Some("wang"));
}
