//! The kinds of site practice (issue 31): `sinking_rate`, `tilt_rate`, `stuck` and
//! `overshoot`, on readings the model makes, against the levels the site sets.

use std::collections::BTreeMap;

use crate::helpers::*;
use caisson_watch::domain::alert::{Alert, AlertKind, Alerts, Level};
use caisson_watch::domain::prediction::Prediction;
use caisson_watch::domain::reading::NewReading;
use caisson_watch::model::{Plan, PlanStep, SimulationRequest, SiteConfig, State, simulate};
use reqwest::StatusCode;
use serde_json::json;

async fn alerts(app: &TestApp) -> Alerts {
    app.get(ADMIN, &format!("/api/v1/sites/{SITE}/alerts"))
        .await
        .expect(StatusCode::OK)
}

/// The open alert of `kind`, if any.
async fn open(app: &TestApp, kind: AlertKind) -> Option<Alert> {
    alerts(app).await.open.into_iter().find(|a| a.kind == kind)
}

/// Every alert of `kind`, open or cleared.
async fn of_kind(app: &TestApp, kind: AlertKind) -> Vec<Alert> {
    let Alerts { open, recent } = alerts(app).await;
    open.into_iter()
        .chain(recent)
        .filter(|a| a.kind == kind)
        .collect()
}

/// A reading `hours_ago` of `state`, level.
fn surveyed(state: &State, hours_ago_h: f64) -> NewReading {
    NewReading {
        tilt_ns_deg: 0.0,
        tilt_ew_deg: 0.0,
        chambers: state
            .excavated_m3
            .iter()
            .map(|(id, v)| chamber(id, *v))
            .collect(),
        ..reading(hours_ago(hours_ago_h), state.depth_m)
    }
}

/// The next `hours` from `state`, digging the northern chambers a tenth faster
/// than the southern ones (so that the caisson leans north), as readings every
/// `every_h` up to now.
fn leaning_stream(site: &SiteConfig, state: &State, hours: f64, every_h: f64) -> Vec<NewReading> {
    let rates: BTreeMap<String, f64> = site
        .chambers
        .iter()
        .map(|c| (c.id.clone(), if c.y_m > 0.0 { 2.1 } else { 1.9 }))
        .collect();
    let run = simulate(&SimulationRequest {
        site: site.clone(),
        state: state.clone(),
        plan: Plan {
            steps: vec![PlanStep {
                hours,
                rates_m3_per_h: rates.clone(),
            }],
        },
        output_interval_min: every_h * 60.0,
    })
    .unwrap();
    run.trajectory
        .iter()
        .map(|p| NewReading {
            tilt_ns_deg: p.tilt_ns_deg,
            tilt_ew_deg: p.tilt_ew_deg,
            chambers: site
                .chambers
                .iter()
                .map(|c| chamber(&c.id, state.excavated_m3[&c.id] + rates[&c.id] * p.t_h))
                .collect(),
            ..reading(hours_ago(hours - p.t_h), p.depth_m)
        })
        .collect()
}

/// What the service is to make of `a` to `b`: the depth gained per day and the
/// larger change of a level difference in mm per day.
fn rates_between(site: &SiteConfig, a: &NewReading, b: &NewReading) -> (f64, f64) {
    let days = (b.taken_at - a.taken_at).as_seconds_f64() / 86_400.0;
    let across = |deg: f64| site.caisson.outer_diameter_m * deg.to_radians().tan();
    let change = (across(b.tilt_ns_deg) - across(a.tilt_ns_deg))
        .abs()
        .max((across(b.tilt_ew_deg) - across(a.tilt_ew_deg)).abs());
    ((b.depth_m - a.depth_m) / days, change * 1e3 / days)
}

#[tokio::test]
async fn a_sinking_and_a_tilting_faster_than_their_rates_raise_them_from_the_reading_a_day_before()
{
    let app = TestApp::start().await;
    let mut site = site_config();
    // Balanced at 9 m: digging sinks it at once.
    let state = state_at_ks(&site, 9.0, 0.999, 0.0);
    // 30 h every 3 h: the first rates are measured at 24 h, back to the first reading.
    let stream = leaning_stream(&site, &state, 30.0, 3.0);
    assert_eq!(stream.len(), 11);
    let (sinking, tilting) = rates_between(&site, &stream[0], &stream[8]);
    eprintln!("model: {sinking:.3} m/d, {tilting:.2} mm/d");
    assert!(
        sinking > 0.05 && tilting > 1.0,
        "the model's stream must move"
    );
    // Red a little below the model's pace, amber well below: red at once.
    site.alerts.sinking_rate_m_per_day = Some(0.8 * sinking);
    site.alerts.amber.sinking_rate = Some(0.4 * sinking);
    site.alerts.tilt_rate_mm_per_day = Some(0.8 * tilting);
    app.create_site_with(&site).await;

    let mut ids = vec![];
    for (k, r) in stream.iter().enumerate() {
        ids.push(app.record(r).await.reading.id);
        if k < 8 {
            assert_eq!(open(&app, AlertKind::SinkingRate).await, None, "at {k}");
            assert_eq!(open(&app, AlertKind::TiltRate).await, None, "at {k}");
        }
    }
    let rate = open(&app, AlertKind::SinkingRate)
        .await
        .expect("sinking_rate open");
    assert_eq!(
        (rate.level, rate.raised_reading_id),
        (Level::Red, Some(ids[8]))
    );
    assert!((rate.raised_value - sinking).abs() < 1e-6, "{rate:?}");
    assert!((rate.limit - 0.8 * sinking).abs() < 1e-9);
    let tilt = open(&app, AlertKind::TiltRate)
        .await
        .expect("tilt_rate open");
    assert_eq!(tilt.raised_reading_id, Some(ids[8]));
    assert!((tilt.raised_value - tilting).abs() < 1e-6, "{tilt:?}");
    assert!(tilt.message.contains("mm/d"), "{}", tilt.message);
}

