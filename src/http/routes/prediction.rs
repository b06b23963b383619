//! The stored prediction, and the plan that overrides the default one.

use axum::Json;
use axum::extract::{Path, State};
use axum::http::header;
use axum::response::IntoResponse;
use utoipa_axum::router::OpenApiRouter;
use utoipa_axum::routes;

use crate::domain::prediction::Prediction;
use crate::http::AppState;
use crate::http::error::{AppError, ErrorBody};
use crate::http::extract::{Authorized, Engineer, JsonBody, Viewer};
use crate::model::Plan;

pub fn router() -> OpenApiRouter<AppState> {
    OpenApiRouter::new()
        .routes(routes!(get_prediction))
        .routes(routes!(put_plan))
}

/// The prediction from the latest reading, as stored: polling computes nothing.
#[utoipa::path(get, path = "/sites/{site}/prediction", tag = "predictions",
    params(("site" = String, Path, description = "Site id")),
    responses(
        (status = 200, body = Prediction),
        (status = 404, description = "No such site, or no reading yet", body = ErrorBody),
    ))]
async fn get_prediction(
    State(app): State<AppState>,
    _: Authorized<Viewer>,
    Path(site): Path<String>,
) -> Result<impl IntoResponse, AppError> {
    let body = app.service.prediction_json(&site).await?;
    Ok(([(header::CONTENT_TYPE, "application/json")], body))
}

/// Re-runs the model from the latest reading with this plan; it stands until the
/// next reading, which brings back the default plan.
#[utoipa::path(put, path = "/sites/{site}/plan", tag = "predictions",
    params(("site" = String, Path, description = "Site id")),
    request_body = Plan,
    responses(
        (status = 200, description = "The prediction with this plan", body = Prediction),
        (status = 404, body = ErrorBody),
        (status = 409, description = "No reading to predict from yet", body = ErrorBody),
        (status = 422, body = ErrorBody),
    ))]
async fn put_plan(
    State(app): State<AppState>,
    auth: Authorized<Engineer>,
    Path(site): Path<String>,
    JsonBody(plan): JsonBody<Plan>,
) -> Result<Json<Prediction>, AppError> {
    Ok(Json(app.service.set_plan(&site, plan, auth.by()).await?))
}
