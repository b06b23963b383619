//! Prediction bands: how far to trust the predicted shift, from how well the
//! back-analysis knows the factors and how far the readings scatter about the model.
//!
//! **What is uncertain.** Three things, taken as independent and Gaussian: the two
//! fitted log-factors (their covariance from the fit, `calibrate.rs`); the depth
//! the shift starts from, which is a reading and so off the caisson by the readings'
//! scatter `s`; and the reading that will be taken at the end of the shift, off by
//! `s` again. The band is where that reading will be: the honest question for a
//! site engineer is "what will the survey say", and it is what a test can check.
//!
//! **How it is propagated.** Sigma points (the unscented transform) over the three
//! inputs, `κ = 0` (n + κ = 3, which matches a Gaussian's fourth moment along each
//! axis): the inputs at `±√3` standard deviations along each principal axis, six
//! model runs of weight 1/6; the central run is the prediction itself (weight 0).
//! Six runs of a shift cost about a millisecond in release, where a random sample
//! that resolved the 10th percentile as well would need dozens. Through the model
//! rather than a linearisation, because the map from factors to depth is not
//! smooth: a slightly weaker soil can start a fall that the best fit does not have.
//!
//! **How it is summed up.** The end reading is the mixture of the six runs' depths,
//! each blurred by the reading's scatter `s`, and its quantiles are read off that
//! mixture. Unlike a normal fitted to the runs, a mixture keeps a one-sided spread
//! one-sided: if one run falls half a metre, p90 goes down with it while p10 stays
//! with the others (a normal would put p10 above the starting depth). `K_s` has no
//! reading noise to blur six values with, so its largest value over the shift is
//! taken as normal with the runs' mean and variance, and `p_ks_high` is its tail
//! beyond the limit.

use nalgebra::{Matrix2, SymmetricEigen, Vector3};
use serde::{Deserialize, Serialize};

use super::request::{SimulationRequest, SimulationResponse, TrajectoryPoint};
use super::resistance::{Model, Pose};
use super::simulate::{Simulation, dig_steps};
use super::validate::volumes_in_order;

/// How well a back-analysis knows the site's factors.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
pub struct FitUncertainty {
    /// Covariance of `(ln blade_factor, ln friction_factor)`.
    pub log_factor_covariance: [[f64; 2]; 2],
    /// Standard deviation of the readings' depths about the fitted model (m).
    pub scatter_m: f64,
}

/// The end-of-shift depth a reading will show, and the chance of `K_s` reaching
/// its limit within the shift.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
pub struct Band {
    /// 10th percentile of the depth at the end of the shift (m).
    pub p10_m: f64,
    pub p50_m: f64,
    pub p90_m: f64,
    /// Probability that `K_s` reaches `alerts.ks_high` within the shift.
    pub p_ks_high: f64,
    /// p10 and p90 through the shift (at most [`MAX_BAND_POINTS`] instants, the
    /// last the end of the shift), for the depth chart's shading.
    pub over_shift: Vec<BandPoint>,
    /// What it is from: the back-analysis's fit, or the site's record of forecasts.
    #[serde(default)]
    pub source: BandSource,
    /// How many scored shifts a band from the record is from: few make it wide.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub scored_shifts: Option<u32>,
}

#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[serde(rename_all = "snake_case")]
pub enum BandSource {
    /// Sigma points of the back-analysis's factors through the model.
    #[default]
    Fit,
    /// The spread of the site's own scored forecast errors (`domain::forecast`).
    Record,
}

#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
pub struct BandPoint {
    pub t_h: f64,
    pub p10_m: f64,
    pub p90_m: f64,
}

pub const MAX_BAND_POINTS: usize = 25;
/// The blur of an exact fit (s = 0), so that its quantiles stay defined (m).
const MIN_SCATTER_M: f64 = 1e-6;
/// Quantiles are located to this (m); the page shows centimetres.
const QUANTILE_TOLERANCE_M: f64 = 1e-5;

/// The band of `central` (the prediction: `request` run as it is, validated). `None`
/// when a run of the band cannot follow the plan within its work limit.
pub fn band(
    request: &SimulationRequest,
    central: &SimulationResponse,
    fit: &FitUncertainty,
) -> Option<Band> {
    let runs = sigma_runs(request, central, fit)?;
    let n = central.trajectory.len();
    // Same plan, same sample instants; checked so that a mismatch is no panic.
    if runs.iter().any(|t| t.len() != n) {
        return None;
    }
    let s = fit.scatter_m.max(MIN_SCATTER_M);
    let depth_at = |k: usize| -> Vec<f64> { runs.iter().map(|t| t[k].depth_m).collect() };
    let stride = n.div_ceil(MAX_BAND_POINTS - 1).max(1);
    let over_shift = (0..n)
        .filter(|k| k % stride == 0 || *k == n - 1)
        .map(|k| {
            let d = depth_at(k);
            BandPoint {
                t_h: central.trajectory[k].t_h,
                p10_m: mixture_quantile(&d, s, 0.1),
                p90_m: mixture_quantile(&d, s, 0.9),
            }
        })
        .collect::<Vec<_>>();
    let end = depth_at(n - 1);
    let last = over_shift.last()?;
    let ks_max: Vec<f64> = runs
        .iter()
        .map(|t| t.iter().map(|p| p.ks).fold(f64::NEG_INFINITY, f64::max))
        .collect();
    let band = Band {
        p10_m: last.p10_m,
        p50_m: mixture_quantile(&end, s, 0.5),
        p90_m: last.p90_m,
        p_ks_high: exceedance(&ks_max, request.site.alerts.ks_high),
        over_shift,
        source: BandSource::Fit,
        scored_shifts: None,
    };
    let finite = [band.p10_m, band.p50_m, band.p90_m, band.p_ks_high]
        .iter()
        .all(|v| v.is_finite());
    finite.then_some(band)
}

