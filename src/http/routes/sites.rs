//! Sites and their config revisions.

use axum::Json;
use axum::extract::{Path, Query, State};
use axum::http::StatusCode;
use serde::Deserialize;
use utoipa::IntoParams;
use utoipa_axum::router::OpenApiRouter;
use utoipa_axum::routes;

use crate::domain::site::{Revision, Site};
use crate::http::AppState;
use crate::http::error::{AppError, ErrorBody};
use crate::http::extract::{Admin, Authorized, JsonBody, Viewer};
use crate::model::SiteConfig;

pub fn router() -> OpenApiRouter<AppState> {
    OpenApiRouter::new()
        .routes(routes!(create_site, list_sites))
        .routes(routes!(get_site, update_site))
        .routes(routes!(list_revisions))
}

#[derive(Debug, Deserialize, IntoParams)]
#[into_params(parameter_in = Query)]
pub struct NewSiteParams {
    /// The id to give the site; derived from its name when absent.
    pub id: Option<String>,
}

#[utoipa::path(post, path = "/sites", tag = "sites",
    params(NewSiteParams),
    request_body = SiteConfig,
    responses(
        (status = 201, description = "Created", body = Site),
        (status = 409, description = "The id is taken", body = ErrorBody),
        (status = 422, description = "A rule of the config is broken", body = ErrorBody),
    ))]
async fn create_site(
    State(app): State<AppState>,
    auth: Authorized<Admin>,
    Query(params): Query<NewSiteParams>,
    JsonBody(config): JsonBody<SiteConfig>,
) -> Result<(StatusCode, Json<Site>), AppError> {
    let site = app
        .service
        .create_site(params.id.as_deref(), config, auth.by())
        .await?;
    Ok((StatusCode::CREATED, Json(site)))
}

#[utoipa::path(get, path = "/sites", tag = "sites",
    responses((status = 200, body = Vec<Site>)))]
async fn list_sites(
    State(app): State<AppState>,
    auth: Authorized<Viewer>,
) -> Result<Json<Vec<Site>>, AppError> {
    Ok(Json(app.service.sites(auth.caller()).await?))
}

#[utoipa::path(get, path = "/sites/{site}", tag = "sites",
    params(("site" = String, Path, description = "Site id")),
    responses((status = 200, body = Site), (status = 404, body = ErrorBody)))]
async fn get_site(
    State(app): State<AppState>,
    _: Authorized<Viewer>,
    Path(site): Path<String>,
) -> Result<Json<Site>, AppError> {
    Ok(Json(app.service.site(&site).await?))
}

/// Replaces the config with a new revision and recomputes the stored prediction
/// with it (from the latest reading, with the default plan; chambers the new
/// config lacks are left out of the state).
#[utoipa::path(put, path = "/sites/{site}", tag = "sites",
    params(("site" = String, Path, description = "Site id")),
    request_body = SiteConfig,
    responses(
        (status = 200, description = "The site at its new revision", body = Site),
        (status = 404, body = ErrorBody),
        (status = 422, description = "A rule of the config is broken", body = ErrorBody),
    ))]
async fn update_site(
    State(app): State<AppState>,
    auth: Authorized<Admin>,
    Path(site): Path<String>,
    JsonBody(config): JsonBody<SiteConfig>,
) -> Result<Json<Site>, AppError> {
    Ok(Json(
        app.service.update_site(&site, config, auth.by()).await?,
    ))
}

#[utoipa::path(get, path = "/sites/{site}/revisions", tag = "sites",
    params(("site" = String, Path, description = "Site id")),
    responses((status = 200, description = "Every config the site had, oldest first", body = Vec<Revision>),
               (status = 404, body = ErrorBody)))]
async fn list_revisions(
    State(app): State<AppState>,
    _: Authorized<Viewer>,
    Path(site): Path<String>,
) -> Result<Json<Vec<Revision>>, AppError> {
    Ok(Json(app.service.revisions(&site).await?))
}
