//! Back-analysis of a site's soil factors from its readings (API.md, "Back-analysis").

use chrono::{DateTime, FixedOffset};

use super::compute::ModelRuns;
use super::prediction::{Predicted, predict_with, store};
use super::{Service, ServiceError, ServiceResult, Written};
use crate::domain::audit::{Action, AuditEntry};
use crate::domain::reading::{Entry, NewReading, Reading, ReadingRef, VolumeLedger};
use crate::domain::site::{CalibrationResult, Site};
use crate::domain::time;
use crate::model::State;
use crate::model::calibrate::{MIN_READINGS, Observation, calibrate};
use crate::model::validate::volumes_in_order;
use crate::store::{Reads, Writes};

/// Every reading that counts (not void) in `taken_at` order, `pending` (checked, not stored yet) among
/// them, with the caisson's state at each.
async fn history(
    conn: &mut dyn Reads,
    site: &Site,
    pending: Option<&NewReading>,
) -> ServiceResult<Vec<(ReadingRef, State)>> {
    let stored = conn.counted_readings(&site.id).await?;
    let mut entries: Vec<Entry> = stored.iter().map(Reading::entry).collect();
    if let Some(p) = pending.map(NewReading::pending) {
        let at = entries.partition_point(|e| e.position() < p.position());
        entries.insert(at, p);
    }
    let mut ledger = VolumeLedger::default();
    Ok(entries
        .iter()
        .map(|e| {
            ledger.post(e.chambers);
            (e.reading, ledger.state_at(&site.config, e))
        })
        .collect())
}

/// A back-analysis made, to be stored: the site at the revision that carries its
/// factors, and the fit.
pub(super) struct Fitted {
    pub site: Site,
    pub result: CalibrationResult,
}

impl Fitted {
    /// The prediction on the fitted site, its band from this fit.
    pub(super) async fn predict(
        &self,
        runs: &ModelRuns,
        conn: &mut dyn Reads,
        pending: Option<&NewReading>,
    ) -> ServiceResult<Option<Predicted>> {
        let fit = Some(self.result.uncertainty);
        predict_with(runs, conn, &self.site, fit, None, pending).await
    }

    /// The new revision and the fit, in the write's transaction.
    pub(super) async fn store(&self, tx: &mut dyn Writes) -> ServiceResult<()> {
        tx.revise_site(&self.site).await?;
        tx.insert_calibration(&self.site.id, &self.result, self.site.updated_at)
            .await?;
        Ok(())
    }
}

/// Fits both factors to `history`. A fit that cannot be made (too few readings)
/// is a 422.
async fn fit(
    runs: &ModelRuns,
    site: &Site,
    history: Vec<(ReadingRef, State)>,
    now: DateTime<FixedOffset>,
) -> ServiceResult<Fitted> {
    let observations: Vec<Observation> = history
        .iter()
        .map(|(_, s)| Observation {
            depth_m: s.depth_m,
            tilt_ns_deg: s.tilt_ns_deg,
            tilt_ew_deg: s.tilt_ew_deg,
            volumes: volumes_in_order(&site.config, &s.excavated_m3),
        })
        .collect();
    let config = site.config.clone();
    // Tens of milliseconds of CPU for weeks of readings: off the async threads.
    let fit = runs
        .run(move |_| calibrate(&config, &observations))
        .await?
        .map_err(|e| ServiceError::Invalid {
            field: None,
            message: e.to_string(),
        })?;
    let mut config = site.config.clone();
    config.coefficients.blade_factor = fit.blade_factor;
    config.coefficients.friction_factor = fit.friction_factor;
    let fitted = site.revised(config, now);
    let result = CalibrationResult {
        blade_factor: fit.blade_factor,
        friction_factor: fit.friction_factor,
        rms_before_m: fit.rms_before_m,
        rms_after_m: fit.rms_after_m,
        readings_used: fit.readings_used,
        // The pending reading is never an outlier of a calibration asked for.
        outliers: fit
            .outliers
            .iter()
            .filter_map(|&i| match history[i].0 {
                ReadingRef::Stored(id) => Some(id),
                ReadingRef::Pending => None,
            })
            .collect(),
        site_revision: fitted.revision,
        uncertainty: fit.uncertainty,
    };
    Ok(Fitted {
        site: fitted,
        result,
    })
}

/// The audit entry of `fitted`, the revision a calibration made.
pub(super) fn calibrated(fitted: &Site, by: &str, why: &str) -> AuditEntry {
    let c = &fitted.config.coefficients;
    AuditEntry::new(
        fitted.updated_at,
        by,
        Action::Calibrated,
        fitted.revision,
        format!(
            "{why}: blade_factor {:.4}, friction_factor {:.4} (revision {})",
            c.blade_factor, c.friction_factor, fitted.revision
        ),
    )
}

/// With a reading pending: the site re-fitted when it asks for a re-fit every N
/// readings and this is the N-th. A fit that cannot be made keeps the factors: a
/// reading is never refused for it.
pub(super) async fn refit_when_due(
    runs: &ModelRuns,
    conn: &mut dyn Reads,
    site: &Site,
    pending: &NewReading,
    now: DateTime<FixedOffset>,
) -> ServiceResult<Option<Fitted>> {
    let Some(every) = site.config.recalibrate_every_readings else {
        return Ok(None);
    };
    let count = conn.reading_count(&site.id).await? + 1;
    if count < MIN_READINGS as i64 || count % i64::from(every) != 0 {
        return Ok(None);
    }
    let history = history(conn, site, Some(pending)).await?;
    match fit(runs, site, history, now).await {
        Ok(fitted) => Ok(Some(fitted)),
        Err(ServiceError::Invalid { message, .. }) => {
            tracing::warn!(site = %site.id, %message, "automatic calibration skipped");
            Ok(None)
        }
        Err(e) => Err(e),
    }
}

impl Service {
    /// Fits the factors to every reading of the site, stores them as a new config
    /// revision and recomputes the prediction with them.
    pub async fn calibrate(&self, site_id: &str, by: &str) -> ServiceResult<CalibrationResult> {
        let by = by.to_string();
        self.write_site(site_id, move |service, site, mut conn| async move {
            let history = history(&mut *conn, &site, None).await?;
            let runs = &service.model_runs;
            let fitted = fit(runs, &site, history, time::now()).await?;
            let predicted = fitted.predict(runs, &mut *conn, None).await?;
            drop(conn);
            let mut tx = service.store.write().await?;
            fitted.store(&mut *tx).await?;
            let stored = store(&mut *tx, predicted).await?;
            tx.record_audit(
                Some(&fitted.site.id),
                &calibrated(&fitted.site, &by, "asked for"),
            )
            .await?;
            tx.commit().await?;
            let result = fitted.result;
            tracing::info!(site = %fitted.site.id, blade = result.blade_factor,
                friction = result.friction_factor, rms_m = result.rms_after_m,
                scatter_m = result.uncertainty.scatter_m, "calibrated");
            Ok(Written::with(result, stored))
        })
        .await
    }
}
