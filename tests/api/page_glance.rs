//! Issue 33, the page at a glance, in real headless Chromium (sharing
//! `helpers::browser`'s one browser at a time): the demo surveyed with noise so
//! that its band has a width, the caisson's plan, charts a tablet can read, and
//! every site at once on `/`.

use caisson_watch::domain::access::Role;
use caisson_watch::domain::reading::{ChamberVolume, NewReading};
use caisson_watch::model::SiteConfig;
use caisson_watch::model::config::Chamber;
use fantoccini::{Client, Locator};
use serde::Deserialize;
use serde_json::json;

use crate::helpers::browser::{click, text, wait_for, with_browser};
use crate::helpers::demo::{prediction, readings, site_page_url};
use crate::helpers::{SITE, TestApp, chamber, hours_ago, reading, site_config};

#[tokio::test]
async fn the_demo_is_surveyed_with_noise_so_its_band_is_wider_than_a_centimetre() {
    let app = TestApp::start_with_demo().await;
    let band = prediction(&app)
        .await
        .band
        .expect("the demo is back-analysed");
    let width = band.p90_m - band.p10_m;
    assert!(width > 0.01, "p10–p90 {} – {}", band.p10_m, band.p90_m);
    // A survey's scatter: the depth does not only ever grow, as the model's does.
    let depths: Vec<f64> = readings(&app).await.iter().map(|r| r.depth_m).collect();
    assert!(depths.windows(2).any(|w| w[1] < w[0]), "{depths:?}");
}

// --- The caisson's plan ----------------------------------------------------------

/// Where the page drew each chamber at a reading: its id and the centre of its shape on screen
/// (x right, y down), with its shape's size, fill and label.
#[derive(Debug, Deserialize)]
struct Drawn {
    id: String,
    x: f64,
    y: f64,
    width: f64,
    height: f64,
    fill: String,
    label: String,
}

async fn drawn_chambers(browser: &Client, count: usize) -> Vec<Drawn> {
    wait_for("the plan's chambers", async || {
        let drawn = browser
            .execute(
                "return [...document.querySelectorAll('#plan svg:not([data-reading-id=\"\"]) [data-chamber]')].map((g) => {
                   const r = g.querySelector('path').getBoundingClientRect();
                   return { id: g.dataset.chamber, x: r.x + r.width / 2, y: r.y + r.height / 2,
                            width: r.width, height: r.height, fill: g.querySelector('path').getAttribute('fill'),
                            label: [...g.querySelectorAll('text')].map((t) => t.textContent).join(' ') };
                 });",
                vec![],
            )
            .await
            .ok()?;
        let drawn: Vec<Drawn> = serde_json::from_value(drawn).ok()?;
        (drawn.len() == count).then_some(drawn)
    })
    .await
}

/// Each chamber east of another is drawn right of it, and each north of another
/// above it: the plan is the config's, north up.
#[track_caller]
fn assert_placed_as(config: &SiteConfig, drawn: &[Drawn]) {
    let at = |id: &str| drawn.iter().find(|d| d.id == id).unwrap();
    for a in &config.chambers {
        for b in &config.chambers {
            let (da, db) = (at(&a.id), at(&b.id));
            if a.x_m > b.x_m + 1.0 {
                assert!(da.x > db.x, "{} is east of {}: {da:?} {db:?}", a.id, b.id);
            }
            if a.y_m > b.y_m + 1.0 {
                assert!(da.y < db.y, "{} is north of {}: {da:?} {db:?}", a.id, b.id);
            }
        }
    }
}

