//! Prediction bands: honest on synthetic histories made by the model itself.

use caisson_watch::domain::prediction::default_plan;
use caisson_watch::model::band::band;
use caisson_watch::model::calibrate::{Observation, calibrate};
use caisson_watch::model::{Plan, PlanStep, SimulationRequest, SiteConfig, State, simulate};
use rand::rngs::StdRng;
use rand::{Rng, SeedableRng};
use rand_distr::{Distribution, Normal};

use crate::helpers::{sb_case, site_config};

/// Readings are this many hours apart, a shift is 12 h.
const EVERY_H: f64 = 3.0;

/// One synthetic site: the SB caisson dug evenly at `rate` m³/h per chamber in soil
/// `blade`/`friction` times what the config says, surveyed every `EVERY_H` with
/// Gaussian noise of `noise_m`, for `days`.
struct History {
    truth: SiteConfig,
    rate: f64,
    noise_m: f64,
    days: u32,
}

impl History {
    fn random(rng: &mut StdRng) -> Self {
        let mut truth = site_config();
        truth.coefficients.blade_factor = rng.random_range(0.7f64.ln()..1.4f64.ln()).exp();
        truth.coefficients.friction_factor = rng.random_range(0.7f64.ln()..1.4f64.ln()).exp();
        Self {
            truth,
            rate: rng.random_range(1.2..2.6),
            noise_m: rng.random_range(0.002..0.008),
            days: rng.random_range(4..=10),
        }
    }

    /// The measured states, every `EVERY_H` from the SB case's start.
    fn readings(&self, rng: &mut StdRng) -> Vec<State> {
        let start: State = serde_json::from_value(sb_case()["start_state"].clone()).unwrap();
        let resp = simulate(&SimulationRequest {
            site: self.truth.clone(),
            state: start,
            plan: even_plan(&self.truth, f64::from(self.days) * 24.0, self.rate),
            output_interval_min: EVERY_H * 60.0,
        })
        .unwrap();
        let noise = Normal::new(0.0, self.noise_m).unwrap();
        let n = self.truth.chambers.len() as f64;
        resp.trajectory
            .iter()
            .map(|p| State {
                depth_m: p.depth_m + noise.sample(rng),
                tilt_ns_deg: 0.0,
                tilt_ew_deg: 0.0,
                excavated_m3: self
                    .truth
                    .chambers
                    .iter()
                    .map(|c| (c.id.clone(), p.excavated_m3 / n))
                    .collect(),
            })
            .collect()
    }
}

fn even_plan(site: &SiteConfig, hours: f64, rate: f64) -> Plan {
    Plan {
        steps: vec![PlanStep {
            hours,
            rates_m3_per_h: site.chambers.iter().map(|c| (c.id.clone(), rate)).collect(),
        }],
    }
}

fn observation(site: &SiteConfig, s: &State) -> Observation {
    Observation {
        depth_m: s.depth_m,
        tilt_ns_deg: s.tilt_ns_deg,
        tilt_ew_deg: s.tilt_ew_deg,
        volumes: site
            .chambers
            .iter()
            .map(|c| s.excavated_m3[&c.id])
            .collect(),
    }
}

/// Where the withheld end-of-shift reading fell in the band predicted from the
/// reading a shift before it, with the factors fitted to every reading up to there.
struct Outcome {
    measured: f64,
    p10: f64,
    p50: f64,
    p90: f64,
}

fn predict_the_last_shift(seed: u64) -> Outcome {
    let mut rng = StdRng::seed_from_u64(seed);
    let history = History::random(&mut rng);
    let readings = history.readings(&mut rng);
    let site = site_config();
    let per_shift = (site.shift_hours / EVERY_H) as usize;
    let (known, withheld) = readings.split_at(readings.len() - per_shift);
    let obs: Vec<Observation> = known.iter().map(|s| observation(&site, s)).collect();
    let fit = calibrate(&site, &obs).unwrap();
    let mut fitted = site.clone();
    fitted.coefficients.blade_factor = fit.blade_factor;
    fitted.coefficients.friction_factor = fit.friction_factor;
    let latest = known.last().unwrap();
    let earlier = &known[known.len() - 1 - per_shift];
    let request = SimulationRequest {
        plan: default_plan(&fitted, site.plan_lookback_h, earlier, latest),
        site: fitted,
        state: latest.clone(),
        output_interval_min: 10.0,
    };
    let central = simulate(&request).unwrap();
    let b = band(&request, &central, &fit.uncertainty).unwrap();
    Outcome {
        measured: withheld.last().unwrap().depth_m,
        p10: b.p10_m,
        p50: b.p50_m,
        p90: b.p90_m,
    }
}

#[test]
fn the_withheld_end_of_shift_depth_falls_inside_p10_p90_in_70_to_90_percent_of_histories() {
    let outcomes: Vec<Outcome> = (0..60).map(predict_the_last_shift).collect();
    let inside = outcomes
        .iter()
        .filter(|o| o.p10 <= o.measured && o.measured <= o.p90)
        .count();
    let coverage = inside as f64 / outcomes.len() as f64;
    for o in &outcomes {
        eprintln!(
            "measured {:.4}  band {:.4} {:.4} {:.4}  width {:.1} mm  z {:+.2}",
            o.measured,
            o.p10,
            o.p50,
            o.p90,
            (o.p90 - o.p10) * 1000.0,
            (o.measured - o.p50) / ((o.p90 - o.p10) / 2.563)
        );
    }
    eprintln!("coverage {inside}/{} = {coverage:.3}", outcomes.len());
    assert!((0.7..=0.9).contains(&coverage), "coverage {coverage}");
}
