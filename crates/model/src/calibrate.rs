//! Back-analysis: fit `blade_factor` and `friction_factor` to the measured depths.
//!
//! **What the model predicts for a reading.** Each reading is compared with the
//! model's balance depth for that reading's excavation and tilt: the depth near the
//! measured one where `K_s = 1` (`D = R`, found by Newton from the measured depth).
//! The residual is measured minus balance depth, used in two ways:
//! - if the caisson moved since the previous trusted reading, it was creeping, and
//!   in creep the dynamics stay within micrometres of the balance (the model's
//!   tests against small-step RK4), so the residual counts both ways;
//! - if it did not move, it was stuck, which only says `K_s ≤ 1`: the balance may lie
//!   above it (it never rises to it), so only a balance *below* it is a misfit.
//!
//! This was chosen over simulating between readings: a simulated depth is flat in
//! the factors wherever it predicts "stuck", which leaves the fit without a gradient,
//! and it costs a simulation per reading per iteration; the balance costs a few force
//! evaluations. What it gives up is the overshoot of a fall, which no survey interval
//! resolves; such readings sit far off the fit and are screened out as events.
//!
//! **Fit.** Levenberg–Marquardt on `(ln blade_factor, ln friction_factor)` within
//! [`FACTOR_MIN`, `FACTOR_MAX`], forward-difference Jacobian (the residuals are only
//! piecewise smooth: layer boundaries). Readings far off the fit are screened out
//! (robustly, by the median absolute deviation) and the fit is redone without them;
//! one that the next reading does not confirm is flagged as a typing error.
//!
//! **How well it knows them.** At the solution the fit also answers the covariance
//! of the log-factors and the readings' scatter about the model, which the
//! prediction band propagates (`band.rs`): see [`uncertainty`].

use nalgebra::{DMatrix, DVector, Matrix2, Vector2};

use super::band::FitUncertainty;
use super::config::SiteConfig;
use super::resistance::{Model, Pose};

pub const FACTOR_MIN: f64 = 0.2;
pub const FACTOR_MAX: f64 = 5.0;
/// Fewest readings a fit accepts: two factors need more than two residuals, and
/// stuck readings carry less.
pub const MIN_READINGS: usize = 4;
/// A residual is off the fit beyond this many robust standard deviations…
const OUTLIER_SIGMAS: f64 = 5.0;
/// …and never within this of it (m): survey noise is a few millimetres.
const OUTLIER_FLOOR_M: f64 = 0.05;
/// Further than this below its previous depth a caisson has moved (m).
const MOVED_M: f64 = 0.01;

/// One reading as the fit sees it.
#[derive(Debug, Clone, PartialEq)]
pub struct Observation {
    pub depth_m: f64,
    pub tilt_ns_deg: f64,
    pub tilt_ew_deg: f64,
    /// Cumulative volumes in the site's chamber order (m³).
    pub volumes: Vec<f64>,
    /// How many readings it stands for (1, or more for one of a long history's
    /// readings sampled evenly in time): its squared residual counts this many times.
    pub weight: f64,
}

#[derive(Debug, Clone, PartialEq)]
pub struct Calibration {
    pub blade_factor: f64,
    pub friction_factor: f64,
    /// RMS of the residuals with the site's current factors, over the readings used.
    pub rms_before_m: f64,
    /// RMS with the fitted factors, over the readings used.
    pub rms_after_m: f64,
    /// Readings whose residual entered the fit.
    pub readings_used: usize,
    /// Indices of readings flagged as typing errors and left out.
    pub outliers: Vec<usize>,
    pub uncertainty: FitUncertainty,
}

#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum CalibrationError {
    #[error("a calibration needs at least {MIN_READINGS} readings; the site has {0}")]
    TooFewReadings(usize),
    #[error("too many readings are far off any fit ({0} left)")]
    TooManyOutliers(usize),
}

