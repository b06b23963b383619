//! `calibrations`: every back-analysis of a site, the latest one for its bands.

use async_trait::async_trait;

use super::{Connection, Session, WriteTx};
use crate::domain::site::CalibrationResult;
use crate::domain::time::time_text;
use crate::model::band::FitUncertainty;
use crate::store::{CalibrationReads, CalibrationWrites, StoreResult};

type CalibrationRow = (i64, f64, f64, f64, f64, i64, String, f64, f64, f64, f64);

#[async_trait]
impl<C: Connection> CalibrationReads for Session<C> {
    async fn latest_calibration(
        &mut self,
        site_id: &str,
    ) -> StoreResult<Option<CalibrationResult>> {
        let row: Option<CalibrationRow> = sqlx::query_as(
            "SELECT site_revision, blade_factor, friction_factor, rms_before_m, rms_after_m,
                    readings_used, outliers, cov_blade, cov_blade_friction, cov_friction,
                    scatter_m
             FROM calibrations WHERE site_id = ? ORDER BY id DESC LIMIT 1",
        )
        .bind(site_id)
        .fetch_optional(self.conn())
        .await?;
        let Some((revision, blade, friction, before, after, used, outliers, bb, bf, ff, s)) = row
        else {
            return Ok(None);
        };
        Ok(Some(CalibrationResult {
            blade_factor: blade,
            friction_factor: friction,
            rms_before_m: before,
            rms_after_m: after,
            readings_used: used as usize,
            outliers: serde_json::from_str(&outliers)?,
            site_revision: revision,
            uncertainty: FitUncertainty {
                log_factor_covariance: [[bb, bf], [bf, ff]],
                scatter_m: s,
            },
        }))
    }
}

#[async_trait]
impl CalibrationWrites for Session<WriteTx> {
    async fn insert_calibration(
        &mut self,
        site_id: &str,
        result: &CalibrationResult,
        at: chrono::DateTime<chrono::FixedOffset>,
    ) -> StoreResult<()> {
        let [[bb, bf], [_, ff]] = result.uncertainty.log_factor_covariance;
        sqlx::query(
            "INSERT INTO calibrations (site_id, site_revision, calibrated_at, blade_factor,
                 friction_factor, rms_before_m, rms_after_m, readings_used, outliers,
                 cov_blade, cov_blade_friction, cov_friction, scatter_m)
             VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?)",
        )
        .bind(site_id)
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
