//! The model against the independent worked values of the SB case, and the
//! properties a sign or stick-rule slip would break.

use std::collections::BTreeMap;

use crate::helpers::{sb_case, site_config, state_at_ks};
use caisson_watch::model::request::TrajectoryPoint;
use caisson_watch::model::simulate::{OutOfWork, WORK_BUDGET};
use caisson_watch::model::validate::volumes_in_order;
use caisson_watch::model::{
    Model, Plan, PlanStep, Pose, Simulation, SimulationRequest, SimulationResponse, SiteConfig,
    State, dig_steps, simulate, static_balance,
};
use proptest::prelude::*;
use serde_json::Value;

/// MODEL.md section 5.
const DEPTH_TOL_M: f64 = 0.005;
const TILT_TOL_DEG: f64 = 0.002;
const KS_TOL: f64 = 0.005;

fn worked() -> Value {
    serde_json::from_str(include_str!("../../cases/sb-worked-values.json")).unwrap()
}

/// Within the rounding of a printed value (half a unit of its last decimal).
fn close(actual: f64, expected: f64, half_unit: f64) -> bool {
    (actual - expected).abs() <= half_unit * 1.0001
}

#[test]
fn resistances_match_the_worked_values_chamber_by_chamber() {
    let site = site_config();
    let model = Model::new(&site);
    let checks = worked()["checks"].as_array().unwrap().clone();
    assert_eq!(checks.len(), 5);
    for check in checks {
        let state: State = serde_json::from_value(check["state"].clone()).unwrap();
        let expect = &check["expect"];
        let pose = Pose::of(&state);
        let e = model.soil_surfaces(&volumes_in_order(&site, &state.excavated_m3));
        let f = model.forces_at(&pose, &e);
        let at = format!("at depth {}", state.depth_m);
        let want = |k: &str| expect[k].as_f64().unwrap();
        // The worked values are rounded to 1e-3 kN and 1e-6 in K_s.
        assert!(
            close(f.wall_friction, want("outer_and_plug_friction_kn"), 5e-4),
            "{at}: friction {} vs {}",
            f.wall_friction,
            want("outer_and_plug_friction_kn")
        );
        assert!(
            close(f.blade, want("blade_resistance_kn"), 5e-4),
            "{at}: blade {}",
            f.blade
        );
        assert!(close(f.sinking_coefficient(), want("ks"), 5e-7), "{at}: ks");
        let (buoyancy, _) = model.buoyancy(pose.h);
        assert!(close(buoyancy, want("buoyancy_kn"), 5e-4));
        for (c, ei) in model.chambers.iter().zip(&e) {
            let h_i = pose.local_depth(c);
            let r = model.chamber_resistance(c, h_i, *ei, model.soil.layer_index(h_i));
            let expected = expect["blade_resistance_by_chamber_kn"][&c.id]
                .as_f64()
                .unwrap();
            assert!(
                close(r.blade, expected, 5e-4),
                "{at}, {}: {} vs {expected}",
                c.id,
                r.blade
            );
        }
    }
}

#[test]
fn the_12_hour_shift_matches_the_worked_simulation_at_every_sample() {
    let w = worked();
    let req: SimulationRequest =
        serde_json::from_value(w["simulation"]["request"].clone()).unwrap();
    let expected: SimulationResponse =
        serde_json::from_value(w["simulation"]["response"].clone()).unwrap();
    let got = simulate(&req).unwrap();
    assert_eq!(got.trajectory.len(), expected.trajectory.len());
    for (g, e) in got.trajectory.iter().zip(&expected.trajectory) {
        assert!((g.t_h - e.t_h).abs() < 1e-9);
        assert!(
            (g.depth_m - e.depth_m).abs() < DEPTH_TOL_M,
            "depth at {} h",
            e.t_h
        );
        assert!(
            (g.tilt_ns_deg - e.tilt_ns_deg).abs() < TILT_TOL_DEG,
            "θn at {} h",
            e.t_h
        );
        assert!(
            (g.tilt_ew_deg - e.tilt_ew_deg).abs() < TILT_TOL_DEG,
            "θe at {} h",
            e.t_h
        );
        assert!((g.ks / e.ks - 1.0).abs() < KS_TOL, "K_s at {} h", e.t_h);
        assert!((g.excavated_m3 - e.excavated_m3).abs() < 1e-6);
    }
    // The breakaway, its two micro-slips and the creep that follows.
    assert_eq!(got.slips.len(), expected.slips.len());
    for (g, e) in got.slips.iter().zip(&expected.slips) {
        assert!((g.start_h - e.start_h).abs() < 1e-4, "{g:?} vs {e:?}");
        assert!((g.gain_m - e.gain_m).abs() < 1e-4, "{g:?} vs {e:?}");
    }
}

