//! Motion over an excavation plan (MODEL.md sections 4 and 5).
//!
//! The caisson is in one of three regimes, and each is solved the cheapest exact way:
//! - **stuck**: the state is frozen, so no time is integrated; `D − R` only rises as
//!   soil is removed, and breakaway is located by bisection on the plan.
//! - **sliding** (transients after breakaway, falls): classical RK4 on eq. 17 and
//!   eqs. 20–21, with the blade layers held fixed inside a step; layer crossings
//!   and the stick instant (`v` falling to 0) are located by bisection on the step.
//! - **creep**: once the transient has died out the motion stays within micrometres
//!   of the quasi-static balance `D − R = m·λt·v` (and its tilt analogue), a smooth
//!   slow manifold. It is followed by Newton solves at the output instants only,
//!   which is what makes a 35-day replay cost milliseconds instead of millions of
//!   RK4 steps. Any layer crossing or plan step hands back to RK4.

use nalgebra::{Matrix3, SVector, Vector3};
use std::sync::atomic::{AtomicBool, Ordering};

use super::config::{AlertLimits, SiteConfig};
use super::locate::locate;
use super::request::{
    Plan, SimulationRequest, SimulationResponse, Slip, TrajectoryPoint, Warning, WarningKind,
};
use super::resistance::{Forces, Loads, Model, Pose};
use super::validate::{ValidationError, validate_request, volumes_in_order};

type Vec6 = SVector<f64, 6>;

/// `D − R` must exceed this share of `D` to break a stuck caisson away: a caisson
/// resting exactly at `K_s = 1` must not chatter on rounding noise.
const BREAKAWAY_SHARE: f64 = 1e-10;
/// Step as a share of the fastest natural period (rad); RK4 is accurate to ~1e-6 here.
const STEP_PER_RADIAN: f64 = 0.25;
const MAX_STEP_S: f64 = 2.0;
/// Events (stick, layer crossing, breakaway) are located to this (s).
const EVENT_TOLERANCE_S: f64 = 1e-7;
/// Creep may take over once the transient that is left is this small.
const SETTLED_TILT_RAD: f64 = 1e-6;
const SETTLED_DEPTH_M: f64 = 1e-5;
/// Steps between checks of whether a slide has settled into creep.
const SETTLE_CHECK_EVERY: u32 = 8;
/// Chamber evaluations one simulation may spend (a few seconds of one core): a
/// bound on time for any input, far above what real plans need (the 35-day SB
/// replay takes under 1 %).
pub const WORK_BUDGET: u64 = 100_000_000;

/// The simulation ran out of its work budget before the horizon.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct OutOfWork;

/// Run a simulation request; validation errors name the field at fault.
pub fn simulate(req: &SimulationRequest) -> Result<SimulationResponse, ValidationError> {
    simulate_until(req, &AtomicBool::new(false))
}

/// [`simulate`], given up as soon as `stop` is raised (by a caller that no longer
/// waits for the answer).
pub fn simulate_until(
    req: &SimulationRequest,
    stop: &AtomicBool,
) -> Result<SimulationResponse, ValidationError> {
    validate_request(req)?;
    let model = Model::new(&req.site);
    let volumes = volumes_in_order(&req.site, &req.state.excavated_m3);
    let mut run = Simulation::new(&model, Pose::of(&req.state), &volumes).with_stop(stop);
    run.run(
        &dig_steps(&req.site, &req.plan),
        req.output_interval_min * 60.0,
    )
    .map_err(|OutOfWork| {
        if stop.load(Ordering::Relaxed) {
            return ValidationError::new("plan", "the simulation was stopped before its end");
        }
        ValidationError::new(
            "plan",
            "the model cannot follow this plan within its work limit (the caisson \
                 chatters or the soil is implausibly stiff); check the site's soil and \
                 caisson data, or simulate a shorter plan",
        )
    })?;
    Ok(run.response(&req.site.alerts))
}

/// One plan step with its rates in the site's chamber order.
#[derive(Debug, Clone, PartialEq)]
pub struct DigStep {
    pub seconds: f64,
    pub rates_m3_per_h: Vec<f64>,
}

