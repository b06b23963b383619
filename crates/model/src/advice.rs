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

use super::config::SiteConfig;
use super::locate::locate;
use super::request::{
    Plan, PlanStep, SimulationRequest, State, TrajectoryPoint, Warning, default_interval,
};
use super::resistance::{Forces, Model, Pose};
use super::simulate::simulate;
use super::validate::volumes_in_order;

/// How close to the target the simulated advice must end to be "on target" (m).
pub const ON_TARGET_M: f64 = 0.05;

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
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
    let mut level = Leveller::new(&model, &e, target_depth_m, Pose::of(state), site);
    // Full correction first; keep more of the tilt only if soil would have to go back.
    let full = level.solve(0.0, Vector3::zeros())?;
    let (lowering, correction) = if full.1.iter().all(|d| *d >= 0.0) {
        (full.1, 1.0)
    } else {
        let mut best = level.solve(1.0, Vector3::zeros())?;
        if best.1.iter().any(|d| *d < 0.0) {
            return None;
        }
        // The least tilt kept that needs no soil put back, to 0.01 % of the tilt:
        // finer than any survey resolves. The deepest negative lowering falls to 0
        // there, which the search follows; each solve starts from the last.
        let mut last = best.0;
        let keep = locate(
            TILT_SHARE_TOLERANCE,
            (0.0, -min_of(&full.1)),
            (1.0, -min_of(&best.1)),
            |keep| match level.solve(keep, last) {
                Some(l) => {
                    last = l.0;
                    let margin = -min_of(&l.1);
                    let feasible = margin <= 0.0;
                    if feasible {
                        best = l;
                    }
                    (feasible, margin)
                }
                // No balance there: as infeasible, with no slope to follow.
                None => (false, f64::INFINITY),
            },
        );
        (best.1, 1.0 - keep)
    };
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

/// The bisection of the tilt share to keep stops at this width (2⁻¹⁴).
const TILT_SHARE_TOLERANCE: f64 = 1.0 / 16384.0;

fn min_of(v: &[f64]) -> f64 {
    v.iter().copied().fold(f64::INFINITY, f64::min)
}

/// The lowering of each chamber's soil that balances the caisson at depth `h` with a
/// share of its present tilt kept: Newton on `(a, g_n, g_e)`, with the Jacobian from
/// the forces' own derivatives in the soil surfaces (eqs. 12–14 differentiated).
struct Leveller<'a> {
    model: &'a Model,
    e: &'a [f64],
    h: f64,
    now: Pose,
    radius: f64,
    /// `∂e_i/∂(a, g_n, g_e)`: 1, `y_i/r`, `x_i/r`.
    basis: [Vec<f64>; 3],
    /// Scratch: the lowered soil surfaces, the blade layers at the target.
    lowered: Vec<f64>,
    layers: Vec<usize>,
}

impl<'a> Leveller<'a> {
    fn new(model: &'a Model, e: &'a [f64], h: f64, now: Pose, site: &SiteConfig) -> Self {
        let radius = site.caisson.outer_diameter_m / 2.0;
        let chambers = &model.chambers;
        Self {
            model,
            e,
            h,
            now,
            radius,
            basis: [
                vec![1.0; e.len()],
                chambers.iter().map(|c| c.y / radius).collect(),
                chambers.iter().map(|c| c.x / radius).collect(),
            ],
            lowered: vec![0.0; e.len()],
            layers: Vec::with_capacity(e.len()),
        }
    }

    /// `a + g_n·y_i/r + g_e·x_i/r`.
    fn lowering(&self, p: &Vector3<f64>, i: usize) -> f64 {
        p[0] + p[1] * self.basis[1][i] + p[2] * self.basis[2][i]
    }

    /// The parameters and the lowering per chamber that keep `keep` of the present
    /// tilt, by Newton from `start`.
    fn solve(&mut self, keep: f64, start: Vector3<f64>) -> Option<(Vector3<f64>, Vec<f64>)> {
        let (model, radius) = (self.model, self.radius);
        let target = Pose {
            h: self.h,
            theta_n: keep * self.now.theta_n,
            theta_e: keep * self.now.theta_e,
        };
        model.blade_layers(&target, &mut self.layers);
        let mut p = start;
        for _ in 0..40 {
            for i in 0..self.e.len() {
                self.lowered[i] = self.e[i] + self.lowering(&p, i);
            }
            let forces = |rates: &[f64]| model.forces(&target, &self.lowered, rates, &self.layers);
            let f = forces(&self.basis[0]);
            let k_theta = model.tilt_stiffness(f.driving);
            // Scaled to kN and kN over a radius, so one tolerance fits all three.
            let r = Vector3::new(
                f.excess(),
                (-f.moment_n - k_theta * target.theta_n) / radius,
                (-f.moment_e - k_theta * target.theta_e) / radius,
            );
            if r.norm() < 1e-6 * model.weight {
                return Some((p, (0..self.e.len()).map(|i| self.lowering(&p, i)).collect()));
            }
            // With the pose held, only R and its moments move with the soil surfaces:
            // given `∂e_i/∂p_j` as the digging rates, the forces' `∂/∂t` are `∂/∂p_j`.
            let column =
                |f: &Forces| Vector3::new(-f.dr_dt, -f.dmn_dt / radius, -f.dme_dt / radius);
            let jac = Matrix3::from_columns(&[
                column(&f),
                column(&forces(&self.basis[1])),
                column(&forces(&self.basis[2])),
            ]);
            let delta = jac.lu().solve(&(-r))?;
            // Keep Newton from leaping across the plug's end, where R stops changing.
            p += delta.map(|d| d.clamp(-2.0, 2.0));
            if !p.iter().all(|v| v.is_finite()) {
                return None;
            }
        }
        None
    }
}
