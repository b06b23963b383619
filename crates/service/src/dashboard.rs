//! What dashboards read besides the prediction: every site's gauges for
//! `/metrics`, and a shift's report.

use chrono::{DateTime, FixedOffset, NaiveDate, NaiveTime, TimeDelta};

use super::prediction::stored;
use super::{Service, ServiceError, ServiceResult, load};
use caisson_domain::access::Caller;
use caisson_domain::alert::Alert;
use caisson_domain::daily::{DailyReport, daily_report};
use caisson_domain::dashboard::{Dashboard, DeliveryTries, LatestGauges, SiteGauges};
use caisson_domain::forecast::{SkillWindow, WINDOWS};
use caisson_domain::reading::{Reading, VolumeLedger};
use caisson_domain::report::{ShiftReport, shift_end, shift_report};
use caisson_domain::site::SiteId;
use caisson_model::SiteConfig;

impl Service {
    /// Every site's gauges as stored now, and the webhook delivery tries so far: a
    /// few queries per site, run per scrape, so no counter is kept beside the
    /// database.
    /// Only the sites `caller` reaches have gauges.
    pub async fn dashboard(&self, caller: &Caller) -> ServiceResult<Dashboard> {
        let mut conn = self.store.read().await?;
        let now = self.clock.now();
        let mut gauges = Vec::new();
        for site in conn.sites().await? {
            if !caller.reaches(&site.id) {
                continue;
            }
            let prediction = stored(&mut *conn, &site.id).await?;
            let latest = conn.latest_taken_at(&site.id).await?;
            let latest = match (prediction, latest) {
                (Some(p), Some((_, taken_at))) => Some(LatestGauges::new(&p, taken_at, now)),
                _ => None,
            };
            let open_alerts = conn.open_alert_levels(&site.id).await?;
            let scored = conn.scored_shifts(&site.id, None).await?;
            gauges.push(SiteGauges {
                forecast: WINDOWS.map(|last| SkillWindow::of(&scored, last)).into(),
                readings: conn.reading_count(&site.id).await?,
                underived: conn.underived(&site.id).await?,
                ks_high: site.config.alerts.ks_high,
                site: site.id.into(),
                latest,
                open_alerts,
            });
        }
        let tries = DeliveryTries::from_status_counts(&conn.tries_by_status().await?);
        Ok(Dashboard {
            sites: gauges,
            tries,
        })
    }

    /// The report of the shift starting at `start`: its readings, what it dug and
    /// gained, its `K_s` range and alerts, and the prediction for the next one.
    pub async fn shift_report(
        &self,
        site_id: &SiteId,
        start: DateTime<FixedOffset>,
    ) -> ServiceResult<ShiftReport> {
        Ok(self.report(site_id, start, None).await?.0)
    }

    /// The daily report of `date`: the day of the duty's `utc_offset`, UTC without
    /// a duty.
    pub async fn daily_report(
        &self,
        site_id: &SiteId,
        date: NaiveDate,
    ) -> ServiceResult<DailyReport> {
        let offset = {
            let mut conn = self.store.read().await?;
            let site = load(&mut *conn, site_id).await?;
            conn.duty(&site.id)
                .await?
                .and_then(|d| d.utc_offset.parse::<FixedOffset>().ok())
                .unwrap_or_else(|| FixedOffset::east_opt(0).expect("UTC is an offset"))
        };
        let start = date
            .and_time(NaiveTime::MIN)
            .and_local_timezone(offset)
            .single()
            .ok_or_else(|| ServiceError::Invalid {
                field: Some("date".into()),
                message: "is not a day of the calendar".into(),
            })?;
        let end = start + TimeDelta::days(1);
        let (day, config, alerts) = self.report(site_id, start, Some(end)).await?;
        Ok(daily_report(&config, date, offset, day, &alerts))
    }

    /// The report from `start` to `end` (a shift's end when `None`), with the
    /// site's config and every alert it had.
    async fn report(
        &self,
        site_id: &SiteId,
        start: DateTime<FixedOffset>,
        end: Option<DateTime<FixedOffset>>,
    ) -> ServiceResult<(ShiftReport, SiteConfig, Vec<Alert>)> {
        // Read in a block of its own: its connection goes back to the pool before the
        // model work, which waits its turn.
        let (site, end, posted, readings, alerts, prediction, record) = {
            let mut conn = self.store.read().await?;
            let site = load(&mut *conn, site_id).await?;
            let end = end
                .or_else(|| shift_end(&site.config, start))
                .ok_or_else(|| ServiceError::Invalid {
                    field: Some("shift".into()),
                    message: "is too far in the future for a shift to end".into(),
                })?;
            // The shift's readings and the one before (a void one counts for nothing,
            // in the hand-over too), with each chamber's volume up to the first.
            let (start_us, end_us) = (start.timestamp_micros(), end.timestamp_micros());
            let mut readings: Vec<Reading> = conn
                .last_before(&site.id, start_us)
                .await?
                .into_iter()
                .collect();
            readings.extend(conn.counted_between(&site.id, start_us, end_us).await?);
            let chambers: Vec<&str> = site.config.chambers.iter().map(|c| c.id.as_str()).collect();
            let posted = match readings.first() {
                Some(first) => conn
                    .posted_volumes(&site.id, &chambers, &[first.entry().position()])
                    .await?
                    .pop()
                    .unwrap_or_default(),
                None => Default::default(),
            };
            // Alerts are few (one per stay in a state), so all of them are read.
            let mut alerts = conn.open_alerts(&site.id).await?;
            alerts.extend(conn.recent_alerts(&site.id, u32::MAX).await?);
            let prediction = stored(&mut *conn, &site.id).await?;
            let last = Some(30);
            let scored = conn.scored_shifts(&site.id, last).await?;
            let record = SkillWindow::of(&scored, last);
            (site, end, posted, readings, alerts, prediction, record)
        };
        // K_s at each of the shift's readings is model work: in turn with the rest.
        let ledger = VolumeLedger::new(posted);
        let config = site.config.clone();
        let (report, alerts) = self
            .model_runs
            .run(move |_| {
                let report = shift_report(
                    &site,
                    (start, end),
                    ledger,
                    readings,
                    &alerts,
                    prediction,
                    record,
                );
                (report, alerts)
            })
            .await?;
        Ok((report, config, alerts))
    }
}