pub fn dig_steps(site: &SiteConfig, plan: &Plan) -> Vec<DigStep> {
    plan.steps
        .iter()
        .map(|s| DigStep {
            seconds: s.hours * 3600.0,
            rates_m3_per_h: volumes_in_order(site, &s.rates_m3_per_h),
        })
        .collect()
}

/// `Δ, 2Δ, …` below the horizon, then the horizon itself.
fn sample_times(horizon: f64, interval: f64) -> Vec<f64> {
    let mut out: Vec<f64> = (1..)
        .map(|k| k as f64 * interval)
        .take_while(|t| *t < horizon - 1e-6)
        .collect();
    out.push(horizon);
    out
}

/// Where the caisson rests once digging stops at `volumes`: `K_s = 1` with the tilt
/// moments balanced (the end point of creep at vanishing rates). `None` when no
/// such balance exists near `guess`, e.g. when it would sit on a layer boundary.
pub fn static_balance(model: &Model, volumes: &[f64], guess: Pose) -> Option<Pose> {
    let mut run = Simulation::new(model, guess, volumes);
    let mut pose = guess;
    for _ in 0..model.soil.layers.len() + 2 {
        model.blade_layers(&pose, &mut run.layers);
        let b = run.balance(0.0, pose)?;
        if run.layers_hold(&b.pose) {
            return Some(b.pose);
        }
        pose = b.pose;
    }
    None
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Regime {
    Stuck,
    Sliding,
    Creep,
}

/// The quasi-static balance at one instant: pose and the rates it moves at.
#[derive(Debug, Clone, Copy)]
struct Balance {
    pose: Pose,
    rates: Vector3<f64>,
    forces: Forces,
}

/// Soil surfaces moving linearly through one plan step.
struct Digging {
    t0: f64,
    e0: Vec<f64>,
    rate: Vec<f64>,
}

impl Digging {
    fn surfaces_at(&self, t: f64, out: &mut [f64]) {
        let dt = t - self.t0;
        for ((o, e), r) in out.iter_mut().zip(&self.e0).zip(&self.rate) {
            *o = e + r * dt;
        }
    }
}

pub struct Simulation<'a> {
    model: &'a Model,
    t: f64,
    /// `(h, θn, θe, v, ωn, ωe)`.
    y: Vec6,
    regime: Regime,
    dig: Digging,
    /// Scratch: soil surfaces at the instant being evaluated.
    e: Vec<f64>,
    /// Blade layer per chamber, fixed within a step.
    layers: Vec<usize>,
    scratch_layers: Vec<usize>,
    step: f64,
    step_per_radian: f64,
    /// Off for a reference solution: RK4 all the way, no creep shortcut.
    creep_allowed: bool,
    /// Chamber evaluations left before the run gives up.
    work_left: u64,
    /// Raised from outside: the run gives up as if out of work.
    stop: Option<&'a AtomicBool>,
    steps_since_check: u32,
    slip_start: Option<(f64, f64)>,
    pub trajectory: Vec<TrajectoryPoint>,
    pub slips: Vec<Slip>,
    /// `(t, h)` wherever the depth was resolved, for the sudden-sinking window.
    track: Vec<(f64, f64)>,
    /// `K_s` at `(t, pose)` with the pose's own blade layers, left by the solver
    /// where it already evaluated it, so that the sample there need not.
    known_ks: Option<(f64, Pose, f64)>,
}

fn pose_of(y: &Vec6) -> Pose {
    Pose {
        h: y[0],
        theta_n: y[1],
        theta_e: y[2],
    }
}

impl<'a> Simulation<'a> {
    pub fn new(model: &'a Model, pose: Pose, volumes: &[f64]) -> Self {
        let e = model.soil_surfaces(volumes);
        let n = e.len();
        let mut layers = Vec::with_capacity(n);
        model.blade_layers(&pose, &mut layers);
        Self {
            model,
            t: 0.0,
            y: Vec6::new(pose.h, pose.theta_n, pose.theta_e, 0.0, 0.0, 0.0),
            regime: Regime::Stuck,
            dig: Digging {
                t0: 0.0,
                e0: e.clone(),
                rate: vec![0.0; n],
            },
            e,
            layers,
            scratch_layers: Vec::with_capacity(n),
            step: MAX_STEP_S,
            step_per_radian: STEP_PER_RADIAN,
            creep_allowed: true,
            work_left: WORK_BUDGET,
            stop: None,
            steps_since_check: 0,
            slip_start: None,
            trajectory: Vec::new(),
            slips: Vec::new(),
            track: Vec::new(),
            known_ks: None,
        }
    }

