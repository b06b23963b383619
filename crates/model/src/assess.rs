//! What a reading means now: `K_s`, the construction phase, the level difference
//! across the caisson, and how much digging would free it.

use std::collections::BTreeMap;

use serde::{Deserialize, Serialize};

use super::config::SiteConfig;
use super::request::State;
use super::resistance::{Model, Pose};
use super::validate::volumes_in_order;

/// Below this depth the caisson is in its initial sinking (m).
pub const INITIAL_PHASE_DEPTH_M: f64 = 6.0;
/// Within this of the design depth it is in its final sinking (m).
pub const FINAL_PHASE_MARGIN_M: f64 = 3.0;

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[serde(rename_all = "snake_case")]
pub enum Phase {
    Initial,
    General,
    Final,
}

impl Phase {
    pub fn at(depth_m: f64, design_depth_m: f64) -> Self {
        if depth_m >= design_depth_m - FINAL_PHASE_MARGIN_M {
            Phase::Final
        } else if depth_m < INITIAL_PHASE_DEPTH_M {
            Phase::Initial
        } else {
            Phase::General
        }
    }
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
pub struct Assessment {
    /// Sinking coefficient at the state, eq. 29.
    pub ks: f64,
    pub phase: Phase,
    /// North edge minus south edge, across the outer diameter (m).
    pub level_diff_ns_m: f64,
    /// East edge minus west edge, across the outer diameter (m).
    pub level_diff_ew_m: f64,
    /// The soil holds the caisson (`D − R ≤ 0`).
    pub stuck: bool,
    /// While stuck: volume to remove from each bladed chamber, lowering their soil
    /// evenly, to bring `K_s` to 1. `None` when not stuck, or when no digging down
    /// to the blade frees it (ballast or lubrication is needed then).
    pub excavation_to_breakaway_m3: Option<BTreeMap<String, f64>>,
}

/// `site` and `state` must be validated.
pub fn assess(site: &SiteConfig, state: &State) -> Assessment {
    let model = Model::new(site);
    let pose = Pose::of(state);
    let e = model.soil_surfaces(&volumes_in_order(site, &state.excavated_m3));
    let f = model.forces_at(&pose, &e);
    let stuck = f.excess() <= 0.0;
    let d1 = site.caisson.outer_diameter_m;
    Assessment {
        ks: f.sinking_coefficient(),
        phase: Phase::at(state.depth_m, site.caisson.design_depth_m),
        level_diff_ns_m: d1 * pose.theta_n.tan(),
        level_diff_ew_m: d1 * pose.theta_e.tan(),
        stuck,
        excavation_to_breakaway_m3: if stuck {
            lowering_to_breakaway(&model, &pose, &e).map(|de| {
                model
                    .chambers
                    .iter()
                    .filter(|c| c.blade > 0.0)
                    .map(|c| (c.id.clone(), c.area * de))
                    .collect()
            })
        } else {
            None
        },
    }
}

/// The even lowering of the soil in every bladed chamber at which `D − R` reaches 0.
/// `R` only falls as soil is removed, so bisection finds it.
fn lowering_to_breakaway(model: &Model, pose: &Pose, e: &[f64]) -> Option<f64> {
    let excess_after = |de: f64| {
        let lowered: Vec<f64> = model
            .chambers
            .iter()
            .zip(e)
            .map(|(c, e)| if c.blade > 0.0 { e + de } else { *e })
            .collect();
        model.forces_at(pose, &lowered).excess()
    };
    // Past the deepest blade there is no plug left to remove.
    let max = model
        .chambers
        .iter()
        .zip(e)
        .filter(|(c, _)| c.blade > 0.0)
        .map(|(c, e)| pose.local_depth(c) - e)
        .fold(0.0, f64::max);
    if excess_after(max) <= 0.0 {
        return None;
    }
    let (mut lo, mut hi) = (0.0, max);
    while hi - lo > 1e-6 {
        let mid = 0.5 * (lo + hi);
        if excess_after(mid) > 0.0 {
            hi = mid;
        } else {
            lo = mid;
        }
    }
    Some(hi)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn phases_follow_depth_and_design_depth() {
        assert_eq!(Phase::at(3.0, 16.9), Phase::Initial);
        assert_eq!(Phase::at(6.0, 16.9), Phase::General);
        assert_eq!(Phase::at(13.9, 16.9), Phase::Final);
        // a shallow design: final wins over initial
        assert_eq!(Phase::at(3.0, 5.0), Phase::Final);
    }
}
