//! Issue 30: automated feeds (API.md, "Feeds"): a backlog imported at once leaves
//! the site as the same readings posted one by one.

use std::time::Duration;

use crate::helpers::histories;
use crate::helpers::*;
use caisson_watch::domain::alert::{AlertKind, Alerts, Level};
use caisson_watch::domain::feed::{FeedSource, PAYLOAD_KEPT, Rejected};
use caisson_watch::domain::prediction::Prediction;
use caisson_watch::domain::reading::{Imported, NewReading, Reading};
use reqwest::StatusCode;

const ONE_BY_ONE: &str = "posted";
const AT_ONCE: &str = "imported";

/// Readings of the SB replay every 20 minutes, some chambers left out now and then
/// (they keep their volume), the caisson tilting north over the last ones so that
/// a tilt alert is open at the end.
fn stream() -> Vec<NewReading> {
    let mut readings = histories::history_every(1.3, 0.8, 40, 1.0 / 3.0);
    let n = readings.len();
    for (k, r) in readings.iter_mut().enumerate() {
        if k % 7 == 3 {
            r.chambers.remove(k % r.chambers.len());
        }
        if k + 5 >= n {
            r.tilt_ns_deg = 0.2 * (k + 6 - n) as f64;
        }
        r.client_id = Some(format!("stream-{k}"));
    }
    readings
}

fn chamber_ids() -> Vec<String> {
    site_config()
        .chambers
        .iter()
        .map(|c| c.id.clone())
        .collect()
}

/// The readings as one CSV file in the export's format (a chamber left out is an
/// empty cell).
pub(crate) fn csv_of(readings: &[NewReading]) -> String {
    let chambers = chamber_ids();
    let mut csv = format!(
        "taken_at,depth_m,tilt_ns_deg,tilt_ew_deg,{},client_id\n",
        chambers
            .iter()
            .map(|c| format!("{c}_excavated_m3"))
            .collect::<Vec<_>>()
            .join(",")
    );
    for r in readings {
        let volumes: Vec<String> = chambers
            .iter()
            .map(|id| {
                r.chambers
                    .iter()
                    .find(|c| &c.id == id)
                    .map_or_else(String::new, |c| c.excavated_m3.to_string())
            })
            .collect();
        csv.push_str(&format!(
            "{},{},{},{},{},{}\n",
            r.taken_at.to_rfc3339(),
            r.depth_m,
            r.tilt_ns_deg,
            r.tilt_ew_deg,
            volumes.join(","),
            r.client_id.as_deref().unwrap_or_default()
        ));
    }
    csv
}

async fn create(app: &TestApp, site: &str) {
    let reply = app
        .post(ADMIN, &format!("/api/v1/sites?id={site}"), &site_config())
        .await;
    assert_eq!(reply.status, StatusCode::CREATED, "{}", reply.body);
}

/// Waits until the background job has derived every reading of `site`.
async fn derived(app: &TestApp, site: &str) {
    let gauge = format!("caisson_readings_underived{{site=\"{site}\"}} 0");
    eventually(Duration::from_secs(60), "every reading derived", || async {
        let metrics = app.get(ADMIN, "/metrics").await.body;
        metrics.lines().any(|l| l == gauge).then_some(())
    })
    .await;
}

/// What the site shows: its prediction (without what names the reading or the
/// time it was computed), its open alerts' kinds and levels, and its charts.
async fn shown(
    app: &TestApp,
    site: &str,
) -> (serde_json::Value, Vec<(AlertKind, Level)>, Vec<String>) {
    let path = format!("/api/v1/sites/{site}");
    let prediction: Prediction = app
        .get(ADMIN, &format!("{path}/prediction"))
        .await
        .expect(StatusCode::OK);
    let mut prediction = serde_json::to_value(prediction).unwrap();
    for varies in ["reading_id", "computed_at"] {
        prediction.as_object_mut().unwrap().remove(varies);
    }
    let alerts: Alerts = app
        .get(ADMIN, &format!("{path}/alerts"))
        .await
        .expect(StatusCode::OK);
    let open = alerts.open.iter().map(|a| (a.kind, a.level)).collect();
    let mut charts = Vec::new();
    for chart in ["depth-time.svg", "depth-excavation.svg", "ks-time.svg"] {
        let reply = app.get(ADMIN, &format!("{path}/charts/{chart}")).await;
        assert_eq!(reply.status, StatusCode::OK, "{chart}: {}", reply.body);
        charts.push(reply.body.replace(site, "SITE"));
    }
    (prediction, open, charts)
}