#[tokio::test]
async fn a_caisson_that_hangs_while_digging_goes_on_is_stuck_amber_then_red_and_clears_once_free() {
    let app = TestApp::start().await;
    let mut site = site_config();
    site.alerts.stuck_h = Some(8.0);
    site.alerts.amber.stuck = Some(4.0);
    app.create_site_with(&site).await;
    // At 9 m, K_s climbing from 0.90 as the plug is dug down, a reading every
    // 2 h over 12 h, and then free.
    let hung = |h: f64, ks: f64| surveyed(&state_at_ks(&site, 9.0, ks, 0.0), 12.0 - h);
    let mut levels = vec![];
    for (k, ks) in [0.90, 0.915, 0.93, 0.945, 0.96, 0.975, 0.99]
        .iter()
        .enumerate()
    {
        let recorded = app.record(&hung(2.0 * k as f64, *ks)).await;
        assert!(
            (recorded.prediction.current.ks - ks).abs() < 1e-3,
            "{}",
            recorded.prediction.current.ks
        );
        levels.push(open(&app, AlertKind::Stuck).await.map(|a| a.level));
    }
    use Level::{Amber, Red};
    assert_eq!(
        levels,
        [
            None,
            None,
            Some(Amber),
            Some(Amber),
            Some(Red),
            Some(Red),
            Some(Red)
        ]
    );
    let free = NewReading {
        taken_at: hours_ago(0.0),
        ..hung(12.0, 1.05)
    };
    app.record(&free).await;
    let all = of_kind(&app, AlertKind::Stuck).await;
    assert_eq!(all.len(), 1, "{all:?}");
    assert!(!all[0].open);
    assert_eq!(all[0].cleared_value, Some(0.0));
}

#[tokio::test]
async fn a_forecast_shift_end_near_the_design_depth_is_an_overshoot_by_its_margins() {
    let app = TestApp::start().await;
    let mut site = site_config();
    site.alerts.overshoot_margin_m = Some(0.3);
    site.alerts.amber.overshoot = Some(1.0);
    app.create_site_with(&site).await;
    let design = site.caisson.design_depth_m;
    let state = state_at_ks(&site, design - 1.2, 0.99, 0.0);
    let at_rest = surveyed(&state, 0.0);
    app.record(&at_rest).await;
    // A single reading: the default plan digs nothing, the caisson stays short.
    assert_eq!(open(&app, AlertKind::Overshoot).await, None);

    let plan_path = format!("/api/v1/sites/{SITE}/plan");
    let dig = |rate: f64| {
        let rates: BTreeMap<&str, f64> = site
            .chambers
            .iter()
            .map(|c| (c.id.as_str(), rate))
            .collect();
        json!({"steps": [{"hours": 12, "rates_m3_per_h": rates}]})
    };
    let mut seen = vec![];
    for rate in [3.0, 15.0] {
        let planned: Prediction = app
            .put(ADMIN, &plan_path, &dig(rate))
            .await
            .expect(StatusCode::OK);
        let end = planned.simulation.final_point.depth_m;
        let expected = if end >= design - 0.3 {
            Some(Level::Red)
        } else if end >= design - 1.0 {
            Some(Level::Amber)
        } else {
            None
        };
        let got = open(&app, AlertKind::Overshoot).await;
        eprintln!("{rate} m³/h a chamber: the shift ends at {end:.3} m, {got:?}");
        assert_eq!(got.as_ref().map(|a| a.level), expected, "ends at {end}");
        if let Some(alert) = got {
            assert!((alert.level_value - (end - design)).abs() < 1e-9);
        }
        seen.push(expected);
    }
    assert_eq!(seen, [Some(Level::Amber), Some(Level::Red)]);
}

#[tokio::test]
async fn the_new_kinds_levels_are_refused_when_they_make_no_sense() {
    let app = TestApp::start().await;
    let cases = [
        (json!({"amber": {"stuck": 4}}), "alerts.amber.stuck"),
        (
            json!({"stuck_h": 6, "amber": {"stuck": 8}}),
            "alerts.amber.stuck",
        ),
        (
            json!({"overshoot_margin_m": 0.5, "amber": {"overshoot": 0.2}}),
            "alerts.amber.overshoot",
        ),
        (
            json!({"sinking_rate_m_per_day": 0}),
            "alerts.sinking_rate_m_per_day",
        ),
        (json!({"rate_window_h": 0}), "alerts.rate_window_h"),
        (json!({"stuck_h": 500}), "alerts.stuck_h"),
    ];
    for (alerts, field) in cases {
        let mut config = sb_case()["site"].clone();
        config["alerts"] = alerts.clone();
        let reply = app.post(ADMIN, "/api/v1/sites", &config).await;
        let error = reply.error(StatusCode::UNPROCESSABLE_ENTITY);
        assert_eq!(error.field.as_deref(), Some(field), "{alerts}: {error:?}");
    }
    let sites: Vec<serde_json::Value> =
        app.get(ADMIN, "/api/v1/sites").await.expect(StatusCode::OK);
    assert!(sites.is_empty());
}