    /// Solve by small RK4 steps only, as a slow reference for the fast path.
    pub fn reference(mut self) -> Self {
        self.creep_allowed = false;
        self.step_per_radian = STEP_PER_RADIAN / 5.0;
        self.with_work_budget(u64::MAX)
    }

    /// Give up after `chamber_evaluations` (default [`WORK_BUDGET`]).
    pub fn with_work_budget(mut self, chamber_evaluations: u64) -> Self {
        self.work_left = chamber_evaluations;
        self
    }

    pub fn with_stop(mut self, stop: &'a AtomicBool) -> Self {
        self.stop = Some(stop);
        self
    }

    /// Follow the plan's steps, sampling every `interval` seconds and at the horizon
    /// (MODEL.md section 5).
    pub fn run(&mut self, steps: &[DigStep], interval: f64) -> Result<(), OutOfWork> {
        let horizon: f64 = steps.iter().map(|s| s.seconds).sum();
        self.track.push((0.0, self.y[0]));
        // A state given as input starts at rest: sliding if D − R > 0.
        let f = self.loads(self.t, &pose_of(&self.y));
        if self.breaks_away(&f) {
            self.start_slide();
        }
        self.sample();
        let samples = sample_times(horizon, interval);
        let mut next = 0;
        let mut start = 0.0;
        for (k, step) in steps.iter().enumerate() {
            let end = if k + 1 == steps.len() {
                horizon
            } else {
                start + step.seconds
            };
            self.begin_step(step, start);
            while next < samples.len() && samples[next] <= end + 1e-6 {
                self.advance_to(samples[next].min(end));
                self.sample();
                next += 1;
            }
            self.advance_to(end);
            start = end;
        }
        if self.work_left == 0 {
            return Err(OutOfWork);
        }
        if let Some((t0, h0)) = self.slip_start.take() {
            self.slips.push(Slip {
                start_h: t0 / 3600.0,
                end_h: self.t / 3600.0,
                gain_m: self.y[0] - h0,
            });
        }
        Ok(())
    }

    fn begin_step(&mut self, step: &DigStep, t0: f64) {
        let mut e0 = vec![0.0; self.e.len()];
        self.dig.surfaces_at(t0, &mut e0);
        let rate = step
            .rates_m3_per_h
            .iter()
            .zip(&self.model.chambers)
            .map(|(r, c)| r / 3600.0 / c.area)
            .collect();
        self.dig = Digging { t0, e0, rate };
        // New rates disturb creep: let RK4 carry the (tiny) transient.
        if self.regime == Regime::Creep {
            self.regime = Regime::Sliding;
            self.choose_step();
        }
    }

    fn forces_now(&mut self) -> Forces {
        self.forces(self.t, &pose_of(&self.y))
    }

    fn forces(&mut self, t: f64, pose: &Pose) -> Forces {
        self.work_left = self.work_left.saturating_sub(self.e.len() as u64);
        self.dig.surfaces_at(t, &mut self.e);
        self.model
            .forces(pose, &self.e, &self.dig.rate, &self.layers)
    }

    /// [`Simulation::forces`] without the derivatives, where they are not needed.
    fn loads(&mut self, t: f64, pose: &Pose) -> Loads {
        self.work_left = self.work_left.saturating_sub(self.e.len() as u64);
        self.dig.surfaces_at(t, &mut self.e);
        self.model.loads(pose, &self.e, &self.layers)
    }

    fn breaks_away(&self, f: &Loads) -> bool {
        self.breakaway_margin(f) < 0.0
    }

    /// How far `D − R` is from breaking the caisson away (kN): negative once it does.
    fn breakaway_margin(&self, f: &Loads) -> f64 {
        BREAKAWAY_SHARE * f.driving.abs() - f.excess()
    }

