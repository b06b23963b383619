//! Excavation advice, simulated: does it do what it promises?

use crate::helpers::{site_config, state_at_ks};
use caisson_watch::model::advice::advise;
use caisson_watch::model::{SimulationRequest, SiteConfig, State, simulate};
use serde_json::Value;

/// The worked 12-hour shift: the north half dug faster leaves the caisson tilted
/// 0.11° north (10 cm across the diameter), creeping.
fn tilted_by_uneven_digging() -> (SiteConfig, State) {
    let worked: Value =
        serde_json::from_str(include_str!("../../cases/sb-worked-values.json")).unwrap();
    let req: SimulationRequest =
        serde_json::from_value(worked["simulation"]["request"].clone()).unwrap();
    let end = simulate(&req).unwrap().final_point;
    let hours = req.plan.horizon_h();
    let mut state = req.state.clone();
    state.depth_m = end.depth_m;
    state.tilt_ns_deg = end.tilt_ns_deg;
    state.tilt_ew_deg = end.tilt_ew_deg;
    for (id, rate) in &req.plan.steps[0].rates_m3_per_h {
        *state.excavated_m3.get_mut(id).unwrap() += rate * hours;
    }
    (req.site, state)
}

#[test]
fn the_advice_reaches_the_target_and_levels_a_tilted_caisson() {
    let (site, state) = tilted_by_uneven_digging();
    assert!(state.tilt_ns_deg > 0.1);
    let target = state.depth_m + 0.2;
    let advice = advise(&site, &state, target, 12.0).expect("advice");
    eprintln!("{advice:?}");
    assert!(
        (advice.expected.depth_m - target).abs() < 0.05,
        "{advice:?}"
    );
    assert!(
        advice.expected.tilt_ns_deg.abs() < 0.05 / 2.0,
        "tilt halved at least: {advice:?}"
    );
    assert!(advice.ks_max < site.alerts.ks_high, "{advice:?}");
    assert!(advice.on_target, "{advice:?}");
    // More is dug on the high (south) side.
    let dug = |north: bool| -> f64 {
        site.chambers
            .iter()
            .filter(|c| (c.y_m > 0.0) == north)
            .map(|c| advice.dig_m3[&c.id])
            .sum()
    };
    assert!(
        dug(false) > dug(true),
        "south {} vs north {}",
        dug(false),
        dug(true)
    );
}

#[test]
fn a_level_caisson_is_dug_evenly() {
    let site = site_config();
    let state = state_at_ks(&site, 12.0, 0.99, 0.0);
    let advice = advise(&site, &state, 12.3, 12.0).expect("advice");
    let first = advice.dig_m3["C1"];
    assert!(first > 0.0);
    for v in advice.dig_m3.values() {
        assert!((v - first).abs() < 1e-6 * first, "{:?}", advice.dig_m3);
    }
    assert!((advice.expected.depth_m - 12.3).abs() < 0.05, "{advice:?}");
    assert_eq!(advice.tilt_correction, 1.0);
}

#[test]
fn no_digging_holds_the_caisson_in_the_soft_clay_just_below_6_7_m() {
    let site = site_config();
    // The soft clay cannot carry it at 6.8 m with the plug it has at 6.5 m: soil
    // would have to go back, so there is no advice, only the warning the
    // prediction gives when it crosses.
    let state = state_at_ks(&site, 6.5, 0.995, 0.0);
    assert_eq!(advise(&site, &state, 6.8, 12.0), None);
    // Short of the boundary it can be advised.
    let advice = advise(&site, &state, 6.65, 12.0).expect("advice");
    assert!(advice.on_target, "{advice:?}");
}
