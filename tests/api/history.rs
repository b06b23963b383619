//! Long histories (API.md, "Long histories"): charts thinned to their pixel
//! columns with every extreme kept, exports streamed in bounded memory, and the
//! automatic re-fit out of the post.

use std::path::Path;
use std::time::Duration;

use chrono::TimeDelta;
use reqwest::StatusCode;

use crate::helpers::binary::Server;
use crate::helpers::histories;
use crate::helpers::processes::{BIN, NO_DEMO};
use crate::helpers::*;
use caisson_watch::domain::prediction::Prediction;
use caisson_watch::domain::reading::{Imported, NewReading};
use caisson_watch::domain::site::CalibrationResult;
use caisson_watch::domain::site::Site;

/// A survey feed's readings every 10 minutes up to an hour ago, the caisson
/// sinking 2 mm a reading, every chamber dug alike, with a fall of `fall_m` at
/// reading `fall_at`: as import files.
fn feed(readings: usize, fall_at: usize, fall_m: f64) -> Vec<String> {
    files(&feed_rows(readings, fall_at, fall_m))
}

fn feed_rows(readings: usize, fall_at: usize, fall_m: f64) -> Vec<String> {
    let chambers = site_config().chambers.len();
    let first = hours_ago(1.0) - TimeDelta::minutes(10 * readings as i64);
    (0..readings)
        .map(|k| {
            let depth = 5.0 + 0.002 * k as f64 + if k >= fall_at { fall_m } else { 0.0 };
            let volume = format!("{:.2}", 10.0 + 0.05 * k as f64);
            let taken_at = first + TimeDelta::minutes(10 * k as i64);
            format!(
                "{},{depth:.3},0.01,-0.02,{},feed-{k}\n",
                taken_at.to_rfc3339(),
                vec![volume; chambers].join(",")
            )
        })
        .collect()
}

/// Import files of `rows`, 500 at most each: a debug build on a loaded
/// PostgreSQL takes up to 10 ms a row, and an import has 27 s to commit.
fn files(rows: &[String]) -> Vec<String> {
    let chambers: Vec<String> = site_config()
        .chambers
        .iter()
        .map(|c| c.id.clone())
        .collect();
    let header = format!(
        "taken_at,depth_m,tilt_ns_deg,tilt_ew_deg,{},client_id\n",
        chambers
            .iter()
            .map(|c| format!("{c}_excavated_m3"))
            .collect::<Vec<_>>()
            .join(",")
    );
    rows.chunks(500)
        .map(|chunk| format!("{header}{}", chunk.concat()))
        .collect()
}

async fn import(app: &TestApp, files: &[String]) {
    for file in files {
        let imported: Imported = app
            .post_csv(ADMIN, &format!("/api/v1/sites/{SITE}/readings"), file)
            .await
            .expect(StatusCode::CREATED);
        assert!(imported.imported > 0, "{imported:?}");
    }
}

/// The chart's SVG, after checking the answer.
async fn chart(app: &TestApp, name: &str, query: &str) -> String {
    let reply = app
        .get(ADMIN, &format!("/api/v1/sites/{SITE}/charts/{name}{query}"))
        .await;
    assert_eq!(reply.status, StatusCode::OK, "{}", reply.body);
    reply.body
}