    fn start_slide(&mut self) {
        self.regime = Regime::Sliding;
        self.slip_start = Some((self.t, self.y[0]));
        self.model.blade_layers(&pose_of(&self.y), &mut self.layers);
        self.choose_step();
    }

    fn stick(&mut self) {
        self.regime = Regime::Stuck;
        for i in 3..6 {
            self.y[i] = 0.0;
        }
        if let Some((t0, h0)) = self.slip_start.take() {
            self.slips.push(Slip {
                start_h: t0 / 3600.0,
                end_h: self.t / 3600.0,
                gain_m: self.y[0] - h0,
            });
        }
    }

    fn sample(&mut self) {
        let pose = pose_of(&self.y);
        self.dig.surfaces_at(self.t, &mut self.e);
        let ks = match self.known_ks.take() {
            Some((t, p, ks)) if t == self.t && p == pose => ks,
            _ => {
                self.model.blade_layers(&pose, &mut self.scratch_layers);
                self.model
                    .loads(&pose, &self.e, &self.scratch_layers)
                    .sinking_coefficient()
            }
        };
        self.trajectory.push(TrajectoryPoint {
            t_h: self.t / 3600.0,
            depth_m: pose.h,
            tilt_ns_deg: pose.theta_n.to_degrees(),
            tilt_ew_deg: pose.theta_e.to_degrees(),
            ks,
            excavated_m3: self.model.total_volume(&self.e),
        });
    }

    fn advance_to(&mut self, stop: f64) {
        while self.t < stop && self.work_left > 0 {
            if self.stop.is_some_and(|s| s.load(Ordering::Relaxed)) {
                self.work_left = 0;
                break;
            }
            match self.regime {
                Regime::Stuck => self.stay_stuck(stop),
                Regime::Sliding => self.slide(stop),
                Regime::Creep => self.creep(stop),
            }
        }
        self.track.push((self.t, self.y[0]));
    }

    /// Frozen until `D − R` turns positive; it only rises as soil is removed, so the
    /// first instant is found by bisection.
    fn stay_stuck(&mut self, stop: f64) {
        let pose = pose_of(&self.y);
        self.model.blade_layers(&pose, &mut self.layers);
        let f = self.loads(stop, &pose);
        if !self.breaks_away(&f) {
            self.t = stop;
            self.known_ks = Some((stop, pose, f.sinking_coefficient()));
            return;
        }
        let f0 = self.loads(self.t, &pose);
        let hi = locate(
            EVENT_TOLERANCE_S,
            (self.t, self.breakaway_margin(&f0)),
            (stop, self.breakaway_margin(&f)),
            |t| {
                let f = self.loads(t, &pose);
                (self.breaks_away(&f), self.breakaway_margin(&f))
            },
        );
        self.t = hi;
        self.track.push((self.t, self.y[0]));
        self.start_slide();
    }

    fn derivative(&mut self, t: f64, y: &Vec6) -> Vec6 {
        let m = self.model;
        let f = self.loads(t, &pose_of(y));
        let k_theta = m.tilt_stiffness(f.driving);
        Vec6::new(
            y[3],
            y[4],
            y[5],
            f.excess() / m.mass - m.sinking_damping * y[3],
            (-f.moment_n - k_theta * y[1]) / m.inertia - m.tilt_damping * y[4],
            (-f.moment_e - k_theta * y[2]) / m.inertia - m.tilt_damping * y[5],
        )
    }

    /// One classical RK4 step of `dt` from the present state (the paper's method);
    /// `k1` is the derivative there, shared by every trial step from it.
    fn rk4(&mut self, k1: &Vec6, dt: f64) -> Vec6 {
        let (t, y) = (self.t, self.y);
        let k1 = *k1;
        let k2 = self.derivative(t + 0.5 * dt, &(y + k1 * (0.5 * dt)));
        let k3 = self.derivative(t + 0.5 * dt, &(y + k2 * (0.5 * dt)));
        let k4 = self.derivative(t + dt, &(y + k3 * dt));
        y + (k1 + k2 * 2.0 + k3 * 2.0 + k4) * (dt / 6.0)
    }

