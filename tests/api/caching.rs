//! Polls are answered from memory (the stored prediction, the token's role); every
//! change is seen by the next poll all the same.

use crate::helpers::{ADMIN, SITE, TestApp, all_chambers, hours_ago, reading, site_config};
use caisson_watch::domain::access::CreatedToken;
use caisson_watch::domain::access::Role;
use caisson_watch::domain::prediction::{PlanSource, Prediction};
use caisson_watch::domain::reading::NewReading;
use reqwest::StatusCode;
use serde_json::json;

async fn polled(app: &TestApp) -> Prediction {
    app.prediction().await.expect(StatusCode::OK)
}

#[tokio::test]
async fn a_polled_prediction_follows_each_reading_plan_and_config_change() {
    let app = TestApp::start().await;
    app.create_site().await;
    let first = app.record(&every_chamber(2.0, 3.0, 100.0)).await;
    assert_eq!(polled(&app).await.reading_id, first.reading.id);
    // Polled twice, so the second answer came from memory.
    assert_eq!(polled(&app).await.reading_id, first.reading.id);

    let second = app.record(&every_chamber(1.0, 3.1, 200.0)).await;
    assert_eq!(polled(&app).await.reading_id, second.reading.id);

    let plan = json!({"steps": [{"hours": 6, "rates_m3_per_h": {"C1": 5.0}}]});
    app.put(ADMIN, &format!("/api/v1/sites/{SITE}/plan"), &plan)
        .await
        .expect::<Prediction>(StatusCode::OK);
    assert_eq!(polled(&app).await.plan_source, PlanSource::Override);

    let mut heavier = site_config();
    heavier.caisson.weight_kn *= 1.1;
    app.put(ADMIN, &format!("/api/v1/sites/{SITE}"), &heavier)
        .await
        .expect::<serde_json::Value>(StatusCode::OK);
    let after_change = polled(&app).await;
    assert_eq!(after_change.site_revision, 2);
    assert_eq!(after_change.plan_source, PlanSource::Default);
}

#[tokio::test]
async fn a_revoked_token_is_refused_at_once_though_it_was_just_accepted() {
    let app = TestApp::start().await;
    app.create_site().await;
    let created: CreatedToken = app
        .post(
            ADMIN,
            "/api/v1/tokens",
            &json!({"name": "dashboard", "role": Role::Viewer}),
        )
        .await
        .expect(StatusCode::CREATED);
    let sites = format!("/api/v1/sites/{SITE}");
    assert_eq!(app.get(&created.token, &sites).await.status, StatusCode::OK);
    assert_eq!(app.get(&created.token, &sites).await.status, StatusCode::OK);
    let revoked = app
        .delete(ADMIN, &format!("/api/v1/tokens/{}", created.id))
        .await;
    assert_eq!(revoked.status, StatusCode::NO_CONTENT);
    assert_eq!(
        app.get(&created.token, &sites).await.status,
        StatusCode::UNAUTHORIZED
    );
}

/// A reading of every chamber at `excavated_m3`, `hours` ago.
fn every_chamber(hours: f64, depth_m: f64, excavated_m3: f64) -> NewReading {
    NewReading {
        chambers: all_chambers(excavated_m3),
        ..reading(hours_ago(hours), depth_m)
    }
}
