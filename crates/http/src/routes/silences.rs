//! Silences per site: planned work during which alerts of some kinds are not sent.

use axum::Json;
use axum::extract::{Path, State};
use axum::http::StatusCode;
use utoipa_axum::router::OpenApiRouter;
use utoipa_axum::routes;

use crate::AppState;
use crate::error::{AppError, ErrorBody};
use crate::extract::{Authorized, Engineer, JsonBody, Viewer};
use caisson_domain::silence::{NewSilence, Silence};
use caisson_domain::site::SiteId;

pub fn router() -> OpenApiRouter<AppState> {
    OpenApiRouter::new()
        .routes(routes!(create_silence, list_silences))
        .routes(routes!(end_silence))
}

/// Silences alerts of some kinds (all when `kinds` is absent) until `until`: they
/// still open, clear and show, but their events are stored as `silenced`, not sent;
/// when it ends, each of its alerts still open is sent once as `alert.reminder`.
#[utoipa::path(post, path = "/sites/{site}/silences", tag = "alerts",
    params(("site" = String, Path, description = "Site id")),
    request_body = NewSilence,
    responses(
        (status = 201, description = "Set", body = Silence),
        (status = 404, body = ErrorBody),
        (status = 422, description = "`until` not ahead or more than 7 days ahead, an empty `kinds`, \
            or `reason` empty or over 500 characters; `field` names it", body = ErrorBody),
    ))]
async fn create_silence(
    State(app): State<AppState>,
    auth: Authorized<Engineer>,
    Path(site): Path<SiteId>,
    JsonBody(input): JsonBody<NewSilence>,
) -> Result<(StatusCode, Json<Silence>), AppError> {
    let silence = app
        .service
        .create_silence(&site, input, auth.caller())
        .await?;
    Ok((StatusCode::CREATED, Json(silence)))
}

/// The silences that hold now, the first to end first.
#[utoipa::path(get, path = "/sites/{site}/silences", tag = "alerts",
    params(("site" = String, Path, description = "Site id")),
    responses((status = 200, body = Vec<Silence>), (status = 404, body = ErrorBody)))]
async fn list_silences(
    State(app): State<AppState>,
    _: Authorized<Viewer>,
    Path(site): Path<SiteId>,
) -> Result<Json<Vec<Silence>>, AppError> {
    Ok(Json(app.service.silences(&site).await?))
}

/// Ends a silence early; each of its alerts still open is sent once as
/// `alert.reminder`.
#[utoipa::path(delete, path = "/sites/{site}/silences/{id}", tag = "alerts",
    params(("site" = String, Path, description = "Site id"),
           ("id" = String, Path, description = "Silence id")),
    responses(
        (status = 204, description = "Ended"),
        (status = 404, body = ErrorBody),
        (status = 409, description = "It has ended already", body = ErrorBody),
    ))]
async fn end_silence(
    State(app): State<AppState>,
    auth: Authorized<Engineer>,
    Path((site, id)): Path<(SiteId, String)>,
) -> Result<StatusCode, AppError> {
    app.service.end_silence(&site, &id, auth.by()).await?;
    Ok(StatusCode::NO_CONTENT)
}