    /// The step from the fastest natural frequency of translation and tilt.
    fn choose_step(&mut self) {
        let m = self.model;
        let f = self.forces_now();
        let k_theta = m.tilt_stiffness(f.driving);
        let w_h = ((f.dr[0] - f.d_driving_dh).max(0.0) / m.mass).sqrt();
        let w_t = ((f.dmn[1].max(f.dme[2]) + k_theta).max(0.0) / m.inertia).sqrt();
        let w = w_h.max(w_t).max(m.sinking_damping).max(m.tilt_damping);
        self.step = if w > 0.0 {
            (self.step_per_radian / w).min(MAX_STEP_S)
        } else {
            MAX_STEP_S
        };
        self.steps_since_check = 0;
    }

    /// True when the step ended in an event: the blade of a chamber left the layer it
    /// started in, or the caisson stopped.
    fn event_in(&mut self, y: &Vec6) -> bool {
        if y[3] <= 0.0 {
            return true;
        }
        let pose = pose_of(y);
        self.model.blade_layers(&pose, &mut self.scratch_layers);
        self.scratch_layers != self.layers
    }

    /// How far `y` is from event `k` of a step, in m, ≥ 0 without the event and ≤ 0
    /// with it: for `k = 0` the caisson stopping (what `v` covers in `dt`), then for
    /// each chamber its blade reaching the bottom and the top of the layer it started
    /// the step in.
    fn event_margin(&self, y: &Vec6, dt: f64, k: usize) -> f64 {
        if k == 0 {
            return y[3] * dt;
        }
        let i = (k - 1) / 2;
        let layer = &self.model.soil.layers[self.layers[i]];
        let h = pose_of(y).local_depth(&self.model.chambers[i]);
        if k % 2 == 1 {
            layer.bottom - h
        } else if self.layers[i] == 0 {
            // The first layer also serves the depths above it.
            f64::INFINITY
        } else {
            h - layer.top
        }
    }

    /// The event that a step from the present state to `y1` likely meets first, by
    /// interpolating each margin linearly over the step: the one `locate` follows.
    /// Following one smooth margin, rather than their minimum, spares the search the
    /// kinks where another takes over (a blade that has just crossed is near its
    /// new layer's top all through the next step).
    fn first_event(&self, y1: &Vec6, dt: f64) -> usize {
        (0..1 + 2 * self.layers.len())
            .filter_map(|k| {
                let (m0, m1) = (
                    self.event_margin(&self.y, dt, k),
                    self.event_margin(y1, dt, k),
                );
                (m1 <= 0.0).then(|| (k, m0 / (m0 - m1)))
            })
            .min_by(|a, b| a.1.total_cmp(&b.1))
            .map_or(0, |(k, _)| k)
    }

    fn slide(&mut self, stop: f64) {
        let dt = self.step.min(stop - self.t);
        let (t, y) = (self.t, self.y);
        let k1 = self.derivative(t, &y);
        let y1 = self.rk4(&k1, dt);
        if !self.event_in(&y1) {
            self.t = if dt == stop - self.t {
                stop
            } else {
                self.t + dt
            };
            self.y = y1;
            self.track.push((self.t, self.y[0]));
            self.steps_since_check += 1;
            if self.creep_allowed && self.steps_since_check >= SETTLE_CHECK_EVERY {
                self.steps_since_check = 0;
                self.try_settle();
            }
            return;
        }
        // Locate the event: the shortest step that reaches it.
        let mut y_hi = y1;
        let k = self.first_event(&y1, dt);
        let hi = locate(
            EVENT_TOLERANCE_S,
            (0.0, self.event_margin(&self.y, dt, k)),
            (dt, self.event_margin(&y1, dt, k)),
            |h| {
                let ym = self.rk4(&k1, h);
                let event = self.event_in(&ym);
                if event {
                    y_hi = ym;
                }
                (event, self.event_margin(&ym, dt, k))
            },
        );
        self.t += hi;
        self.y = y_hi;
        self.track.push((self.t, self.y[0]));
        if self.y[3] <= 0.0 {
            // v fell to 0 while D − R ≤ 0: the soil holds it again.
            self.stick();
        } else {
            self.model.blade_layers(&pose_of(&self.y), &mut self.layers);
            self.choose_step();
        }
    }

