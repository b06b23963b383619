//! The stored prediction of a site: the model run from its latest reading, once per
//! reading (or plan, or config change), and served as stored to every poll.

use chrono::{DateTime, FixedOffset, TimeDelta};
use serde::{Deserialize, Serialize};
use sqlx::SqliteConnection;
use utoipa::ToSchema;

use crate::alerts;
use crate::db;
use crate::error::AppError;
use crate::model::advice::{Advice, advise_shift};
use crate::model::request::{Warning, default_interval};
use crate::model::{
    Assessment, Plan, PlanStep, SimulationRequest, SimulationResponse, SiteConfig, State, assess,
    simulate,
};
use crate::routes::readings::{self, Reading};
use crate::routes::sites::Site;

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, ToSchema)]
#[serde(rename_all = "snake_case")]
pub enum PlanSource {
    /// Each chamber's mean rate over the site's `plan_lookback_h`, for `shift_hours`.
    Default,
    /// Set by `PUT .../plan`, until the next reading.
    Override,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct Prediction {
    /// The latest reading by `taken_at`, which the state is taken from.
    pub reading_id: i64,
    /// The site config revision the model ran with.
    pub site_revision: i64,
    pub computed_at: DateTime<FixedOffset>,
    pub plan_source: PlanSource,
    pub state: State,
    pub plan: Plan,
    pub simulation: SimulationResponse,
    pub current: Assessment,
    /// What to dig over the next shift to sink at the planned rate, levelling the
    /// caisson; absent when no digging can hold it at that depth.
    pub advice: Option<Advice>,
    /// The simulation's warnings, repeated here for dashboards.
    pub warnings: Vec<Warning>,
}

/// API.md's default plan: `shift_hours` at each chamber's mean rate between the
/// earliest reading in the lookback window (`earlier`, `span_h` before) and the latest.
pub fn default_plan(site: &SiteConfig, span_h: f64, earlier: &State, latest: &State) -> Plan {
    let volume = |s: &State, id: &str| s.excavated_m3.get(id).copied().unwrap_or(0.0);
    Plan {
        steps: vec![PlanStep {
            hours: site.shift_hours,
            rates_m3_per_h: site
                .chambers
                .iter()
                .map(|c| {
                    let rate = if span_h > 0.0 {
                        (volume(latest, &c.id) - volume(earlier, &c.id)) / span_h
                    } else {
                        0.0
                    };
                    (c.id.clone(), rate)
                })
                .collect(),
        }],
    }
}

/// Runs the model from the site's latest reading with `plan` (the default plan when
/// `None`) and stores the result as the site's prediction; `None` without readings.
pub async fn refresh(
    conn: &mut SqliteConnection,
    site: &Site,
    plan: Option<Plan>,
) -> Result<Option<Prediction>, AppError> {
    let Some(inputs) = inputs(conn, site, plan, None).await? else {
        return Ok(None);
    };
    let taken_at = inputs.taken_at;
    let prediction = compute(site, inputs).await?;
    store(conn, site, &prediction, taken_at).await?;
    Ok(Some(prediction))
}

/// What the model runs on for a prediction.
pub struct Inputs {
    /// The latest reading's id (`readings::PENDING_ID` for the pending one).
    reading_id: i64,
    /// When the latest reading was taken.
    pub taken_at: DateTime<FixedOffset>,
    plan_source: PlanSource,
    request: SimulationRequest,
}

/// The model's inputs from the site's latest reading, counting `pending` (a reading
/// checked but not stored yet) as stored; `None` without readings.
pub async fn inputs(
    conn: &mut SqliteConnection,
    site: &Site,
    plan: Option<Plan>,
    pending: Option<&Reading>,
) -> Result<Option<Inputs>, AppError> {
    let stored = readings::latest(conn, &site.id).await?;
    let Some(latest) = [stored.as_ref(), pending]
        .into_iter()
        .flatten()
        .max_by_key(|r| readings::order_key(r))
        .cloned()
    else {
        return Ok(None);
    };
    let (state, plan, plan_source) = match plan {
        Some(plan) => {
            let [state] = readings::states_at(conn, site, [&latest], pending).await?;
            (state, plan, PlanSource::Override)
        }
        None => {
            let lookback = TimeDelta::milliseconds((site.config.plan_lookback_h * 3.6e6) as i64);
            let since = latest.taken_at - lookback;
            let stored_first = readings::first_since(conn, &site.id, since).await?;
            let first = [
                stored_first.as_ref(),
                pending.filter(|p| p.taken_at >= since),
            ]
            .into_iter()
            .flatten()
            .min_by_key(|r| readings::order_key(r))
            .unwrap_or(&latest);
            let [state, earlier] =
                readings::states_at(conn, site, [&latest, first], pending).await?;
            let span_h = (latest.taken_at - first.taken_at).as_seconds_f64() / 3600.0;
            let plan = default_plan(&site.config, span_h, &earlier, &state);
            (state, plan, PlanSource::Default)
        }
    };
    Ok(Some(Inputs {
        reading_id: latest.id,
        taken_at: latest.taken_at,
        plan_source,
        request: SimulationRequest {
            site: site.config.clone(),
            state,
            plan,
            output_interval_min: default_interval(),
        },
    }))
}

/// Runs the model on `inputs`: CPU work that needs no connection.
pub async fn compute(site: &Site, inputs: Inputs) -> Result<Prediction, AppError> {
    let (request, simulation, current, advice) = run_model(inputs.request).await?;
    Ok(Prediction {
        reading_id: inputs.reading_id,
        site_revision: site.revision,
        computed_at: db::now(),
        plan_source: inputs.plan_source,
        state: request.state,
        plan: request.plan,
        warnings: simulation.warnings.clone(),
        simulation,
        current,
        advice,
    })
}

/// What `store` stored.
pub struct Stored {
    /// Alert events queued for the webhooks.
    pub queued: usize,
    /// The prediction as stored and served.
    pub json: String,
}

/// Stores `prediction` as the site's, and the alert states that follow from it
/// (`taken_at`: when its reading was taken).
pub async fn store(
    conn: &mut SqliteConnection,
    site: &Site,
    prediction: &Prediction,
    taken_at: DateTime<FixedOffset>,
) -> Result<Stored, AppError> {
    let json = serde_json::to_string(prediction)?;
    sqlx::query(
        "INSERT INTO predictions (site_id, reading_id, site_revision, body, computed_at)
         VALUES (?, ?, ?, ?, ?)
         ON CONFLICT (site_id) DO UPDATE SET reading_id = excluded.reading_id,
             site_revision = excluded.site_revision, body = excluded.body,
             computed_at = excluded.computed_at",
    )
    .bind(&site.id)
    .bind(prediction.reading_id)
    .bind(prediction.site_revision)
    .bind(&json)
    .bind(db::time_text(&prediction.computed_at))
    .execute(&mut *conn)
    .await?;
    // The alert states follow the stored prediction, in the same transaction.
    let queued = alerts::store::after_prediction(conn, site, prediction, taken_at).await?;
    Ok(Stored { queued, json })
}

/// The model is CPU work (about a millisecond): it runs off the async threads.
async fn run_model(
    request: SimulationRequest,
) -> Result<
    (
        SimulationRequest,
        SimulationResponse,
        Assessment,
        Option<Advice>,
    ),
    AppError,
> {
    tokio::task::spawn_blocking(move || {
        let simulation = simulate(&request)?;
        let current = assess(&request.site, &request.state);
        let advice = advise_shift(&request.site, &request.state);
        Ok((request, simulation, current, advice))
    })
    .await?
}

/// The stored prediction as the JSON text it was stored as.
pub async fn stored_json(
    conn: &mut SqliteConnection,
    site_id: &str,
) -> Result<Option<String>, AppError> {
    Ok(
        sqlx::query_scalar("SELECT body FROM predictions WHERE site_id = ?")
            .bind(site_id)
            .fetch_optional(conn)
            .await?,
    )
}

pub async fn stored(
    conn: &mut SqliteConnection,
    site_id: &str,
) -> Result<Option<Prediction>, AppError> {
    match stored_json(conn, site_id).await? {
        Some(body) => Ok(Some(serde_json::from_str(&body)?)),
        None => Ok(None),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn site() -> SiteConfig {
        let case: serde_json::Value =
            serde_json::from_str(include_str!("../cases/sb-pump-station.json")).unwrap();
        serde_json::from_value(case["site"].clone()).unwrap()
    }

    fn state(volumes: &[(&str, f64)]) -> State {
        State {
            depth_m: 5.0,
            tilt_ns_deg: 0.0,
            tilt_ew_deg: 0.0,
            excavated_m3: volumes.iter().map(|(k, v)| (k.to_string(), *v)).collect(),
        }
    }

    #[test]
    fn the_default_plan_digs_each_chamber_at_its_mean_rate_for_one_shift() {
        let site = site();
        let plan = default_plan(
            &site,
            4.0,
            &state(&[("C1", 10.0)]),
            &state(&[("C1", 18.0), ("C2", 2.0)]),
        );
        assert_eq!(plan.steps.len(), 1);
        assert_eq!(plan.steps[0].hours, site.shift_hours);
        let rates = &plan.steps[0].rates_m3_per_h;
        assert_eq!(rates["C1"], 2.0);
        assert_eq!(rates["C2"], 0.5);
        assert_eq!(rates["C3"], 0.0);
        assert_eq!(rates.len(), site.chambers.len());
    }

    #[test]
    fn a_single_reading_plans_no_digging() {
        let s = state(&[("C1", 10.0)]);
        let plan = default_plan(&site(), 0.0, &s, &s);
        assert!(plan.steps[0].rates_m3_per_h.values().all(|r| *r == 0.0));
    }
}
