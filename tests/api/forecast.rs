//! The next shift's forecast from readings without volumes, and each site's record
//! of how its forecasts did (API.md, "Forecasts and their record").

use caisson_watch::domain::forecast::ForecastSource;
use caisson_watch::domain::reading::NewReading;
use caisson_watch::model::band::BandSource;
use caisson_watch::model::{Plan, PlanStep, SimulationRequest, SiteConfig, simulate};
use chrono::{DateTime, FixedOffset, TimeDelta};
use rand::rngs::StdRng;
use rand::{Rng, SeedableRng};
use rand_distr::{Distribution, Normal};
use reqwest::StatusCode;
use serde_json::Value;

use crate::helpers::browser::{wait_for, wait_for_text, with_browser};
use crate::helpers::histories::post_all;
use crate::helpers::{
    ADMIN, SITE, TestApp, all_chambers, hours_ago, reading, sb_case, site_config,
};
use fantoccini::Locator;

const SKILL: &str = "/api/v1/sites/test-site/forecast-skill";

fn site_with_shifts(hours: f64) -> SiteConfig {
    let mut site = site_config();
    site.shift_hours = hours;
    site.plan_lookback_h = hours;
    site
}

/// A survey feed of the model's own caisson, dug by a crew that changes its pace
/// every 2 to 8 hours and stops now and then: readings every 30 minutes over
/// `hours`, the last an hour ago, with 2 mm of survey noise in depth and 0.002° in
/// tilt, posted without volumes.
fn dug_at_random(seed: u64, hours: f64) -> Vec<NewReading> {
    let site = site_config();
    let mut rng = StdRng::seed_from_u64(seed);
    let mut steps = Vec::new();
    let mut planned = 0.0;
    while planned < hours {
        let step_h: f64 = rng.random_range(2.0..8.0);
        let pace = if rng.random_bool(0.25) {
            0.0
        } else {
            rng.random_range(0.5..2.5)
        };
        steps.push(PlanStep {
            hours: step_h.min(hours - planned),
            rates_m3_per_h: site
                .chambers
                .iter()
                .map(|c| (c.id.clone(), 1.86 * pace))
                .collect(),
        });
        planned += step_h;
    }
    let run = simulate(&SimulationRequest {
        site,
        state: serde_json::from_value(sb_case()["start_state"].clone()).unwrap(),
        plan: Plan { steps },
        output_interval_min: 30.0,
    })
    .unwrap();
    let depth_noise = Normal::new(0.0, 0.002).unwrap();
    let tilt_noise = Normal::new(0.0, 0.002).unwrap();
    run.trajectory
        .iter()
        .map(|p| NewReading {
            tilt_ns_deg: p.tilt_ns_deg + tilt_noise.sample(&mut rng),
            tilt_ew_deg: p.tilt_ew_deg + tilt_noise.sample(&mut rng),
            ..reading(
                hours_ago(hours + 1.0 - p.t_h),
                p.depth_m + depth_noise.sample(&mut rng),
            )
        })
        .collect()
}

async fn skill(app: &TestApp) -> Value {
    app.get(ADMIN, SKILL).await.expect(StatusCode::OK)
}

/// The window of every scored shift.
fn all(skill: &Value) -> &Value {
    &skill["windows"][2]
}

fn f(v: &Value) -> f64 {
    v.as_f64().unwrap_or_else(|| panic!("{v} is not a number"))
}

#[tokio::test]
async fn a_feed_without_volumes_is_forecast_from_its_depth_trend_and_beats_the_last_shift() {
    let app = TestApp::start().await;
    app.create_site_with(&site_with_shifts(8.0)).await;
    let feed = dug_at_random(29, 168.0);
    post_all(&app, &feed).await;

    let prediction: caisson_watch::domain::prediction::Prediction =
        app.prediction().await.expect(StatusCode::OK);
    assert_eq!(prediction.forecast_source, ForecastSource::DepthTrend);
    let record = skill(&app).await;
    let window = all(&record);
    assert!(f(&window["scored"]) >= 18.0, "{record}");
    assert!(
        f(&window["mae_m"]) < f(&window["persistence_mae_m"]),
        "the depth trend does no better than the last shift: {window}"
    );
    assert!(f(&window["skill"]) > 0.0, "{window}");
}

