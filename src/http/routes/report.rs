//! `GET /sites/{site}/report`: the shift report's data, for the printable page
//! at `/sites/{site}/report` (API.md, "Dashboards").

use axum::Json;
use axum::extract::{Path, Query, State};
use chrono::DateTime;
use serde::Deserialize;
use utoipa::IntoParams;
use utoipa_axum::router::OpenApiRouter;
use utoipa_axum::routes;

use crate::domain::report::ShiftReport;
use crate::domain::site::SiteId;
use crate::http::AppState;
use crate::http::error::{AppError, ErrorBody};
use crate::http::extract::{Authorized, Viewer};

pub fn router() -> OpenApiRouter<AppState> {
    OpenApiRouter::new().routes(routes!(get_report))
}

#[derive(Debug, Deserialize, IntoParams)]
#[into_params(parameter_in = Query)]
pub struct ReportParams {
    /// The start of the shift, RFC 3339 with its offset; the shift lasts the
    /// site's `shift_hours`.
    pub shift: Option<String>,
}

/// One shift for the hand-over: its readings, the depth it gained, what it dug
/// per chamber, its `K_s` range, the alerts raised and cleared in it, and the
/// prediction and digging advice for the next shift.
#[utoipa::path(get, path = "/sites/{site}/report", tag = "dashboards",
    params(("site" = String, Path, description = "Site id"), ReportParams),
    responses(
        (status = 200, body = ShiftReport),
        (status = 404, description = "No such site", body = ErrorBody),
        (status = 422, description = "`shift` is missing or not an RFC 3339 time", body = ErrorBody),
    ))]
async fn get_report(
    State(app): State<AppState>,
    _: Authorized<Viewer>,
    Path(site): Path<SiteId>,
    Query(params): Query<ReportParams>,
) -> Result<Json<ShiftReport>, AppError> {
    // Read as text, so a missing or malformed time is a 422 naming it.
    let text = params
        .shift
        .ok_or_else(|| AppError::invalid("shift", "is required: the start of the shift"))?;
    let start = DateTime::parse_from_rfc3339(&text).map_err(|e| {
        AppError::invalid(
            "shift",
            format!("must be an RFC 3339 time with its offset: {e}"),
        )
    })?;
    Ok(Json(app.service.shift_report(&site, start).await?))
}