/// The points of the readings' line (drawn 3 px wide in ink), in pixels.
fn measured_points(svg: &str) -> Vec<(f64, f64)> {
    let mut lines: Vec<&str> = svg
        .split("<polyline")
        .skip(1)
        .filter(|p| p.contains(r##"stroke="#111111""##) && p.contains(r#"stroke-width="3""#))
        .collect();
    // The last is the legend's sample of the line.
    lines.pop();
    lines
        .into_iter()
        .flat_map(|p| {
            let points = p
                .split("points=\"")
                .nth(1)
                .unwrap()
                .split('"')
                .next()
                .unwrap();
            points
                .split_whitespace()
                .map(|xy| {
                    let (x, y) = xy.split_once(',').unwrap();
                    (x.parse().unwrap(), y.parse().unwrap())
                })
                .collect::<Vec<_>>()
        })
        .collect()
}

/// The value at a height of the plot, read off the y axis' labels.
fn y_axis(svg: &str) -> impl Fn(f64) -> f64 {
    let ticks: Vec<(f64, f64)> = svg
        .split("<text")
        .skip(1)
        .filter_map(|t| {
            let attr = |name: &str| -> Option<f64> {
                t.split(&format!(" {name}=\""))
                    .nth(1)?
                    .split('"')
                    .next()?
                    .parse()
                    .ok()
            };
            let value: f64 = t
                .split('>')
                .nth(1)?
                .split('<')
                .next()?
                .trim()
                .parse()
                .ok()?;
            // The y axis' labels end at its left edge.
            t.contains(r#"text-anchor="end""#)
                .then_some((attr("y")?, value))
        })
        .collect();
    assert!(ticks.len() >= 2, "y labels in {svg}");
    let ((y0, v0), (y1, v1)) = (ticks[0], ticks[ticks.len() - 1]);
    move |y| v0 + (y - y0) * (v1 - v0) / (y1 - y0)
}

#[tokio::test]
async fn a_chart_of_a_long_history_keeps_the_falls_lowest_point_after_thinning() {
    let app = TestApp::start().await;
    app.create_site().await;
    let readings = 3_000;
    import(&app, &feed(readings, 1_700, 1.5)).await;
    let svg = chart(&app, "depth-time.svg", "").await;
    let points = measured_points(&svg);
    assert!(
        points.len() <= 2 * 700,
        "{} points for {readings} readings",
        points.len()
    );
    let depth = y_axis(&svg);
    let deepest = points.iter().map(|p| depth(p.1)).fold(f64::MIN, f64::max);
    // The fall took the caisson 1.5 m down; the last reading is the deepest.
    let expected = 5.0 + 0.002 * (readings - 1) as f64 + 1.5;
    assert!(
        (deepest - expected).abs() < 0.1,
        "deepest drawn {deepest} m, the readings reach {expected} m"
    );
    // Before the fall the line shows the reading just above it, 1.5 m higher.
    let before = 5.0 + 0.002 * 1_699.0;
    let near = points
        .iter()
        .map(|p| depth(p.1))
        .filter(|d| (d - before).abs() < 0.1)
        .count();
    assert!(
        near > 0,
        "no point near the depth before the fall, {before} m"
    );
}

#[tokio::test]
async fn a_charts_answer_stays_within_its_limit_as_the_history_grows() {
    let app = TestApp::start().await;
    app.create_site().await;
    let mut sizes = Vec::new();
    // A feed, then the same feed grown four times as long: its chart is no larger.
    let rows = feed_rows(4_000, 500, 0.5);
    for (readings, more) in [(1_000, &rows[..1_000]), (4_000, &rows[1_000..])] {
        import(&app, &files(more)).await;
        let all = chart(&app, "depth-time.svg", "").await;
        let ks = chart(&app, "ks-time.svg", "").await;
        let excavation = chart(&app, "depth-excavation.svg", "").await;
        for svg in [&all, &ks, &excavation] {
            assert!(svg.len() < 150_000, "{} bytes at {readings}", svg.len());
            assert!(measured_points(svg).len() <= 2 * 700);
        }
        sizes.push(all.len());
        // The window reads only its own readings: one every 10 minutes.
        let last_day = measured_points(&chart(&app, "depth-time.svg", "?hours=24").await);
        assert_eq!(last_day.len(), 24 * 6 + 1, "at {readings}");
    }
    assert!(sizes[1] < sizes[0] * 2, "{sizes:?}");
}

#[tokio::test]
async fn the_k_s_chart_draws_every_reading_once_they_are_derived_in_the_background() {
    let app = TestApp::start().await;
    app.create_site().await;
    // Imported readings are derived by the background job, not by the import.
    import(&app, &feed(300, 1_000, 0.0)).await;
    eventually(
        Duration::from_secs(30),
        "every reading on the K_s chart",
        || async {
            let points = measured_points(&chart(&app, "ks-time.svg", "").await);
            (points.len() == 300).then_some(())
        },
    )
    .await;
    // A reading posted after them is on it at once, from its prediction.
    let latest = app.readings().await.pop().unwrap();
    let mut next = reading(hours_ago(0.5), latest.depth_m + 0.002);
    next.chambers = latest.chambers.clone();
    app.record(&next).await;
    let points = measured_points(&chart(&app, "ks-time.svg", "").await);
    assert_eq!(points.len(), 301);
}

#[tokio::test]
async fn the_automatic_re_fit_runs_after_the_post_that_asks_for_it() {
    let app = TestApp::start().await;
    let mut config = site_config();
    config.recalibrate_every_readings = Some(10);
    app.create_site_with(&config).await;
    let readings = histories::history(1.3, 0.8, 10);
    for r in &readings[..9] {
        app.record(r).await;
    }
    let tenth = app.record(&readings[9]).await;
    assert_eq!(
        tenth.prediction.site_revision, 1,
        "the post answers with the factors it found, not waiting for the fit"
    );
    let refitted: Prediction = eventually(Duration::from_secs(30), "the re-fit", || async {
        let p: Prediction = app.prediction().await.expect(StatusCode::OK);
        (p.site_revision == 2).then_some(p)
    })
    .await;
    assert_banded(&refitted);
    let site: Site = app
        .get(ADMIN, &format!("/api/v1/sites/{SITE}"))
        .await
        .expect(StatusCode::OK);
    assert_ne!(site.config.coefficients.blade_factor, 1.0);
    // The next reading's prediction is made with the fitted factors.
    let eleventh = app.record(&readings[10]).await;
    assert_eq!(eleventh.prediction.site_revision, 2);
    assert_banded(&eleventh.prediction);
}

#[tokio::test]
async fn a_back_analysis_of_a_10_minute_feed_fits_a_sample_12_hours_apart_and_finds_the_factors() {
    let app = TestApp::start().await;
    app.create_site().await;
    // 21 days of the replay every 10 minutes: a fit of each would take 3,000.
    let readings = histories::history_every(1.3, 0.8, 3_000, 1.0 / 6.0);
    import(&app, &csv_of(&readings)).await;
    let fit: CalibrationResult = app
        .post(
            ADMIN,
            &format!("/api/v1/sites/{SITE}/calibrate"),
            &serde_json::json!({}),
        )
        .await
        .expect(StatusCode::OK);
    assert!(
        fit.readings_used <= 45,
        "one a 12 h and the latest: {fit:?}"
    );
    assert!((fit.blade_factor / 1.3 - 1.0).abs() < 0.01, "{fit:?}");
    assert!((fit.friction_factor / 0.8 - 1.0).abs() < 0.01, "{fit:?}");
}

/// Readings as import files.
fn csv_of(readings: &[NewReading]) -> Vec<String> {
    let chambers: Vec<String> = site_config()
        .chambers
        .iter()
        .map(|c| c.id.clone())
        .collect();
    let rows: Vec<String> = readings
        .iter()
        .enumerate()
        .map(|(k, r)| {
            let volumes: Vec<String> = chambers
                .iter()
                .map(|id| {
                    let v = r.chambers.iter().find(|c| &c.id == id).unwrap();
                    v.excavated_m3.to_string()
                })
                .collect();
            format!(
                "{},{},{},{},{},replay-{k}\n",
                r.taken_at.to_rfc3339(),
                r.depth_m,
                r.tilt_ns_deg,
                r.tilt_ew_deg,
                volumes.join(",")
            )
        })
        .collect();
    files(&rows)
}

/// Waits until the background job has derived every reading (its batches would
/// count in the server's memory).
async fn underived_none(client: &reqwest::Client, server: &Server) {
    eventually(
        Duration::from_secs(120),
        "every reading derived",
        || async {
            let metrics = client
                .get(server.url("/metrics"))
                .bearer_auth(ADMIN)
                .send()
                .await
                .ok()?
                .text()
                .await
                .ok()?;
            let pending = metrics.lines().find(|l| {
                l.starts_with(&format!("caisson_readings_underived{{site=\"{SITE}\"}}"))
            })?;
            pending.ends_with(" 0").then_some(())
        },
    )
    .await;
}

/// Every reading of `SITE` as JSON and as CSV, read as it comes: the bytes.
async fn export_all(client: &reqwest::Client, server: &Server, readings: usize) -> usize {
    let mut bytes = 0;
    for (accept, row_end) in [("application/json", "\"void\":"), ("text/csv", "\n")] {
        let mut res = client
            .get(server.url(&format!("/api/v1/sites/{SITE}/readings")))
            .bearer_auth(ADMIN)
            .header("accept", accept)
            .send()
            .await
            .unwrap()
            .error_for_status()
            .unwrap();
        let mut body = Vec::new();
        let mut rows = 0;
        while let Some(chunk) = res.chunk().await.unwrap() {
            bytes += chunk.len();
            body.extend_from_slice(&chunk);
            // Counted as it comes, so the test holds one chunk, not the answer.
            let text = String::from_utf8_lossy(&body);
            let whole = text.rfind(row_end).map_or(0, |i| i + row_end.len());
            rows += text[..whole].matches(row_end).count();
            body.drain(..whole);
        }
        // The CSV has its header line besides.
        let expected = readings + usize::from(accept == "text/csv");
        assert_eq!(rows, expected, "{accept}");
    }
    bytes
}

#[tokio::test]
async fn an_export_of_a_long_history_keeps_the_servers_memory_bounded() {
    let dir = tempfile::tempdir().unwrap();
    let db = dir.path().join("long.db");
    let server = Server::start_with(Path::new(BIN), &db, "127.0.0.1:0", ADMIN, &[NO_DEMO]);
    let client = reqwest::Client::new();
    client
        .post(server.url(&format!("/api/v1/sites?id={SITE}")))
        .bearer_auth(ADMIN)
        .json(&site_config())
        .send()
        .await
        .unwrap()
        .error_for_status()
        .unwrap();
    let files = feed(12_000, 100_000, 0.0);
    let (mut grew_kib, mut exported) = (Vec::new(), Vec::new());
    // The history, then twice as long: its export takes no more memory.
    let (first, second) = files.split_at(files.len() / 2);
    for (half, readings) in [(first, 6_000), (second, 12_000)] {
        for file in half {
            client
                .post(server.url(&format!("/api/v1/sites/{SITE}/readings")))
                .bearer_auth(ADMIN)
                .header("content-type", "text/csv")
                .body(file.clone())
                .send()
                .await
                .unwrap()
                .error_for_status()
                .unwrap();
        }
        underived_none(&client, &server).await;
        let before = server.memory_kib().unwrap().peak_kib;
        exported.push(export_all(&client, &server, readings).await);
        grew_kib.push(server.memory_kib().unwrap().peak_kib.saturating_sub(before));
    }
    assert!(exported[1] > 12_000_000, "{exported:?} bytes exported");
    // Whatever the export's pages leave in the database's caches is bounded (a
    // few MB); an answer built whole would take more than its own size.
    assert!(
        grew_kib[1] * 1024 < exported[1] as u64 * 3 / 4,
        "the peak grew by {grew_kib:?} KiB for exports of {exported:?} bytes"
    );
}
