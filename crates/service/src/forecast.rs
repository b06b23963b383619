//! The record of a site's forecasts: shifts scored as readings pass their ends, and
//! the record read back (API.md, "Forecasts and their record").

use chrono::{FixedOffset, Offset};

use super::{Service, ServiceResult, load};
use caisson_domain::forecast::{ForecastSkill, SHIFTS_SHOWN, ScoredShift, Shifts, depth_at};
use caisson_domain::site::{Site, SiteId};
use caisson_store::Writes;

/// The readings after `after_us` up to `to_us` are new: the shifts that ended
/// between them are scored.
#[derive(Debug, Clone, Copy)]
pub(super) struct RecordUpTo {
    /// When the first counted reading was taken, once the new ones are stored.
    pub first_us: Option<i64>,
    pub after_us: i64,
    pub to_us: i64,
}

/// Scores, in the write that stores the reading taken at `record.to_us`, every
/// shift that ended since the reading before it and can be scored: its forecast
/// in force at its start, and the depths at its ends and at the start of the
/// shift before, each within `alerts.stale_after_h` of a reading.
pub(super) async fn score_shifts(
    tx: &mut dyn Writes,
    site: &Site,
    record: RecordUpTo,
) -> ServiceResult<()> {
    let Some(first_us) = record.first_us else {
        return Ok(());
    };
    let shifts = Shifts::of(&site.config, first_us);
    let reach_us = (site.config.alerts.stale_after_h * 3.6e9) as i64;
    for end_us in shifts.ends_near(record.after_us, record.to_us, reach_us) {
        let start_us = end_us - shifts.length_us;
        let Some(forecast) = tx.forecast_in_force(&site.id, start_us).await? else {
            continue;
        };
        let mut depths = [None; 3];
        for (depth, at_us) in depths
            .iter_mut()
            .zip([start_us - shifts.length_us, start_us, end_us])
        {
            let [before, after] = tx.depths_around(&site.id, at_us).await?;
            *depth = depth_at(before, after, at_us, reach_us);
        }
        if let Some(shift) = ScoredShift::score(start_us, end_us, Some(forecast), depths) {
            tx.record_shift(&site.id, &shift).await?;
        }
    }
    Ok(())
}

impl Service {
    /// How the site's forecasts did, shift by shift and over the windows of API.md.
    pub async fn forecast_skill(&self, site_id: &SiteId) -> ServiceResult<ForecastSkill> {
        let mut conn = self.store.read().await?;
        let site = load(&mut *conn, site_id).await?;
        let shifts = conn.scored_shifts(&site.id, None).await?;
        Ok(ForecastSkill::of(site.config.shift_hours, shifts))
    }

    /// The record's latest shifts, with the time zone of the site's latest reading
    /// (UTC before its first) for a chart's hours.
    pub async fn forecast_chart(
        &self,
        site_id: &SiteId,
    ) -> ServiceResult<(ForecastSkill, FixedOffset)> {
        let mut conn = self.store.read().await?;
        let site = load(&mut *conn, site_id).await?;
        let shifts = conn
            .scored_shifts(&site.id, Some(SHIFTS_SHOWN as u32))
            .await?;
        let offset = conn
            .latest_taken_at(&site.id)
            .await?
            .map_or(chrono::Utc.fix(), |(_, t)| *t.offset());
        Ok((ForecastSkill::of(site.config.shift_hours, shifts), offset))
    }
}
