//! Issue 33, the page at a glance, in real headless Chromium (sharing
//! `helpers::browser`'s one browser at a time): the demo surveyed with noise so
//! that its band has a width, the caisson's plan, charts a tablet can read, and
//! every site at once on `/`.

use caisson_watch::domain::access::Role;
use caisson_watch::domain::reading::{ChamberVolume, NewReading};
use caisson_watch::model::SiteConfig;
use caisson_watch::model::config::Chamber;
use caisson_watch::service::DEMO_SITE_ID;
use fantoccini::{Client, Locator};
use reqwest::StatusCode;
use serde::Deserialize;
use serde_json::json;

use crate::helpers::browser::{click, text, wait_for, with_browser};
use crate::helpers::demo::{prediction, readings, site_page_url};
use crate::helpers::{ADMIN, SITE, TestApp, chamber, hours_ago, reading, site_config};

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

        // The shift report draws it too, where the config puts each chamber.
        browser
            .goto(&app.url(&format!("/sites/{DEMO_SITE_ID}/report")))
            .await
            .unwrap();
        assert_placed_as(&config, &drawn_chambers(&browser, 16).await);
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

// --- Charts a tablet can read --------------------------------------------------------

#[tokio::test]
async fn the_charts_fill_their_column_at_1024_px_with_labels_of_12_px_or_more_and_show_the_value_under_a_finger()
 {
    let app = TestApp::start_with_demo().await;
    let viewer = app.token(Role::Viewer).await;
    let depths: Vec<String> = readings(&app)
        .await
        .iter()
        .map(|r| format!("{:.2} m", r.depth_m))
        .collect();
    let page = site_page_url(&app, &viewer);
    with_browser(|browser| async move {
        browser.set_window_size(1024, 1366).await.unwrap();
        browser.goto(&page).await.unwrap();
        wait_for("the three charts", async || {
            let svgs = browser.find_all(Locator::Css("#charts svg")).await.ok()?;
            (svgs.len() == 3).then_some(())
        })
        .await;
        drawn_chambers(&browser, 16).await;
        // Drawn at the width shown (one SVG pixel a screen pixel), across the column.
        let sizes = browser
            .execute(
                "return [...document.querySelectorAll('#charts figure')].map((f) => {
                   const svg = f.querySelector('svg');
                   return [svg.getBoundingClientRect().width, f.clientWidth, svg.getScreenCTM().a];
                 });",
                vec![],
            )
            .await
            .unwrap();
        let sizes: Vec<(f64, f64, f64)> = serde_json::from_value(sizes).unwrap();
        for (shown, column, scale) in &sizes {
            assert!(shown > &(column - 16.0) && shown <= column, "{sizes:?}");
            assert!((scale - 1.0).abs() < 0.02, "{sizes:?}");
        }
        // Every label of the charts and the plan as it is on screen.
        let smallest = browser
            .execute(
                "return Math.min(...[...document.querySelectorAll('#charts svg text, #plan svg text')]
                   .filter((t) => t.textContent.trim())
                   .map((t) => parseFloat(getComputedStyle(t).fontSize) * t.ownerSVGElement.getScreenCTM().a));",
                vec![],
            )
            .await
            .unwrap();
        let smallest = smallest.as_f64().unwrap();
        assert!(smallest >= 12.0, "a label of {smallest} px");

        // A finger at the plot's left edge: the first reading of the last 3 days.
        let at = |fraction: f64| {
            format!(
                "const fig = document.querySelector('#charts figure[data-chart=\"depth-time.svg\"]');
                 const svg = fig.querySelector('svg');
                 const [l, t, r, b] = svg.dataset.plot.split(' ').map(Number);
                 const box = svg.getBoundingClientRect();
                 const x = box.left + (l + (r - l) * {fraction}) * box.width / svg.viewBox.baseVal.width;
                 svg.dispatchEvent(new PointerEvent('pointerdown', {{ clientX: x, clientY: box.top + b / 2, bubbles: true }}));
                 return fig.querySelector('.readout').textContent;"
            )
        };
        let first = browser.execute(&at(0.0), vec![]).await.unwrap();
        let first = first.as_str().unwrap();
        assert!(
            depths.iter().any(|d| first.ends_with(&format!(": {d}"))),
            "{first}"
        );
        // At its right edge, the end of the predicted shift with its band: the demo's,
        // wider than a centimetre.
        let end = browser.execute(&at(1.0), vec![]).await.unwrap();
        let end = end.as_str().unwrap();
        let band = end
            .split("p10–p90 ")
            .nth(1)
            .unwrap_or_else(|| panic!("{end}"));
        let (p10, p90) = band.trim_end_matches(" m)").split_once('–').unwrap();
        let width = p90.parse::<f64>().unwrap() - p10.parse::<f64>().unwrap();
        assert!(width >= 0.01, "{end}");
        // Shaded, and edged so that it shows.
        let shaded = browser
            .execute(
                "const band = document.querySelector('#charts figure[data-chart=\"depth-time.svg\"] polygon');
                 return band ? band.getBoundingClientRect().height : 0;",
                vec![],
            )
            .await
            .unwrap();
        assert!(shaded.as_f64().unwrap() >= 1.0, "{shaded}");
    })
    .await;
}

