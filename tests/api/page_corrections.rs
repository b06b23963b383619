//! Issue 12 on the site page, in real headless Chromium (sharing `helpers::browser`'s
//! one browser at a time): a reading corrected through "Correct", and refused readings
//! kept on the tablet until fixed or discarded.

use crate::helpers::ADMIN;
use crate::helpers::browser::{
    attr, click, displayed, text, type_into, wait_for, wait_for_text, with_browser,
};
use crate::helpers::demo::{prediction, readings, site_page_url};
use caisson_watch::domain::access::Role;
use caisson_watch::domain::reading::{NewReading, Recorded};
use caisson_watch::service::DEMO_SITE_ID;
use chrono::{SubsecRound, Utc};
use fantoccini::{Client, Locator};
use reqwest::StatusCode;
use serde_json::json;

use crate::helpers::TestApp;
use crate::people::{owned_token, user};

async fn value_of(browser: &Client, name: &str) -> String {
    let css = format!("#reading-form [name={name:?}]");
    let el = browser.find(Locator::Css(&css)).await.unwrap();
    el.prop("value").await.unwrap().unwrap_or_default()
}

#[tokio::test]
async fn a_reading_voided_through_the_page_gives_back_the_prediction_of_the_reading_before_it() {
    let app = TestApp::start_with_demo().await;
    // A surveyor's own token: the page names her.
    let li = user(&app, "li", json!({"*": "surveyor"})).await;
    let engineer = owned_token(&app, &li, "surveyor").await.token;
    let before = prediction(&app).await;
    let latest = readings(&app).await.pop().unwrap();
    // Typed 1.5 m too deep.
    let typo = NewReading {
        taken_at: Utc::now().trunc_subsecs(0).fixed_offset(),
        depth_m: latest.depth_m + 1.5,
        tilt_ns_deg: latest.tilt_ns_deg,
        tilt_ew_deg: latest.tilt_ew_deg,
        chambers: Vec::new(),
        client_id: None,
        note: Some("end of shift".into()),
    };
    let typo: Recorded = app
        .post(
            ADMIN,
            &format!("/api/v1/sites/{DEMO_SITE_ID}/readings"),
            &typo,
        )
        .await
        .expect(StatusCode::CREATED);
    let typo = typo.reading;
    let page = site_page_url(&app, &engineer);
    with_browser(|browser| async move {
        browser.goto(&page).await.unwrap();
        let item = format!("#latest-readings li[data-reading-id='{}']", typo.id);
        wait_for_text(
            &browser,
            "#current-depth",
            &format!("{:.2} m", typo.depth_m),
        )
        .await;
        click(&browser, &format!("{item} .correct")).await;
        browser
            .find(Locator::Css(&format!("{item} [name=reason]")))
            .await
            .unwrap()
            .send_keys("typed 1.5 m too deep")
            .await
            .unwrap();
        click(&browser, &format!("{item} form button[type=submit]")).await;

        // The prediction of the reading before it, on the page and on the server.
        let predicted = format!("{:.2} m", before.simulation.final_point.depth_m);
        wait_for_text(&browser, "#predicted-depth", &predicted).await;
        let shown = attr(&browser, "#predicted-depth", "data-reading-id").await;
        assert_eq!(shown, Some(before.reading_id.to_string()));
        assert_eq!(prediction(&app).await.reading_id, before.reading_id);
        wait_for_text(
            &browser,
            "#current-depth",
            &format!("{:.2} m", latest.depth_m),
        )
        .await;
        // Struck through, with its reason, and no longer correctable.
        wait_for("the void reading struck through", async || {
            let class = attr(&browser, &item, "class").await?;
            (class.split_whitespace().any(|c| c == "void")).then_some(())
        })
        .await;
        wait_for_text(
            &browser,
            &format!("{item} .why"),
            "voided by li: typed 1.5 m too deep",
        )
        .await;
        // The form holds its values, to correct.
        let typed = typo.depth_m.to_string();
        wait_for("the void reading's values in the form", async || {
            (value_of(&browser, "depth_m").await == typed).then_some(())
        })
        .await;
        assert_eq!(value_of(&browser, "note").await, "end of shift");

        let corrected = latest.depth_m + 0.015;
        let depth = browser.find(Locator::Css("[name=depth_m]")).await.unwrap();
        depth.clear().await.unwrap();
        type_into(&browser, "depth_m", &format!("{corrected}")).await;
        click(&browser, "#reading-form button[type=submit]").await;
        let stored = wait_for("the corrected reading stored", async || {
            readings(&app).await.into_iter().find(|r| r.id > typo.id)
        })
        .await;
        assert_eq!(
            stored.taken_at, typo.taken_at,
            "a correction keeps the time"
        );
        assert!((stored.depth_m - corrected).abs() < 1e-9);
        assert_eq!(stored.note.as_deref(), Some("end of shift"));
        wait_for("its prediction on the page", async || {
            let shown = attr(&browser, "#predicted-depth", "data-reading-id").await;
            (shown == Some(stored.id.to_string())).then_some(())
        })
        .await;
    })
    .await;
}

