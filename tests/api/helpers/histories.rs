//! Synthetic histories made by the model itself, on a site whose soil is not what
//! its config says: what a back-analysis must recover.

use caisson_watch::domain::reading::NewReading;
use caisson_watch::model::{SimulationRequest, SiteConfig, simulate};

use super::{TestApp, all_chambers, hours_ago, reading, sb_case, site_config};

/// `SITE`'s back-analysis.
pub const CALIBRATE: &str = "/api/v1/sites/test-site/calibrate";

/// Readings every 12 h over `days` of the SB replay, made by the model on a site
/// whose soil is `blade`/`friction` times what the config says.
pub fn history(blade: f64, friction: f64, days: usize) -> Vec<NewReading> {
    history_every(blade, friction, days * 2 + 1, 12.0)
}

/// The first `readings` of the SB replay every `every_h`, the last an hour ago,
/// made by the model on a site whose soil is `blade`/`friction` times what the
/// config says.
pub fn history_every(blade: f64, friction: f64, readings: usize, every_h: f64) -> Vec<NewReading> {
    let case = sb_case();
    let mut truth: SiteConfig = site_config();
    truth.coefficients.blade_factor = blade;
    truth.coefficients.friction_factor = friction;
    let resp = simulate(&SimulationRequest {
        site: truth.clone(),
        state: serde_json::from_value(case["start_state"].clone()).unwrap(),
        plan: serde_json::from_value(case["replay_plan"].clone()).unwrap(),
        output_interval_min: every_h * 60.0,
    })
    .unwrap();
    let span_h = (readings - 1) as f64 * every_h;
    let per_chamber = |total: f64| total / truth.chambers.len() as f64;
    resp.trajectory
        .iter()
        .take(readings)
        .map(|p| NewReading {
            tilt_ns_deg: 0.0,
            tilt_ew_deg: 0.0,
            chambers: all_chambers(per_chamber(p.excavated_m3)),
            ..reading(hours_ago(span_h + 1.0 - p.t_h), p.depth_m)
        })
        .collect()
}

pub async fn post_all(app: &TestApp, readings: &[NewReading]) {
    for r in readings {
        app.record(r).await;
    }
}
