//! What the automated feeds could not store for good (API.md, "Feeds").

use axum::Json;
use axum::extract::{Path, Query, State};
use serde::Deserialize;
use utoipa::IntoParams;
use utoipa_axum::router::OpenApiRouter;
use utoipa_axum::routes;

use crate::AppState;
use crate::error::{AppError, ErrorBody};
use crate::extract::{Authorized, Engineer};
use caisson_domain::feed::Rejected;
use caisson_domain::site::SiteId;

/// The most a page answers, and what it answers without `limit`.
const LATEST: u32 = 1000;

pub fn router() -> OpenApiRouter<AppState> {
    OpenApiRouter::new().routes(routes!(list_rejected))
}

#[derive(Debug, Deserialize, IntoParams)]
#[into_params(parameter_in = Query)]
pub struct RejectedPage {
    /// At most this many, the latest (1,000 when absent, and at most).
    #[param(format = Int64, maximum = 4294967295_u64)]
    pub limit: Option<u32>,
}

/// Messages (MQTT) and dropped files that could not be stored for good, newest
/// first: where each came from, the error a POST would have had, and its first
/// 4 KB.
#[utoipa::path(get, path = "/sites/{site}/rejected", tag = "feeds",
    params(("site" = String, Path, description = "Site id"), RejectedPage),
    responses(
        (status = 200, body = Vec<Rejected>),
        (status = 404, body = ErrorBody),
    ))]
async fn list_rejected(
    State(app): State<AppState>,
    _: Authorized<Engineer>,
    Path(site): Path<SiteId>,
    Query(page): Query<RejectedPage>,
) -> Result<Json<Vec<Rejected>>, AppError> {
    let limit = page.limit.unwrap_or(LATEST).min(LATEST);
    Ok(Json(app.service.rejected(&site, limit).await?))
}
