//! Prediction bands (API.md, "Prediction bands"): honest on synthetic histories made
//! by the model itself; `null` until a back-analysis, then in every prediction, on
//! the depth chart and on the site page.

use std::time::Duration;

use caisson_watch::domain::prediction::default_plan;
use caisson_watch::model::band::band;
use caisson_watch::model::calibrate::{Observation, calibrate};
use caisson_watch::model::{Plan, PlanStep, SimulationRequest, SiteConfig, State, simulate};
use rand::rngs::StdRng;
use rand::{Rng, SeedableRng};
use rand_distr::{Distribution, Normal};

use crate::helpers::browser::{wait_for_text, with_browser};
use crate::helpers::demo;
use crate::helpers::histories::{CALIBRATE, history, post_all};
use crate::helpers::{ADMIN, SITE, TestApp, assert_banded, eventually, sb_case, site_config};
use caisson_watch::domain::access::Role;
use caisson_watch::domain::prediction::Prediction;
use caisson_watch::domain::reading::NewReading;
use caisson_watch::domain::site::CalibrationResult;
use caisson_watch::service::DEMO_SITE_ID;
use reqwest::StatusCode;
use serde_json::json;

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
        weight: 1.0,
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

// --- Through the service --------------------------------------------------------

/// `history`'s readings with Gaussian survey noise of 4 mm (seeded).
fn noisy(readings: Vec<NewReading>) -> Vec<NewReading> {
    let mut rng = StdRng::seed_from_u64(17);
    let noise = Normal::new(0.0, 0.004).unwrap();
    readings
        .into_iter()
        .map(|r| NewReading {
            depth_m: r.depth_m + noise.sample(&mut rng),
            ..r
        })
        .collect()
}

async fn depth_chart(app: &TestApp) -> String {
    let reply = app
        .get(
            ADMIN,
            &format!("/api/v1/sites/{SITE}/charts/depth-time.svg"),
        )
        .await;
    assert_eq!(reply.status, StatusCode::OK, "{}", reply.body);
    reply.body
}

const SHADED: &str = "80 % band (p10–p90)";

#[tokio::test]
async fn the_prediction_has_a_band_once_a_back_analysis_has_run_and_keeps_it_across_a_restart() {
    let app = TestApp::start().await;
    app.create_site().await;
    let readings = noisy(history(1.3, 0.8, 12));
    let (last, earlier) = readings.split_last().unwrap();
    post_all(&app, earlier).await;
    let reply = app.prediction().await;
    assert!(reply.body.contains(r#""band":null"#), "{}", reply.body);
    assert!(!depth_chart(&app).await.contains(SHADED));

    let fit: CalibrationResult = app
        .post(ADMIN, CALIBRATE, &json!({}))
        .await
        .expect(StatusCode::OK);
    let u = fit.uncertainty;
    assert!(
        (0.002..0.008).contains(&u.scatter_m),
        "the scatter is the survey noise: {u:?}"
    );
    let [[bb, bf], [fb, ff]] = u.log_factor_covariance;
    assert!(
        bb > 0.0 && ff > 0.0 && bf == fb && bf * bf < bb * ff,
        "{u:?}"
    );

    let prediction: Prediction = app.prediction().await.expect(StatusCode::OK);
    let band = prediction.band.expect("a band after the back-analysis");
    let end = prediction.simulation.final_point.depth_m;
    assert!(
        band.p10_m < band.p50_m && band.p50_m < band.p90_m,
        "{band:?}"
    );
    assert!((band.p50_m - end).abs() < 0.01, "{band:?} about {end}");
    assert!(
        band.p90_m - band.p10_m > 2.0 * 1.28 * u.scatter_m,
        "at least the survey's own spread: {band:?}"
    );
    assert_eq!(band.p_ks_high, 0.0, "creeping at K_s ≈ 1: {band:?}");
    let over = band.over_shift.last().unwrap();
    assert_eq!((over.p10_m, over.p90_m), (band.p10_m, band.p90_m));
    assert!(depth_chart(&app).await.contains(SHADED));

    // The fit is stored: the next reading, after a restart, has its band too.
    let app = app.restart().await;
    let next = app.record(last).await;
    assert_banded(&next.prediction);
}

#[tokio::test]
async fn the_automatic_re_fit_gives_the_prediction_its_band() {
    let app = TestApp::start().await;
    let mut config = site_config();
    config.recalibrate_every_readings = Some(10);
    app.create_site_with(&config).await;
    let readings = noisy(history(1.3, 0.8, 10));
    post_all(&app, &readings[..9]).await;
    let ninth: Prediction = app.prediction().await.expect(StatusCode::OK);
    assert_eq!(ninth.band, None);
    app.record(&readings[9]).await;
    let refitted = eventually(
        Duration::from_secs(30),
        "the tenth reading re-fits",
        || async {
            let p: Prediction = app.prediction().await.expect(StatusCode::OK);
            (p.site_revision == 2).then_some(p)
        },
    )
    .await;
    assert_banded(&refitted);
}

#[tokio::test]
async fn the_site_page_shows_the_band_and_the_chance_of_k_s_reaching_its_limit() {
    let app = TestApp::start_with_demo().await;
    let engineer = app.token(Role::Engineer).await;
    app.post(
        &engineer,
        &format!("/api/v1/sites/{DEMO_SITE_ID}/calibrate"),
        &json!({}),
    )
    .await
    .expect::<CalibrationResult>(StatusCode::OK);
    let band = demo::prediction(&app).await.band.expect("a band");
    let page = demo::site_page_url(&app, &engineer);
    with_browser(|browser| async move {
        browser.goto(&page).await.unwrap();
        let range = format!("({:.2}–{:.2})", band.p10_m, band.p90_m);
        wait_for_text(&browser, "#predicted-band", &range).await;
        wait_for_text(
            &browser,
            "#predicted-ks-chance",
            "chance of K_s ≥ 1.25 this shift: under 1 %",
        )
        .await;
    })
    .await;
}