#[tokio::test]
async fn a_backlog_imported_at_once_shows_what_the_same_readings_posted_one_by_one_show() {
    let app = TestApp::start().await;
    let readings = stream();
    for site in [ONE_BY_ONE, AT_ONCE] {
        create(&app, site).await;
    }
    for r in &readings {
        let reply = app
            .post(ADMIN, &format!("/api/v1/sites/{ONE_BY_ONE}/readings"), r)
            .await;
        assert_eq!(reply.status, StatusCode::CREATED, "{}", reply.body);
    }
    let imported: Imported = app
        .post_csv(
            ADMIN,
            &format!("/api/v1/sites/{AT_ONCE}/readings"),
            &csv_of(&readings),
        )
        .await
        .expect(StatusCode::CREATED);
    assert_eq!((imported.imported, imported.skipped), (readings.len(), 0));
    for site in [ONE_BY_ONE, AT_ONCE] {
        derived(&app, site).await;
    }

    let (posted, imported) = (shown(&app, ONE_BY_ONE).await, shown(&app, AT_ONCE).await);
    assert_eq!(posted.0, imported.0, "the prediction");
    assert!(
        posted.1.iter().any(|(kind, _)| *kind == AlertKind::Tilt),
        "the stream ends tilted: {:?}",
        posted.1
    );
    assert_eq!(posted.1, imported.1, "the open alerts");
    for (chart, (one_by_one, at_once)) in ["depth-time", "depth-excavation", "ks-time"]
        .iter()
        .zip(posted.2.iter().zip(&imported.2))
    {
        assert!(one_by_one == at_once, "the {chart} chart differs");
    }
    let stored = |site: &'static str| {
        let app = &app;
        async move {
            let readings: Vec<Reading> = app
                .get(ADMIN, &format!("/api/v1/sites/{site}/readings"))
                .await
                .expect(StatusCode::OK);
            readings
                .into_iter()
                .map(|r| (r.taken_at, r.depth_m, r.chambers, r.client_id))
                .collect::<Vec<_>>()
        }
    };
    assert_eq!(stored(ONE_BY_ONE).await, stored(AT_ONCE).await);
}

#[tokio::test]
async fn a_row_that_breaks_the_volume_order_of_the_stored_readings_is_refused_by_row() {
    let app = TestApp::start().await;
    app.create_site().await;
    let readings = stream();
    let (early, late) = readings.split_at(20);
    app.post_csv(
        ADMIN,
        &format!("/api/v1/sites/{SITE}/readings"),
        &csv_of(late),
    )
    .await
    .expect::<Imported>(StatusCode::CREATED);
    // The early rows slot in before the stored ones, but one of them claims more
    // than the first stored reading holds.
    let mut early = early.to_vec();
    early[15].chambers[0].excavated_m3 = late[0].chambers[0].excavated_m3 + 1.0;
    let chamber = early[15].chambers[0].id.clone();
    let refused = app
        .post_csv(
            ADMIN,
            &format!("/api/v1/sites/{SITE}/readings"),
            &csv_of(&early),
        )
        .await
        .error(StatusCode::UNPROCESSABLE_ENTITY);
    assert_eq!(
        refused.field.as_deref(),
        Some(format!("row 17: {chamber}_excavated_m3").as_str()),
        "{}",
        refused.message
    );
    assert_eq!(
        app.readings().await.len(),
        late.len(),
        "nothing more is stored"
    );
}

