//! Issue 30: automated feeds (API.md, "Feeds"): a backlog imported at once leaves
//! the site as the same readings posted one by one.

use std::time::Duration;

use crate::helpers::histories;
use crate::helpers::*;
use caisson_watch::domain::alert::{AlertKind, Alerts, Level};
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

/// The readings as one CSV file in the export's format (a chamber left out is an
/// empty cell).
fn csv_of(readings: &[NewReading]) -> String {
    let chambers: Vec<String> = site_config()
        .chambers
        .iter()
        .map(|c| c.id.clone())
        .collect();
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
