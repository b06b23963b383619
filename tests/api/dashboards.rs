//! Dashboards (API.md, "Dashboards"): `/metrics` scraped and parsed as Prometheus
//! parses it, conditional and compressed prediction polls, and the shift report,
//! its data and its page printed to PDF by real Chromium.

use std::io::Read;
use std::time::Duration;

use crate::helpers::browser::{wait_for_text, with_browser};
use crate::helpers::receiver::{Receiver, Reply};
use crate::helpers::{
    ADMIN, SITE, TestApp, all_chambers, eventually, hours_ago, reading, site_config,
};
use caisson_watch::domain::access::Role;
use caisson_watch::domain::alert::{Alert, AlertKind, Alerts};
use caisson_watch::domain::prediction::Prediction;
use caisson_watch::domain::reading::NewReading;
use caisson_watch::domain::report::ShiftReport;
use chrono::{DateTime, FixedOffset, SecondsFormat};
use fantoccini::Locator;
use fantoccini::wd::{PrintConfiguration, PrintSize};
use openmetrics_parser::prometheus::parse_prometheus;
use openmetrics_parser::{MetricsExposition, PrometheusType, PrometheusValue};
use reqwest::StatusCode;
use serde_json::json;

const SECRET: &str = "whsec_ZGFzaGJvYXJkcy10ZXN0LXNlY3JldC0zMi1ieXRlcyE=";

/// A reading of every chamber at `excavated_m3`, `hours` ago, tilted `tilt_ns_deg`.
fn survey(hours: f64, depth_m: f64, excavated_m3: f64, tilt_ns_deg: f64) -> NewReading {
    NewReading {
        tilt_ns_deg,
        tilt_ew_deg: 0.0,
        chambers: all_chambers(excavated_m3),
        ..reading(hours_ago(hours), depth_m)
    }
}

type Exposition = MetricsExposition<PrometheusType, PrometheusValue>;

/// `/metrics` as Prometheus reads it.
async fn scrape(app: &TestApp, token: &str) -> Exposition {
    let reply = app.get(token, "/metrics").await;
    assert_eq!(reply.status, StatusCode::OK, "{}", reply.body);
    assert!(
        reply.headers["content-type"]
            .to_str()
            .unwrap()
            .starts_with("text/plain; version=0.0.4"),
        "{:?}",
        reply.headers["content-type"]
    );
    parse_prometheus(&reply.body).unwrap_or_else(|e| panic!("{e:?} in\n{}", reply.body))
}

/// The value of the one sample of `metric` with these labels.
#[track_caller]
fn value<'a>(scrape: &'a Exposition, metric: &str, labels: &[(&str, &str)]) -> &'a PrometheusValue {
    let family = scrape
        .families
        .get(metric)
        .unwrap_or_else(|| panic!("no {metric}"));
    let found: Vec<_> = family
        .iter_samples()
        .filter(|s| {
            let set = s.get_labelset().unwrap();
            labels
                .iter()
                .all(|(k, v)| set.get_label_value(k) == Some(v))
        })
        .collect();
    assert_eq!(found.len(), 1, "{metric} {labels:?}: {found:?}");
    &found[0].value
}

#[track_caller]
fn gauge(scrape: &Exposition, metric: &str, labels: &[(&str, &str)]) -> f64 {
    match value(scrape, metric, labels) {
        PrometheusValue::Gauge(v) => v.as_f64(),
        other => panic!("{metric} is not a gauge: {other:?}"),
    }
}

#[track_caller]
fn counter(scrape: &Exposition, metric: &str, labels: &[(&str, &str)]) -> f64 {
    match value(scrape, metric, labels) {
        PrometheusValue::Counter(c) => c.value.as_f64(),
        other => panic!("{metric} is not a counter: {other:?}"),
    }
}