/// The six sigma-point runs' trajectories, equally weighted. A principal axis of
/// no spread (an exact fit, a factor fixed) gives the central run twice, unrun.
fn sigma_runs<'a>(
    request: &SimulationRequest,
    central: &'a SimulationResponse,
    fit: &FitUncertainty,
) -> Option<Vec<std::borrow::Cow<'a, [TrajectoryPoint]>>> {
    let [[a, b], [c, d]] = fit.log_factor_covariance;
    let eigen = SymmetricEigen::new(Matrix2::new(a, 0.5 * (b + c), 0.5 * (b + c), d));
    let axes = (0..2)
        .map(|i| {
            let v = eigen.eigenvectors.column(i) * eigen.eigenvalues[i].max(0.0).sqrt();
            Vector3::new(v[0], v[1], 0.0)
        })
        .chain(std::iter::once(Vector3::new(0.0, 0.0, fit.scatter_m)));
    let spread = 3f64.sqrt();
    let mut runs = Vec::with_capacity(6);
    for axis in axes {
        for sign in [-1.0, 1.0] {
            let delta = axis * (sign * spread);
            if delta.iter().all(|x| x.abs() < 1e-12) {
                runs.push(central.trajectory.as_slice().into());
            } else {
                runs.push(run(request, &delta)?.into());
            }
        }
    }
    Some(runs)
}

/// The request run with its factors times `exp(δ₀)`, `exp(δ₁)` and its starting
/// depth `δ₂` deeper (not above the surface).
fn run(request: &SimulationRequest, delta: &Vector3<f64>) -> Option<Vec<TrajectoryPoint>> {
    let mut site = request.site.clone();
    site.coefficients.blade_factor *= delta[0].exp();
    site.coefficients.friction_factor *= delta[1].exp();
    let model = Model::new(&site);
    let mut pose = Pose::of(&request.state);
    pose.h = (pose.h + delta[2]).max(0.0);
    let volumes = volumes_in_order(&site, &request.state.excavated_m3);
    let mut sim = Simulation::new(&model, pose, &volumes);
    sim.run(
        &dig_steps(&site, &request.plan),
        request.output_interval_min * 60.0,
    )
    .ok()?;
    Some(sim.trajectory)
}

/// The `q` quantile of the equal mixture of normals centred on `centres` with
/// standard deviation `s`, by bisection on its distribution function.
fn mixture_quantile(centres: &[f64], s: f64, q: f64) -> f64 {
    let cdf = |x: f64| {
        centres.iter().map(|c| normal_cdf((x - c) / s)).sum::<f64>() / centres.len() as f64
    };
    let (lo, hi) = centres
        .iter()
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), c| {
            (lo.min(*c), hi.max(*c))
        });
    let (mut lo, mut hi) = (lo - 6.0 * s, hi + 6.0 * s);
    while hi - lo > QUANTILE_TOLERANCE_M {
        let mid = 0.5 * (lo + hi);
        if cdf(mid) < q { lo = mid } else { hi = mid }
    }
    0.5 * (lo + hi)
}

/// P(X ≥ limit) for X normal with the mean and variance of the equally weighted
/// `values`; a step when they do not spread.
fn exceedance(values: &[f64], limit: f64) -> f64 {
    let n = values.len() as f64;
    let mean = values.iter().sum::<f64>() / n;
    let sd = (values.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / n).sqrt();
    if sd > 0.0 {
        1.0 - normal_cdf((limit - mean) / sd)
    } else if mean >= limit {
        1.0
    } else {
        0.0
    }
}

fn normal_cdf(z: f64) -> f64 {
    0.5 * libm::erfc(-z / std::f64::consts::SQRT_2)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// z of the 90th percentile of a standard normal.
    const Z90: f64 = 1.281_551_565_544_600_5;

    #[test]
    fn the_mixture_of_one_normal_has_its_quantiles() {
        let q90 = mixture_quantile(&[2.0], 0.01, 0.9);
        assert!((q90 - (2.0 + Z90 * 0.01)).abs() < 2e-5, "{q90}");
        assert!((mixture_quantile(&[2.0], 0.01, 0.5) - 2.0).abs() < 1e-5);
    }

    #[test]
    fn one_run_of_six_falling_far_moves_p90_and_not_p10() {
        let centres = [2.0, 2.0, 2.0, 2.0, 2.0, 2.5];
        assert!(mixture_quantile(&centres, 0.01, 0.9) > 2.4);
        assert!(mixture_quantile(&centres, 0.01, 0.1) < 2.0);
    }

    #[test]
    fn the_chance_of_reaching_a_limit_is_the_normal_tail() {
        assert_eq!(exceedance(&[1.0; 6], 1.25), 0.0);
        assert_eq!(exceedance(&[1.3; 6], 1.25), 1.0);
        let p = exceedance(&[1.2, 1.2, 1.2, 1.3, 1.3, 1.3], 1.25);
        assert!((p - 0.5).abs() < 1e-12, "{p}");
    }
}
