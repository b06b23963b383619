//! The shift report (API.md, "Dashboards"): what one shift did, for the hand-over
//! to the next, from the stored readings, alerts and prediction.

use std::collections::BTreeMap;

use chrono::{DateTime, FixedOffset, TimeDelta};
use serde::{Deserialize, Serialize};
use utoipa::ToSchema;

use super::alert::Alert;
use super::forecast::SkillWindow;
use super::prediction::Prediction;
use super::reading::{Reading, VolumeLedger};
use super::site::Site;
use caisson_model::{SiteConfig, State, assess};

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct ShiftReport {
    pub site: String,
    pub site_name: String,
    pub shift_start: DateTime<FixedOffset>,
    /// `shift_start` plus the site's `shift_hours`; readings taken at it belong to
    /// the next shift.
    pub shift_end: DateTime<FixedOffset>,
    /// The shift's readings, oldest first.
    pub readings: Vec<ShiftReading>,
    /// Depth at the shift's last reading minus depth at the last reading before
    /// the shift (or the shift's first, when there is none); `null` without readings.
    pub depth_gained_m: Option<f64>,
    /// Each chamber's volume dug between the same two readings.
    pub excavated_m3: BTreeMap<String, f64>,
    /// The lowest and highest `K_s` at the shift's readings.
    pub ks_min: Option<f64>,
    pub ks_max: Option<f64>,
    /// Alerts raised within the shift, oldest first.
    pub alerts_raised: Vec<Alert>,
    /// Alerts cleared within the shift, oldest first.
    pub alerts_cleared: Vec<Alert>,
    /// Alerts acknowledged within the shift, oldest first: who saw what.
    pub alerts_acknowledged: Vec<Alert>,
    /// The site's stored prediction for the next shift, with the digging advice:
    /// from the latest reading, which is the shift's own when it is the latest
    /// shift; `null` before the site's first reading.
    pub prediction: Option<Prediction>,
    /// The record of the site's forecasts over its latest 30 scored shifts.
    pub forecast_record: SkillWindow,
}

/// A reading of the shift with what the model makes of it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct ShiftReading {
    #[serde(flatten)]
    pub reading: Reading,
    /// `K_s` at the reading, with the site's current config.
    pub ks: f64,
    /// Total over all chambers, cumulative.
    pub excavated_m3_total: f64,
}

/// The end of a shift starting at `start` under `site`; `None` past the calendar.
pub fn shift_end(site: &SiteConfig, start: DateTime<FixedOffset>) -> Option<DateTime<FixedOffset>> {
    let length = TimeDelta::try_milliseconds((site.shift_hours * 3.6e6).round() as i64)?;
    start.checked_add_signed(length)
}

/// The report of the shift from `start` to `end`, from the site's readings (in
/// `taken_at` order: the shift's, and before them at least the last one before
/// it), each chamber's volume up to the first of them (`ledger`), every alert it
/// had, and what the site's record says of its forecasts.
pub fn shift_report(
    site: &Site,
    (start, end): (DateTime<FixedOffset>, DateTime<FixedOffset>),
    mut ledger: VolumeLedger,
    readings: Vec<Reading>,
    alerts: &[Alert],
    prediction: Option<Prediction>,
    forecast_record: SkillWindow,
) -> ShiftReport {
    let (site_id, site) = (&site.id, &site.config);
    let mut before: Option<(f64, State)> = None;
    let mut during: Vec<(ShiftReading, State)> = Vec::new();
    for reading in readings {
        if reading.taken_at >= end {
            break;
        }
        ledger.post(&reading.chambers);
        let state = ledger.state_at(site, &reading.entry());
        if reading.taken_at < start {
            before = Some((reading.depth_m, state));
            continue;
        }
        let shift_reading = ShiftReading {
            ks: assess(site, &state).ks,
            excavated_m3_total: state.excavated_m3.values().sum(),
            reading,
        };
        during.push((shift_reading, state));
    }
    let baseline = before.or_else(|| during.first().map(|(r, s)| (r.reading.depth_m, s.clone())));
    let (depth_gained_m, excavated_m3) = match (baseline, during.last()) {
        (Some((depth, from)), Some((last, to))) => (
            Some(last.reading.depth_m - depth),
            to.excavated_m3
                .iter()
                .map(|(id, v)| {
                    (
                        id.clone(),
                        v - from.excavated_m3.get(id).copied().unwrap_or(0.0),
                    )
                })
                .collect(),
        ),
        _ => (None, BTreeMap::new()),
    };
    let ks = during.iter().map(|(r, _)| r.ks).filter(|k| k.is_finite());
    let ks_min = ks.clone().reduce(f64::min);
    let ks_max = ks.reduce(f64::max);
    let within = |t: &DateTime<FixedOffset>| *t >= start && *t < end;
    // The alerts with `at` within the shift, by `at`.
    let in_shift = |at: fn(&Alert) -> Option<DateTime<FixedOffset>>| {
        let mut found: Vec<Alert> = alerts
            .iter()
            .filter(|a| at(a).as_ref().is_some_and(within))
            .cloned()
            .collect();
        found.sort_by_key(at);
        found
    };
    let alerts_raised = in_shift(|a| Some(a.raised_at));
    let alerts_cleared = in_shift(|a| a.cleared_at);
    let alerts_acknowledged = in_shift(|a| a.acknowledged.as_ref().map(|k| k.at));
    ShiftReport {
        site: site_id.to_string(),
        site_name: site.name.clone(),
        shift_start: start,
        shift_end: end,
        readings: during.into_iter().map(|(r, _)| r).collect(),
        depth_gained_m,
        excavated_m3,
        ks_min,
        ks_max,
        alerts_raised,
        alerts_cleared,
        alerts_acknowledged,
        prediction,
        forecast_record,
    }
}
