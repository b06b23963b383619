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
use caisson_watch::domain::reading::{ChamberVolume, Imported, NewReading};
use caisson_watch::domain::site::CalibrationResult;
use caisson_watch::domain::site::Site;
use caisson_watch::store::Store;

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
    files_with("client_id", rows)
}

/// [`files`] with `last` (comma-separated) as the columns after the volumes.
fn files_with(last: &str, rows: &[String]) -> Vec<String> {
    let chambers: Vec<String> = site_config()
        .chambers
        .iter()
        .map(|c| c.id.clone())
        .collect();
    let header = format!(
        "taken_at,depth_m,tilt_ns_deg,tilt_ew_deg,{},{last}\n",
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
async fn a_post_answers_while_the_automatic_re_fit_it_follows_is_still_running() {
    // The fit takes one run of the model; the post has the other.
    let app = TestApp::start_with(|c| c.model_runs = Some(2)).await;
    let mut config = site_config();
    config.recalibrate_every_readings = Some(1_000);
    app.create_site_with(&config).await;
    // A re-fit of 1,000 readings, each fitted: seconds of a debug build's model.
    let readings = histories::history_every(1.3, 0.8, 1_001, 1.0 / 6.0);
    import(&app, &csv_of(&readings[..999])).await;
    let asked = app.record(&readings[999]).await;
    let posted = std::time::Instant::now();
    let next = app.record(&readings[1_000]).await;
    let post_took = posted.elapsed();
    let site: Site = app
        .get(ADMIN, &format!("/api/v1/sites/{SITE}"))
        .await
        .expect(StatusCode::OK);
    assert_eq!(
        (
            asked.prediction.site_revision,
            next.prediction.site_revision,
            site.revision
        ),
        (1, 1, 1),
        "the post after the one that asked for a re-fit answered in {post_took:?}, \
         before the fit was stored"
    );
    let refitted = eventually(Duration::from_secs(120), "the re-fit", || async {
        let p: Prediction = app.prediction().await.expect(StatusCode::OK);
        (p.site_revision == 2).then_some(p)
    })
    .await;
    assert_banded(&refitted);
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
            let metrics = metrics_of(client, server).await?;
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

/// What `server` answers at `/metrics`, if it answers.
async fn metrics_of(client: &reqwest::Client, server: &Server) -> Option<String> {
    let reply = client.get(server.url("/metrics")).bearer_auth(ADMIN).send();
    reply.await.ok()?.text().await.ok()
}

/// The store of the app's database, opened beside the app's own.
async fn open_store(db: &str) -> Store {
    caisson_watch::store::open(db, Duration::from_secs(10))
        .await
        .unwrap()
}

#[tokio::test]
async fn a_sample_of_a_history_is_chosen_in_the_database_as_the_back_analysis_rule_says() {
    let app = TestApp::start().await;
    app.create_site().await;
    let chambers = site_config().chambers.len();
    // Minutes to each next reading: readings at one time, steps, gaps.
    let steps = [0, 10, 10, 3, 0, 47, 10, 600, 1, 10, 25, 0, 10];
    let readings = 300;
    let minutes: i64 = (0..readings).map(|k| steps[k % steps.len()]).sum();
    let mut at = hours_ago(1.0) - TimeDelta::minutes(minutes);
    let rows: Vec<String> = (0..readings)
        .map(|k| {
            at += TimeDelta::minutes(steps[k % steps.len()]);
            let volume = format!("{:.2}", 10.0 + 0.05 * k as f64);
            let void = if k % 17 == 5 { "typed twice" } else { "" };
            format!(
                "{},{:.3},0.01,-0.02,{},sample-{k},{void}\n",
                at.to_rfc3339(),
                5.0 + 0.002 * k as f64,
                vec![volume; chambers].join(",")
            )
        })
        .collect();
    // The later half first, so that ids are out of `taken_at` order.
    let (earlier, later) = rows.split_at(readings / 2);
    for file in [later, earlier] {
        import(&app, &files_with("client_id,void_reason", file)).await;
    }

    // The rule, as the back-analysis first made it over every reading's time.
    let mut counted: Vec<(i64, i64)> = app
        .readings()
        .await
        .iter()
        .filter(|r| r.void.is_none())
        .map(|r| (r.taken_at.timestamp_micros(), r.id))
        .collect();
    counted.sort_unstable();
    let n = counted.len();
    let apart = TimeDelta::minutes(25).num_microseconds().unwrap();
    let mut picked = vec![0];
    for (i, &(t, _)) in counted.iter().enumerate().take(n - 1) {
        if t - counted[picked[picked.len() - 1]].0 >= apart {
            picked.push(i);
        }
    }
    if picked.last() != Some(&(n - 1)) {
        picked.push(n - 1);
    }
    let expected: Vec<(i64, i64, i64)> = picked
        .iter()
        .enumerate()
        .map(|(k, &i)| {
            let next = picked.get(k + 1).copied().unwrap_or(n);
            (counted[i].1, counted[i].0, (next - i) as i64)
        })
        .collect();

    let store = open_store(&app.config.db).await;
    let sample = store
        .read()
        .await
        .unwrap()
        .surveys_apart(&SITE.into(), apart)
        .await
        .unwrap();
    let got: Vec<(i64, i64, i64)> = sample
        .iter()
        .map(|(s, stands_for)| (s.id, s.taken_at_us, *stands_for))
        .collect();
    assert!(expected.len() > 50, "{expected:?}");
    assert_eq!(got, expected);
    store.close().await;
}

#[tokio::test]
async fn a_reading_is_exported_with_each_volume_as_it_was_posted() {
    let app = TestApp::start().await;
    app.create_site().await;
    // Numbers whose shortest text takes all 17 digits, or an exponent.
    let awkward = [1.0 / 3.0, 0.1 + 0.2, 123.456_789_012_345_68, 1e-7, 5e-324];
    let mut posted = reading(hours_ago(1.0), 5.0);
    posted.chambers = site_config()
        .chambers
        .iter()
        .zip(awkward.iter().cycle())
        .map(|(c, v)| chamber(&c.id, *v))
        .collect();
    app.record(&posted).await;
    let volumes = |chambers: &[ChamberVolume]| -> Vec<(String, f64)> {
        chambers
            .iter()
            .map(|c| (c.id.clone(), c.excavated_m3))
            .collect()
    };
    let expected = volumes(&posted.chambers);
    let listed = app.readings().await.pop().unwrap();
    assert_eq!(volumes(&listed.chambers), expected);
    let csv = app
        .send(
            reqwest::Method::GET,
            &format!("/api/v1/sites/{SITE}/readings"),
            Some(ADMIN),
            None,
            Some("text/csv"),
        )
        .await
        .body;
    let mut lines = csv.lines();
    let header: Vec<&str> = lines.next().unwrap().split(',').collect();
    let row: Vec<&str> = lines.next().unwrap().split(',').collect();
    for (id, v) in &expected {
        let column = header
            .iter()
            .position(|h| *h == format!("{id}_excavated_m3"))
            .unwrap();
        assert_eq!(row[column].parse::<f64>().unwrap(), *v, "{id}");
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_claimed_re_fit_is_not_claimed_again_by_a_claim_made_meanwhile() {
    let app = TestApp::start().await;
    app.create_site().await;
    let db = app.config.db.clone();
    // No job of the app's to claim the re-fit first.
    let _stopped = app.stop().await;
    let store = open_store(&db).await;
    let now_us = chrono::Utc::now().timestamp_micros();
    let until_us = now_us + 300_000_000;
    let mut tx = store.write().await.unwrap();
    tx.request_refit(
        &SITE.into(),
        now_us,
        &caisson_watch::domain::actor::Actor::service("test"),
    )
    .await
    .unwrap();
    tx.commit().await.unwrap();
    let mut first = store.write().await.unwrap();
    let claimed = first.claim_refit("first", now_us, until_us).await.unwrap();
    assert_eq!(claimed.map(|(site, _)| site).as_deref(), Some(SITE));
    // A second claim while the first is not committed: on PostgreSQL it picks the
    // same re-fit and waits for the first's row, then must find it claimed.
    let second = tokio::spawn({
        let store = store.clone();
        async move {
            let mut tx = store.write().await.unwrap();
            let claimed = tx.claim_refit("second", now_us, until_us).await.unwrap();
            tx.commit().await.unwrap();
            claimed
        }
    });
    tokio::time::sleep(Duration::from_millis(500)).await;
    first.commit().await.unwrap();
    assert_eq!(second.await.unwrap(), None);
    store.close().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
#[ignore = "needs a PostgreSQL cluster in CAISSON_WATCH_TEST_PG: .ci/run's PostgreSQL pass runs it"]
async fn an_automatic_re_fit_is_made_once_by_two_processes_on_one_database() {
    let cluster = test_pg().unwrap_or_else(|| panic!("{TEST_PG} names no PostgreSQL cluster"));
    let db = fresh_pg_database(&cluster).await;
    let bin = std::path::PathBuf::from(env!("CARGO_BIN_EXE_caisson-watch"));
    // Both run the background jobs that claim re-fits.
    let servers: Vec<Server> = (0..2)
        .map(|_| Server::start(&bin, std::path::Path::new(&db), "127.0.0.1:0", ADMIN))
        .collect();
    let client = reqwest::Client::new();
    let post = async |server: &Server, path: String, body: &serde_json::Value| {
        client
            .post(server.url(&path))
            .bearer_auth(ADMIN)
            .json(body)
            .send()
            .await
            .unwrap()
            .error_for_status()
            .unwrap();
    };
    let mut config = site_config();
    config.recalibrate_every_readings = Some(10);
    let config = serde_json::to_value(&config).unwrap();
    let readings: Vec<serde_json::Value> = histories::history(1.3, 0.8, 10)[..10]
        .iter()
        .map(|r| serde_json::to_value(r).unwrap())
        .collect();
    let sites: Vec<String> = (0..4).map(|i| format!("refit-{i}")).collect();
    for (i, site) in sites.iter().enumerate() {
        post(&servers[i % 2], format!("/api/v1/sites?id={site}"), &config).await;
        for r in &readings[..9] {
            post(&servers[i % 2], format!("/api/v1/sites/{site}/readings"), r).await;
        }
    }
    // Every site's tenth reading at once, to each process in turn: both processes'
    // jobs wake to the same queue of re-fits.
    futures_util::future::join_all(sites.iter().enumerate().map(|(i, site)| {
        post(
            &servers[(i + 1) % 2],
            format!("/api/v1/sites/{site}/readings"),
            &readings[9],
        )
    }))
    .await;
    // The site's calibrations on its audit trail, and its revision.
    let calibrations = async |site: &str| -> (usize, i64) {
        let get = |path: String| client.get(servers[1].url(&path)).bearer_auth(ADMIN).send();
        let audit: Vec<serde_json::Value> = get(format!("/api/v1/sites/{site}/audit"))
            .await
            .unwrap()
            .json()
            .await
            .unwrap();
        let site: Site = get(format!("/api/v1/sites/{site}"))
            .await
            .unwrap()
            .json()
            .await
            .unwrap();
        let calibrated = audit.iter().filter(|e| e["action"] == "calibrated").count();
        (calibrated, site.revision)
    };
    for site in &sites {
        eventually(Duration::from_secs(60), "the re-fit", || async {
            (calibrations(site).await.0 > 0).then_some(())
        })
        .await;
    }
    // No re-fit left to claim (a re-fit's row goes with its fit's commit) and
    // neither process's model running one: no calibration can come any more.
    let queue = sqlx::PgPool::connect(&db).await.unwrap();
    eventually(Duration::from_secs(60), "every re-fit done", || async {
        let left: i64 = sqlx::query_scalar("SELECT count(*) FROM refits")
            .fetch_one(&queue)
            .await
            .ok()?;
        for server in &servers {
            let metrics = metrics_of(&client, server).await?;
            for state in ["running", "waiting"] {
                let idle = format!("caisson_model_runs{{state=\"{state}\"}} 0");
                metrics.lines().any(|l| l == idle).then_some(())?;
            }
        }
        (left == 0).then_some(())
    })
    .await;
    queue.close().await;
    for site in &sites {
        assert_eq!(
            calibrations(site).await,
            (1, 2),
            "{site}: one calibration, one revision after the first"
        );
    }
}