    /// Newton solve of the quasi-static balance at `t` from `guess`, with the blade
    /// layers held fixed:
    /// `D − R − m·λt·v = 0`, `−Σ R_ji·y_i − k_θ·θn − I·λr·ωn = 0` (and east), where the
    /// rates are those at which the balance itself moves as soil is removed.
    fn balance(&mut self, t: f64, guess: Pose) -> Option<Balance> {
        let m = self.model;
        let mut pose = guess;
        for _ in 0..30 {
            let f = self.forces(t, &pose);
            let k_theta = m.tilt_stiffness(f.driving);
            let dk = 0.5 * m.height * f.d_driving_dh;
            let jac = Matrix3::new(
                f.d_driving_dh - f.dr[0],
                -f.dr[1],
                -f.dr[2],
                -f.dmn[0] - dk * pose.theta_n,
                -f.dmn[1] - k_theta,
                -f.dmn[2],
                -f.dme[0] - dk * pose.theta_e,
                -f.dme[1],
                -f.dme[2] - k_theta,
            );
            let lu = jac.lu();
            let rates = lu.solve(&Vector3::new(f.dr_dt, f.dmn_dt, f.dme_dt))?;
            let residual = Vector3::new(
                f.excess() - m.mass * m.sinking_damping * rates[0],
                -f.moment_n - k_theta * pose.theta_n - m.inertia * m.tilt_damping * rates[1],
                -f.moment_e - k_theta * pose.theta_e - m.inertia * m.tilt_damping * rates[2],
            );
            let delta = lu.solve(&(-residual))?;
            pose.h += delta[0];
            pose.theta_n += delta[1];
            pose.theta_e += delta[2];
            if !(pose.h.is_finite() && pose.theta_n.is_finite() && pose.theta_e.is_finite()) {
                return None;
            }
            if delta[0].abs() < 1e-10 && delta[1].abs() < 1e-13 && delta[2].abs() < 1e-13 {
                let forces = self.forces(t, &pose);
                return Some(Balance {
                    pose,
                    rates,
                    forces,
                });
            }
        }
        None
    }

    /// Hand over to creep when what is left of the transient cannot stop the
    /// caisson again and is far below the output tolerances.
    fn try_settle(&mut self) {
        let Some(b) = self.balance(self.t, pose_of(&self.y)) else {
            return;
        };
        let m = self.model;
        let v_eq = b.rates[0];
        if v_eq <= 0.0 {
            return;
        }
        let w_h2 = (b.forces.dr[0] - b.forces.d_driving_dh).max(0.0) / m.mass;
        let dh = self.y[0] - b.pose.h;
        let dv = self.y[3] - v_eq;
        let amplitude_v = (dv * dv + w_h2 * dh * dh).sqrt();
        let settled = amplitude_v < 0.5 * v_eq
            && dh.abs() < SETTLED_DEPTH_M
            && (self.y[1] - b.pose.theta_n).abs() < SETTLED_TILT_RAD
            && (self.y[2] - b.pose.theta_e).abs() < SETTLED_TILT_RAD
            && (self.y[4] - b.rates[1]).abs() * self.step < SETTLED_TILT_RAD
            && (self.y[5] - b.rates[2]).abs() * self.step < SETTLED_TILT_RAD;
        if settled {
            self.regime = Regime::Creep;
            self.set_balance(&b);
        }
    }

    fn set_balance(&mut self, b: &Balance) {
        self.y = Vec6::new(
            b.pose.h,
            b.pose.theta_n,
            b.pose.theta_e,
            b.rates[0],
            b.rates[1],
            b.rates[2],
        );
    }

    fn layers_hold(&mut self, pose: &Pose) -> bool {
        self.model.blade_layers(pose, &mut self.scratch_layers);
        self.scratch_layers == self.layers
    }

