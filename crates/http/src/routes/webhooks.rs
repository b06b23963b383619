//! Webhook endpoints per site (admin), and what was delivered to them (any role).

use axum::Json;
use axum::extract::{Path, Query, State};
use axum::http::StatusCode;
use serde::Deserialize;
use utoipa::IntoParams;
use utoipa_axum::router::OpenApiRouter;
use utoipa_axum::routes;

use crate::AppState;
use crate::error::{AppError, ErrorBody};
use crate::extract::{Admin, Authorized, JsonBody, Viewer};
use caisson_domain::site::SiteId;
use caisson_domain::webhook::{CreatedWebhook, Delivery, NewWebhook, Webhook};

pub fn router() -> OpenApiRouter<AppState> {
    OpenApiRouter::new()
        .routes(routes!(create_webhook, list_webhooks))
        .routes(routes!(delete_webhook))
        .routes(routes!(list_deliveries))
}

/// Registers a webhook: from now on it gets every raise and clear of the site
/// (of its `kinds`), signed with its secret, which the service makes when none is
/// given and shows only in this answer.
#[utoipa::path(post, path = "/sites/{site}/webhooks", tag = "webhooks",
    params(("site" = String, Path, description = "Site id")),
    request_body = NewWebhook,
    responses(
        (status = 201, description = "Registered; its secret is shown here only", body = CreatedWebhook),
        (status = 400, description = "Malformed JSON", body = ErrorBody),
        (status = 404, body = ErrorBody),
        (status = 422, description = "A bad URL, secret or kind; `field` names it", body = ErrorBody),
    ))]
async fn create_webhook(
    State(app): State<AppState>,
    auth: Authorized<Admin>,
    Path(site): Path<SiteId>,
    JsonBody(input): JsonBody<NewWebhook>,
) -> Result<(StatusCode, Json<CreatedWebhook>), AppError> {
    let webhook = app.service.create_webhook(&site, input, auth.by()).await?;
    Ok((StatusCode::CREATED, Json(webhook)))
}

#[utoipa::path(get, path = "/sites/{site}/webhooks", tag = "webhooks",
    params(("site" = String, Path, description = "Site id")),
    responses((status = 200, body = Vec<Webhook>), (status = 404, body = ErrorBody)))]
async fn list_webhooks(
    State(app): State<AppState>,
    _: Authorized<Admin>,
    Path(site): Path<SiteId>,
) -> Result<Json<Vec<Webhook>>, AppError> {
    Ok(Json(app.service.webhooks(&site).await?))
}

/// Deletes a webhook; what was still to be delivered to it is cancelled.
#[utoipa::path(delete, path = "/sites/{site}/webhooks/{id}", tag = "webhooks",
    params(("site" = String, Path, description = "Site id"),
           ("id" = String, Path, description = "Webhook id")),
    responses((status = 204, description = "Deleted"), (status = 404, body = ErrorBody)))]
async fn delete_webhook(
    State(app): State<AppState>,
    auth: Authorized<Admin>,
    Path((site, id)): Path<(SiteId, String)>,
) -> Result<StatusCode, AppError> {
    app.service.delete_webhook(&site, &id, auth.by()).await?;
    Ok(StatusCode::NO_CONTENT)
}

#[derive(Debug, Deserialize, IntoParams)]
#[into_params(parameter_in = Query)]
pub struct DeliveriesParams {
    /// How many deliveries, newest first (100 unless given, at most 1000).
    #[param(format = Int64, maximum = 4294967295_u64)]
    pub limit: Option<u32>,
}

/// What was sent for the site's alerts, to which webhook, and how each try went.
#[utoipa::path(get, path = "/sites/{site}/deliveries", tag = "webhooks",
    params(("site" = String, Path, description = "Site id"), DeliveriesParams),
    responses((status = 200, description = "Newest first", body = Vec<Delivery>),
               (status = 404, body = ErrorBody)))]
async fn list_deliveries(
    State(app): State<AppState>,
    _: Authorized<Viewer>,
    Path(site): Path<SiteId>,
    Query(params): Query<DeliveriesParams>,
) -> Result<Json<Vec<Delivery>>, AppError> {
    Ok(Json(app.service.deliveries(&site, params.limit).await?))
}
