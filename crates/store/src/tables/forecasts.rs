//! `forecasts` and `forecast_shifts`: what each reading's prediction forecast for
//! the next shift, and the shifts scored against what the caisson did.

use async_trait::async_trait;
use caisson_domain::site::SiteId;

use crate::sql::{Sql, SqlWrite, sql};
use crate::{ForecastReads, ForecastWrites, StoreResult};
use caisson_domain::forecast::{Issued, Observed, ScoredShift};
use caisson_domain::time::from_micros;

/// `taken_at_us, depth_m, tilt_ns_deg, tilt_ew_deg, has_volumes`.
type ObservedRow = (i64, f64, f64, f64, bool);

/// `start_us, end_us, predicted_m, actual_m, persistence_m, p10_m, p90_m`.
type ShiftRow = (i64, i64, f64, f64, f64, Option<f64>, Option<f64>);

#[async_trait]
impl<S: Sql> ForecastReads for S {
    async fn observed_since(
        &mut self,
        site_id: &SiteId,
        from_us: i64,
    ) -> StoreResult<Vec<Observed>> {
        let rows: Vec<ObservedRow> = sql(
            "SELECT r.taken_at_us, r.depth_m, r.tilt_ns_deg, r.tilt_ew_deg,
                    EXISTS (SELECT 1 FROM reading_volumes v WHERE v.reading_id = r.id)
             FROM readings r
             WHERE r.site_id = $1 AND r.void_at IS NULL AND r.taken_at_us >= $2
             ORDER BY r.taken_at_us, r.id",
        )
        .bind(site_id.as_str())
        .bind(from_us)
        .fetch_all(self.conn())
        .await?;
        Ok(rows
            .into_iter()
            .map(
                |(taken_at_us, depth_m, tilt_ns_deg, tilt_ew_deg, has_volumes)| Observed {
                    taken_at_us,
                    depth_m,
                    tilt_ns_deg,
                    tilt_ew_deg,
                    has_volumes,
                },
            )
            .collect())
    }

    async fn forecast_in_force(
        &mut self,
        site_id: &SiteId,
        at_us: i64,
    ) -> StoreResult<Option<Issued>> {
        let row: Option<(Option<f64>, Option<f64>, Option<f64>)> =
            sql("SELECT f.predicted_m, f.p10_m, f.p90_m
             FROM (SELECT id FROM readings
                   WHERE site_id = $1 AND void_at IS NULL AND taken_at_us <= $2
                   ORDER BY taken_at_us DESC, id DESC LIMIT 1) r
             LEFT JOIN forecasts f ON f.reading_id = r.id")
            .bind(site_id.as_str())
            .bind(at_us)
            .fetch_optional(self.conn())
            .await?;
        Ok(row.and_then(|(predicted_m, p10_m, p90_m)| {
            Some(Issued {
                predicted_m: predicted_m?,
                p10_m,
                p90_m,
            })
        }))
    }

    async fn depths_around(
        &mut self,
        site_id: &SiteId,
        at_us: i64,
    ) -> StoreResult<[Option<(i64, f64)>; 2]> {
        let before = sql("SELECT taken_at_us, depth_m FROM readings
             WHERE site_id = $1 AND void_at IS NULL AND taken_at_us <= $2
             ORDER BY taken_at_us DESC, id DESC LIMIT 1")
        .bind(site_id.as_str())
        .bind(at_us)
        .fetch_optional(self.conn())
        .await?;
        let after = sql("SELECT taken_at_us, depth_m FROM readings
             WHERE site_id = $1 AND void_at IS NULL AND taken_at_us >= $2
             ORDER BY taken_at_us, id LIMIT 1")
        .bind(site_id.as_str())
        .bind(at_us)
        .fetch_optional(self.conn())
        .await?;
        Ok([before, after])
    }

    async fn scored_shifts(
        &mut self,
        site_id: &SiteId,
        limit: Option<u32>,
    ) -> StoreResult<Vec<ScoredShift>> {
        let rows: Vec<ShiftRow> = sql(
            "SELECT start_us, end_us, predicted_m, actual_m, persistence_m, p10_m, p90_m
             FROM forecast_shifts WHERE site_id = $1 ORDER BY start_us DESC LIMIT $2",
        )
        .bind(site_id.as_str())
        .bind(limit.map_or(i64::MAX, i64::from))
        .fetch_all(self.conn())
        .await?;
        Ok(rows
            .into_iter()
            .map(
                |(start_us, end_us, predicted_m, actual_m, persistence_m, p10_m, p90_m)| {
                    ScoredShift {
                        start: from_micros(start_us),
                        end: from_micros(end_us),
                        predicted_m,
                        actual_m,
                        persistence_m,
                        p10_m,
                        p90_m,
                    }
                },
            )
            .collect())
    }
}

#[async_trait]
impl<S: SqlWrite> ForecastWrites for S {
    async fn put_forecast(&mut self, reading_id: i64, issued: &Issued) -> StoreResult<()> {
        sql(
            "INSERT INTO forecasts (reading_id, predicted_m, p10_m, p90_m) VALUES ($1, $2, $3, $4)
             ON CONFLICT (reading_id) DO UPDATE SET predicted_m = excluded.predicted_m,
                 p10_m = excluded.p10_m, p90_m = excluded.p90_m",
        )
        .bind(reading_id)
        .bind(issued.predicted_m)
        .bind(issued.p10_m)
        .bind(issued.p90_m)
        .later(self.conn())
        .await
    }

    async fn record_shift(&mut self, site_id: &SiteId, shift: &ScoredShift) -> StoreResult<()> {
        sql("INSERT INTO forecast_shifts
                 (site_id, start_us, end_us, predicted_m, actual_m, persistence_m, p10_m, p90_m)
             VALUES ($1, $2, $3, $4, $5, $6, $7, $8)
             ON CONFLICT (site_id, start_us) DO NOTHING")
        .bind(site_id.as_str())
        .bind(shift.start.timestamp_micros())
        .bind(shift.end.timestamp_micros())
        .bind(shift.predicted_m)
        .bind(shift.actual_m)
        .bind(shift.persistence_m)
        .bind(shift.p10_m)
        .bind(shift.p90_m)
        .execute(self.conn())
        .await?;
        Ok(())
    }
}
