//! `GET /sites/{site}/alerts`: what is open now and what was lately; an alert
//! acknowledged.

use axum::Json;
use axum::extract::{Path, Query, State};
use serde::Deserialize;
use utoipa::IntoParams;
use utoipa_axum::router::OpenApiRouter;
use utoipa_axum::routes;

use crate::AppState;
use crate::error::{AppError, ErrorBody};
use crate::extract::{Authorized, Engineer, JsonBody, Viewer};
use caisson_domain::alert::{AckRequest, Alert, Alerts};
use caisson_domain::site::SiteId;

pub fn router() -> OpenApiRouter<AppState> {
    OpenApiRouter::new()
        .routes(routes!(list_alerts))
        .routes(routes!(acknowledge))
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
    Path(site): Path<SiteId>,
    Query(params): Query<RecentParams>,
) -> Result<Json<Alerts>, AppError> {
    Ok(Json(app.service.alerts(&site, params.limit).await?))
}

/// Acknowledges an open alert with a comment: who, when and what they said are
/// kept and shown, its reminders stop, and `alert.acknowledged` is sent. An
/// escalation to red clears it again.
#[utoipa::path(post, path = "/sites/{site}/alerts/{alert_id}/ack", tag = "alerts",
    params(("site" = String, Path, description = "Site id"),
           ("alert_id" = i64, Path, description = "Alert id")),
    request_body = AckRequest,
    responses(
        (status = 200, description = "Acknowledged", body = Alert),
        (status = 404, body = ErrorBody),
        (status = 409, description = "The alert has cleared", body = ErrorBody),
        (status = 422, description = "`comment` is empty or over 500 characters", body = ErrorBody),
    ))]
async fn acknowledge(
    State(app): State<AppState>,
    auth: Authorized<Engineer>,
    Path((site, alert_id)): Path<(SiteId, i64)>,
    JsonBody(input): JsonBody<AckRequest>,
) -> Result<Json<Alert>, AppError> {
    Ok(Json(
        app.service
            .acknowledge(&site, alert_id, input, auth.caller())
            .await?,
    ))
}