#[tokio::test]
async fn the_depth_trend_beats_the_last_shift_on_other_crews_too() {
    let app = TestApp::start().await;
    app.create_site_with(&site_with_shifts(12.0)).await;
    // Another seed and shift: the measure is no one stream's luck.
    post_all(&app, &dug_at_random(7, 240.0)).await;
    let window = all(&skill(&app).await).clone();
    assert!(f(&window["skill"]) > 0.0, "{window}");
}

/// Readings by hand, at times relative to `t0`.
fn at(t0: DateTime<FixedOffset>, hours: f64, depth_m: f64) -> NewReading {
    reading(t0 + TimeDelta::minutes((hours * 60.0) as i64), depth_m)
}

/// Hourly readings over the last 40 h of a caisson sinking faster and faster, so
/// that no forecast is exact.
fn sinking_faster_and_faster() -> Vec<NewReading> {
    let t0 = hours_ago(40.0);
    let depth = |h: f64| 5.0 + 0.012 * h + 0.0002 * h * h;
    (0..=39)
        .map(|h| at(t0, f64::from(h), depth(f64::from(h))))
        .collect()
}

fn interpolate(readings: &[(f64, f64)], hour: f64) -> f64 {
    let i = readings.iter().position(|(h, _)| *h >= hour).unwrap();
    let ((h0, d0), (h1, d1)) = (readings[i - 1], readings[i]);
    d0 + (d1 - d0) * (hour - h0) / (h1 - h0)
}

#[tokio::test]
async fn a_shift_whose_outcome_is_known_is_scored_exactly() {
    let app = TestApp::start().await;
    app.create_site_with(&site_with_shifts(8.0)).await;
    let t0 = hours_ago(30.0);
    // Off the shifts' boundaries (0, 8, 16, 24 h), within `stale_after_h` of each.
    let readings = [
        (0.0, 5.0),
        (3.0, 5.06),
        (7.0, 5.1),
        (9.5, 5.2),
        (14.0, 5.26),
        (18.0, 5.31),
        (23.0, 5.4),
        (26.0, 5.45),
    ];
    let mut in_force_at_8 = None;
    for (hour, depth) in readings {
        let recorded = app.record(&at(t0, hour, depth)).await;
        if hour == 7.0 {
            let p = &recorded.prediction;
            in_force_at_8 = Some(p.simulation.final_point.depth_m - p.state.depth_m);
        }
    }
    let record = skill(&app).await;
    let shifts = record["shifts"].as_array().unwrap();
    // The shift from 8 to 16 h, and the one from 16 to 24 h; the first (0–8 h) has
    // no shift before it to repeat.
    assert_eq!(shifts.len(), 2, "{record}");
    let second = &shifts[1];
    let depth = |h: f64| interpolate(&readings, h);
    let start: DateTime<FixedOffset> = second["start"].as_str().unwrap().parse().unwrap();
    assert_eq!(start, t0 + TimeDelta::hours(8));
    assert!((f(&second["predicted_m"]) - in_force_at_8.unwrap()).abs() < 1e-12);
    assert!(
        (f(&second["actual_m"]) - (depth(16.0) - depth(8.0))).abs() < 1e-9,
        "{second}"
    );
    assert!(
        (f(&second["persistence_m"]) - (depth(8.0) - 5.0)).abs() < 1e-9,
        "{second}"
    );
    let window = all(&record);
    let errors: Vec<f64> = shifts
        .iter()
        .map(|s| f(&s["predicted_m"]) - f(&s["actual_m"]))
        .collect();
    let mae = errors.iter().map(|e| e.abs()).sum::<f64>() / 2.0;
    assert!((f(&window["mae_m"]) - mae).abs() < 1e-12, "{window}");
    assert!((f(&window["bias_m"]) - (errors[0] + errors[1]) / 2.0).abs() < 1e-12);
    let persistence = shifts
        .iter()
        .map(|s| (f(&s["persistence_m"]) - f(&s["actual_m"])).abs())
        .sum::<f64>()
        / 2.0;
    assert!((f(&window["persistence_mae_m"]) - persistence).abs() < 1e-12);
    assert!((f(&window["skill"]) - (1.0 - mae / persistence)).abs() < 1e-12);
}