/// The depth near `o.depth_m` where `D = R` under the reading's excavation and tilt
/// (Newton on the centre depth, steps limited so that it stays near the reading).
pub fn balance_depth(model: &Model, o: &Observation) -> f64 {
    let e = model.soil_surfaces(&o.volumes);
    let mut pose = Pose {
        h: o.depth_m,
        theta_n: o.tilt_ns_deg.to_radians(),
        theta_e: o.tilt_ew_deg.to_radians(),
    };
    for _ in 0..20 {
        let f = model.forces_at(&pose, &e);
        let slope = f.dr[0] - f.d_driving_dh;
        if slope <= 0.0 {
            break;
        }
        let step = (f.excess() / slope).clamp(-1.0, 1.0);
        pose.h += step;
        if step.abs() < 1e-7 {
            break;
        }
    }
    pose.h
}

fn with_factors(site: &SiteConfig, blade: f64, friction: f64) -> Model {
    let mut s = site.clone();
    s.coefficients.blade_factor = blade;
    s.coefficients.friction_factor = friction;
    Model::new(&s)
}

/// Which readings the fit leaves out, and why.
#[derive(Debug, Clone, PartialEq)]
struct Screen {
    /// Far off the fit and not confirmed by the next reading: a typing error. It
    /// neither enters the fit nor serves as the previous depth for the next reading.
    typo: Vec<bool>,
    /// Far off the fit but confirmed by the next reading: a real event the balance
    /// does not resolve (the overshoot of a fall). Left out of the fit, but the
    /// caisson really is there.
    event: Vec<bool>,
}

impl Screen {
    fn none(n: usize) -> Self {
        Self {
            typo: vec![false; n],
            event: vec![false; n],
        }
    }

    fn used(&self, k: usize) -> bool {
        !self.typo[k] && !self.event[k]
    }
}

/// Residual of one reading, `previous` the depth of the last trusted reading before it.
fn residual(model: &Model, previous: Option<f64>, o: &Observation) -> f64 {
    let r = o.depth_m - balance_depth(model, o);
    match previous {
        Some(p) if o.depth_m > p + MOVED_M => r,
        _ => r.min(0.0),
    }
}

/// For every reading: its residual and the depth of the last trusted reading before it.
fn residuals(model: &Model, obs: &[Observation], screen: &Screen) -> Vec<(f64, Option<f64>)> {
    let mut previous = None;
    obs.iter()
        .enumerate()
        .map(|(k, o)| {
            let before = previous;
            if !screen.typo[k] {
                previous = Some(o.depth_m);
            }
            (residual(model, before, o), before)
        })
        .collect()
}

/// The residuals that enter the fit.
fn fitted_residuals(
    site: &SiteConfig,
    obs: &[Observation],
    screen: &Screen,
    p: &Vector2<f64>,
) -> DVector<f64> {
    let model = with_factors(site, p[0].exp(), p[1].exp());
    let r = residuals(&model, obs, screen);
    DVector::from_iterator(
        (0..obs.len()).filter(|&k| screen.used(k)).count(),
        r.iter()
            .zip(obs)
            .enumerate()
            .filter(|(k, _)| screen.used(*k))
            .map(|(_, (v, o))| v.0 * o.weight.sqrt()),
    )
}

/// The weights of the readings that enter the fit, in the order of their residuals.
fn fitted_weights(obs: &[Observation], screen: &Screen) -> Vec<f64> {
    (0..obs.len())
        .filter(|&k| screen.used(k))
        .map(|k| obs[k].weight)
        .collect()
}

