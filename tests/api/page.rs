//! The web page against the real service: its files and charts over HTTP, and the
//! site page driven in real headless Chromium (`helpers::browser`).

use std::path::{Path, PathBuf};

use crate::helpers::browser::{
    assert_chosen_by_the_page, attr, click, displayed, text, type_into, wait_for, wait_for_text,
    with_browser,
};
use crate::helpers::demo::{prediction, readings, site_page_url, site_page_url_retrying};
use crate::helpers::{ADMIN, SITE, TestApp};
use caisson_watch::domain::access::Role;
use caisson_watch::domain::reading::Reading;
use caisson_watch::service::DEMO_SITE_ID;
use fantoccini::Locator;
use reqwest::StatusCode;
use serde_json::json;

// --- Served over HTTP ---------------------------------------------------------

#[tokio::test]
async fn the_page_escapes_quotes_in_what_it_puts_into_attributes() {
    let app = TestApp::start().await;
    with_browser(|browser| async move {
        browser.goto(&app.url("/")).await.unwrap();
        let escaped = browser
            .execute(
                "return import('/static/common.js').then((m) => m.escape(arguments[0]));",
                vec![json!(r#"x" onfocus="alert(1)' <b>&"#)],
            )
            .await
            .unwrap();
        assert_eq!(
            escaped,
            json!("x&quot; onfocus=&quot;alert(1)&#39; &lt;b&gt;&amp;")
        );
    })
    .await;
}

#[tokio::test]
async fn the_pages_and_their_scripts_are_served_without_a_token() {
    let app = TestApp::start().await;
    for (path, content_type, marker) in [
        ("/", "text/html", "/static/index.js"),
        ("/sites/any-site", "text/html", "/static/site.js"),
        ("/static/site.js", "text/javascript", "reading-form"),
        ("/static/style.css", "text/css", "--ink"),
    ] {
        let reply = app.send(reqwest::Method::GET, path, None, None, None).await;
        assert_eq!(reply.status, StatusCode::OK, "{path}");
        assert!(
            reply.headers["content-type"]
                .to_str()
                .unwrap()
                .starts_with(content_type),
            "{path}: {:?}",
            reply.headers["content-type"]
        );
        assert_eq!(reply.headers["cache-control"], "no-cache", "{path}");
        assert!(reply.body.contains(marker), "{path}");
    }
    let missing = app
        .send(reqwest::Method::GET, "/static/nothing.js", None, None, None)
        .await;
    assert_eq!(missing.error(StatusCode::NOT_FOUND).code, "not_found");
}

#[tokio::test]
async fn each_chart_is_svg_of_the_readings_and_the_predicted_shift() {
    let app = TestApp::start_with_demo().await;
    let viewer = app.token(Role::Viewer).await;
    let charts = format!("/api/v1/sites/{DEMO_SITE_ID}/charts");
    for chart in ["depth-time.svg", "depth-excavation.svg", "ks-time.svg"] {
        let reply = app.get(&viewer, &format!("{charts}/{chart}")).await;
        assert_eq!(reply.status, StatusCode::OK, "{chart}: {}", reply.body);
        assert_eq!(reply.headers["content-type"], "image/svg+xml");
        assert!(reply.body.starts_with("<svg"), "{chart}");
        for text in ["readings", "predicted shift"] {
            assert!(reply.body.contains(text), "{chart} lacks {text:?}");
        }
    }
    // The demo's readings come every 6 hours; a reading is drawn as a circle.
    let circles = |body: &str| body.matches("<circle").count();
    let all = app.get(&viewer, &format!("{charts}/depth-time.svg")).await;
    let recent = app
        .get(&viewer, &format!("{charts}/depth-time.svg?hours=20"))
        .await;
    assert_eq!(
        circles(&recent.body),
        4,
        "the latest and the three before it"
    );
    assert!(circles(&all.body) > 100);
    let ks = app.get(&viewer, &format!("{charts}/ks-time.svg")).await;
    assert!(ks.body.contains("K_s high limit 1.25"));

    let unknown = app.get(&viewer, &format!("{charts}/pie.svg")).await;
    assert_eq!(unknown.error(StatusCode::NOT_FOUND).code, "not_found");
    let bad = app
        .get(&viewer, &format!("{charts}/ks-time.svg?hours=0"))
        .await;
    assert_eq!(
        bad.error(StatusCode::UNPROCESSABLE_ENTITY).field.as_deref(),
        Some("hours")
    );
    let anonymous = app
        .send(
            reqwest::Method::GET,
            &format!("{charts}/ks-time.svg"),
            None,
            None,
            None,
        )
        .await;
    assert_eq!(anonymous.status, StatusCode::UNAUTHORIZED);
    app.create_site().await;
    let empty = app
        .get(&viewer, &format!("/api/v1/sites/{SITE}/charts/ks-time.svg"))
        .await;
    assert_eq!(empty.status, StatusCode::NOT_FOUND, "no reading yet");
    let doc = app.get(ADMIN, "/api/v1/openapi.json").await.body;
    assert!(doc.contains("/api/v1/sites/{site}/charts/{chart}"));
}

// --- In Chromium ----------------------------------------------------------------

#[tokio::test]
async fn a_reading_posted_through_the_form_updates_the_prediction() {
    let app = TestApp::start_with_demo().await;
    let engineer = app.token(Role::Engineer).await;
    let before = prediction(&app).await;
    let page = site_page_url(&app, &engineer);
    with_browser(|browser| async move {
        browser.goto(&page).await.unwrap();
        let depth = format!("{:.2} m", before.state.depth_m);
        wait_for_text(&browser, "#current-depth", &depth).await;
        assert_eq!(
            browser.current_url().await.unwrap().fragment(),
            None,
            "the token is taken out of the address bar"
        );
        let predicted_before = text(&browser, "#predicted-depth").await;

        // A typo is caught next to its field, and nothing is sent.
        let readings_before = readings(&app).await.len();
        type_into(&browser, "depth_m", "14,3x").await;
        click(&browser, "#reading-form button[type=submit]").await;
        wait_for_text(
            &browser,
            "#f-depth_m-error",
            "Depth: enter a number from 0 to 32.8 m.",
        )
        .await;
        assert_eq!(readings(&app).await.len(), readings_before);

        let new_depth = before.state.depth_m + 0.12;
        browser
            .find(Locator::Css("[name=depth_m]"))
            .await
            .unwrap()
            .clear()
            .await
            .unwrap();
        type_into(&browser, "depth_m", &format!("{new_depth:.3}")).await;
        type_into(&browser, "level_ns_mm", "15").await;
        type_into(&browser, "level_ew_mm", "-8").await;
        type_into(&browser, "C1", "40").await;
        type_into(&browser, "C2", "35,5").await;
        type_into(&browser, "note", "end of shift 2").await;
        click(&browser, "#reading-form button[type=submit]").await;

        let stored = wait_for("the new reading's prediction on the page", async || {
            let shown = attr(&browser, "#predicted-depth", "data-reading-id").await;
            let latest = readings(&app).await.pop()?;
            (latest.id != before.reading_id && shown == Some(latest.id.to_string()))
                .then_some(latest)
        })
        .await;
        assert_eq!(stored.note.as_deref(), Some("end of shift 2"));
        assert!((stored.depth_m - new_depth).abs() < 1e-9);
        let diameter = crate::helpers::site_config().caisson.outer_diameter_m;
        let tilt = |mm: f64| (mm / 1000.0 / diameter).atan().to_degrees();
        assert!((stored.tilt_ns_deg - tilt(15.0)).abs() < 1e-12);
        assert!((stored.tilt_ew_deg - tilt(-8.0)).abs() < 1e-12);
        let volumes: Vec<(&str, f64)> = stored
            .chambers
            .iter()
            .map(|c| (c.id.as_str(), c.excavated_m3))
            .collect();
        let was = |id: &str| before.state.excavated_m3[id];
        assert_eq!(volumes.len(), 2, "chambers left empty are left out");
        assert!((volumes[0].1 - (was("C1") + 40.0)).abs() < 1e-6);
        assert!((volumes[1].1 - (was("C2") + 35.5)).abs() < 1e-6);
        assert_chosen_by_the_page(stored.client_id.as_deref());

        let after = prediction(&app).await;
        assert_eq!(after.reading_id, stored.id);
        let predicted = format!("{:.2} m", after.simulation.final_point.depth_m);
        wait_for_text(&browser, "#predicted-depth", &predicted).await;
        assert_ne!(predicted, predicted_before, "the predicted shift moved");
        wait_for_text(&browser, "#current-depth", &format!("{new_depth:.2} m")).await;
        assert!(!displayed(&browser, "#outbox-count").await);
        // The model's digging advice for the next shift, to the planned depth.
        let advice = after.advice.expect("advice for the demo site");
        let total: f64 = advice.dig_m3.values().sum();
        let shown = format!("{total:.0} m³ → {:.2} m", advice.target_depth_m);
        wait_for_text(&browser, "#advice-total", &shown).await;

        wait_for("the three charts", async || {
            let svgs = browser.find_all(Locator::Css("#charts svg")).await.ok()?;
            (svgs.len() == 3).then_some(())
        })
        .await;
        let png = browser.screenshot().await.unwrap();
        let path = screenshot_path();
        std::fs::create_dir_all(path.parent().unwrap()).unwrap();
        std::fs::write(&path, png).unwrap();
        eprintln!("screenshot: {}", path.display());
    })
    .await;
}

#[tokio::test]
async fn a_reading_made_offline_waits_on_the_tablet_and_is_sent_when_the_server_returns() {
    let app = TestApp::start_with_demo().await;
    let engineer = app.token(Role::Engineer).await;
    let page = site_page_url_retrying(&app, &engineer);
    with_browser(|browser| async move {
        browser.goto(&page).await.unwrap();
        let depth = format!("{:.2} m", prediction(&app).await.state.depth_m);
        wait_for_text(&browser, "#current-depth", &depth).await;

        let down = app.stop().await;
        type_into(&browser, "depth_m", "14.5").await;
        type_into(&browser, "level_ns_mm", "0").await;
        type_into(&browser, "level_ew_mm", "3").await;
        type_into(&browser, "C7", "12").await;
        type_into(&browser, "note", "made offline").await;
        click(&browser, "#reading-form button[type=submit]").await;
        wait_for_text(&browser, "#outbox-count", "Waiting to send: 1").await;
        assert!(displayed(&browser, "#connection").await, "shown offline");
        let form_depth = browser
            .find(Locator::Css("[name=depth_m]"))
            .await
            .unwrap()
            .prop("value")
            .await
            .unwrap();
        assert_eq!(form_depth.as_deref(), Some(""), "the form is free again");

        let app = down.start_again().await;
        let sent = wait_for("the waiting reading sent", async || {
            if displayed(&browser, "#outbox-count").await {
                return None;
            }
            readings(&app)
                .await
                .into_iter()
                .find(|r| r.note.as_deref() == Some("made offline"))
        })
        .await;
        let offline: Vec<Reading> = readings(&app)
            .await
            .into_iter()
            .filter(|r| r.note.as_deref() == Some("made offline"))
            .collect();
        assert_eq!(offline.len(), 1, "sent once");
        assert_eq!(sent.depth_m, 14.5);
        wait_for("its prediction on the page", async || {
            let shown = attr(&browser, "#predicted-depth", "data-reading-id").await;
            (shown == Some(sent.id.to_string())).then_some(())
        })
        .await;
        assert!(!displayed(&browser, "#connection").await, "back online");
    })
    .await;
}

// --- Helpers ----------------------------------------------------------------------

/// `target/site-page.png` of this crate, wherever the build's target dir is.
fn screenshot_path() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("target/site-page.png")
}
