//! Issue 13 on the site page, in real headless Chromium (sharing `helpers::browser`'s
//! one browser at a time): an open alert in its level's colour, acknowledged through
//! the page with a comment, a silence shown, and K_s coloured by the site's levels.

use crate::helpers::browser::{attr, click, text, wait_for, with_browser};
use crate::helpers::{ADMIN, SITE, TestApp, all_chambers, hours_ago, reading, site_config};
use caisson_watch::domain::access::Role;
use caisson_watch::domain::alert::{Alerts, Level};
use caisson_watch::domain::reading::{NewReading, Recorded};
use fantoccini::Locator;
use reqwest::StatusCode;
use serde_json::json;

#[tokio::test]
async fn an_engineer_acknowledges_a_red_alert_on_the_page_and_sees_who_did() {
    let app = TestApp::start().await;
    let mut config = site_config();
    config.alerts.amber.tilt = Some(0.05);
    app.create_site_with(&config).await;
    // 0.2° across the caisson: 0.18 m, past the red 0.10 m.
    let tilted = NewReading {
        tilt_ns_deg: 0.2,
        tilt_ew_deg: 0.0,
        chambers: all_chambers(0.0),
        ..reading(hours_ago(0.0), 5.0)
    };
    let recorded: Recorded = app
        .post(ADMIN, &format!("/api/v1/sites/{SITE}/readings"), &tilted)
        .await
        .expect(StatusCode::CREATED);
    // A caisson held by the soil: below 1, its normal state, not a warning.
    assert!(recorded.prediction.current.ks < 1.0);
    let body = json!({"until": hours_ago(-3.0), "kinds": ["stale"], "reason": "night shift off"});
    let reply = app
        .post(ADMIN, &format!("/api/v1/sites/{SITE}/silences"), &body)
        .await;
    assert_eq!(reply.status, StatusCode::CREATED, "{}", reply.body);
    let engineer = app.created_token(Role::Engineer).await;
    let page = app.url(&format!("/sites/{SITE}#token={}", engineer.token));

    with_browser(|browser| async move {
        browser.goto(&page).await.unwrap();
        let red = "#alerts li[data-level='red']";
        wait_for("the red alert across the top", async || {
            browser.find(Locator::Css(red)).await.ok()
        })
        .await;
        assert!(text(&browser, red).await.contains("Tilt"));
        let silence = text(&browser, "#alerts li.silence").await;
        assert!(silence.starts_with("Silenced until"), "{silence}");
        assert!(silence.contains("No reading") && silence.contains("night shift off"));
        assert_eq!(
            attr(&browser, "#current-ks", "data-level").await.as_deref(),
            Some("good")
        );

        click(&browser, &format!("{red} .acknowledge")).await;
        browser
            .find(Locator::Css(&format!("{red} [name=comment]")))
            .await
            .unwrap()
            .send_keys("jacks set on the south side")
            .await
            .unwrap();
        click(&browser, &format!("{red} form button[type=submit]")).await;

        let shown = wait_for("the acknowledgement on the page", async || {
            let el = browser
                .find(Locator::Css(&format!("{red} .ack")))
                .await
                .ok()?;
            el.text().await.ok()
        })
        .await;
        assert!(
            shown.starts_with(&format!("Acknowledged by {}", engineer.id)),
            "{shown}"
        );
        assert!(shown.ends_with("jacks set on the south side"), "{shown}");
        let alerts: Alerts = app
            .get(ADMIN, &format!("/api/v1/sites/{SITE}/alerts"))
            .await
            .expect(StatusCode::OK);
        let ack = alerts.open[0].acknowledged.as_ref().expect("acknowledged");
        assert_eq!(alerts.open[0].level, Level::Red);
        assert_eq!(
            (ack.by.as_str(), ack.comment.as_str()),
            (engineer.id.as_str(), "jacks set on the south side")
        );
        let history = wait_for("who did what in the alert history", async || {
            let text = text(&browser, "#alert-history").await;
            text.contains("alert.acknowledged").then_some(text)
        })
        .await;
        assert!(history.contains(&engineer.id), "{history}");
        assert!(history.contains("silence.created"), "{history}");
    })
    .await;
}
