//! Alert states: evaluated after every prediction, and listed.

use chrono::{DateTime, FixedOffset};

use super::{Service, ServiceResult, sites};
use crate::domain::alert::{
    AlertKind, Alerts, Transition, prediction_measures, stale_measure, transitions,
};
use crate::domain::time::hours_since;
use crate::model::config::AlertLimits;
use crate::model::{Assessment, SimulationResponse};

const DEFAULT_RECENT: u32 = 50;
const MAX_RECENT: u32 = 1000;

/// The raises and clears a new prediction calls for, every kind evaluated against
/// it and the age of the reading it starts from (taken at `taken_at`).
pub(super) fn after_prediction(
    limits: &AlertLimits,
    open: &[AlertKind],
    current: &Assessment,
    simulation: &SimulationResponse,
    taken_at: DateTime<FixedOffset>,
    now: DateTime<FixedOffset>,
) -> Vec<Transition> {
    let [ks, sudden, tilt] = prediction_measures(
        limits,
        current,
        &simulation.trajectory,
        &simulation.warnings,
    );
    let stale = stale_measure(limits, hours_since(taken_at, now));
    transitions(open, &[ks, sudden, tilt, stale])
}

impl Service {
    /// Open alert states, and the latest `limit` cleared ones (50 unless given, at
    /// most 1000).
    pub async fn alerts(&self, site_id: &str, limit: Option<u32>) -> ServiceResult<Alerts> {
        let mut conn = self.store.read().await?;
        let site = sites::load(&mut *conn, site_id).await?;
        let open = conn.open_alerts(&site.id).await?;
        let limit = limit.unwrap_or(DEFAULT_RECENT).min(MAX_RECENT);
        let recent = conn.recent_alerts(&site.id, limit).await?;
        Ok(Alerts { open, recent })
    }
}
