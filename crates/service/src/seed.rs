//! The first start on an empty database: an admin token, and unless `--no-demo`
//! the demo site (the SB pump station case) with a history of readings replayed
//! from the model.

use base64::Engine;
use base64::engine::general_purpose::URL_SAFE_NO_PAD;
use chrono::{DateTime, DurationRound, FixedOffset, TimeDelta};
use rand::SeedableRng;
use rand::rngs::StdRng;
use rand_distr::{Distribution, Normal};
use serde::Deserialize;

use super::prediction::{RunInputs, store};
use super::{Service, access, people, readings, sites};
use caisson_domain::access::Role;
use caisson_domain::actor::Actor;
use caisson_domain::people::{EVERY_SITE, Roles, User};
use caisson_domain::reading::{ChamberVolume, NewReading};
use caisson_domain::site::SiteId;
use caisson_model::{Plan, PlanStep, SimulationRequest, SiteConfig, State, simulate};
use caisson_store::Writes;

const SB_CASE: &str = include_str!("../../../cases/sb-pump-station.json");
pub const DEMO_SITE_ID: &str = "sb-pump-station";
/// 28 of the case's 35 days: the demo caisson is still sinking, so its prediction
/// has a shift of digging ahead rather than sitting at the design depth.
const HISTORY_H: f64 = 672.0;
/// One survey every six hours, ending at the last full hour.
const SURVEY_EVERY_MIN: f64 = 360.0;
/// The site's own time zone, as a tablet there would send.
const SHANGHAI_OFFSET_S: i32 = 8 * 3600;
/// A survey's scatter (one standard deviation) of depth and of tilt. Without it the
/// back-analysis fits the replay exactly and its band is a line. The band's width is
/// about 2.56 times the readings' scatter (the end-of-shift reading's own error;
/// MODEL.md, "Prediction bands"): 2 mm drew a 5 mm band, too thin to see on a chart.
const DEPTH_NOISE_M: f64 = 0.0045;
const TILT_NOISE_DEG: f64 = 0.002;
/// The same noise at every seed, so the demo (and what its tests see) is repeatable.
const NOISE_SEED: u64 = 33;

#[derive(Deserialize)]
struct Case {
    site: SiteConfig,
    start_state: State,
    replay_plan: Plan,
}

/// Who the demo site and its readings are by, in `recorded_by` and the audit trail.
const SEEDER: &Actor = &Actor::service("seed");
/// The name of the admin user the first start makes.
const FIRST_ADMIN: &str = "admin";

/// What a first start made, shown once: the admin token, and the admin user's
/// name and password.
pub struct Seeded {
    pub token: String,
    pub user: String,
    pub password: String,
}

impl Service {
    /// Seeds an empty database, with the demo site when `demo`, and answers the new
    /// admin token; `None` when the database already had sites or tokens. All or
    /// nothing: one transaction.
    pub async fn seed_if_empty(&self, demo: bool) -> anyhow::Result<Option<Seeded>> {
        let Some(seeded) = self.seed(demo).await? else {
            return Ok(None);
        };
        if demo {
            // Back-analysed once its history is in, so a newcomer sees the prediction's
            // band from the first start. After the seed's commit and outside its turn,
            // since calibrating takes the site's turn itself; a failure leaves the demo
            // without a band, not the service without a start.
            let demo = SiteId::from(DEMO_SITE_ID);
            if let Err(e) = self.calibrate(&demo, SEEDER).await {
                tracing::warn!(error = %e, "the demo site is not back-analysed");
            }
            // Its charts whole from the first page, not after the background job
            // (which takes the site's turn too).
            while self.derive_batch(&demo).await? > 0 {}
        }
        Ok(Some(seeded))
    }

    /// An admin user and their token, and the demo site with its replayed history when `demo`, in
    /// one transaction; `None` when the database already had sites or tokens.
    async fn seed(&self, demo: bool) -> anyhow::Result<Option<Seeded>> {
        let password = URL_SAFE_NO_PAD.encode(rand::random::<[u8; 16]>());
        let password_hash = self.hash_password(password.clone()).await?;
        // Processes starting together on one database take turns: the second one
        // finds the first one's seed.
        let mut tx = self
            .store
            .begin_new_site(&DEMO_SITE_ID.into(), self.after_commit.clone())
            .await?;
        if !tx.sites().await?.is_empty() || tx.has_tokens().await? {
            return Ok(None);
        }
        let now = self.clock.now();
        if demo {
            self.insert_demo(&mut *tx, now).await?;
        }
        let user = User {
            id: uuid::Uuid::new_v4().simple().to_string(),
            name: FIRST_ADMIN.into(),
            email: None,
            roles: Roles::from([(EVERY_SITE.to_string(), Role::Admin)]),
            created_at: now,
            oidc: None,
        };
        people::insert_user(&mut *tx, &user, Some(&password_hash)).await?;
        let admin = access::issue(
            &mut *tx,
            "admin (first start)",
            Role::Admin,
            None,
            Some(user.as_ref()),
            now,
        )
        .await?;
        tx.commit().await?;
        Ok(Some(Seeded {
            token: admin.token,
            user: FIRST_ADMIN.into(),
            password,
        }))
    }