#[tokio::test]
async fn from_the_tenth_scored_shift_the_band_is_from_the_record_and_its_coverage_counts_as_defined()
 {
    let app = TestApp::start().await;
    app.create_site_with(&site_with_shifts(4.0)).await;
    let feed = dug_at_random(3, 80.0);
    post_all(&app, &feed).await;
    let record = skill(&app).await;
    let window = all(&record);
    assert!(f(&window["scored"]) >= 12.0, "{record}");
    let prediction: caisson_watch::domain::prediction::Prediction =
        app.prediction().await.expect(StatusCode::OK);
    let band = prediction.band.expect("a band from the record");
    assert_eq!(band.source, BandSource::Record);
    assert!(band.p10_m < band.p90_m, "{band:?}");
    let banded: Vec<&Value> = record["shifts"]
        .as_array()
        .unwrap()
        .iter()
        .filter(|s| s.get("p10_m").is_some())
        .collect();
    let held = banded
        .iter()
        .filter(|s| (f(&s["p10_m"])..=f(&s["p90_m"])).contains(&f(&s["actual_m"])))
        .count();
    assert!(!banded.is_empty(), "{record}");
    assert_eq!(f(&window["banded"]) as usize, banded.len());
    assert!((f(&window["band_coverage"]) - held as f64 / banded.len() as f64).abs() < 1e-12);
}

#[tokio::test]
async fn a_stop_in_the_readings_leaves_its_shifts_unscored_rather_than_scored_as_zero() {
    let app = TestApp::start().await;
    app.create_site_with(&site_with_shifts(8.0)).await;
    let t0 = hours_ago(120.0);
    // Hourly for two days, nothing for two days (far past `stale_after_h`, 4 h),
    // then hourly again to an hour ago.
    let hours: Vec<f64> = (0..=48).chain(96..=119).map(f64::from).collect();
    let feed: Vec<_> = hours.iter().map(|h| at(t0, *h, 5.0 + 0.01 * h)).collect();
    post_all(&app, &feed).await;
    let record = skill(&app).await;
    let shifts = record["shifts"].as_array().unwrap();
    let ends: Vec<f64> = shifts
        .iter()
        .map(|s| {
            let end: DateTime<FixedOffset> = s["end"].as_str().unwrap().parse().unwrap();
            (end - t0).as_seconds_f64() / 3600.0
        })
        .collect();
    assert!(!ends.is_empty(), "{record}");
    // A shift ending in the stop, more than 4 h from a reading, is not scored.
    assert!(
        ends.iter().all(|e| *e <= 52.0 || *e >= 92.0),
        "a shift inside the stop was scored: {ends:?}"
    );
    // Nor is one whose shift before (persistence) or start lies in the stop.
    for s in shifts {
        assert!(f(&s["actual_m"]) > 0.05, "{s}");
        assert!(f(&s["persistence_m"]) > 0.05, "{s}");
    }
}

#[tokio::test]
async fn the_record_answers_every_field_of_the_contract_and_metrics_show_it() {
    let app = TestApp::start().await;
    app.create_site_with(&site_with_shifts(8.0)).await;
    let empty = skill(&app).await;
    assert_eq!(empty["shift_hours"], 8.0);
    let lasts: Vec<&Value> = empty["windows"]
        .as_array()
        .unwrap()
        .iter()
        .map(|w| &w["last"])
        .collect();
    assert_eq!(lasts, [&Value::from(10), &Value::from(30), &Value::Null]);
    for w in empty["windows"].as_array().unwrap() {
        assert_eq!(w["scored"], 0);
        for key in [
            "mae_m",
            "bias_m",
            "rmse_m",
            "persistence_mae_m",
            "skill",
            "band_coverage",
        ] {
            assert_eq!(w[key], Value::Null, "{key} of an empty window");
        }
        assert_eq!(w["banded"], 0);
    }
    assert_eq!(empty["shifts"], Value::Array(vec![]));

    post_all(&app, &sinking_faster_and_faster()).await;
    let record = skill(&app).await;
    let shift = &record["shifts"][0];
    for key in ["start", "end", "predicted_m", "actual_m", "persistence_m"] {
        assert!(shift.get(key).is_some(), "{key} missing from {shift}");
    }
    let ten = &record["windows"][0];
    for key in ["mae_m", "bias_m", "rmse_m", "persistence_mae_m", "skill"] {
        assert!(ten[key].is_number(), "{key} of {ten}");
    }
    let metrics = app.get(ADMIN, "/metrics").await.body;
    let mae_line = format!("caisson_forecast_mae_m{{site=\"{SITE}\",last=\"all\"}} ");
    let line = metrics
        .lines()
        .find(|l| l.starts_with(&mae_line))
        .unwrap_or_else(|| panic!("no {mae_line} in {metrics}"));
    let served: f64 = line[mae_line.len()..].parse().unwrap();
    assert!(
        (served - f(&record["windows"][2]["mae_m"])).abs() < 1e-9,
        "{line}"
    );
    assert!(metrics.contains(&format!(
        "caisson_forecast_skill{{site=\"{SITE}\",last=\"10\"}}"
    )));
}

