//! `calibrations`: every back-analysis of a site, the latest one for its bands.

use async_trait::async_trait;

use crate::rows::{CalibrationRow, calibration_from_row};
use crate::sql::{Sql, SqlWrite, sql};
use crate::{CalibrationReads, CalibrationWrites, StoreResult};
use caisson_domain::site::{CalibrationResult, SiteId};
use caisson_domain::time::time_text;

#[async_trait]
impl<S: Sql> CalibrationReads for S {
    async fn latest_calibration(
        &mut self,
        site_id: &SiteId,
    ) -> StoreResult<Option<CalibrationResult>> {
        let row: Option<CalibrationRow> = sql(
            "SELECT site_revision, blade_factor, friction_factor, rms_before_m, rms_after_m,
                    readings_used, outliers, cov_blade, cov_blade_friction, cov_friction,
                    scatter_m
             FROM calibrations WHERE site_id = $1 ORDER BY id DESC LIMIT 1",
        )
        .bind(site_id.as_str())
        .fetch_optional(self.conn())
        .await?;
        row.map(calibration_from_row).transpose()
    }
}

#[async_trait]
impl<S: SqlWrite> CalibrationWrites for S {
    async fn insert_calibration(
        &mut self,
        site_id: &SiteId,
        result: &CalibrationResult,
        at: chrono::DateTime<chrono::FixedOffset>,
    ) -> StoreResult<()> {
        let [[bb, bf], [_, ff]] = result.uncertainty.log_factor_covariance;
        sql(
            "INSERT INTO calibrations (site_id, site_revision, calibrated_at, blade_factor,
                 friction_factor, rms_before_m, rms_after_m, readings_used, outliers,
                 cov_blade, cov_blade_friction, cov_friction, scatter_m)
             VALUES ($1, $2, $3, $4, $5, $6, $7, $8, $9, $10, $11, $12, $13)",
        )
        .bind(site_id.as_str())
        .bind(result.site_revision)
        .bind(time_text(&at))
        .bind(result.blade_factor)
        .bind(result.friction_factor)
        .bind(result.rms_before_m)
        .bind(result.rms_after_m)
        .bind(result.readings_used as i64)
        .bind(serde_json::to_string(&result.outliers)?)
        .bind(bb)
        .bind(bf)
        .bind(ff)
        .bind(result.uncertainty.scatter_m)
        .execute(self.conn())
        .await?;
        Ok(())
    }
}