#[tokio::test]
async fn the_plan_draws_the_demo_s_16_chambers_round_its_centre_and_a_tap_puts_a_chamber_s_advice_into_the_form()
 {
    let app = TestApp::start_with_demo().await;
    let engineer = app.token(Role::Engineer).await;
    let predicted = prediction(&app).await;
    let page = site_page_url(&app, &engineer);
    with_browser(|browser| async move {
        browser.set_window_size(1024, 1366).await.unwrap();
        browser.goto(&page).await.unwrap();
        let config = site_config();
        let drawn = drawn_chambers(&browser, 16).await;
        assert_placed_as(&config, &drawn);
        // Round: every chamber as far from the plan's centre as the others.
        let (cx, cy) = (
            drawn.iter().map(|d| d.x).sum::<f64>() / 16.0,
            drawn.iter().map(|d| d.y).sum::<f64>() / 16.0,
        );
        let r: Vec<f64> = drawn.iter().map(|d| (d.x - cx).hypot(d.y - cy)).collect();
        let mean = r.iter().sum::<f64>() / 16.0;
        assert!(r.iter().all(|r| (r / mean - 1.0).abs() < 0.05), "{r:?}");
        let advice = predicted.advice.as_ref().expect("the demo's advice");
        for d in &drawn {
            let volume = format!("{:.0}", predicted.state.excavated_m3[&d.id]);
            let dig = format!("dig {:.0}", advice.dig_m3[&d.id]);
            assert!(d.label.contains(&volume) && d.label.contains(&dig), "{d:?}");
        }
        let caption = text(&browser, "#plan figcaption").await;
        let edge = format!("cutting edge at {:.2} m", predicted.state.depth_m);
        assert!(caption.contains(&edge), "{caption}");

        click(&browser, "#plan [data-chamber='C5']").await;
        let field = browser.find(Locator::Css("#f-C5")).await.unwrap();
        assert_eq!(
            field.prop("value").await.unwrap(),
            Some(format!("{:.0}", advice.dig_m3["C5"]))
        );
        let focused = browser
            .execute("return document.activeElement.id;", vec![])
            .await
            .unwrap();
        assert_eq!(focused, json!("f-C5"), "typing replaces it");
    })
    .await;
}

/// A rectangular caisson of 2 × 4 chambers, 40 m by 20 m: each chamber's blade
/// point on the long walls, north and south.
fn rectangular() -> SiteConfig {
    let mut config = site_config();
    config.caisson.outer_perimeter_m = Some(120.0);
    config.caisson.wall_plan_area_m2 = Some(144.0);
    config.chambers = [-15.0, -5.0, 5.0, 15.0]
        .iter()
        .enumerate()
        .flat_map(|(i, &x)| {
            [(10.0, "N"), (-10.0, "S")].map(|(y, side)| Chamber {
                id: format!("{side}{}", i + 1),
                plan_area_m2: 100.0,
                blade_length_m: 10.0,
                x_m: x,
                y_m: y,
            })
        })
        .collect();
    config
}

#[tokio::test]
async fn the_plan_of_a_rectangular_caisson_is_a_grid_each_chamber_filled_by_how_far_it_is_dug_ahead()
 {
    let app = TestApp::start().await;
    let config = rectangular();
    app.create_site_with(&config).await;
    // N1 dug 80 m³ more than the others: 0.7 m of soil ahead of their mean.
    let mut chambers: Vec<ChamberVolume> = config
        .chambers
        .iter()
        .map(|c| chamber(&c.id, 40.0))
        .collect();
    chambers[0].excavated_m3 = 120.0;
    app.record(&NewReading {
        chambers,
        ..reading(hours_ago(1.0), 3.2)
    })
    .await;
    let engineer = app.token(Role::Engineer).await;
    let page = app.url(&format!("/sites/{SITE}#token={engineer}"));
    with_browser(|browser| async move {
        browser.set_window_size(1024, 1366).await.unwrap();
        browser.goto(&page).await.unwrap();
        let drawn = drawn_chambers(&browser, 8).await;
        assert_placed_as(&config, &drawn);
        // Square cells of equal size: 10 m by 10 m each.
        let first = &drawn[0];
        for d in &drawn {
            assert!((d.width - first.width).abs() < 1.0, "{d:?} {first:?}");
            assert!((d.height - d.width).abs() < 1.0, "{d:?}");
        }
        let at = |id: &str| drawn.iter().find(|d| d.id == id).unwrap();
        assert!(at("N1").label.contains("+0.70"), "{:?}", at("N1"));
        assert!(at("S4").label.contains("−0.10"), "{:?}", at("S4"));
        assert_ne!(at("N1").fill, at("S4").fill);
        assert_eq!(at("S3").fill, at("S4").fill, "equally behind");
    })
    .await;
}
