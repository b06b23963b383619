//! The stored prediction, and the plan that overrides the default one.

use axum::Json;
use axum::body::Bytes;
use axum::extract::{Path, State};
use axum::http::header;
use axum::response::IntoResponse;
use utoipa_axum::router::OpenApiRouter;
use utoipa_axum::routes;

use crate::app::AppState;
use crate::auth::{Authorized, Engineer, Viewer};
use crate::cache::Lookup;
use crate::db;
use crate::error::{AppError, ErrorBody};
use crate::extract::JsonBody;
use crate::model::Plan;
use crate::model::validate::validate_plan;
use crate::predict::{self, Prediction};
use crate::routes::sites;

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
    let seen = match app.predictions.get(&site) {
        Lookup::Hit(body) => return Ok(([(header::CONTENT_TYPE, "application/json")], body)),
        Lookup::Miss(seen) => seen,
    };
    let mut conn = app.db.acquire().await?;
    let site = sites::load(&mut conn, &site).await?;
    let body = Bytes::from(
        predict::stored_json(&mut conn, &site.id)
            .await?
            .ok_or_else(|| {
                AppError::not_found(format!("prediction for {:?} (no reading yet)", site.id))
            })?,
    );
    app.predictions.fill(site.id, body.clone(), seen);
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
    _: Authorized<Engineer>,
    Path(site): Path<String>,
    JsonBody(plan): JsonBody<Plan>,
) -> Result<Json<Prediction>, AppError> {
    let id = site.clone();
    let prediction = app
        .write_site(&site, move |app| async move {
            let _turn = db::site_turn(&app.db, &id).await;
            let mut tx = db::begin_write(&app.db).await?;
            let site = sites::load(&mut tx, &id).await?;
            validate_plan(&site.config, &plan)?;
            let prediction = predict::refresh(&mut tx, &site, Some(plan))
                .await?
                .ok_or_else(|| AppError::Conflict("no reading to predict from yet".into()))?;
            tx.commit().await?;
            app.outbox.notify_one();
            Ok((prediction, None))
        })
        .await?;
    Ok(Json(prediction))
}