#[tokio::test]
async fn a_scrape_has_each_sites_gauges_as_the_stored_prediction_says() {
    let app = TestApp::start().await;
    app.create_site().await;
    let viewer = app.token(Role::Viewer).await;
    app.record(&survey(3.0, 5.0, 150.0, 0.0)).await;
    // 0.2° across 52.4 m is 0.18 m: a tilt alert.
    app.record(&survey(2.0, 5.1, 180.0, 0.2)).await;
    let stored: Prediction = app.prediction().await.expect(StatusCode::OK);

    let scrape = scrape(&app, &viewer).await;
    let site = [("site", SITE)];
    let now = stored.current;
    let end = stored.simulation.final_point;
    assert_eq!(gauge(&scrape, "caisson_depth_m", &site), 5.1);
    assert_eq!(gauge(&scrape, "caisson_ks", &site), now.ks);
    assert_eq!(
        gauge(&scrape, "caisson_predicted_depth_m", &site),
        end.depth_m
    );
    let ks_max = stored
        .simulation
        .trajectory
        .iter()
        .map(|p| p.ks)
        .fold(now.ks, f64::max);
    assert_eq!(gauge(&scrape, "caisson_predicted_ks_max", &site), ks_max);
    for (axis, value) in [("ns", now.level_diff_ns_m), ("ew", now.level_diff_ew_m)] {
        let labels = [("site", SITE), ("axis", axis)];
        assert_eq!(gauge(&scrape, "caisson_level_diff_m", &labels), value);
    }
    let age = gauge(&scrape, "caisson_reading_age_seconds", &site);
    assert!((7200.0..7260.0).contains(&age), "{age}");
    assert_eq!(counter(&scrape, "caisson_readings_total", &site), 2.0);
    assert_eq!(gauge(&scrape, "caisson_ks_high_limit", &site), 1.25);
    let open_kinds: Vec<AlertKind> = alerts(&app).await.open.iter().map(|a| a.kind).collect();
    assert!(open_kinds.contains(&AlertKind::Tilt));
    for kind in AlertKind::ALL {
        let labels = [("site", SITE), ("kind", kind.as_ref()), ("level", "red")];
        let open = f64::from(open_kinds.contains(&kind));
        assert_eq!(
            gauge(&scrape, "caisson_alert_open", &labels),
            open,
            "{kind}"
        );
    }
    // The two readings, by route pattern, and their latencies.
    let readings_route = [
        ("route", "/api/v1/sites/{site}/readings"),
        ("status", "201"),
    ];
    assert_eq!(
        counter(&scrape, "http_requests_total", &readings_route),
        2.0
    );
    let latency = value(
        &scrape,
        "http_request_duration_seconds",
        &[("route", "/api/v1/sites/{site}/readings")],
    );
    let PrometheusValue::Histogram(latency) = latency else {
        panic!("not a histogram: {latency:?}")
    };
    assert_eq!(latency.count, Some(2));
}

#[tokio::test]
async fn the_readings_counter_counts_the_stored_readings_but_not_the_void_ones() {
    let app = TestApp::start().await;
    app.create_site().await;
    let first = app.record(&survey(5.0, 5.0, 150.0, 0.0)).await;
    app.record(&survey(4.0, 5.05, 160.0, 0.0)).await;
    // An import of two rows, one of them void as it comes.
    let volumes = |v: f64| vec![format!("{v}"); site_config().chambers.len()].join(",");
    let header = format!(
        "taken_at,depth_m,tilt_ns_deg,tilt_ew_deg,{},void_reason",
        site_config()
            .chambers
            .iter()
            .map(|c| format!("{}_excavated_m3", c.id))
            .collect::<Vec<_>>()
            .join(",")
    );
    let csv = format!(
        "{header}\n{},5.1,0,0,{},\n{},5.15,0,0,{},typed twice\n",
        hours_ago(3.0).to_rfc3339(),
        volumes(170.0),
        hours_ago(2.0).to_rfc3339(),
        volumes(180.0),
    );
    let imported = app
        .post_csv(ADMIN, &format!("/api/v1/sites/{SITE}/readings"), &csv)
        .await;
    assert_eq!(imported.status, StatusCode::CREATED, "{}", imported.body);
    let void = app
        .post(
            ADMIN,
            &format!("/api/v1/sites/{SITE}/readings/{}/void", first.reading.id),
            &json!({"reason": "the wrong caisson"}),
        )
        .await;
    assert_eq!(void.status, StatusCode::OK, "{}", void.body);

    let scrape = scrape(&app, ADMIN).await;
    let counted = counter(&scrape, "caisson_readings_total", &[("site", SITE)]);
    assert_eq!(counted, 2.0, "four stored, two of them void");
}

