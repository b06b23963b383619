//! Excavation advice: how much to dig in each chamber over the next shift so that
//! the caisson reaches a target depth level, with `K_s` within the site's limits.
//!
//! Solved with the model, in two steps:
//! 1. **Where it should end.** In creep the caisson follows the balance of its
//!    excavation (`D − R = 0`, tilt moments balanced), so the digging is chosen to
//!    put that balance at the target: depth `h_T` and the tilt taken toward zero.
//!    The soil in chamber `i` is lowered by `a + g_n·y_i/r + g_e·x_i/r` (`r` the outer
//!    radius): an even lowering `a` plus a gradient that digs more on the high side.
//!    With the pose fixed at the target these are three equations in `(a, g_n, g_e)`,
//!    solved by Newton. Soil cannot be put back, so where full correction would need
//!    negative digging somewhere, only as much of the tilt is corrected as allows.
//! 2. **What really happens.** The advice is then simulated over the shift as a
//!    plan of constant rates; the response says where it ends, the largest `K_s` on
//!    the way and any warning (a fall into a softer layer, say), so the site sees
//!    whether the advice keeps its promise.

use std::collections::BTreeMap;

use nalgebra::{Matrix3, Vector3};
use serde::{Deserialize, Serialize};
use utoipa::ToSchema;

use super::config::SiteConfig;
use super::request::{
    Plan, PlanStep, SimulationRequest, State, TrajectoryPoint, Warning, default_interval,
};
use super::resistance::{Model, Pose};
use super::simulate::simulate;
use super::validate::volumes_in_order;

/// How close to the target the simulated advice must end to be "on target" (m).
pub const ON_TARGET_M: f64 = 0.05;

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct Advice {
    /// Volume to remove from each chamber over the shift (m³).
    pub dig_m3: BTreeMap<String, f64>,
    pub hours: f64,
    pub target_depth_m: f64,
    /// The share of the present tilt the digging corrects (1 = all of it).
    pub tilt_correction: f64,
    /// The advice simulated: the state at the end of the shift.
    pub expected: TrajectoryPoint,
    /// Largest `K_s` on the way.
    pub ks_max: f64,
    /// Ends within 5 cm of the target with `K_s` below the site's `alerts.ks_high`
    /// and no warning on the way.
    pub on_target: bool,
    pub warnings: Vec<Warning>,
}

/// The site's advice for its next shift: `planned_rate_m_per_day` deeper, up to the
/// design depth.
pub fn advise_shift(site: &SiteConfig, state: &State) -> Option<Advice> {
    let target = (state.depth_m + site.planned_rate_m_per_day * site.shift_hours / 24.0)
        .min(site.caisson.design_depth_m);
    advise(site, state, target, site.shift_hours)
}

/// Advice to reach `target_depth_m` from `state` over `hours`. `site` and `state`
/// must be validated; `None` when no digging puts the balance there (the target
/// is above where the caisson already rests, or beyond what removing the whole
/// plug gives).
pub fn advise(site: &SiteConfig, state: &State, target_depth_m: f64, hours: f64) -> Option<Advice> {
    let model = Model::new(site);
    let volumes = volumes_in_order(site, &state.excavated_m3);
    let e = model.soil_surfaces(&volumes);
    let now = Pose::of(state);
    let radius = site.caisson.outer_diameter_m / 2.0;
    // Full correction first; keep more of the tilt only if soil would have to go back.
    let (mut lowering, mut correction) = (
        lowering_for(&model, &e, target_depth_m, now, 0.0, radius)?,
        1.0,
    );
    if lowering.iter().any(|d| *d < 0.0) {
        let (mut lo, mut hi) = (0.0, 1.0);
        let mut best = lowering_for(&model, &e, target_depth_m, now, 1.0, radius)?;
        if best.iter().any(|d| *d < 0.0) {
            return None;
        }
        // To 0.01 % of the tilt: finer than any survey resolves.
        for _ in 0..14 {
            let mid = 0.5 * (lo + hi);
            match lowering_for(&model, &e, target_depth_m, now, mid, radius) {
                Some(l) if l.iter().all(|d| *d >= 0.0) => {
                    best = l;
                    hi = mid;
                }
                _ => lo = mid,
            }
        }
        lowering = best;
        correction = 1.0 - hi;
    }
    let dig_m3: BTreeMap<String, f64> = site
        .chambers
        .iter()
        .zip(&lowering)
        .map(|(c, d)| (c.id.clone(), d.max(0.0) * c.plan_area_m2))
        .collect();
    let sim = simulate(&SimulationRequest {
        site: site.clone(),
        state: state.clone(),
        plan: Plan {
            steps: vec![PlanStep {
                hours,
                rates_m3_per_h: dig_m3.iter().map(|(k, v)| (k.clone(), v / hours)).collect(),
            }],
        },
        output_interval_min: default_interval(),
    })
    .ok()?;
    let ks_max = sim.trajectory.iter().map(|p| p.ks).fold(0.0, f64::max);
    let expected = sim.final_point;
    Some(Advice {
        on_target: (expected.depth_m - target_depth_m).abs() <= ON_TARGET_M
            && ks_max < site.alerts.ks_high
            && sim.warnings.is_empty(),
        dig_m3,
        hours,
        target_depth_m,
        tilt_correction: correction,
        expected,
        ks_max,
        warnings: sim.warnings,
    })
}

/// The lowering of each chamber's soil that balances the caisson at depth `h` with
/// `keep` of its present tilt (Newton on `(a, g_n, g_e)`).
fn lowering_for(
    model: &Model,
    e: &[f64],
    h: f64,
    now: Pose,
    keep: f64,
    radius: f64,
) -> Option<Vec<f64>> {
    let target = Pose {
        h,
        theta_n: keep * now.theta_n,
        theta_e: keep * now.theta_e,
    };
    let lowering = |p: &Vector3<f64>| -> Vec<f64> {
        model
            .chambers
            .iter()
            .map(|c| p[0] + p[1] * c.y / radius + p[2] * c.x / radius)
            .collect()
    };
    let residual = |p: &Vector3<f64>| -> Vector3<f64> {
        let lowered: Vec<f64> = e.iter().zip(lowering(p)).map(|(e, d)| e + d).collect();
        let f = model.forces_at(&target, &lowered);
        let k_theta = model.tilt_stiffness(f.driving);
        // Scaled to kN and kN over a radius, so one tolerance fits all three.
        Vector3::new(
            f.excess(),
            (-f.moment_n - k_theta * target.theta_n) / radius,
            (-f.moment_e - k_theta * target.theta_e) / radius,
        )
    };
    let mut p = Vector3::zeros();
    for _ in 0..40 {
        let r = residual(&p);
        if r.norm() < 1e-6 * model.weight {
            return Some(lowering(&p));
        }
        let step = 1e-5;
        let mut jac = Matrix3::zeros();
        for j in 0..3 {
            let mut q = p;
            q[j] += step;
            jac.set_column(j, &((residual(&q) - r) / step));
        }
        let delta = jac.lu().solve(&(-r))?;
        // Keep Newton from leaping across the plug's end, where R stops changing.
        p += delta.map(|d| d.clamp(-2.0, 2.0));
        if !p.iter().all(|v| v.is_finite()) {
            return None;
        }
    }
    None
}