#[tokio::test]
async fn a_site_whose_readings_carry_volumes_keeps_the_model_s_forecast() {
    let app = TestApp::start().await;
    app.create_site().await;
    let first = reading(hours_ago(6.0), 5.0);
    app.record(&NewReading {
        chambers: all_chambers(10.0),
        ..first
    })
    .await;
    let recorded = app
        .record(&NewReading {
            chambers: all_chambers(30.0),
            ..reading(hours_ago(1.0), 5.02)
        })
        .await;
    assert_eq!(recorded.prediction.forecast_source, ForecastSource::Volumes);
    let put = app
        .put(
            ADMIN,
            "/api/v1/sites/test-site/plan",
            &serde_json::json!({"steps": [{"hours": 4, "rates_m3_per_h": {"C1": 2.0}}]}),
        )
        .await
        .expect::<caisson_watch::domain::prediction::Prediction>(StatusCode::OK);
    assert_eq!(put.forecast_source, ForecastSource::Plan);
}

#[tokio::test]
async fn shifts_follow_the_configured_origin_and_an_origin_that_is_no_time_is_refused_by_name() {
    let app = TestApp::start().await;
    let t0 = hours_ago(30.0);
    let mut config = site_with_shifts(8.0);
    config.shift_origin = Some(t0 + TimeDelta::hours(2));
    app.create_site_with(&config).await;
    let feed: Vec<_> = (0..30)
        .map(|h| at(t0, f64::from(h), 5.0 + 0.01 * f64::from(h)))
        .collect();
    post_all(&app, &feed).await;
    let record = skill(&app).await;
    let starts: Vec<DateTime<FixedOffset>> = record["shifts"]
        .as_array()
        .unwrap()
        .iter()
        .map(|s| s["start"].as_str().unwrap().parse().unwrap())
        .collect();
    // Shifts from 2 h on: 10–18 and 18–26 scored; 2–10 has no shift before it.
    assert_eq!(
        starts,
        [t0 + TimeDelta::hours(18), t0 + TimeDelta::hours(10)]
    );

    let mut bad = serde_json::to_value(site_with_shifts(8.0)).unwrap();
    bad["shift_origin"] = "tomorrow morning".into();
    let error = app
        .post(ADMIN, "/api/v1/sites?id=other-site", &bad)
        .await
        .error(StatusCode::UNPROCESSABLE_ENTITY);
    assert_eq!(error.field.as_deref(), Some("shift_origin"), "{error:?}");
}

#[tokio::test]
async fn the_site_page_shows_the_forecast_record_and_its_chart() {
    let app = TestApp::start().await;
    app.create_site_with(&site_with_shifts(8.0)).await;
    post_all(&app, &sinking_faster_and_faster()).await;
    let w = skill(&app).await["windows"][1].clone();
    let summary = format!(
        "Last {} shifts: ±{:.1} cm; same as last shift ±{:.1} cm",
        w["scored"],
        f(&w["mae_m"]) * 100.0,
        f(&w["persistence_mae_m"]) * 100.0
    );
    let viewer = app.token(caisson_watch::domain::access::Role::Viewer).await;
    let page = app.url(&format!("/sites/{SITE}#token={viewer}"));
    with_browser(|browser| async move {
        browser.goto(&page).await.unwrap();
        wait_for_text(&browser, "#forecast-record-text", &summary).await;
        wait_for_text(
            &browser,
            "#predicted-plan",
            "at the sinking rate of the recent readings (no volumes posted)",
        )
        .await;
        wait_for("the record's chart", async || {
            let figure = browser
                .find(Locator::Css("figure[data-chart='forecast-shifts.svg'] svg"))
                .await
                .ok()?;
            let svg = figure.html(false).await.ok()?;
            svg.contains("forecast against the readings").then_some(())
        })
        .await;
    })
    .await;
}
