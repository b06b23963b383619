//! Back-analysis through the API: fit, store, predict with the fitted factors; and
//! the excavation advice every prediction carries.

use std::time::Duration;

use crate::helpers::histories::{CALIBRATE, history, post_all};
use crate::helpers::*;
use caisson_watch::domain::access::Role;
use caisson_watch::domain::prediction::Prediction;
use caisson_watch::domain::reading::NewReading;
use caisson_watch::domain::site::CalibrationResult;
use caisson_watch::domain::site::Site;
use caisson_watch::model::advice::advise_shift;
use reqwest::StatusCode;

#[tokio::test]
async fn calibration_recovers_the_soil_factors_and_the_prediction_uses_them() {
    let app = TestApp::start().await;
    app.create_site().await;
    post_all(&app, &history(1.3, 0.8, 20)).await;
    let engineer = app.token(Role::Engineer).await;

    let fit: CalibrationResult = app
        .post(&engineer, CALIBRATE, &serde_json::json!({}))
        .await
        .expect(StatusCode::OK);
    assert!((fit.blade_factor / 1.3 - 1.0).abs() < 0.03, "{fit:?}");
    assert!((fit.friction_factor / 0.8 - 1.0).abs() < 0.03, "{fit:?}");
    assert!(
        fit.rms_after_m < 0.01 && fit.rms_after_m < fit.rms_before_m,
        "{fit:?}"
    );
    assert!(fit.readings_used >= 35, "{fit:?}");
    assert_eq!(fit.site_revision, 2);

    let site: Site = app
        .get(&engineer, "/api/v1/sites/test-site")
        .await
        .expect(StatusCode::OK);
    assert_eq!(site.revision, 2);
    assert_eq!(site.config.coefficients.blade_factor, fit.blade_factor);
    assert_eq!(
        site.config.coefficients.friction_factor,
        fit.friction_factor
    );
    let prediction: Prediction = app.prediction().await.expect(StatusCode::OK);
    assert_eq!(prediction.site_revision, 2);

    // Later readings are checked and predicted with the fitted revision.
    let next = app
        .record(&NewReading {
            client_id: Some("after-calibration".into()),
            chambers: all_chambers(1000.0),
            ..reading(hours_ago(0.1), 11.0)
        })
        .await;
    assert_eq!(next.prediction.site_revision, 2);
}

#[tokio::test]
async fn a_viewer_cannot_calibrate() {
    let app = TestApp::start().await;
    app.create_site().await;
    post_all(&app, &history(1.0, 1.0, 3)).await;
    let viewer = app.token(Role::Viewer).await;
    let reply = app.post(&viewer, CALIBRATE, &serde_json::json!({})).await;
    assert_eq!(reply.error(StatusCode::FORBIDDEN).code, "forbidden");
}

#[tokio::test]
async fn three_readings_are_too_few_and_nothing_changes() {
    let app = TestApp::start().await;
    app.create_site().await;
    post_all(&app, &history(1.0, 1.0, 1)).await;
    let reply = app.post(ADMIN, CALIBRATE, &serde_json::json!({})).await;
    let err = reply.error(StatusCode::UNPROCESSABLE_ENTITY);
    assert!(err.message.contains("at least"), "{}", err.message);
    let site: Site = app
        .get(ADMIN, "/api/v1/sites/test-site")
        .await
        .expect(StatusCode::OK);
    assert_eq!(site.revision, 1);
}

#[tokio::test]
async fn a_site_can_ask_to_recalibrate_every_n_readings() {
    let app = TestApp::start().await;
    let mut config = site_config();
    config.recalibrate_every_readings = Some(10);
    app.post(ADMIN, "/api/v1/sites?id=test-site", &config)
        .await
        .expect::<Site>(StatusCode::CREATED);
    let readings = history(1.3, 0.8, 10);
    post_all(&app, &readings[..9]).await;
    let site: Site = app
        .get(ADMIN, "/api/v1/sites/test-site")
        .await
        .expect(StatusCode::OK);
    assert_eq!(site.revision, 1, "not yet: nine readings");
    app.record(&readings[9]).await;
    eventually(
        Duration::from_secs(30),
        "the tenth reading re-fits",
        || async {
            let p: Prediction = app.prediction().await.expect(StatusCode::OK);
            (p.site_revision == 2).then_some(())
        },
    )
    .await;
    let site: Site = app
        .get(ADMIN, "/api/v1/sites/test-site")
        .await
        .expect(StatusCode::OK);
    assert_ne!(site.config.coefficients.blade_factor, 1.0);
}

#[tokio::test]
async fn every_prediction_carries_the_advice_for_the_next_shift() {
    let app = TestApp::start().await;
    app.create_site().await;
    let readings = history(1.0, 1.0, 12);
    post_all(&app, &readings).await;
    let prediction: Prediction = app.prediction().await.expect(StatusCode::OK);
    let advice = prediction
        .advice
        .clone()
        .expect("advice while creeping at 10 m");
    assert_eq!(
        Some(advice.clone()),
        advise_shift(&site_config(), &prediction.state)
    );
    let planned = 0.4 * 12.0 / 24.0;
    assert!((advice.target_depth_m - prediction.state.depth_m - planned).abs() < 1e-9);
    assert!(advice.on_target, "{advice:?}");
    assert!(advice.dig_m3.values().all(|v| *v > 0.0), "{advice:?}");
}
