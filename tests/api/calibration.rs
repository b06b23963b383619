//! Back-analysis on synthetic histories made by the model itself with known factors.

use std::collections::BTreeMap;

use caisson_watch::model::calibrate::{CalibrationError, Observation, calibrate};
use caisson_watch::model::{Plan, PlanStep, SimulationRequest, SiteConfig, State, simulate};
use serde_json::Value;

fn sb() -> (SiteConfig, State, Plan) {
    let case: Value =
        serde_json::from_str(include_str!("../../cases/sb-pump-station.json")).unwrap();
    (
        serde_json::from_value(case["site"].clone()).unwrap(),
        serde_json::from_value(case["start_state"].clone()).unwrap(),
        serde_json::from_value(case["replay_plan"].clone()).unwrap(),
    )
}

fn with_factors(site: &SiteConfig, blade: f64, friction: f64) -> SiteConfig {
    let mut s = site.clone();
    s.coefficients.blade_factor = blade;
    s.coefficients.friction_factor = friction;
    s
}

/// Survey noise of a few millimetres, reproducible (a fixed LCG, uniform in ±`amp`).
fn noise(k: usize, amp: f64) -> f64 {
    let x = (k as u64)
        .wrapping_mul(6364136223846793005)
        .wrapping_add(1442695040888963407);
    ((x >> 11) as f64 / (1u64 << 53) as f64 * 2.0 - 1.0) * amp
}

/// Readings every `every_h` hours of the SB replay on a site with the given factors.
fn history(site: &SiteConfig, start: &State, plan: &Plan, every_h: f64) -> Vec<Observation> {
    let resp = simulate(&SimulationRequest {
        site: site.clone(),
        state: start.clone(),
        plan: plan.clone(),
        output_interval_min: every_h * 60.0,
    })
    .unwrap();
    let n = site.chambers.len() as f64;
    resp.trajectory
        .iter()
        .enumerate()
        .map(|(k, p)| Observation {
            depth_m: p.depth_m + noise(k, 0.003),
            tilt_ns_deg: 0.0,
            tilt_ew_deg: 0.0,
            volumes: vec![p.excavated_m3 / n; site.chambers.len()],
            weight: 1.0,
        })
        .collect()
}

#[test]
fn known_factors_come_back_from_a_noisy_history() {
    let (site, start, plan) = sb();
    let truth = with_factors(&site, 1.3, 0.8);
    let obs = history(&truth, &start, &plan, 6.0);
    let fit = calibrate(&site, &obs).unwrap();
    eprintln!("{fit:?}");
    assert!((fit.blade_factor / 1.3 - 1.0).abs() < 0.03, "{fit:?}");
    assert!((fit.friction_factor / 0.8 - 1.0).abs() < 0.03, "{fit:?}");
    assert!(fit.rms_after_m < fit.rms_before_m / 5.0, "{fit:?}");
}

#[test]
fn the_fitted_factors_predict_the_held_out_next_day_within_2_cm() {
    let (site, start, plan) = sb();
    let truth = with_factors(&site, 0.85, 1.25);
    let obs = history(&truth, &start, &plan, 6.0);
    // Fit on the first 30 days, predict day 31 from the day-30 reading.
    let day30 = 30 * 4;
    let fit = calibrate(&site, &obs[..=day30]).unwrap();
    let rate = plan.steps[0].rates_m3_per_h.clone();
    let state = State {
        depth_m: obs[day30].depth_m,
        tilt_ns_deg: 0.0,
        tilt_ew_deg: 0.0,
        excavated_m3: site
            .chambers
            .iter()
            .zip(&obs[day30].volumes)
            .map(|(c, v)| (c.id.clone(), *v))
            .collect::<BTreeMap<_, _>>(),
    };
    let predicted = simulate(&SimulationRequest {
        site: with_factors(&site, fit.blade_factor, fit.friction_factor),
        state,
        plan: Plan {
            steps: vec![PlanStep {
                hours: 24.0,
                rates_m3_per_h: rate,
            }],
        },
        output_interval_min: 60.0,
    })
    .unwrap()
    .final_point
    .depth_m;
    let actual = obs[day30 + 4].depth_m;
    assert!(
        (predicted - actual).abs() < 0.02,
        "predicted {predicted}, actual {actual}, {fit:?}"
    );
}

#[test]
fn one_absurd_reading_is_flagged_and_the_fit_still_holds() {
    let (site, start, plan) = sb();
    let truth = with_factors(&site, 1.3, 0.8);
    let mut obs = history(&truth, &start, &plan, 6.0);
    // 8.2 typed as 18.2.
    obs[60].depth_m += 10.0;
    let fit = calibrate(&site, &obs).unwrap();
    assert!(fit.outliers.contains(&60), "{fit:?}");
    assert!((fit.blade_factor / 1.3 - 1.0).abs() < 0.03, "{fit:?}");
    assert!((fit.friction_factor / 0.8 - 1.0).abs() < 0.03, "{fit:?}");
}

#[test]
fn three_readings_are_too_few_to_fit_two_factors() {
    let (site, start, plan) = sb();
    let obs = history(&site, &start, &plan, 6.0);
    assert_eq!(
        calibrate(&site, &obs[..3]),
        Err(CalibrationError::TooFewReadings(3))
    );
}
