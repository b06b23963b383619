//! Back-analysis of a site's soil factors from its readings (API.md, "Back-analysis").

use axum::Json;
use axum::extract::{Path, State};
use serde::{Deserialize, Serialize};
use sqlx::SqliteConnection;
use utoipa::ToSchema;
use utoipa_axum::router::OpenApiRouter;
use utoipa_axum::routes;

use crate::app::AppState;
use crate::auth::{Authorized, Engineer};
use crate::db;
use crate::error::{AppError, ErrorBody};
use crate::model::calibrate::{MIN_READINGS, Observation, calibrate};
use crate::model::validate::volumes_in_order;
use crate::predict;
use crate::routes::readings;
use crate::routes::sites::{self, Site};

pub fn router() -> OpenApiRouter<AppState> {
    OpenApiRouter::new().routes(routes!(calibrate_site))
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct CalibrationResult {
    /// Multiplies `k_m·k_mp`.
    pub blade_factor: f64,
    /// Multiplies every layer's skin friction.
    pub friction_factor: f64,
    /// RMS depth misfit with the factors the site had (m).
    pub rms_before_m: f64,
    /// RMS depth misfit with the fitted factors (m).
    pub rms_after_m: f64,
    pub readings_used: usize,
    /// Readings far off the fit that the next reading does not confirm (a typing
    /// error, most likely): left out of the fit. Check and correct them.
    pub outliers: Vec<i64>,
    /// The site config revision that carries the fitted factors.
    pub site_revision: i64,
}

/// Fits the factors to every reading of the site, stores them as a new config
/// revision and recomputes the prediction with them.
#[utoipa::path(post, path = "/sites/{site}/calibrate", tag = "back-analysis",
    params(("site" = String, Path, description = "Site id")),
    responses(
        (status = 200, description = "Fitted and stored", body = CalibrationResult),
        (status = 404, body = ErrorBody),
        (status = 422, description = "Too few readings to fit", body = ErrorBody),
    ))]
async fn calibrate_site(
    State(app): State<AppState>,
    _: Authorized<Engineer>,
    Path(site): Path<String>,
) -> Result<Json<CalibrationResult>, AppError> {
    let id = site.clone();
    let (site, result) = app
        .write_site(&site, move |app| async move {
            let _turn = db::site_turn(&app.db, &id).await;
            let mut tx = db::begin_write(&app.db).await?;
            let site = sites::load(&mut tx, &id).await?;
            let (site, result) = recalibrate(&mut tx, site).await?;
            predict::refresh(&mut tx, &site, None).await?;
            tx.commit().await?;
            app.outbox.notify_one();
            Ok(((site, result), None))
        })
        .await?;
    tracing::info!(site = %site.id, blade = result.blade_factor, friction = result.friction_factor,
        rms_m = result.rms_after_m, "calibrated");
    Ok(Json(result))
}

async fn recalibrate(
    conn: &mut SqliteConnection,
    site: Site,
) -> Result<(Site, CalibrationResult), AppError> {
    let history = readings::history(conn, &site).await?;
    let ids: Vec<i64> = history.iter().map(|(r, _)| r.id).collect();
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
    let fit = tokio::task::spawn_blocking(move || calibrate(&config, &observations))
        .await?
        .map_err(|e| AppError::Invalid {
            field: None,
            message: e.to_string(),
        })?;
    let mut config = site.config.clone();
    config.coefficients.blade_factor = fit.blade_factor;
    config.coefficients.friction_factor = fit.friction_factor;
    let site = sites::revise(conn, &site.id, &config).await?;
    let result = CalibrationResult {
        blade_factor: fit.blade_factor,
        friction_factor: fit.friction_factor,
        rms_before_m: fit.rms_before_m,
        rms_after_m: fit.rms_after_m,
        readings_used: fit.readings_used,
        outliers: fit.outliers.iter().map(|&i| ids[i]).collect(),
        site_revision: site.revision,
    };
    Ok((site, result))
}

/// After a reading: re-fits when the site asks for it every N readings and this
/// is the N-th. A fit that cannot be made keeps the factors: a reading is never
/// refused for it.
pub async fn when_due(conn: &mut SqliteConnection, site: Site) -> Result<Site, AppError> {
    let Some(every) = site.config.recalibrate_every_readings else {
        return Ok(site);
    };
    let count: i64 = sqlx::query_scalar("SELECT COUNT(*) FROM readings WHERE site_id = ?")
        .bind(&site.id)
        .fetch_one(&mut *conn)
        .await?;
    if count < MIN_READINGS as i64 || count % i64::from(every) != 0 {
        return Ok(site);
    }
    match recalibrate(conn, site.clone()).await {
        Ok((site, _)) => Ok(site),
        Err(AppError::Invalid { message, .. }) => {
            tracing::warn!(site = %site.id, %message, "automatic calibration skipped");
            Ok(site)
        }
        Err(e) => Err(e),
    }
}