/// Sort readings far off the fit at `p` into typing errors and real events.
fn classify(site: &SiteConfig, obs: &[Observation], screen: &Screen, p: &Vector2<f64>) -> Screen {
    let model = with_factors(site, p[0].exp(), p[1].exp());
    let r = residuals(&model, obs, screen);
    let kept: Vec<f64> = (0..obs.len())
        .filter(|&k| screen.used(k))
        .map(|k| r[k].0)
        .collect();
    let centre = median(&kept);
    let limit = (OUTLIER_SIGMAS * 1.4826 * median_abs_deviation(&kept)).max(OUTLIER_FLOOR_M);
    let mut next = Screen::none(obs.len());
    for (k, &(rk, before)) in r.iter().enumerate() {
        if (rk - centre).abs() <= limit {
            continue;
        }
        // Is the next reading off too, when judged as if this one were not there?
        let confirmed = obs
            .get(k + 1)
            .is_some_and(|o| (residual(&model, before, o) - centre).abs() > limit);
        if confirmed {
            next.event[k] = true;
        } else {
            next.typo[k] = true;
        }
    }
    next
}

/// Of weighted residuals `v` (each times the square root of its weight `w`).
fn rms(v: &DVector<f64>, w: &[f64]) -> f64 {
    let total: f64 = w.iter().sum();
    if v.is_empty() || total <= 0.0 {
        0.0
    } else {
        (v.norm_squared() / total).sqrt()
    }
}

/// Forward-difference Jacobian of `eval` at `p`, whose value there is `r`.
fn jacobian(
    eval: impl Fn(&Vector2<f64>) -> DVector<f64>,
    p: &Vector2<f64>,
    r: &DVector<f64>,
) -> DMatrix<f64> {
    let h = 1e-5;
    let mut jac = DMatrix::zeros(r.len(), 2);
    for j in 0..2 {
        let mut q = *p;
        q[j] += h;
        jac.set_column(j, &((eval(&q) - r) / h));
    }
    jac
}

/// Levenberg–Marquardt from `start` (log factors) over the readings the screen keeps.
fn fit(
    site: &SiteConfig,
    obs: &[Observation],
    screen: &Screen,
    start: Vector2<f64>,
) -> Vector2<f64> {
    let (lo, hi) = (FACTOR_MIN.ln(), FACTOR_MAX.ln());
    let clamp = |p: Vector2<f64>| Vector2::new(p[0].clamp(lo, hi), p[1].clamp(lo, hi));
    let eval = |p: &Vector2<f64>| fitted_residuals(site, obs, screen, p);
    let mut p = clamp(start);
    let mut r = eval(&p);
    let mut cost = r.norm_squared();
    let mut mu = 1e-3;
    for _ in 0..60 {
        let jac = jacobian(eval, &p, &r);
        let jtj: Matrix2<f64> = (jac.transpose() * &jac).fixed_view::<2, 2>(0, 0).into();
        let jtr: Vector2<f64> = (jac.transpose() * &r).fixed_rows::<2>(0).into();
        let mut improved = false;
        for _ in 0..12 {
            let damped = jtj + Matrix2::from_diagonal(&jtj.diagonal().map(|d| mu * d.max(1e-12)));
            let Some(step) = damped.lu().solve(&(-jtr)) else {
                mu *= 10.0;
                continue;
            };
            let q = clamp(p + step);
            let rq = eval(&q);
            let cq = rq.norm_squared();
            if cq < cost {
                let moved = (q - p).norm();
                p = q;
                r = rq;
                cost = cq;
                mu = (mu / 3.0).max(1e-9);
                improved = moved > 1e-9;
                break;
            }
            mu *= 4.0;
        }
        if !improved {
            break;
        }
    }
    p
}