#[tokio::test]
async fn a_scrape_counts_webhook_tries_by_outcome_and_needs_a_token() {
    let app = TestApp::start_with(|c| c.alerts.webhook_retry_s = vec![0.1]).await;
    app.create_site().await;
    let receiver = Receiver::start(SECRET).await;
    receiver.script([Reply::Status(500)]);
    app.post(
        ADMIN,
        &format!("/api/v1/sites/{SITE}/webhooks"),
        &json!({"url": receiver.url(), "secret": SECRET}),
    )
    .await
    .expect::<serde_json::Value>(StatusCode::CREATED);
    app.record(&survey(1.0, 5.0, 150.0, 0.2)).await;
    receiver.accepted_at_least(1, Duration::from_secs(30)).await;

    let tries = eventually(Duration::from_secs(10), "both tries counted", || async {
        let scrape = scrape(&app, ADMIN).await;
        let delivered = counter(
            &scrape,
            "caisson_webhook_deliveries_total",
            &[("outcome", "delivered")],
        );
        let failed = counter(
            &scrape,
            "caisson_webhook_deliveries_total",
            &[("outcome", "failed")],
        );
        (delivered == 1.0).then_some(failed)
    })
    .await;
    assert_eq!(tries, 1.0, "the 500 before the delivery");

    let anonymous = app
        .send(reqwest::Method::GET, "/metrics", None, None, None)
        .await;
    assert_eq!(anonymous.status, StatusCode::UNAUTHORIZED);
}

#[tokio::test]
async fn a_poll_with_the_etag_it_has_gets_304_and_no_body_until_the_prediction_changes() {
    let app = TestApp::start().await;
    app.create_site().await;
    let viewer = app.token(Role::Viewer).await;
    app.record(&survey(2.0, 5.0, 150.0, 0.0)).await;
    let path = format!("/api/v1/sites/{SITE}/prediction");
    let first = app.get(&viewer, &path).await;
    assert_eq!(first.status, StatusCode::OK);
    assert_eq!(first.headers["cache-control"], "no-cache");
    let etag = first.headers["etag"].to_str().unwrap().to_string();

    let client = reqwest::Client::new();
    let conditional = |tag: String| {
        client
            .get(app.url(&path))
            .bearer_auth(&viewer)
            .header("if-none-match", tag)
            .send()
    };
    for tag in [
        etag.clone(),
        format!("W/{etag}"),
        format!("\"other\", {etag}"),
    ] {
        let unchanged = conditional(tag.clone()).await.unwrap();
        assert_eq!(unchanged.status(), StatusCode::NOT_MODIFIED, "{tag}");
        assert_eq!(unchanged.headers()["etag"].to_str().unwrap(), etag);
        assert!(unchanged.bytes().await.unwrap().is_empty());
    }

    app.record(&survey(1.0, 5.1, 180.0, 0.0)).await;
    let changed = conditional(etag.clone()).await.unwrap();
    assert_eq!(changed.status(), StatusCode::OK);
    let new_etag = changed.headers()["etag"].to_str().unwrap().to_string();
    assert_ne!(new_etag, etag);
    let body: Prediction = changed.json().await.unwrap();
    assert_eq!(body.state.depth_m, 5.1);
}

