//! The stored prediction of a site: the model run from its latest reading, once per
//! reading (or plan, or config change), and served as stored to every poll.

use chrono::{DateTime, FixedOffset};
use serde::{Deserialize, Serialize};
use utoipa::ToSchema;

use crate::forecast::ForecastSource;
use caisson_model::advice::Advice;
use caisson_model::band::Band;
use caisson_model::request::Warning;
use caisson_model::{Assessment, Plan, PlanStep, SimulationResponse, SiteConfig, State};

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
    /// What the forecast of the shift (`simulation`) is from; `volumes` in
    /// predictions stored before there were others.
    #[serde(default)]
    pub forecast_source: ForecastSource,
    pub state: State,
    pub plan: Plan,
    pub simulation: SimulationResponse,
    pub current: Assessment,
    /// What to dig over the next shift to sink at the planned rate, levelling the
    /// caisson; absent when no digging can hold it at that depth.
    pub advice: Option<Advice>,
    /// The simulation's warnings, repeated here for dashboards.
    pub warnings: Vec<Warning>,
    /// How sure the end of the shift is: from the site's latest back-analysis
    /// (`source: fit`), or for a depth trend from its record of scored forecasts
    /// (`record`, from its tenth scored shift); `null` until then.
    #[serde(default)]
    pub band: Option<Band>,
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

#[cfg(test)]
mod tests {
    use super::*;

    fn site() -> SiteConfig {
        let case: serde_json::Value =
            serde_json::from_str(include_str!("../../../cases/sb-pump-station.json")).unwrap();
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
