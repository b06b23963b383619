//! `GET /sites/{site}/alerts`: what is open now and what was lately.

use axum::Json;
use axum::extract::{Path, Query, State};
use serde::Deserialize;
use utoipa::IntoParams;
use utoipa_axum::router::OpenApiRouter;
use utoipa_axum::routes;

use crate::domain::alert::Alerts;
use crate::http::AppState;
use crate::http::error::{AppError, ErrorBody};
use crate::http::extract::{Authorized, Viewer};

pub fn router() -> OpenApiRouter<AppState> {
    OpenApiRouter::new().routes(routes!(list_alerts))
}

#[derive(Debug, Deserialize, IntoParams)]
#[into_params(parameter_in = Query)]
pub struct RecentParams {
    /// How many cleared alerts to list (50 unless given, at most 1000).
    #[param(format = Int64, maximum = 4294967295_u64)]
    pub limit: Option<u32>,
}

/// Open alert states and the latest cleared ones.
#[utoipa::path(get, path = "/sites/{site}/alerts", tag = "alerts",
    params(("site" = String, Path, description = "Site id"), RecentParams),
    responses((status = 200, body = Alerts), (status = 404, body = ErrorBody)))]
async fn list_alerts(
    State(app): State<AppState>,
    _: Authorized<Viewer>,
    Path(site): Path<String>,
    Query(params): Query<RecentParams>,
) -> Result<Json<Alerts>, AppError> {
    Ok(Json(app.service.alerts(&site, params.limit).await?))
}