#[tokio::test]
async fn a_poll_that_accepts_gzip_gets_the_same_json_gzipped() {
    let app = TestApp::start().await;
    app.create_site().await;
    app.record(&survey(2.0, 5.0, 150.0, 0.0)).await;
    let plain = app.prediction().await;
    let zipped = reqwest::Client::new()
        .get(app.url(&format!("/api/v1/sites/{SITE}/prediction")))
        .bearer_auth(ADMIN)
        .header("accept-encoding", "gzip")
        .send()
        .await
        .unwrap();
    assert_eq!(zipped.headers()["content-encoding"], "gzip");
    let bytes = zipped.bytes().await.unwrap();
    let mut json = String::new();
    flate2::read::GzDecoder::new(&bytes[..])
        .read_to_string(&mut json)
        .unwrap();
    assert_eq!(json, plain.body);
    assert!(
        bytes.len() * 3 < json.len(),
        "{} bytes for {}",
        bytes.len(),
        json.len()
    );
}

async fn alerts(app: &TestApp) -> Alerts {
    app.get(ADMIN, &format!("/api/v1/sites/{SITE}/alerts"))
        .await
        .expect(StatusCode::OK)
}

/// `t` as a URL's query value.
fn query_time(t: DateTime<FixedOffset>) -> String {
    url::form_urlencoded::byte_serialize(t.to_rfc3339_opts(SecondsFormat::Secs, false).as_bytes())
        .collect()
}

/// `SITE` with a reading before a 12-hour shift that started 11.5 h ago (so that
/// what the posts raise now falls within it) and three in it. The readings are
/// posted now, so the first ones raise `stale` and the last clears it; the last is
/// tilted, which raises `tilt`.
async fn site_with_a_shift(app: &TestApp) -> DateTime<FixedOffset> {
    app.create_site().await;
    app.record(&survey(14.0, 3.0, 100.0, 0.0)).await;
    app.record(&survey(10.0, 3.1, 150.0, 0.0)).await;
    app.record(&survey(6.0, 3.2, 200.0, 0.0)).await;
    app.record(&survey(2.0, 3.25, 260.0, 0.2)).await;
    hours_ago(11.5)
}

#[tokio::test]
async fn a_shift_report_has_the_shifts_readings_depth_digging_ks_and_alerts() {
    let app = TestApp::start().await;
    let start = site_with_a_shift(&app).await;
    let viewer = app.token(Role::Viewer).await;
    let path = format!("/api/v1/sites/{SITE}/report?shift={}", query_time(start));
    let report: ShiftReport = app.get(&viewer, &path).await.expect(StatusCode::OK);

    assert_eq!(report.shift_start, start);
    assert_eq!((report.shift_end - start).num_hours(), 12);
    let depths: Vec<f64> = report.readings.iter().map(|r| r.reading.depth_m).collect();
    assert_eq!(depths, [3.1, 3.2, 3.25]);
    // From the reading before the shift to its last.
    assert!((report.depth_gained_m.unwrap() - 0.25).abs() < 1e-12);
    assert_eq!(report.excavated_m3.len(), site_config().chambers.len());
    assert!(report.excavated_m3.values().all(|v| *v == 160.0));
    let prediction: Prediction = app.prediction().await.expect(StatusCode::OK);
    let ks: Vec<f64> = report.readings.iter().map(|r| r.ks).collect();
    assert_eq!(ks[2], prediction.current.ks, "K_s at the latest reading");
    assert_eq!(report.ks_min, ks.iter().copied().reduce(f64::min));
    assert_eq!(report.ks_max, ks.iter().copied().reduce(f64::max));
    // Every alert was raised by the posts just now, within the shift: the open
    // ones and those cleared since.
    let stored = alerts(&app).await;
    let ids = |alerts: &[Alert]| {
        let mut ids: Vec<i64> = alerts.iter().map(|a| a.id).collect();
        ids.sort();
        ids
    };
    let mut every = [stored.open.clone(), stored.recent.clone()].concat();
    every.sort_by_key(|a| a.id);
    assert_eq!(ids(&report.alerts_raised), ids(&every));
    assert_eq!(ids(&report.alerts_cleared), ids(&stored.recent));
    let kinds = |alerts: &[Alert]| alerts.iter().map(|a| a.kind).collect::<Vec<_>>();
    assert!(kinds(&report.alerts_raised).contains(&AlertKind::Tilt));
    assert!(kinds(&report.alerts_cleared).contains(&AlertKind::Stale));
    assert_eq!(report.prediction.unwrap(), prediction);

    // A shift before every reading has none of them, and nothing gained.
    let early = format!(
        "/api/v1/sites/{SITE}/report?shift={}",
        query_time(hours_ago(48.0))
    );
    let empty: ShiftReport = app.get(&viewer, &early).await.expect(StatusCode::OK);
    assert_eq!(empty.readings.len(), 0);
    assert_eq!(empty.depth_gained_m, None);
}

