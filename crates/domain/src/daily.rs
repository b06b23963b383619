//! The daily report (issue 31) in the layout of GB 50497's record sheets: the
//! day's readings with the change since the reading before and over the day, the
//! alarm values and the state of each kind at the day's end, the day's alerts,
//! the forecast, and who observed.

use chrono::{DateTime, FixedOffset, NaiveDate, Timelike};
use serde::{Deserialize, Serialize};

use super::alert::{Alert, AlertKind, Level};
use super::duty::minutes_of;
use super::report::ShiftReport;
use caisson_model::SiteConfig;

/// One reading of the day.
#[derive(Debug, Clone, PartialEq)]
pub struct DailyRow {
    pub taken_at: DateTime<FixedOffset>,
    pub depth_m: f64,
    /// Since the reading before (the day's first: since the last one before it).
    pub change_m: Option<f64>,
    /// Since the last reading before the day.
    pub day_change_m: Option<f64>,
    /// Across the outer diameter (mm).
    pub level_diff_ns_mm: f64,
    pub level_diff_ew_mm: f64,
    /// Since the day's first reading (mm).
    pub day_change_ns_mm: f64,
    pub day_change_ew_mm: f64,
    pub ks: f64,
    /// Who recorded it.
    pub observer: String,
}

/// A kind's alarm values and where it stood at the day's end.
#[derive(Debug, Clone, PartialEq)]
pub struct AlarmValue {
    pub kind: AlertKind,
    pub amber: Option<f64>,
    pub red: f64,
    /// The level its alert was at when the day ended; `None`: normal.
    pub state: Option<Level>,
}

#[derive(Debug, Clone, PartialEq)]
pub struct DailyReport {
    pub site: String,
    pub site_name: String,
    pub date: NaiveDate,
    pub utc_offset: FixedOffset,
    pub rows: Vec<DailyRow>,
    pub alarms: Vec<AlarmValue>,
    /// Raised, cleared or acknowledged within the day.
    pub alerts: Vec<Alert>,
    /// The stored forecast depth at the end of the next shift.
    pub forecast_depth_m: Option<f64>,
    pub observers: Vec<String>,
}

/// The daily report of `date` from the report of its window (`day`), the site's
/// config and every alert it had.
pub fn daily_report(
    config: &SiteConfig,
    date: NaiveDate,
    offset: FixedOffset,
    day: ShiftReport,
    alerts: &[Alert],
) -> DailyReport {
    let d1 = config.caisson.outer_diameter_m;
    let across = |deg: f64| d1 * deg.to_radians().tan() * 1e3;
    let last_depth = day.readings.last().map(|r| r.reading.depth_m);
    // The depth of the last reading before the day, as the shift report's gain has it.
    let before = last_depth.zip(day.depth_gained_m).map(|(d, g)| d - g);
    let first = day
        .readings
        .first()
        .map(|r| (across(r.reading.tilt_ns_deg), across(r.reading.tilt_ew_deg)));
    let mut previous = before;
    let mut observers: Vec<String> = Vec::new();
    let rows = day
        .readings
        .iter()
        .map(|r| {
            let (ns, ew) = (across(r.reading.tilt_ns_deg), across(r.reading.tilt_ew_deg));
            let (ns0, ew0) = first.unwrap_or((ns, ew));
            let depth = r.reading.depth_m;
            let row = DailyRow {
                taken_at: r.reading.taken_at.with_timezone(&offset),
                depth_m: depth,
                change_m: previous.map(|p| depth - p),
                day_change_m: before.map(|b| depth - b),
                level_diff_ns_mm: ns,
                level_diff_ew_mm: ew,
                day_change_ns_mm: ns - ns0,
                day_change_ew_mm: ew - ew0,
                ks: r.ks,
                observer: r.reading.recorded_by.clone(),
            };
            previous = Some(depth);
            if !observers.contains(&row.observer) {
                observers.push(row.observer.clone());
            }
            row
        })
        .collect();
    let end = day.shift_end;
    let alarms = AlertKind::ALL
        .iter()
        .filter_map(|&kind| {
            let levels = kind.levels(&config.alerts)?;
            let state = alerts
                .iter()
                .find(|a| {
                    a.kind == kind && a.raised_at < end && a.cleared_at.is_none_or(|c| c >= end)
                })
                .map(|a| a.level);
            Some(AlarmValue {
                kind,
                amber: levels.amber,
                red: levels.red,
                state,
            })
        })
        .collect();
    let within = |t: &DateTime<FixedOffset>| *t >= day.shift_start && *t < end;
    let alerts = alerts
        .iter()
        .filter(|a| {
            within(&a.raised_at)
                || a.cleared_at.as_ref().is_some_and(within)
                || a.acknowledged.as_ref().is_some_and(|k| within(&k.at))
        })
        .cloned()
        .collect();
    DailyReport {
        site: day.site,
        site_name: day.site_name,
        date,
        utc_offset: offset,
        rows,
        alarms,
        alerts,
        forecast_depth_m: day.prediction.map(|p| p.simulation.final_point.depth_m),
        observers,
    }
}

/// The outbox event type of a daily report emailed to a channel.
pub const DAILY_REPORT_EVENT: &str = "report.daily";

/// The day whose report an email channel sending it at `at` (`HH:MM` on the
/// `offset` clock) is due to send at `now`: the day before today, once today's
/// `at` has come.
pub fn report_due(now: DateTime<FixedOffset>, offset: FixedOffset, at: &str) -> Option<NaiveDate> {
    let local = now.with_timezone(&offset);
    let minute = local.hour() * 60 + local.minute();
    (minute >= minutes_of(at)?).then(|| local.date_naive().pred_opt())?
}

/// A daily report emailed to a channel: an event of the outbox, its id the
/// channel's and the day's, so that each day's is queued once whatever restarts.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct DailyMail {
    pub id: String,
    pub site: String,
    pub date: NaiveDate,
    pub subject: String,
    /// The printable page, the email's body.
    pub html: String,
    /// The workbook, attached: base64.
    pub xlsx: String,
}

impl DailyMail {
    pub fn id_of(channel_id: &str, date: NaiveDate) -> String {
        format!("daily_{channel_id}_{date}")
    }

    /// The attachment's file name.
    pub fn file_name(&self) -> String {
        format!("{}-{}.xlsx", self.site, self.date)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_report_of_the_day_before_is_due_once_the_hour_has_come_on_the_site_s_clock() {
        let offset: FixedOffset = "+08:00".parse().unwrap();
        let at = |t: &str| DateTime::parse_from_rfc3339(t).unwrap();
        // 06:59 and 07:00 on 2 December in Shanghai.
        assert_eq!(
            report_due(at("2026-12-01T22:59:00Z"), offset, "07:00"),
            None
        );
        assert_eq!(
            report_due(at("2026-12-01T23:00:00Z"), offset, "07:00"),
            NaiveDate::from_ymd_opt(2026, 12, 1)
        );
        assert_eq!(report_due(at("2026-12-01T23:00:00Z"), offset, "7h"), None);
    }
}
