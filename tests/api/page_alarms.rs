//! Issue 13 on the site page, in real headless Chromium (sharing `helpers::browser`'s
//! one browser at a time): an open alert in its level's colour, acknowledged through
//! the page with a comment, a silence shown, and K_s coloured by the site's levels;
//! then, for an admin, the alarm channels and the duty roster managed on the page.

use crate::helpers::browser::{attr, click, displayed, text, wait_for, with_browser};
use crate::helpers::{ADMIN, SITE, TestApp, all_chambers, hours_ago, reading, site_config};
use crate::people::{owned_token, user};
use caisson_watch::domain::alert::{Alerts, Level};
use caisson_watch::domain::channel::{Channel, ChannelKind};
use caisson_watch::domain::duty::Duty;
use caisson_watch::domain::reading::{NewReading, Recorded};
use fantoccini::{Client, Locator};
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
    // The engineer's token is theirs: the page names them, not it.
    let wang = user(&app, "wang", json!({"*": "engineer"})).await;
    let engineer = owned_token(&app, &wang, "engineer").await;
    let body = json!({"until": hours_ago(-3.0), "kinds": ["stale"], "reason": "night shift off"});
    let reply = app
        .post(
            &engineer.token,
            &format!("/api/v1/sites/{SITE}/silences"),
            &body,
        )
        .await;
    assert_eq!(reply.status, StatusCode::CREATED, "{}", reply.body);
    let page = app.url(&format!("/sites/{SITE}#token={}", engineer.token));
    let channels = format!("/api/v1/sites/{SITE}/channels");
    // Of a kind not open: nothing is sent to it while the page is looked at.
    let robot = json!({"kind": "wecom", "name": "site group", "kinds": ["stale"],
                       "url": "https://qyapi.weixin.qq.com/cgi-bin/webhook/send?key=k"});
    let reply = app.post(ADMIN, &channels, &robot).await;
    assert_eq!(reply.status, StatusCode::CREATED, "{}", reply.body);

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
        assert!(silence.contains("by wang"), "{silence}");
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
        assert!(shown.starts_with("Acknowledged by wang"), "{shown}");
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
        assert!(history.contains("by wang"), "{history}");
        assert!(!history.contains(&engineer.id), "{history}");
        assert!(history.contains("silence.created"), "{history}");
        // Channels and duty are an admin's to manage: not on an engineer's page.
        assert!(!displayed(&browser, "#practice").await);

        browser
            .goto(&app.url(&format!("/sites/{SITE}#token={ADMIN}")))
            .await
            .unwrap();
        browser.refresh().await.unwrap();
        click(&browser, "#practice:not([hidden]) summary").await;
        manage_channels_and_duty(&app, &browser, &channels).await;
    })
    .await;
}

async fn fill(browser: &Client, css: &str, keys: &str) {
    let el = browser.find(Locator::Css(css)).await.unwrap();
    el.clear().await.unwrap();
    el.send_keys(keys).await.unwrap();
}

/// An admin adds an email channel, removes the robot and puts the roster.
async fn manage_channels_and_duty(app: &TestApp, browser: &Client, channels: &str) {
    let robot = "#channels li[data-kind='wecom']";
    let shown = wait_for("the robot listed", async || {
        let text = browser
            .find(Locator::Css(robot))
            .await
            .ok()?
            .text()
            .await
            .ok()?;
        (!text.is_empty()).then_some(text)
    })
    .await;
    assert!(shown.starts_with("WeCom · site group"), "{shown}");
    assert!(
        shown.contains("No reading") && shown.contains("nothing sent yet"),
        "{shown}"
    );

    fill(browser, "#channel-form [name=name]", "site engineers").await;
    fill(
        browser,
        "#channel-form [name=to]",
        "duty@example.com, chief@example.com",
    )
    .await;
    click(browser, "#channel-form button[type=submit]").await;
    wait_for("the email channel listed", async || {
        browser
            .find(Locator::Css("#channels li[data-kind='email']"))
            .await
            .ok()
    })
    .await;
    click(browser, &format!("{robot} .remove")).await;
    let listed = wait_for("the robot gone", async || {
        let listed: Vec<Channel> = app.get(ADMIN, channels).await.expect(StatusCode::OK);
        (listed.len() == 1).then_some(listed)
    })
    .await;
    assert_eq!(listed[0].settings.kind, ChannelKind::Email);
    assert_eq!(
        listed[0].settings.to,
        ["duty@example.com", "chief@example.com"]
    );

    fill(browser, "#duty-form [name=shift-name]", "day").await;
    fill(browser, "#duty-form [name=starts]", "08:00").await;
    fill(
        browser,
        "#duty-form [name=people]",
        "Wang, wang@example.com, +8613800000001",
    )
    .await;
    click(browser, "#duty-form [name=lang] option[value='zh-CN']").await;
    click(browser, "#duty-form button[type=submit]").await;
    wait_for("the roster saved", async || {
        let said = text(browser, "#duty-why").await;
        (said == "Roster saved.").then_some(())
    })
    .await;
    let duty: Duty = app
        .get(ADMIN, &format!("/api/v1/sites/{SITE}/duty"))
        .await
        .expect(StatusCode::OK);
    assert_eq!(duty.lang.tag(), "zh-CN");
    assert_eq!(duty.shifts[0].starts, "08:00");
    let wang = &duty.shifts[0].people[0];
    assert_eq!(wang.email.as_deref(), Some("wang@example.com"));
    assert_eq!(wang.phone.as_deref(), Some("+8613800000001"));
}
