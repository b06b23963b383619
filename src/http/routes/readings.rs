//! Survey readings: posted, listed (JSON or CSV) and read.

use axum::Json;
use axum::extract::{Path, Query, State};
use axum::http::{HeaderMap, StatusCode, header};
use axum::response::{IntoResponse, Response};
use serde::Deserialize;
use utoipa::IntoParams;
use utoipa_axum::router::OpenApiRouter;
use utoipa_axum::routes;

use crate::domain::reading::{NewReading, Reading, ReadingsPage, Recorded, VoidRequest, Voided};
use crate::domain::time::time_text;
use crate::http::AppState;
use crate::http::error::{AppError, ErrorBody};
use crate::http::extract::{Authorized, Engineer, JsonBody, Viewer};
use crate::model::SiteConfig;

pub fn router() -> OpenApiRouter<AppState> {
    OpenApiRouter::new()
        .routes(routes!(post_reading, list_readings))
        .routes(routes!(get_reading))
        .routes(routes!(void_reading))
}

#[derive(Debug, Deserialize, IntoParams)]
#[into_params(parameter_in = Query)]
pub struct Page {
    /// At most this many readings (all when absent).
    pub limit: Option<u32>,
    /// Only readings after the one with this id, in `taken_at` order.
    pub after: Option<i64>,
}

/// Stores the reading and the prediction it leads to, in one transaction: a 201
/// means both are on disk; a retried `client_id` answers 200 with what is stored.
#[utoipa::path(post, path = "/sites/{site}/readings", tag = "readings",
    params(("site" = String, Path, description = "Site id")),
    request_body = NewReading,
    responses(
        (status = 201, description = "Stored, with the new prediction", body = Recorded),
        (status = 200, description = "This client_id was stored before: nothing new is stored", body = Recorded),
        (status = 400, description = "Malformed JSON", body = ErrorBody),
        (status = 404, body = ErrorBody),
        (status = 422, description = "A rule is broken; `field` names it", body = ErrorBody),
    ))]
async fn post_reading(
    State(app): State<AppState>,
    auth: Authorized<Engineer>,
    Path(site): Path<String>,
    JsonBody(input): JsonBody<NewReading>,
) -> Result<(StatusCode, Json<Recorded>), AppError> {
    let (recorded, created) = app.service.record_reading(&site, input, auth.by()).await?;
    let status = if created {
        StatusCode::CREATED
    } else {
        StatusCode::OK
    };
    Ok((status, Json(recorded)))
}

/// All readings, oldest first by `taken_at`, as JSON or, for `Accept: text/csv`,
/// as CSV with one `<chamber>_excavated_m3` column per chamber (empty where a
/// reading left the chamber out).
#[utoipa::path(get, path = "/sites/{site}/readings", tag = "readings",
    params(("site" = String, Path, description = "Site id"), Page),
    responses(
        (status = 200, content(
            (Vec<Reading> = "application/json"),
            (String = "text/csv"))),
        (status = 404, body = ErrorBody),
        (status = 422, description = "`after` names no reading of this site", body = ErrorBody),
    ))]
async fn list_readings(
    State(app): State<AppState>,
    _: Authorized<Viewer>,
    Path(site): Path<String>,
    Query(page): Query<Page>,
    headers: HeaderMap,
) -> Result<Response, AppError> {
    let page = ReadingsPage {
        after: page.after,
        limit: page.limit,
    };
    let (site, readings) = app.service.readings(&site, page).await?;
    let wants_csv = headers
        .get(header::ACCEPT)
        .and_then(|v| v.to_str().ok())
        .is_some_and(|v| v.contains("text/csv"));
    if wants_csv {
        let body = to_csv(&site.config, &readings)?;
        Ok(([(header::CONTENT_TYPE, "text/csv; charset=utf-8")], body).into_response())
    } else {
        Ok(Json(readings).into_response())
    }
}

fn to_csv(site: &SiteConfig, readings: &[Reading]) -> Result<Vec<u8>, AppError> {
    // The config's chambers in its order, then any that only older revisions had.
    let mut chambers: Vec<&str> = site.chambers.iter().map(|c| c.id.as_str()).collect();
    let mut older: Vec<&str> = readings
        .iter()
        .flat_map(|r| r.chambers.iter().map(|c| c.id.as_str()))
        .filter(|id| !chambers.contains(id))
        .collect();
    older.sort_unstable();
    older.dedup();
    chambers.extend(older);

    let mut w = csv::Writer::from_writer(Vec::new());
    let mut header: Vec<String> = ["id", "taken_at", "depth_m", "tilt_ns_deg", "tilt_ew_deg"]
        .map(String::from)
        .to_vec();
    header.extend(chambers.iter().map(|c| format!("{c}_excavated_m3")));
    header.extend(["client_id", "note", "received_at", "site_revision"].map(String::from));
    w.write_record(&header).map_err(anyhow::Error::from)?;
    for r in readings {
        let mut row = vec![
            r.id.to_string(),
            time_text(&r.taken_at),
            r.depth_m.to_string(),
            r.tilt_ns_deg.to_string(),
            r.tilt_ew_deg.to_string(),
        ];
        row.extend(chambers.iter().map(|id| {
            r.chambers
                .iter()
                .find(|c| c.id == *id)
                .map(|c| c.excavated_m3.to_string())
                .unwrap_or_default()
        }));
        row.extend([
            r.client_id.clone().unwrap_or_default(),
            r.note.clone().unwrap_or_default(),
            time_text(&r.received_at),
            r.site_revision.to_string(),
        ]);
        w.write_record(&row).map_err(anyhow::Error::from)?;
    }
    w.into_inner()
        .map_err(|e| AppError::Internal(anyhow::anyhow!("{e}")))
}

#[utoipa::path(get, path = "/sites/{site}/readings/{id}", tag = "readings",
    params(("site" = String, Path, description = "Site id"),
           ("id" = i64, Path, description = "Reading id")),
    responses((status = 200, body = Reading), (status = 404, body = ErrorBody)))]
async fn get_reading(
    State(app): State<AppState>,
    _: Authorized<Viewer>,
    Path((site, id)): Path<(String, i64)>,
) -> Result<Json<Reading>, AppError> {
    Ok(Json(app.service.reading(&site, id).await?))
}

/// Voids a reading with a reason: it stays listed, with its `void`, but counts for
/// nothing, and the prediction and alerts become those of the latest reading that
/// is not void (`prediction` is null when none is left). A correction is a void
/// and a new reading.
#[utoipa::path(post, path = "/sites/{site}/readings/{id}/void", tag = "readings",
    params(("site" = String, Path, description = "Site id"),
           ("id" = i64, Path, description = "Reading id")),
    request_body = VoidRequest,
    responses(
        (status = 200, description = "Voided, with the site's prediction now", body = Voided),
        (status = 404, body = ErrorBody),
        (status = 409, description = "The reading is void already", body = ErrorBody),
        (status = 422, description = "`reason` is empty or over 500 characters", body = ErrorBody),
    ))]
async fn void_reading(
    State(app): State<AppState>,
    auth: Authorized<Engineer>,
    Path((site, id)): Path<(String, i64)>,
    JsonBody(input): JsonBody<VoidRequest>,
) -> Result<Json<Voided>, AppError> {
    Ok(Json(
        app.service
            .void_reading(&site, id, input, auth.by())
            .await?,
    ))
}