    /// Follow the slow manifold to `stop`; a blade reaching another layer hands
    /// back to RK4 just before the crossing.
    fn creep(&mut self, stop: f64) {
        let start = pose_of(&self.y);
        let predict = |dt: f64, y: &Vec6| Pose {
            h: y[0] + y[3] * dt,
            theta_n: y[1] + y[4] * dt,
            theta_e: y[2] + y[5] * dt,
        };
        let target = self.balance(stop, predict(stop - self.t, &self.y));
        if let Some(b) = target
            && b.rates[0] > 0.0
            && self.layers_hold(&b.pose)
        {
            self.t = stop;
            self.set_balance(&b);
            self.known_ks = Some((stop, b.pose, b.forces.sinking_coefficient()));
            return;
        }
        // Something changes before `stop`: find the last instant creep still holds.
        let (t0, y0) = (self.t, self.y);
        let (mut lo, mut hi) = (t0, stop);
        let mut last = None;
        while hi - lo > 1e-3 {
            let mid = 0.5 * (lo + hi);
            match self.balance(mid, predict(mid - t0, &y0)) {
                Some(b) if b.rates[0] > 0.0 && self.layers_hold(&b.pose) => {
                    lo = mid;
                    last = Some(b);
                }
                _ => hi = mid,
            }
        }
        if let Some(b) = last {
            self.t = lo;
            self.set_balance(&b);
        } else {
            self.y = Vec6::new(start.h, start.theta_n, start.theta_e, y0[3], y0[4], y0[5]);
        }
        self.track.push((self.t, self.y[0]));
        self.regime = Regime::Sliding;
        self.choose_step();
    }

    /// The response: samples, slips, and warnings (MODEL.md section 5).
    pub fn response(self, alerts: &AlertLimits) -> SimulationResponse {
        let mut warnings = Vec::new();
        let mut high = false;
        for p in &self.trajectory {
            if p.ks >= alerts.ks_high && !high {
                warnings.push(Warning {
                    kind: WarningKind::KsHigh,
                    t_h: p.t_h,
                    value: p.ks,
                    message: format!(
                        "K_s reaches {:.3} (limit {:.2}) at {:.2} h",
                        p.ks, alerts.ks_high, p.t_h
                    ),
                });
            }
            high = p.ks >= alerts.ks_high;
        }
        warnings.extend(sudden_sinkings(
            &self.track,
            alerts.sudden_sinking_window_min * 60.0,
            alerts.sudden_sinking_m,
        ));
        warnings.sort_by(|a, b| a.t_h.total_cmp(&b.t_h));
        let final_point = *self.trajectory.last().expect("t = 0 is always sampled");
        SimulationResponse {
            trajectory: self.trajectory,
            final_point,
            slips: self.slips,
            warnings,
        }
    }
}

/// One warning per episode in which the depth gained within a window of `window`
/// seconds reaches `limit`, stamped when it first does, valued at the episode's
/// largest gain. `track` is ordered in time and never loses depth.
fn sudden_sinkings(track: &[(f64, f64)], window: f64, limit: f64) -> Vec<Warning> {
    let mut episodes: Vec<(f64, f64)> = Vec::new();
    let mut i = 0;
    let mut active = false;
    for &(tj, hj) in track {
        let from = tj - window;
        while i + 2 < track.len() && track[i + 1].0 <= from {
            i += 1;
        }
        // Depth at tj − window, interpolated (the track is piecewise linear in between).
        let (ta, ha) = track[i];
        let (tb, hb) = track.get(i + 1).copied().unwrap_or(track[i]);
        let h_from = if from <= ta || tb <= ta {
            ha
        } else {
            ha + (hb - ha) * ((from - ta) / (tb - ta)).min(1.0)
        };
        let gain = hj - h_from;
        if gain >= limit {
            match episodes.last_mut() {
                Some(e) if active => e.1 = e.1.max(gain),
                _ => episodes.push((tj, gain)),
            }
        }
        active = gain >= limit;
    }
    episodes
        .into_iter()
        .map(|(t, gain)| Warning {
            kind: WarningKind::SuddenSinking,
            t_h: t / 3600.0,
            value: gain,
            message: format!(
                "sudden sinking: {gain:.2} m within {:.0} min from {:.2} h",
                window / 60.0,
                t / 3600.0
            ),
        })
        .collect()
}
