//! Survey readings: posted, listed (JSON or CSV) and read.

use axum::Json;
use axum::extract::{Path, Query, State};
use axum::http::{HeaderMap, StatusCode, header};
use axum::response::{IntoResponse, Response};
use serde::{Deserialize, Serialize};
use utoipa::{IntoParams, ToSchema};
use utoipa_axum::router::OpenApiRouter;
use utoipa_axum::routes;

use crate::AppState;
use crate::error::{AppError, ErrorBody};
use crate::export::{Encoding, json_rows, paged};
use crate::extract::{Authorized, JsonBody, JsonOrCsv, Surveyor, Viewer};
use crate::readings_csv::{csv_header, csv_rows, import_rows};
use caisson_domain::reading::{
    Imported, NewReading, Reading, ReadingsPage, Recorded, VoidRequest, Voided,
};
use caisson_domain::site::SiteId;
use caisson_service::PAGE;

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
    #[param(format = Int64, maximum = 4294967295_u64)]
    pub limit: Option<u32>,
    /// Only readings after the one with this id, in `taken_at` order.
    pub after: Option<i64>,
    /// Only the latest this many, still oldest first (not with `limit`): what the
    /// site page lists.
    #[param(format = Int64, maximum = 4294967295_u64)]
    pub last: Option<u32>,
}

/// What a post of readings answers: one reading (JSON) or a whole file (CSV).
#[derive(Serialize, ToSchema)]
#[serde(untagged)]
pub enum Posted {
    Recorded(Box<Recorded>),
    Imported(Box<Imported>),
}

/// A reading (JSON): stored with the prediction it leads to, in one transaction;
/// a 201 means both are on disk, and a retried `client_id` answers 200 with what is
/// stored. A file (`Content-Type: text/csv`, the export's header): every row stored,
/// or none; rows whose `client_id` is stored already are skipped; a row with a
/// `void_reason` is stored void; a refusal names the row as a spreadsheet numbers
/// it (`row 17: depth_m`, the header is row 1).
#[utoipa::path(post, path = "/sites/{site}/readings", tag = "readings",
    params(("site" = String, Path, description = "Site id")),
    request_body(content(
        (NewReading = "application/json"),
        (String = "text/csv"))),
    responses(
        (status = 201, description = "Stored: the reading with the new prediction (JSON), or how many rows were imported and skipped, with the prediction (CSV)", body = Posted),
        (status = 200, description = "This client_id was stored before with this reading: nothing new is stored", body = Recorded),
        (status = 400, description = "Malformed JSON", body = ErrorBody),
        (status = 404, body = ErrorBody),
        (status = 409, description = "`client_id_reused`: this client_id is stored with another reading", body = ErrorBody),
        (status = 422, description = "A rule is broken; `field` names it", body = ErrorBody),
    ))]
async fn post_reading(
    State(app): State<AppState>,
    auth: Authorized<Surveyor>,
    Path(site): Path<SiteId>,
    body: JsonOrCsv<NewReading>,
) -> Result<(StatusCode, Json<Posted>), AppError> {
    match body {
        JsonOrCsv::Json(input) => {
            let (recorded, created) = app.service.record_reading(&site, input, auth.by()).await?;
            let status = if created {
                StatusCode::CREATED
            } else {
                StatusCode::OK
            };
            Ok((status, Json(Posted::Recorded(Box::new(recorded)))))
        }
        JsonOrCsv::Csv(file) => {
            let rows = import_rows(file, app.import_limit_bytes).await?;
            let imported = app
                .service
                .import_readings(&site, rows, auth.by(), auth.caller().user.as_ref())
                .await?;
            Ok((
                StatusCode::CREATED,
                Json(Posted::Imported(Box::new(imported))),
            ))
        }
    }
}

/// All readings, void ones too, oldest first by `taken_at`, as JSON or, for
/// `Accept: text/csv`, as CSV with one `<chamber>_excavated_m3` column per chamber
/// (empty where a reading left the chamber out) and a `void_reason` column; a text
/// cell that begins with `=`, `+`, `-`, `@`, a tab or a carriage return is written
/// with a leading `'`, so that a spreadsheet does not run it.
#[utoipa::path(get, path = "/sites/{site}/readings", tag = "readings",
    params(("site" = String, Path, description = "Site id"), Page),
    responses(
        (status = 200, content(
            (Vec<Reading> = "application/json"),
            (String = "text/csv"))),
        (status = 404, body = ErrorBody),
        (status = 422, description = "`after` names no reading of this site, or `limit` and `last` are both given", body = ErrorBody),
    ))]
async fn list_readings(
    State(app): State<AppState>,
    _: Authorized<Viewer>,
    Path(site): Path<SiteId>,
    Query(page): Query<Page>,
    headers: HeaderMap,
) -> Result<Response, AppError> {
    let wants_csv = headers
        .get(header::ACCEPT)
        .and_then(|v| v.to_str().ok())
        .is_some_and(|v| v.contains("text/csv"));
    // The latest `last` are one page as asked; the first `limit`, or all, are
    // streamed a page at a time.
    let first_page = match page.last {
        Some(_) => page.limit,
        None => Some(page.limit.map_or(PAGE, |l| l.min(PAGE))),
    };
    let asked = ReadingsPage {
        after: page.after,
        limit: first_page,
        last: page.last,
    };
    let (site, first) = app.service.readings(&site, asked).await?;
    let limit = match page.last {
        Some(_) => Some(first.len() as u32),
        None => page.limit,
    };
    let cursor = |r: &Reading| r.id;
    let (content_type, encoding) = if wants_csv {
        let chambers = app.service.chambers_ever(&site).await?;
        let encoding = Encoding {
            head: csv_header(&chambers)?,
            tail: Vec::new(),
            rows: Box::new(move |rows, _| csv_rows(&chambers, rows)),
            cursor,
        };
        ("text/csv; charset=utf-8", encoding)
    } else {
        let encoding = Encoding {
            head: b"[".to_vec(),
            tail: b"]".to_vec(),
            rows: Box::new(json_rows),
            cursor,
        };
        ("application/json", encoding)
    };
    let service = app.service.clone();
    let body = paged(first, limit, encoding, move |after, n| {
        let (service, site) = (service.clone(), site.id.clone());
        async move { service.readings_page(&site, after, n).await }
    });
    Ok(([(header::CONTENT_TYPE, content_type)], body).into_response())
}

#[utoipa::path(get, path = "/sites/{site}/readings/{id}", tag = "readings",
    params(("site" = String, Path, description = "Site id"),
           ("id" = i64, Path, description = "Reading id")),
    responses((status = 200, body = Reading), (status = 404, body = ErrorBody)))]
async fn get_reading(
    State(app): State<AppState>,
    _: Authorized<Viewer>,
    Path((site, id)): Path<(SiteId, i64)>,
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
    auth: Authorized<Surveyor>,
    Path((site, id)): Path<(SiteId, i64)>,
    JsonBody(input): JsonBody<VoidRequest>,
) -> Result<Json<Voided>, AppError> {
    Ok(Json(
        app.service
            .void_reading(&site, id, input, auth.caller())
            .await?,
    ))
}