/// Fit the two factors to `obs` (in `taken_at` order), starting from the site's own.
pub fn calibrate(site: &SiteConfig, obs: &[Observation]) -> Result<Calibration, CalibrationError> {
    if obs.len() < MIN_READINGS {
        return Err(CalibrationError::TooFewReadings(obs.len()));
    }
    let k = &site.coefficients;
    let initial = Vector2::new(k.blade_factor.ln(), k.friction_factor.ln());
    // Screen first at the site's own factors, so that a reading typed 10 m off
    // cannot drag the first fit away; then fit and screen again until it settles.
    let mut screen = classify(site, obs, &Screen::none(obs.len()), &initial);
    let mut p = initial;
    for _ in 0..4 {
        let used = (0..obs.len()).filter(|&i| screen.used(i)).count();
        if used < MIN_READINGS - 1 {
            return Err(CalibrationError::TooManyOutliers(used));
        }
        p = fit(site, obs, &screen, p);
        let next = classify(site, obs, &screen, &p);
        if next == screen {
            break;
        }
        screen = next;
    }
    let before = fitted_residuals(site, obs, &screen, &initial);
    let after = fitted_residuals(site, obs, &screen, &p);
    let jac = jacobian(|q| fitted_residuals(site, obs, &screen, q), &p, &after);
    let weights = fitted_weights(obs, &screen);
    Ok(Calibration {
        blade_factor: p[0].exp(),
        friction_factor: p[1].exp(),
        rms_before_m: rms(&before, &weights),
        rms_after_m: rms(&after, &weights),
        readings_used: after.len(),
        outliers: (0..obs.len()).filter(|&i| screen.typo[i]).collect(),
        uncertainty: uncertainty(&jac, &after, &weights),
    })
}

/// Standard deviation of a log-factor before any reading: the factors' range
/// reaches five times either way.
const PRIOR_LOG_SD: f64 = 1.609_437_912_434_100_3; // ln 5

/// The covariance of the fitted log-factors and the readings' scatter, from the
/// weighted residuals `r` at the solution (of readings weighing `w`) and their
/// Jacobian `jac` there.
///
/// The scatter is `s² = RSS/(n − 2)`, counting only residuals that can carry noise:
/// a stuck reading whose one-sided residual is zero says nothing of the noise, and
/// counting it would shrink `s`. The covariance is the Gauss–Newton one,
/// `s²(JᵀJ)⁻¹`, with a broad prior on each log-factor (`PRIOR_LOG_SD`) added to
/// `JᵀJ`: a factor the readings do not reach (all readings in one layer, the blade
/// never bearing) then keeps the prior's spread instead of making `JᵀJ` singular,
/// and wherever the readings do reach it the prior changes nothing measurable.
fn uncertainty(jac: &DMatrix<f64>, r: &DVector<f64>, w: &[f64]) -> FitUncertainty {
    // A sampled reading stands for `w` readings, each with its residual.
    let noisy: f64 = r
        .iter()
        .zip(w)
        .filter(|(v, _)| **v != 0.0)
        .map(|(_, w)| w)
        .sum();
    let s2 = r.norm_squared() / (noisy - 2.0).max(1.0);
    let jtj: Matrix2<f64> = (jac.transpose() * jac).fixed_view::<2, 2>(0, 0).into();
    let prior = Matrix2::identity() * (s2 / (PRIOR_LOG_SD * PRIOR_LOG_SD));
    // Singular only for an exact fit (s = 0) that leaves a factor unreached.
    let cov = (jtj + prior)
        .try_inverse()
        .map_or(Matrix2::identity() * PRIOR_LOG_SD.powi(2), |inv| inv * s2);
    FitUncertainty {
        log_factor_covariance: [[cov[(0, 0)], cov[(0, 1)]], [cov[(1, 0)], cov[(1, 1)]]],
        scatter_m: s2.sqrt(),
    }
}

fn median(v: &[f64]) -> f64 {
    if v.is_empty() {
        return 0.0;
    }
    let mut s = v.to_vec();
    s.sort_by(f64::total_cmp);
    let n = s.len();
    if n % 2 == 1 {
        s[n / 2]
    } else {
        0.5 * (s[n / 2 - 1] + s[n / 2])
    }
}

fn median_abs_deviation(v: &[f64]) -> f64 {
    let m = median(v);
    median(&v.iter().map(|x| (x - m).abs()).collect::<Vec<_>>())
}