#[tokio::test]
async fn a_shift_report_without_a_valid_shift_start_is_refused_naming_it() {
    let app = TestApp::start().await;
    app.create_site().await;
    let report = format!("/api/v1/sites/{SITE}/report");
    for query in ["", "?shift=yesterday", "?shift=2026-12-01T08:00:00"] {
        let refused = app.get(ADMIN, &format!("{report}{query}")).await;
        let error = refused.error(StatusCode::UNPROCESSABLE_ENTITY);
        assert_eq!(error.field.as_deref(), Some("shift"), "{query}");
    }
    let unknown = app
        .get(
            ADMIN,
            "/api/v1/sites/nowhere/report?shift=2026-12-01T08:00:00Z",
        )
        .await;
    assert_eq!(unknown.status, StatusCode::NOT_FOUND);
}

#[tokio::test]
async fn the_shift_report_prints_on_one_or_two_a4_pages_with_its_numbers() {
    let app = TestApp::start().await;
    let start = site_with_a_shift(&app).await;
    let viewer = app.token(Role::Viewer).await;
    let url = app.url(&format!(
        "/sites/{SITE}/report?shift={}#token={viewer}",
        query_time(start)
    ));
    with_browser(|browser| async move {
        browser.goto(&url).await.unwrap();
        browser
            .wait()
            .at_most(Duration::from_secs(30))
            .for_element(Locator::Css("body[data-ready=true]"))
            .await
            .unwrap();
        wait_for_text(&browser, "#depth-gained", "0.250 m").await;
        wait_for_text(&browser, "#reading-count", "3").await;
        wait_for_text(&browser, "#dug-total", "2560.0 m³").await;
        let charts = browser
            .find_all(Locator::Css(".charts figure svg"))
            .await
            .unwrap();
        assert_eq!(charts.len(), 3);

        let pdf = browser
            .print(
                PrintConfiguration::builder()
                    .size(PrintSize::A4)
                    .build()
                    .unwrap(),
            )
            .await
            .unwrap();
        let path = report_pdf_path();
        std::fs::create_dir_all(path.parent().unwrap()).unwrap();
        std::fs::write(&path, &pdf).unwrap();
        let doc = lopdf::Document::load_mem(&pdf).unwrap();
        let pages: Vec<u32> = doc.get_pages().keys().copied().collect();
        assert!((1..=2).contains(&pages.len()), "{} pages", pages.len());
        let text = doc.extract_text(&pages).unwrap();
        for number in ["0.250 m", "2560.0 m³", "3.250"] {
            assert!(
                text.contains(number),
                "{number:?} not in the PDF's text: {text}"
            );
        }
    })
    .await;
}

/// `target/shift-report.pdf` of this crate, beside the page's screenshot.
fn report_pdf_path() -> std::path::PathBuf {
    std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("target/shift-report.pdf")
}