fn replay_request() -> SimulationRequest {
    let case = sb_case();
    SimulationRequest {
        site: site_config(),
        state: serde_json::from_value(case["start_state"].clone()).unwrap(),
        plan: serde_json::from_value(case["replay_plan"].clone()).unwrap(),
        output_interval_min: 10.0,
    }
}

#[test]
fn the_35_day_replay_ends_at_the_static_balance_of_its_final_excavation() {
    let req = replay_request();
    let resp = simulate(&req).unwrap();
    let end = resp.final_point;
    assert!((end.t_h - 840.0).abs() < 1e-9);
    assert!(
        (end.excavated_m3 - 25_000.0).abs() < 1.0,
        "{}",
        end.excavated_m3
    );
    // The paper's site record: about 16.9 m after 35 days.
    assert!((end.depth_m - 16.9).abs() < 0.1, "{}", end.depth_m);

    let model = Model::new(&req.site);
    let per_chamber = end.excavated_m3 / req.site.chambers.len() as f64;
    let volumes = vec![per_chamber; req.site.chambers.len()];
    let guess = Pose {
        h: 10.0,
        ..Default::default()
    };
    let rest = static_balance(&model, &volumes, guess).expect("a balance exists");
    let e = model.soil_surfaces(&volumes);
    assert!((model.forces_at(&rest, &e).sinking_coefficient() - 1.0).abs() < 1e-9);
    assert!(
        (end.depth_m - rest.h).abs() < DEPTH_TOL_M,
        "replay {} vs balance {}",
        end.depth_m,
        rest.h
    );
}

#[test]
fn falling_into_the_soft_clay_at_6_7_m_is_warned_as_sudden_sinking() {
    let resp = simulate(&replay_request()).unwrap();
    let soft = resp
        .warnings
        .iter()
        .find(|w| w.message.contains("sudden") && w.t_h > 200.0)
        .expect("a sudden sinking into layer 4");
    assert!(soft.value > 1.0, "{soft:?}");
}

// ---- properties ----------------------------------------------------------------

/// Rates `north` in chambers with y > 0 and `south` in the others (m³/h).
fn rates(site: &SiteConfig, north: f64, south: f64) -> BTreeMap<String, f64> {
    site.chambers
        .iter()
        .map(|c| (c.id.clone(), if c.y_m > 0.0 { north } else { south }))
        .collect()
}

fn run(state: State, rates: BTreeMap<String, f64>, hours: f64) -> SimulationResponse {
    simulate(&SimulationRequest {
        site: site_config(),
        state,
        plan: Plan {
            steps: vec![PlanStep {
                hours,
                rates_m3_per_h: rates,
            }],
        },
        output_interval_min: 30.0,
    })
    .unwrap()
}