#[tokio::test]
async fn every_refused_reading_stays_listed_on_the_tablet_until_fixed_or_discarded() {
    let app = TestApp::start_with_demo().await;
    let engineer = app.token(Role::Engineer).await;
    let stored_before = readings(&app).await.len();
    let page = site_page_url(&app, &engineer);
    // Two readings queued on the tablet that the server refuses, as if made offline.
    let queued = json!([
        {"reading": {"taken_at": "1999-06-01T08:00:00+08:00", "depth_m": 5.0, "tilt_ns_deg": 0.0,
                     "tilt_ew_deg": 0.0, "chambers": [], "client_id": "refused-1"},
         "fields": {"depth_m": "5", "level_ns_mm": "0", "level_ew_mm": "0", "note": "clock wrong"}},
        {"reading": {"taken_at": Utc::now().to_rfc3339(), "depth_m": 6.0, "tilt_ns_deg": 0.0,
                     "tilt_ew_deg": 0.0, "chambers": [{"id": "C1", "excavated_m3": 1e9}],
                     "client_id": "refused-2", "note": "typo"},
         "fields": {"depth_m": "6", "level_ns_mm": "0", "level_ew_mm": "0", "C1": "1000000000", "note": "typo"}},
    ]);
    with_browser(|browser| async move {
        browser.goto(&page).await.unwrap();
        wait_for_text(&browser, "#page-status", "").await;
        browser
            .execute(
                "localStorage.setItem(`caisson-watch.outbox.${arguments[0]}`, JSON.stringify(arguments[1]))",
                vec![json!(DEMO_SITE_ID), queued],
            )
            .await
            .unwrap();
        browser.refresh().await.unwrap();
        let listed = wait_for("both refused readings listed", async || {
            let items = browser.find_all(Locator::Css("#refused-list li")).await.ok()?;
            (items.len() == 2).then_some(items)
        })
        .await;
        assert!(displayed(&browser, "#refused").await);
        assert!(!displayed(&browser, "#outbox-count").await, "nothing waits to be sent");
        let why = listed[0].find(Locator::Css(".why")).await.unwrap().text().await.unwrap();
        assert!(why.contains("2000-01-01"), "{why}");
        // It survives a reload: kept on the tablet.
        browser.refresh().await.unwrap();
        wait_for("still listed after a reload", async || {
            let items = browser.find_all(Locator::Css("#refused-list li")).await.ok()?;
            (items.len() == 2).then_some(())
        })
        .await;

        click(&browser, "#refused-list li[data-client-id=refused-1] [data-act=discard]").await;
        browser.accept_alert().await.unwrap();
        click(&browser, "#refused-list li[data-client-id=refused-2] [data-act=fix]").await;
        wait_for("the fixed one in the form", async || {
            (value_of(&browser, "depth_m").await == "6").then_some(())
        })
        .await;
        assert_eq!(value_of(&browser, "C1").await, "1000000000");
        assert!(!displayed(&browser, "#refused").await, "the list is empty");
        let error = text(&browser, "#f-C1-error").await;
        assert!(error.contains("more than chamber C1 holds"), "{error}");
    })
    .await;
    assert_eq!(
        readings(&app).await.len(),
        stored_before,
        "nothing refused was stored"
    );
}
