//! `GET /sites/{site}/report`: the shift report's data, for the printable page
//! at `/sites/{site}/report` (API.md, "Dashboards").

use axum::Json;
use axum::extract::{Path, Query, State};
use axum::http::header::{ACCEPT, ACCEPT_LANGUAGE, CONTENT_DISPOSITION, CONTENT_TYPE};
use axum::http::{HeaderMap, HeaderValue};
use axum::response::{IntoResponse, Response};
use chrono::{DateTime, NaiveDate};
use serde::Deserialize;
use utoipa::IntoParams;
use utoipa_axum::router::OpenApiRouter;
use utoipa_axum::routes;

use crate::AppState;
use crate::error::{AppError, ErrorBody};
use crate::extract::{Authorized, Viewer};
use crate::i18n;
use caisson_domain::daily_sheet as daily;
use caisson_domain::report::ShiftReport;
use caisson_domain::site::SiteId;

pub fn router() -> OpenApiRouter<AppState> {
    OpenApiRouter::new()
        .routes(routes!(get_report))
        .routes(routes!(get_daily_report))
}

#[derive(Debug, Deserialize, IntoParams)]
#[into_params(parameter_in = Query)]
pub struct DailyParams {
    /// The day, `YYYY-MM-DD`, of the duty's `utc_offset` (UTC without a duty).
    pub date: Option<String>,
    /// `xlsx` for the workbook; else as `Accept` asks, HTML by default.
    pub format: Option<String>,
    /// `en` or `zh-CN`; else from `Accept-Language`.
    pub lang: Option<String>,
}

const XLSX: &str = "application/vnd.openxmlformats-officedocument.spreadsheetml.sheet";

/// The daily report: the day's readings with the change since the one before and
/// over the day, the alarm values and the state of each kind, the day's alerts,
/// the forecast, observer and checker; a printable page or an XLSX workbook.
#[utoipa::path(get, path = "/sites/{site}/daily-report", tag = "dashboards",
    params(("site" = String, Path, description = "Site id"), DailyParams),
    responses(
        (status = 200, description = "The printable page, or (`format=xlsx`) the XLSX workbook", content_type = "text/html"),
        (status = 404, description = "No such site", body = ErrorBody),
        (status = 422, description = "`date`, `format` or `lang` not one the report knows", body = ErrorBody),
    ))]
async fn get_daily_report(
    State(app): State<AppState>,
    _: Authorized<Viewer>,
    Path(site): Path<SiteId>,
    Query(params): Query<DailyParams>,
    headers: HeaderMap,
) -> Result<Response, AppError> {
    let text = params
        .date
        .ok_or_else(|| AppError::invalid("date", "is required: YYYY-MM-DD"))?;
    let date = NaiveDate::parse_from_str(&text, "%Y-%m-%d")
        .map_err(|e| AppError::invalid("date", format!("must be YYYY-MM-DD: {e}")))?;
    let header = |name| {
        headers
            .get(name)
            .and_then(|v: &HeaderValue| v.to_str().ok())
    };
    let lang = i18n::negotiate(params.lang.as_deref(), header(ACCEPT_LANGUAGE))?;
    let workbook = match params.format.as_deref() {
        Some("xlsx") => true,
        Some("html") => false,
        Some(_) => return Err(AppError::invalid("format", "must be html or xlsx")),
        None => header(ACCEPT).is_some_and(|a| a.contains(XLSX)),
    };
    let report = app.service.daily_report(&site, date).await?;
    Ok(if workbook {
        let bytes = daily::xlsx(&report, lang)
            .map_err(|e| AppError::Internal(anyhow::anyhow!("the workbook: {e}")))?;
        let name = format!(
            "attachment; filename=\"{}-{}.xlsx\"",
            report.site, report.date
        );
        (
            [
                (CONTENT_TYPE, XLSX.to_string()),
                (CONTENT_DISPOSITION, name),
            ],
            bytes,
        )
            .into_response()
    } else {
        (
            [(CONTENT_TYPE, "text/html; charset=utf-8".to_string())],
            daily::html(&report, lang),
        )
            .into_response()
    })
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