proptest! {
    // No regression files: a failure prints its minimal case, which becomes a test.
    #![proptest_config(ProptestConfig { cases: 48, failure_persistence: None, ..ProptestConfig::default() })]

    #[test]
    fn more_excavation_never_leaves_the_caisson_shallower(
        h in 4.0f64..15.0, ks in 0.95f64..1.05, rate in 0.0f64..4.0, extra in 0.1f64..3.0,
    ) {
        let site = site_config();
        let state = state_at_ks(&site, h, ks, 0.0);
        let less = run(state.clone(), rates(&site, rate, rate), 12.0);
        let more = run(state, rates(&site, rate + extra, rate + extra), 12.0);
        prop_assert!(more.final_point.depth_m >= less.final_point.depth_m - 1e-9,
            "{} < {}", more.final_point.depth_m, less.final_point.depth_m);
    }

    #[test]
    fn symmetric_chambers_dug_evenly_keep_both_tilts_at_zero(
        h in 4.0f64..15.0, ks in 0.95f64..1.05, rate in 0.0f64..4.0,
    ) {
        let site = site_config();
        let resp = run(state_at_ks(&site, h, ks, 0.0), rates(&site, rate, rate), 12.0);
        for p in &resp.trajectory {
            prop_assert!(p.tilt_ns_deg.abs() < 1e-9 && p.tilt_ew_deg.abs() < 1e-9, "{p:?}");
        }
    }

    #[test]
    fn the_depth_never_decreases(
        h in 4.0f64..15.0, ks in 0.9f64..1.3, north in 0.0f64..4.0, south in 0.0f64..4.0,
        tilt in -0.05f64..0.05,
    ) {
        let site = site_config();
        let resp = run(state_at_ks(&site, h, ks, tilt), rates(&site, north, south), 12.0);
        for w in resp.trajectory.windows(2) {
            prop_assert!(w[1].depth_m >= w[0].depth_m, "{:?} then {:?}", w[0], w[1]);
        }
    }

    #[test]
    fn a_stuck_caisson_stays_put_while_ks_is_at_most_one(
        h in 4.0f64..15.0, ks in 0.9f64..0.999, rate in 0.0f64..2.0, tilt in -0.05f64..0.05,
    ) {
        let site = site_config();
        let resp = run(state_at_ks(&site, h, ks, tilt), rates(&site, rate, rate), 6.0);
        let start = resp.trajectory[0];
        prop_assume!(start.ks < 1.0);
        // Frozen up to the first breakaway, and K_s never above 1 before it
        // (a breakaway may come between samples, and a fall end below K_s = 1).
        let breakaway = resp.slips.first().map_or(f64::INFINITY, |s| s.start_h);
        for p in resp.trajectory.iter().take_while(|p| p.t_h < breakaway) {
            prop_assert_eq!(p.depth_m, start.depth_m);
            prop_assert_eq!(p.tilt_ns_deg, start.tilt_ns_deg);
            prop_assert_eq!(p.tilt_ew_deg, start.tilt_ew_deg);
            prop_assert!(p.ks <= 1.0 + 1e-9, "{p:?} before the breakaway at {breakaway} h");
        }
        // Excavation only lowers R: a caisson still held at the end never moved.
        if resp.final_point.ks <= 1.0 && resp.final_point.depth_m == start.depth_m {
            prop_assert!(resp.slips.is_empty(), "{:?}", resp.slips);
        }
    }

    /// Within one layer: a blade that reaches a stronger layer first is held there
    /// while the other side goes on sinking, which rightly tilts it the other way.
    #[test]
    fn digging_the_north_side_faster_tilts_the_caisson_north(
        h in 5.0f64..15.0, ks in 0.97f64..1.0, rate in 1.0f64..3.0, extra in 0.3f64..2.0,
    ) {
        let site = site_config();
        let resp = run(state_at_ks(&site, h, ks, 0.0), rates(&site, rate + extra, rate), 12.0);
        prop_assume!(resp.final_point.depth_m > h + 0.01);
        let reach = site.caisson.outer_diameter_m / 2.0 * resp.final_point.tilt_ns_deg.to_radians().abs();
        prop_assume!(!site.soil.layers.iter().any(|l| {
            l.top_m > h - reach && l.top_m < resp.final_point.depth_m + reach
        }));
        prop_assert!(resp.final_point.tilt_ns_deg > 0.0, "{:?}", resp.final_point);
        prop_assert!(resp.final_point.tilt_ew_deg.abs() < 1e-6 * resp.final_point.tilt_ns_deg.abs().max(1e-3));
    }
}

// ---- the fast path against a plain small-step RK4 reference ------------------

fn reference(req: &SimulationRequest) -> SimulationResponse {
    let model = Model::new(&req.site);
    let volumes = volumes_in_order(&req.site, &req.state.excavated_m3);
    let mut sim = Simulation::new(&model, Pose::of(&req.state), &volumes).reference();
    sim.run(
        &dig_steps(&req.site, &req.plan),
        req.output_interval_min * 60.0,
    )
    .expect("the reference has no work limit");
    sim.response(&req.site.alerts)
}