#[tokio::test]
async fn a_csv_import_over_the_import_limit_is_a_413_and_one_under_it_may_exceed_the_body_limit() {
    let app = TestApp::start_with(|c| {
        // The site's config fits; a fifth of the history does not.
        c.body_limit_bytes = 10_000;
        c.import_limit_bytes = 40_000;
    })
    .await;
    app.create_site().await;
    let readings = histories::history_every(1.3, 0.8, 400, 1.0 / 3.0);
    let small = csv_of(&readings[..80]);
    assert!(
        small.len() > 10_000 && small.len() < 40_000,
        "{}",
        small.len()
    );
    let imported: Imported = app
        .post_csv(ADMIN, &format!("/api/v1/sites/{SITE}/readings"), &small)
        .await
        .expect(StatusCode::CREATED);
    assert_eq!(imported.imported, 80);
    let large = csv_of(&readings);
    assert!(large.len() > 40_000, "{}", large.len());
    let refused = app
        .post_csv(ADMIN, &format!("/api/v1/sites/{SITE}/readings"), &large)
        .await
        .error(StatusCode::PAYLOAD_TOO_LARGE);
    assert!(refused.message.contains("40000"), "{}", refused.message);
    assert_eq!(app.readings().await.len(), 80, "nothing more is stored");
}

/// The SB site with its TOA5 columns mapped as a CR1000X program names them.
fn site_with_toa5() -> caisson_watch::model::SiteConfig {
    let mut config = site_config();
    let chambers: serde_json::Map<String, serde_json::Value> = config
        .chambers
        .iter()
        .map(|c| (c.id.clone(), format!("Vol_{}", c.id).into()))
        .collect();
    config.feeds = Some(
        serde_json::from_value(serde_json::json!({"toa5": {
            "taken_at": "TIMESTAMP", "depth_m": "Depth_m", "tilt_ns_deg": "TiltNS_deg",
            "tilt_ew_deg": "TiltEW_deg", "chambers": chambers, "utc_offset": "+08:00"
        }}))
        .unwrap(),
    );
    config
}

/// `readings` as a CR1000X writes a table (TOA5): the environment line, field
/// names, units and processing, every text quoted, CRLF line ends, the logger's
/// local time (+08:00) without an offset, `"NAN"` where a sensor gave nothing.
fn toa5_of(readings: &[NewReading]) -> String {
    let chambers = chamber_ids();
    let quoted = |cells: Vec<String>| {
        cells
            .iter()
            .map(|c| format!("\"{c}\""))
            .collect::<Vec<_>>()
            .join(",")
    };
    let mut names = vec!["TIMESTAMP", "RECORD", "Depth_m", "TiltNS_deg", "TiltEW_deg"]
        .into_iter()
        .map(String::from)
        .collect::<Vec<_>>();
    names.extend(chambers.iter().map(|c| format!("Vol_{c}")));
    let mut units = vec!["TS", "RN", "m", "deg", "deg"]
        .into_iter()
        .map(String::from)
        .collect::<Vec<_>>();
    units.extend(chambers.iter().map(|_| "m3".to_string()));
    let mut processing = vec![String::new(), String::new()];
    processing.extend(names[2..].iter().map(|_| "Smp".to_string()));
    let mut text = format!(
        "\"TOA5\",\"SB-caisson\",\"CR1000X\",\"48213\",\"CR1000X.Std.07.02\",\"CPU:caisson.CR1X\",\"52311\",\"Survey\"\r\n{}\r\n{}\r\n{}\r\n",
        quoted(names),
        quoted(units),
        quoted(processing)
    );
    let local = chrono::FixedOffset::east_opt(8 * 3600).unwrap();
    for (record, r) in readings.iter().enumerate() {
        let mut cells = vec![
            format!(
                "\"{}\"",
                r.taken_at.with_timezone(&local).format("%Y-%m-%d %H:%M:%S")
            ),
            record.to_string(),
            r.depth_m.to_string(),
            r.tilt_ns_deg.to_string(),
            r.tilt_ew_deg.to_string(),
        ];
        cells.extend(chambers.iter().map(|id| {
            r.chambers
                .iter()
                .find(|c| &c.id == id)
                .map_or_else(|| "\"NAN\"".to_string(), |c| c.excavated_m3.to_string())
        }));
        text.push_str(&cells.join(","));
        text.push_str("\r\n");
    }
    text
}

