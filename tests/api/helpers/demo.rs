//! The demo site of a `TestApp::with_demo()`: its page, its prediction, its readings.

use caisson_watch::domain::prediction::Prediction;
use caisson_watch::domain::reading::Reading;
use caisson_watch::service::DEMO_SITE_ID;
use reqwest::StatusCode;

use super::{ADMIN, TestApp};

/// The demo's site page, logged in with `token`.
pub fn site_page_url(app: &TestApp, token: &str) -> String {
    app.url(&format!("/sites/{DEMO_SITE_ID}#token={token}"))
}

/// `site_page_url` with the page's outbox retried every 200 ms, not every 5 s: for
/// a test that waits for a retry once the server is back.
pub fn site_page_url_retrying(app: &TestApp, token: &str) -> String {
    app.url(&format!("/sites/{DEMO_SITE_ID}?retry_ms=200#token={token}"))
}

pub async fn prediction(app: &TestApp) -> Prediction {
    app.get(ADMIN, &format!("/api/v1/sites/{DEMO_SITE_ID}/prediction"))
        .await
        .expect(StatusCode::OK)
}

pub async fn readings(app: &TestApp) -> Vec<Reading> {
    app.get(ADMIN, &format!("/api/v1/sites/{DEMO_SITE_ID}/readings"))
        .await
        .expect(StatusCode::OK)
}