fn assert_same_trajectory(req: &SimulationRequest) {
    let fast = simulate(req).unwrap();
    let slow = reference(req);
    assert_eq!(fast.trajectory.len(), slow.trajectory.len());
    let worst = |d: fn(&TrajectoryPoint) -> f64| {
        fast.trajectory
            .iter()
            .zip(&slow.trajectory)
            .map(|(f, s)| (d(f) - d(s)).abs())
            .fold(0.0, f64::max)
    };
    eprintln!(
        "fast vs reference: depth {:.2e} m, θn {:.2e}°, θe {:.2e}°; slips {} vs {}",
        worst(|p| p.depth_m),
        worst(|p| p.tilt_ns_deg),
        worst(|p| p.tilt_ew_deg),
        fast.slips.len(),
        slow.slips.len()
    );
    for (f, s) in fast.trajectory.iter().zip(&slow.trajectory) {
        assert!(
            (f.depth_m - s.depth_m).abs() < DEPTH_TOL_M,
            "depth {f:?} vs {s:?}"
        );
        assert!(
            (f.tilt_ns_deg - s.tilt_ns_deg).abs() < TILT_TOL_DEG,
            "θn {f:?} vs {s:?}"
        );
        assert!(
            (f.tilt_ew_deg - s.tilt_ew_deg).abs() < TILT_TOL_DEG,
            "θe {f:?} vs {s:?}"
        );
        assert!((f.ks / s.ks - 1.0).abs() < KS_TOL, "K_s {f:?} vs {s:?}");
    }
}

fn request(state: State, steps: Vec<PlanStep>) -> SimulationRequest {
    SimulationRequest {
        site: site_config(),
        state,
        plan: Plan { steps },
        output_interval_min: 10.0,
    }
}

#[test]
fn creep_matches_small_step_rk4_through_uneven_digging_and_a_pause() {
    let site = site_config();
    let mut state = state_at_ks(&site, 10.0, 0.995, 0.0);
    state.tilt_ew_deg = 0.01;
    let steps = vec![
        PlanStep {
            hours: 1.5,
            rates_m3_per_h: rates(&site, 3.0, 1.5),
        },
        PlanStep {
            hours: 0.5,
            rates_m3_per_h: BTreeMap::new(),
        },
        PlanStep {
            hours: 1.0,
            rates_m3_per_h: rates(&site, 2.0, 2.0),
        },
    ];
    assert_same_trajectory(&request(state, steps));
}

#[test]
fn a_fall_into_soft_clay_matches_small_step_rk4() {
    let site = site_config();
    // Just above the 6.7 m boundary, tilted, digging: it creeps, crosses, falls.
    let state = state_at_ks(&site, 6.67, 0.998, 0.02);
    let steps = vec![PlanStep {
        hours: 2.0,
        rates_m3_per_h: rates(&site, 3.0, 2.0),
    }];
    let req = request(state, steps);
    let fast = simulate(&req).unwrap();
    assert!(fast.final_point.depth_m > 7.5, "{:?}", fast.final_point);
    assert!(
        fast.slips.len() >= 2,
        "creep, then the fall: {:?}",
        fast.slips
    );
    assert_same_trajectory(&req);
}

#[test]
fn a_simulation_that_outgrows_its_work_budget_stops_with_an_error() {
    let w = worked();
    let req: SimulationRequest =
        serde_json::from_value(w["simulation"]["request"].clone()).unwrap();
    let model = Model::new(&req.site);
    let volumes = volumes_in_order(&req.site, &req.state.excavated_m3);
    let steps = dig_steps(&req.site, &req.plan);
    let interval = req.output_interval_min * 60.0;
    let mut starved =
        Simulation::new(&model, Pose::of(&req.state), &volumes).with_work_budget(1_000);
    assert_eq!(starved.run(&steps, interval), Err(OutOfWork));
    let mut enough = Simulation::new(&model, Pose::of(&req.state), &volumes);
    assert_eq!(enough.run(&steps, interval), Ok(()));
    // The budget is far above real plans: the 35-day replay fits in 1 % of it.
    let replay = replay_request();
    let volumes = volumes_in_order(&replay.site, &replay.state.excavated_m3);
    let mut replayed = Simulation::new(&model, Pose::of(&replay.state), &volumes)
        .with_work_budget(WORK_BUDGET / 100);
    let steps = dig_steps(&replay.site, &replay.plan);
    assert_eq!(replayed.run(&steps, 600.0), Ok(()));
}
