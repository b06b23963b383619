//! The stored prediction, and the plan that overrides the default one.

use axum::Json;
use axum::extract::{Path, State};
use axum::http::{HeaderMap, HeaderValue, StatusCode, header};
use axum::response::{IntoResponse, Response};
use headers::{ETag, HeaderMapExt, IfNoneMatch};
use utoipa_axum::router::OpenApiRouter;
use utoipa_axum::routes;

use crate::AppState;
use crate::error::{AppError, ErrorBody};
use crate::extract::{Authorized, Engineer, JsonBody, Viewer};
use caisson_domain::forecast::ForecastSkill;
use caisson_domain::prediction::Prediction;
use caisson_domain::site::SiteId;
use caisson_model::Plan;

pub fn router() -> OpenApiRouter<AppState> {
    OpenApiRouter::new()
        .routes(routes!(get_prediction))
        .routes(routes!(put_plan))
        .routes(routes!(get_forecast_skill))
}

/// How the site's forecasts of the next shift did against what the caisson did,
/// and against "the same as last shift": the latest 10 and 30 scored shifts and
/// all of them, and the latest 100 shifts one by one (newest first). Up to date as
/// of the latest reading.
#[utoipa::path(get, path = "/sites/{site}/forecast-skill", tag = "predictions",
    params(("site" = String, Path, description = "Site id")),
    responses(
        (status = 200, body = ForecastSkill),
        (status = 404, description = "No such site", body = ErrorBody),
    ))]
async fn get_forecast_skill(
    State(app): State<AppState>,
    _: Authorized<Viewer>,
    Path(site): Path<SiteId>,
) -> Result<Json<ForecastSkill>, AppError> {
    Ok(Json(app.service.forecast_skill(&site).await?))
}

/// The prediction from the latest reading, as stored: polling computes nothing.
/// A poll that sends the `ETag` it has as `If-None-Match` gets 304 with no body
/// until the prediction changes.
#[utoipa::path(get, path = "/sites/{site}/prediction", tag = "predictions",
    params(("site" = String, Path, description = "Site id"),
           ("If-None-Match" = Option<String>, Header,
            description = "The `ETag` of the prediction the dashboard has")),
    responses(
        (status = 200, body = Prediction, headers(
            ("ETag" = String, description = "Changes exactly when the prediction does"),
            ("Cache-Control" = String, description = "`no-cache`: revalidate every poll"))),
        (status = 304, description = "Unchanged since the `If-None-Match` tag", headers(
            ("ETag" = String, description = "The tag sent"))),
        (status = 404, description = "No such site, or no reading yet", body = ErrorBody),
    ))]
async fn get_prediction(
    State(app): State<AppState>,
    _: Authorized<Viewer>,
    Path(site): Path<SiteId>,
    request: HeaderMap,
) -> Result<Response, AppError> {
    let polled = app.service.prediction_json(&site).await?;
    let tag: ETag = polled
        .etag
        .parse()
        .map_err(|_| anyhow::anyhow!("a prediction's entity tag is not a valid one"))?;
    let unchanged = request
        .typed_get::<IfNoneMatch>()
        .is_some_and(|sent| !sent.precondition_passes(&tag));
    let mut response = if unchanged {
        StatusCode::NOT_MODIFIED.into_response()
    } else {
        ([(header::CONTENT_TYPE, "application/json")], polled.body).into_response()
    };
    let headers = response.headers_mut();
    headers.typed_insert(tag);
    headers.insert(header::CACHE_CONTROL, HeaderValue::from_static("no-cache"));
    Ok(response)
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
    Path(site): Path<SiteId>,
    JsonBody(plan): JsonBody<Plan>,
) -> Result<Json<Prediction>, AppError> {
    Ok(Json(app.service.set_plan(&site, plan, auth.by()).await?))
}
