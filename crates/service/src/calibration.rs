//! Back-analysis of a site's soil factors from its readings (API.md, "Back-analysis").

use chrono::{DateTime, FixedOffset};

use super::compute::ModelRuns;
use super::prediction::{Predicted, RunInputs, predict, store};
use super::{Service, ServiceError, ServiceResult, load};
use caisson_domain::actor::Actor;
use caisson_domain::audit::{Action, AuditEntry};
use caisson_domain::history::{FITTED_AT_MOST, sampled_apart_us};
use caisson_domain::reading::{Entry, Position, ReadingRef, VolumeLedger};
use caisson_domain::site::{CalibrationResult, Site, SiteId};
use caisson_domain::time::Clock;
use caisson_model::State;
use caisson_model::calibrate::{Observation, calibrate};
use caisson_model::validate::volumes_in_order;
use caisson_store::{Reads, Survey, Writes};

/// The readings a back-analysis fits, in `taken_at` order, each with the caisson's
/// state at it and how many readings it stands for: every counted reading of a
/// short history, and of a long one a bounded sample (`sampled_apart_us`), chosen
/// by the store, so that neither its reads nor its fit grow with the history.
async fn sample(conn: &mut dyn Reads, site: &Site) -> ServiceResult<Vec<(i64, State, f64)>> {
    let (readings, times) = conn.extent(&site.id, FITTED_AT_MOST as i64 + 1).await?;
    let span_us = times.map_or(0, |(first, latest)| latest - first);
    let picked: Vec<(Survey, f64)> = match sampled_apart_us(readings, span_us) {
        None => conn
            .surveys(&site.id)
            .await?
            .into_iter()
            .map(|s| (s, 1.0))
            .collect(),
        Some(apart_us) => conn
            .surveys_apart(&site.id, apart_us)
            .await?
            .into_iter()
            .map(|(s, stands_for)| (s, stands_for as f64))
            .collect(),
    };
    let positions: Vec<Position> = picked
        .iter()
        .map(|(s, _)| Position {
            taken_at_us: s.taken_at_us,
            reading: ReadingRef::Stored(s.id),
        })
        .collect();
    let chambers: Vec<&str> = site.config.chambers.iter().map(|c| c.id.as_str()).collect();
    let posted = conn.posted_volumes(&site.id, &chambers, &positions).await?;
    picked
        .into_iter()
        .zip(posted)
        .map(|((s, weight), posted)| {
            let taken_at = DateTime::from_timestamp_micros(s.taken_at_us)
                .ok_or_else(|| ServiceError::internal("a stored time out of range"))?
                .fixed_offset();
            let entry = Entry {
                reading: ReadingRef::Stored(s.id),
                taken_at,
                depth_m: s.depth_m,
                tilt_ns_deg: s.tilt_ns_deg,
                tilt_ew_deg: s.tilt_ew_deg,
                chambers: &[],
            };
            let state = VolumeLedger::new(posted).state_at(&site.config, &entry);
            Ok((s.id, state, weight))
        })
        .collect()
}

/// A back-analysis made, to be stored: the site at the revision that carries its
/// factors, and the fit.
struct Fitted {
    pub site: Site,
    pub result: CalibrationResult,
}

impl Fitted {
    /// The prediction on the fitted site, its band from this fit.
    async fn predict(
        &self,
        runs: &ModelRuns,
        clock: &dyn Clock,
        conn: &mut dyn Reads,
    ) -> ServiceResult<Option<Predicted>> {
        let fit = Some(self.result.uncertainty);
        predict(
            runs,
            clock,
            conn,
            &self.site,
            RunInputs {
                fit,
                ..RunInputs::default()
            },
        )
        .await
    }

    /// The new revision and the fit, in the write's transaction.
    async fn store(&self, tx: &mut dyn Writes) -> ServiceResult<()> {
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
    history: Vec<(i64, State, f64)>,
    now: DateTime<FixedOffset>,
) -> ServiceResult<Fitted> {
    let observations: Vec<Observation> = history
        .iter()
        .map(|(_, s, weight)| Observation {
            depth_m: s.depth_m,
            tilt_ns_deg: s.tilt_ns_deg,
            tilt_ew_deg: s.tilt_ew_deg,
            volumes: volumes_in_order(&site.config, &s.excavated_m3),
            weight: *weight,
        })
        .collect();
    let config = site.config.clone();
    // Up to a second of CPU for the largest sample: off the async threads, in turn.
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
        outliers: fit.outliers.iter().map(|&i| history[i].0).collect(),
        site_revision: fitted.revision,
        uncertainty: fit.uncertainty,
    };
    Ok(Fitted {
        site: fitted,
        result,
    })
}

/// The audit entry of `fitted`, the revision a calibration made.
pub(super) fn calibrated(fitted: &Site, by: &Actor, why: &str) -> AuditEntry {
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

impl Service {
    /// Fits the factors to the site's readings (a bounded sample of a long
    /// history), stores them as a new config revision and recomputes the
    /// prediction with them.
    pub async fn calibrate(
        &self,
        site_id: &SiteId,
        by: &Actor,
    ) -> ServiceResult<CalibrationResult> {
        self.calibrate_for(site_id, by, "asked for", None).await
    }

    /// [`Service::calibrate`], `why` said in the audit trail; `refit`: the claim
    /// of the automatic re-fit it is, ended in the same transaction. The fit is
    /// read and made without the site's lock, so that the site's other writes go
    /// on meanwhile; only its store takes the lock, and finds the site at the
    /// revision it was fitted to (else 409: it changed meanwhile).
    pub(super) async fn calibrate_for(
        &self,
        site_id: &SiteId,
        by: &Actor,
        why: &'static str,
        refit: Option<String>,
    ) -> ServiceResult<CalibrationResult> {
        let (site, history) = {
            let mut conn = self.store.read().await?;
            let site = load(&mut *conn, site_id).await?;
            let history = sample(&mut *conn, &site).await?;
            (site, history)
        };
        let fitted = fit(&self.model_runs, &site, history, self.clock.now()).await?;
        let (service, site_id, by) = (self.clone(), site_id.clone(), by.clone());
        self.detached(async move {
            let (now, mut write) = service.begin(&site_id).await?;
            if now.revision != site.revision {
                return Err(ServiceError::Conflict(format!(
                    "the site was revised (to revision {}) during the back-analysis; ask again",
                    now.revision
                )));
            }
            let predicted = fitted
                .predict(&service.model_runs, &*service.clock, write.reads())
                .await?;
            let mut tx = write.transaction().await?;
            fitted.store(&mut *tx).await?;
            store(&mut *tx, predicted).await?;
            tx.record_audit(Some(&fitted.site.id), &calibrated(&fitted.site, &by, why))
                .await?;
            if let Some(claim) = &refit {
                tx.end_refit(&fitted.site.id, claim, true).await?;
            }
            tx.commit().await?;
            let result = fitted.result;
            tracing::info!(site = %fitted.site.id, blade = result.blade_factor,
                friction = result.friction_factor, rms_m = result.rms_after_m,
                readings_used = result.readings_used,
                scatter_m = result.uncertainty.scatter_m, why, "calibrated");
            Ok(result)
        })
        .await
    }
}
