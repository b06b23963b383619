//! Back-analysis of a site's soil factors from its readings (API.md, "Back-analysis").

use axum::Json;
use axum::extract::{Path, State};
use utoipa_axum::router::OpenApiRouter;
use utoipa_axum::routes;

use crate::AppState;
use crate::error::{AppError, ErrorBody};
use crate::extract::{Authorized, Engineer};
use caisson_domain::site::{CalibrationResult, SiteId};

pub fn router() -> OpenApiRouter<AppState> {
    OpenApiRouter::new().routes(routes!(calibrate_site))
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
    auth: Authorized<Engineer>,
    Path(site): Path<SiteId>,
) -> Result<Json<CalibrationResult>, AppError> {
    Ok(Json(app.service.calibrate(&site, auth.by()).await?))
}