    /// The demo site, its history replayed from the model, and its prediction.
    async fn insert_demo(
        &self,
        tx: &mut dyn Writes,
        now: DateTime<FixedOffset>,
    ) -> anyhow::Result<()> {
        let case: Case = serde_json::from_str(SB_CASE)?;
        let site = sites::insert(tx, Some(DEMO_SITE_ID), case.site.clone(), now, SEEDER).await?;
        let plan = first_hours(&case.replay_plan, HISTORY_H);
        let request = SimulationRequest {
            site: case.site,
            state: case.start_state,
            plan,
            output_interval_min: SURVEY_EVERY_MIN,
        };
        let (request, replay) = self
            .model_runs
            .run(move |_| {
                let replay = simulate(&request);
                (request, replay)
            })
            .await?;
        let offset = FixedOffset::east_opt(SHANGHAI_OFFSET_S).expect("a valid offset");
        let end = self
            .clock
            .now()
            .duration_trunc(TimeDelta::hours(1))?
            .with_timezone(&offset);
        let mut survey = Survey::new();
        for point in replay?.trajectory {
            let before_end = TimeDelta::minutes(((HISTORY_H - point.t_h) * 60.0).round() as i64);
            let reading = NewReading {
                taken_at: end - before_end,
                depth_m: round_to(survey.depth(point.depth_m), 1000.0),
                tilt_ns_deg: round_to(survey.tilt(point.tilt_ns_deg), 1000.0),
                tilt_ew_deg: round_to(survey.tilt(point.tilt_ew_deg), 1000.0),
                chambers: volumes_at(&request.site, &request.state, &request.plan, point.t_h),
                client_id: None,
                note: Some("replayed from the model".into()),
            };
            readings::check(tx, &site, &reading, now).await?;
            tx.insert_reading(&site, &reading, now, SEEDER, &|_| None)
                .await?;
        }
        let predicted = self.predict(tx, &site, RunInputs::default()).await?;
        store(tx, predicted).await?;
        Ok(())
    }
}

/// What a surveyor reads of the model's caisson: its depth and tilts, scattered.
struct Survey {
    rng: StdRng,
    depth: Normal<f64>,
    tilt: Normal<f64>,
}

impl Survey {
    fn new() -> Self {
        Self {
            rng: StdRng::seed_from_u64(NOISE_SEED),
            depth: Normal::new(0.0, DEPTH_NOISE_M).expect("a positive deviation"),
            tilt: Normal::new(0.0, TILT_NOISE_DEG).expect("a positive deviation"),
        }
    }

    /// Never above the ground.
    fn depth(&mut self, exact_m: f64) -> f64 {
        (exact_m + self.depth.sample(&mut self.rng)).max(0.0)
    }

    fn tilt(&mut self, exact_deg: f64) -> f64 {
        exact_deg + self.tilt.sample(&mut self.rng)
    }
}

/// The plan's first `hours`.
fn first_hours(plan: &Plan, hours: f64) -> Plan {
    let mut left = hours;
    let mut steps = Vec::new();
    for step in &plan.steps {
        if left <= 0.0 {
            break;
        }
        steps.push(PlanStep {
            hours: step.hours.min(left),
            rates_m3_per_h: step.rates_m3_per_h.clone(),
        });
        left -= step.hours;
    }
    Plan { steps }
}

/// Each chamber's cumulative volume `t_h` hours into the plan, to 0.1 m³ as a
/// surveyor would write it down.
fn volumes_at(site: &SiteConfig, start: &State, plan: &Plan, t_h: f64) -> Vec<ChamberVolume> {
    site.chambers
        .iter()
        .map(|c| {
            let mut v = start.excavated_m3.get(&c.id).copied().unwrap_or(0.0);
            let mut step_start = 0.0;
            for step in &plan.steps {
                let dug_h = (t_h - step_start).clamp(0.0, step.hours);
                v += dug_h * step.rates_m3_per_h.get(&c.id).copied().unwrap_or(0.0);
                step_start += step.hours;
            }
            ChamberVolume {
                id: c.id.clone(),
                excavated_m3: round_to(v, 10.0),
            }
        })
        .collect()
}

/// `x` to the nearest `1 / per_unit` (dividing, since `n * 0.1` is not `n / 10`).
fn round_to(x: f64, per_unit: f64) -> f64 {
    (x * per_unit).round() / per_unit
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn volumes_follow_the_plan_step_by_step() {
        let case: Case = serde_json::from_str(SB_CASE).unwrap();
        let plan = Plan {
            steps: vec![
                PlanStep {
                    hours: 2.0,
                    rates_m3_per_h: [("C1".to_string(), 3.0)].into(),
                },
                PlanStep {
                    hours: 2.0,
                    rates_m3_per_h: [("C1".to_string(), 1.0)].into(),
                },
            ],
        };
        let at = |t| volumes_at(&case.site, &case.start_state, &plan, t)[0].excavated_m3;
        assert_eq!(case.site.chambers[0].id, "C1");
        assert_eq!(at(0.0), 0.0);
        assert_eq!(at(1.0), 3.0);
        assert_eq!(at(3.0), 7.0);
        assert_eq!(at(9.0), 8.0);
        assert_eq!(first_hours(&plan, 3.0).horizon_h(), 3.0);
    }

    #[test]
    fn the_survey_scatters_by_its_deviation_the_same_at_every_start() {
        let scatter = |n| {
            let mut survey = Survey::new();
            (0..n)
                .map(|_| survey.depth(10.0) - 10.0)
                .collect::<Vec<_>>()
        };
        let errors = scatter(2000);
        assert_eq!(errors[..10], scatter(10)[..], "seeded");
        let rms = (errors.iter().map(|e| e * e).sum::<f64>() / errors.len() as f64).sqrt();
        assert!((rms / DEPTH_NOISE_M - 1.0).abs() < 0.1, "{rms}");
    }
}
