//! What a dashboard scrapes of a site (API.md, "Dashboards"): gauges read off the
//! stored prediction and readings at scrape time, so nothing is kept in step with
//! the writes.

use chrono::{DateTime, FixedOffset};

use super::alert::{AlertKind, Level};
use super::forecast::SkillWindow;
use super::prediction::Prediction;
use super::time::hours_since;
use super::webhook::accepted;

/// Everything `/metrics` serves that the service stores.
#[derive(Debug, Clone, PartialEq)]
pub struct Dashboard {
    pub sites: Vec<SiteGauges>,
    pub tries: DeliveryTries,
}

/// Webhook delivery tries of every site so far, by outcome (tries are never
/// deleted, so both only rise).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct DeliveryTries {
    /// The receiver answered 2xx.
    pub delivered: i64,
    /// Any other answer, or none (refused, timed out, blocked).
    pub failed: i64,
}

impl DeliveryTries {
    /// From the counts of tries by the receiver's status code.
    pub fn from_status_counts(counts: &[(Option<u16>, i64)]) -> Self {
        counts
            .iter()
            .fold(Self::default(), |mut tries, &(code, n)| {
                if accepted(code) {
                    tries.delivered += n;
                } else {
                    tries.failed += n;
                }
                tries
            })
    }
}

/// One site's gauges.
#[derive(Debug, Clone, PartialEq)]
pub struct SiteGauges {
    pub site: String,
    /// Every reading stored (readings are never deleted, so this only rises).
    pub readings: i64,
    /// Readings whose chart values the background job has still to compute.
    pub underived: i64,
    /// The site's `alerts.ks_high`, for a panel of `K_s` against it.
    pub ks_high: f64,
    /// `None` before the site's first reading.
    pub latest: Option<LatestGauges>,
    /// The kinds open now, each at its level.
    pub open_alerts: Vec<(AlertKind, Level)>,
    /// The record of its forecasts: the latest 10 and 30 shifts, and all.
    pub forecast: Vec<SkillWindow>,
}

/// What the latest reading and its prediction say.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LatestGauges {
    pub depth_m: f64,
    pub ks: f64,
    /// At the end of the predicted shift.
    pub predicted_depth_m: f64,
    /// The largest `K_s` at the reading or anywhere in the predicted shift.
    pub predicted_ks_max: f64,
    pub level_diff_ns_m: f64,
    pub level_diff_ew_m: f64,
    /// Since the latest reading was taken.
    pub reading_age_s: f64,
}

impl LatestGauges {
    /// From the stored prediction, whose reading was taken at `taken_at`.
    pub fn new(
        prediction: &Prediction,
        taken_at: DateTime<FixedOffset>,
        now: DateTime<FixedOffset>,
    ) -> Self {
        let simulation = &prediction.simulation;
        let current = &prediction.current;
        Self {
            depth_m: prediction.state.depth_m,
            ks: current.ks,
            predicted_depth_m: simulation.final_point.depth_m,
            predicted_ks_max: simulation
                .trajectory
                .iter()
                .map(|p| p.ks)
                .fold(current.ks.max(simulation.final_point.ks), f64::max),
            level_diff_ns_m: current.level_diff_ns_m,
            level_diff_ew_m: current.level_diff_ew_m,
            reading_age_s: hours_since(taken_at, now) * 3600.0,
        }
    }
}
