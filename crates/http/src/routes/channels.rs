//! Alert channels per site (admin): chat robots and an SMS gateway beside webhooks.

use axum::Json;
use axum::extract::{Path, State};
use axum::http::StatusCode;
use utoipa_axum::router::OpenApiRouter;
use utoipa_axum::routes;

use crate::AppState;
use crate::error::{AppError, ErrorBody};
use crate::extract::{Admin, Authorized, Engineer, JsonBody, Viewer};
use caisson_domain::channel::{Channel, NewChannel};
use caisson_domain::duty::Duty;
use caisson_domain::site::SiteId;

pub fn router() -> OpenApiRouter<AppState> {
    OpenApiRouter::new()
        .routes(routes!(create_channel, list_channels))
        .routes(routes!(delete_channel))
        .routes(routes!(put_duty, get_duty))
}

/// Who is on each shift: events and reminders go to the people of the shift in
/// force, and a red alert left unacknowledged also to the next shift's.
#[utoipa::path(put, path = "/sites/{site}/duty", tag = "webhooks",
    params(("site" = String, Path, description = "Site id")),
    request_body = Duty,
    responses(
        (status = 200, description = "Stored", body = Duty),
        (status = 400, description = "Malformed JSON", body = ErrorBody),
        (status = 404, body = ErrorBody),
        (status = 422, description = "A bad shift, time or offset; `field` names it", body = ErrorBody),
    ))]
async fn put_duty(
    State(app): State<AppState>,
    auth: Authorized<Engineer>,
    Path(site): Path<SiteId>,
    JsonBody(duty): JsonBody<Duty>,
) -> Result<Json<Duty>, AppError> {
    Ok(Json(app.service.put_duty(&site, duty, auth.by()).await?))
}

#[utoipa::path(get, path = "/sites/{site}/duty", tag = "webhooks",
    params(("site" = String, Path, description = "Site id")),
    responses((status = 200, body = Duty), (status = 404, description = "No such site, or no duty set", body = ErrorBody)))]
async fn get_duty(
    State(app): State<AppState>,
    _: Authorized<Viewer>,
    Path(site): Path<SiteId>,
) -> Result<Json<Duty>, AppError> {
    Ok(Json(app.service.duty(&site).await?))
}

/// Registers a channel: from now on it gets the site's alert events (of its
/// `kinds` and `levels`) through the outbox, as a webhook does; its deliveries are
/// in `…/deliveries`. Its secret is never answered.
#[utoipa::path(post, path = "/sites/{site}/channels", tag = "webhooks",
    params(("site" = String, Path, description = "Site id")),
    request_body = NewChannel,
    responses(
        (status = 201, description = "Registered", body = Channel),
        (status = 400, description = "Malformed JSON", body = ErrorBody),
        (status = 404, body = ErrorBody),
        (status = 422, description = "A bad URL, template, number or kind; `field` names it", body = ErrorBody),
    ))]
async fn create_channel(
    State(app): State<AppState>,
    auth: Authorized<Admin>,
    Path(site): Path<SiteId>,
    JsonBody(input): JsonBody<NewChannel>,
) -> Result<(StatusCode, Json<Channel>), AppError> {
    let channel = app.service.create_channel(&site, input, auth.by()).await?;
    Ok((StatusCode::CREATED, Json(channel)))
}

#[utoipa::path(get, path = "/sites/{site}/channels", tag = "webhooks",
    params(("site" = String, Path, description = "Site id")),
    responses((status = 200, body = Vec<Channel>), (status = 404, body = ErrorBody)))]
async fn list_channels(
    State(app): State<AppState>,
    _: Authorized<Admin>,
    Path(site): Path<SiteId>,
) -> Result<Json<Vec<Channel>>, AppError> {
    Ok(Json(app.service.channels(&site).await?))
}

/// Deletes a channel; what was still to be delivered to it is cancelled.
#[utoipa::path(delete, path = "/sites/{site}/channels/{id}", tag = "webhooks",
    params(("site" = String, Path, description = "Site id"),
           ("id" = String, Path, description = "Channel id")),
    responses((status = 204, description = "Deleted"), (status = 404, body = ErrorBody)))]
async fn delete_channel(
    State(app): State<AppState>,
    auth: Authorized<Admin>,
    Path((site, id)): Path<(SiteId, String)>,
) -> Result<StatusCode, AppError> {
    app.service.delete_channel(&site, &id, auth.by()).await?;
    Ok(StatusCode::NO_CONTENT)
}