#[tokio::test]
async fn a_chart_is_drawn_at_the_width_asked_for_and_a_width_no_screen_has_is_refused_naming_it() {
    let app = TestApp::start_with_demo().await;
    let charts = format!("/api/v1/sites/{DEMO_SITE_ID}/charts");
    let drawn = app
        .get(ADMIN, &format!("{charts}/ks-time.svg?width=430"))
        .await;
    assert_eq!(drawn.status, StatusCode::OK, "{}", drawn.body);
    assert!(
        drawn.body.contains(r#"width="430" height="240""#),
        "{}",
        &drawn.body[..300]
    );
    let spark = app
        .get(ADMIN, &format!("{charts}/sparkline.svg?width=240"))
        .await;
    assert!(
        spark.body.contains(r#"width="240" height="48""#),
        "{}",
        spark.body
    );
    for width in ["100", "2401", "430.5", "-430"] {
        let refused = app
            .get(ADMIN, &format!("{charts}/depth-time.svg?width={width}"))
            .await;
        let error = refused.error(StatusCode::UNPROCESSABLE_ENTITY);
        assert_eq!(error.field.as_deref(), Some("width"), "{width}");
    }
}

// --- Every site at once ------------------------------------------------------------------

/// A reading taken now at 5 m, nothing dug, whose level difference across the
/// diameter is `level_diff_m`.
fn tilted(level_diff_m: f64) -> NewReading {
    let diameter = site_config().caisson.outer_diameter_m;
    NewReading {
        tilt_ns_deg: (level_diff_m / diameter).asin().to_degrees(),
        tilt_ew_deg: 0.0,
        chambers: crate::helpers::all_chambers(0.0),
        ..reading(hours_ago(0.0), 5.0)
    }
}

#[tokio::test]
async fn the_site_list_puts_the_worst_open_alert_first_each_site_with_its_depth_k_s_age_and_sparkline()
 {
    let app = TestApp::start().await;
    let mut config = site_config();
    config.alerts.amber.tilt = Some(0.05);
    // By name the calm one would come first, the red one last.
    for (id, name, level_diff_m, taken_h_ago) in [
        ("a-calm", "A calm", 0.01, 0.0),
        ("b-amber", "B amber", 0.07, 0.0),
        ("c-red", "C red", 0.15, 30.0),
    ] {
        config.name = name.into();
        app.post(ADMIN, &format!("/api/v1/sites?id={id}"), &config)
            .await
            .expect::<serde_json::Value>(StatusCode::CREATED);
        let taken = NewReading {
            taken_at: hours_ago(taken_h_ago),
            ..tilted(level_diff_m)
        };
        app.post(ADMIN, &format!("/api/v1/sites/{id}/readings"), &taken)
            .await
            .expect::<serde_json::Value>(StatusCode::CREATED);
    }
    let viewer = app.token(Role::Viewer).await;
    let page = app.url(&format!("/#token={viewer}"));
    with_browser(|browser| async move {
        browser.set_window_size(1024, 1366).await.unwrap();
        browser.goto(&page).await.unwrap();
        let cards = wait_for("the three sites", async || {
            let cards = browser
                .execute(
                    "return [...document.querySelectorAll('#sites > li')].map((li) => ({
                       site: li.dataset.site, depth: li.querySelector('.depth')?.textContent,
                       ks: li.querySelector('.ks')?.dataset.level, open: li.querySelector('.count')?.dataset.open,
                       stale: li.querySelector('.when').dataset.stale, age: li.querySelector('.when').textContent,
                       spark: li.querySelectorAll('.spark svg circle, .spark svg polyline').length }));",
                    vec![],
                )
                .await
                .ok()?;
            let cards: Vec<serde_json::Value> = serde_json::from_value(cards).ok()?;
            (cards.len() == 3).then_some(cards)
        })
        .await;
        let order: Vec<&str> = cards.iter().map(|c| c["site"].as_str().unwrap()).collect();
        assert_eq!(order, ["c-red", "b-amber", "a-calm"], "{cards:?}");
        for card in &cards {
            assert_eq!(card["depth"], "5.00 m", "{card}");
            assert_eq!(card["ks"], "good", "{card}");
            assert_eq!(card["spark"], 1, "one reading, one dot: {card}");
        }
        // The red site's tilt, and once the stale check has run its silence too.
        assert_ne!(cards[0]["open"], "0", "{:?}", cards[0]);
        assert_eq!([&cards[1]["open"], &cards[2]["open"]], ["1", "0"]);
        // Its reading is older than its stale_after_h (4 h): grey.
        assert_eq!(cards[0]["stale"], "true", "{:?}", cards[0]);
        assert_eq!(cards[0]["age"], "30 h 0 min ago");
        assert_eq!(cards[1]["stale"], "false", "{:?}", cards[1]);
    })
    .await;
}