/// The file named `name` in `folder`, once there.
async fn arrives(folder: &std::path::Path, name: &str) {
    let path = folder.join(name);
    eventually(
        Duration::from_secs(30),
        &format!("{}", path.display()),
        || async { path.exists().then_some(()) },
    )
    .await;
}

/// The drop folder looked at (every 0.5 s) once a file is written, and again
/// once it has been unchanged for the 2 s that make it complete.
async fn unchanged_past_settling(app: &TestApp) {
    app.clock.turn(Duration::from_millis(500)).await;
    app.clock.turn(Duration::from_secs(2)).await;
}

#[tokio::test]
async fn files_dropped_for_a_site_are_imported_once_complete_and_moved_with_their_reason() {
    let drop = tempfile::tempdir().unwrap();
    let dir = drop.path().to_path_buf();
    let app = TestApp::start_with(|c| c.drop_dir = Some(dir.clone())).await;
    app.create_site_with(&site_with_toa5()).await;
    let site_dir = dir.join(SITE);
    std::fs::create_dir(&site_dir).unwrap();
    let readings = stream();

    // Written as `.part`, then renamed: taken at once.
    let toa5 = toa5_of(&readings[..30]);
    std::fs::write(site_dir.join("Survey_1.dat.part"), &toa5).unwrap();
    // The folder looked at (every 0.5 s) while it is a part.
    app.clock.turn(Duration::from_millis(500)).await;
    std::fs::rename(
        site_dir.join("Survey_1.dat.part"),
        site_dir.join("Survey_1.dat"),
    )
    .unwrap();
    arrives(&site_dir.join("done"), "Survey_1.dat").await;
    let stored = app.readings().await;
    assert_eq!(stored.len(), 30);
    assert_eq!(stored[0].recorded_by, "feed:file");
    let left_out = readings[3].chambers.len();
    assert_eq!(
        stored[3].chambers.len(),
        left_out,
        "the NAN volume is left out"
    );

    // The same content again, written in place: taken once it stopped growing,
    // and nothing new is stored.
    std::fs::write(site_dir.join("Survey_1_again.dat"), &toa5).unwrap();
    unchanged_past_settling(&app).await;
    arrives(&site_dir.join("done"), "Survey_1_again.dat").await;
    assert_eq!(app.readings().await.len(), 30, "the same content twice");

    // A CSV file with a bad row fails with the answer a POST would have had.
    let mut bad = readings[30..].to_vec();
    bad[1].depth_m = 99.0;
    std::fs::write(site_dir.join("late.csv"), csv_of(&bad)).unwrap();
    unchanged_past_settling(&app).await;
    arrives(&site_dir.join("failed"), "late.csv.reason.json").await;
    assert!(site_dir.join("failed/late.csv").exists());
    let reason: serde_json::Value = serde_json::from_slice(
        &std::fs::read(site_dir.join("failed/late.csv.reason.json")).unwrap(),
    )
    .unwrap();
    assert_eq!(reason["error"]["field"], "row 3: depth_m", "{reason}");
    assert_eq!(app.readings().await.len(), 30, "nothing of the failed file");
    let rejected: Vec<Rejected> = app
        .get(ADMIN, &format!("/api/v1/sites/{SITE}/rejected"))
        .await
        .expect(StatusCode::OK);
    assert_eq!(rejected.len(), 1, "{rejected:?}");
    let (kept, csv) = (&rejected[0], csv_of(&bad));
    assert_eq!(
        (kept.source, kept.origin.as_str()),
        (FeedSource::File, "late.csv")
    );
    assert_eq!(kept.error, reason["error"]);
    assert_eq!(kept.payload, csv[..csv.len().min(PAYLOAD_KEPT)]);

    let health: serde_json::Value = app
        .get(ADMIN, "/api/v1/health")
        .await
        .expect(StatusCode::OK);
    assert_eq!(health["feeds"]["drop_dir"]["pending"], 0, "{health}");
    let metrics = app.get(ADMIN, "/metrics").await.body;
    for (outcome, n) in [("stored", 2), ("rejected", 1)] {
        let line =
            format!("caisson_feed_messages_total{{feed=\"file\",outcome=\"{outcome}\"}} {n}");
        assert!(metrics.lines().any(|l| l == line), "{line} in:\n{metrics}");
    }
}
