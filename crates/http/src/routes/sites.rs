//! Sites and their config revisions.

use axum::Json;
use axum::extract::{Path, Query, State};
use axum::http::{HeaderMap, HeaderName, StatusCode, header};
use axum::response::IntoResponse;
use serde::Deserialize;
use utoipa::IntoParams;
use utoipa_axum::router::OpenApiRouter;
use utoipa_axum::routes;

use crate::AppState;
use crate::error::{AppError, ErrorBody};
use crate::extract::{Admin, Authorized, JsonBody, Viewer};
use caisson_domain::site::{Revision, Site, SiteId};
use caisson_model::SiteConfig;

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

/// The `ETag` of a site's revision, which `PUT`'s `If-Match` names.
fn revision_tag(site: &Site) -> [(HeaderName, String); 1] {
    [(header::ETAG, format!("\"r{}\"", site.revision))]
}

/// The revision an `If-Match` names: `None` without one or for `*`; a tag that
/// names no revision can match none (412).
fn expected_revision(headers: &HeaderMap) -> Result<Option<i64>, AppError> {
    let Some(value) = headers.get(header::IF_MATCH) else {
        return Ok(None);
    };
    let text = value.to_str().unwrap_or("").trim();
    if text == "*" {
        return Ok(None);
    }
    text.strip_prefix("\"r")
        .and_then(|t| t.strip_suffix('"'))
        .and_then(|n| n.parse().ok())
        .map(Some)
        .ok_or_else(|| {
            AppError::PreconditionFailed(format!(
                "If-Match {text:?} is not the ETag of a revision of this site"
            ))
        })
}

#[utoipa::path(get, path = "/sites/{site}", tag = "sites",
    params(("site" = String, Path, description = "Site id")),
    responses((status = 200, body = Site,
                 headers(("ETag" = String, description = "Of the site's revision, for `If-Match` on PUT"))),
               (status = 404, body = ErrorBody)))]
async fn get_site(
    State(app): State<AppState>,
    _: Authorized<Viewer>,
    Path(site): Path<SiteId>,
) -> Result<impl IntoResponse, AppError> {
    let site = app.service.site(&site).await?;
    Ok((revision_tag(&site), Json(site)))
}

/// Replaces the config with a new revision and recomputes the stored prediction
/// with it (from the latest reading, with the default plan; chambers the new
/// config lacks are left out of the state).
#[utoipa::path(put, path = "/sites/{site}", tag = "sites",
    params(("If-Match" = Option<String>, Header,
            description = "The `ETag` of the revision this change is made over"),
           ("site" = String, Path)),
    request_body = SiteConfig,
    responses(
        (status = 200, description = "The site at its new revision", body = Site,
         headers(("ETag" = String, description = "Of the new revision"))),
        (status = 404, body = ErrorBody),
        (status = 412, description = "`If-Match` names another revision than the current one", body = ErrorBody),
        (status = 422, description = "A rule of the config is broken", body = ErrorBody),
    ))]
async fn update_site(
    State(app): State<AppState>,
    auth: Authorized<Admin>,
    Path(site): Path<SiteId>,
    headers: HeaderMap,
    JsonBody(config): JsonBody<SiteConfig>,
) -> Result<impl IntoResponse, AppError> {
    let expected = expected_revision(&headers)?;
    let site = app
        .service
        .update_site(&site, config, auth.by(), expected)
        .await?;
    Ok((revision_tag(&site), Json(site)))
}

#[utoipa::path(get, path = "/sites/{site}/revisions", tag = "sites",
    params(("site" = String, Path, description = "Site id")),
    responses((status = 200, description = "Every config the site had, oldest first", body = Vec<Revision>),
               (status = 404, body = ErrorBody)))]
async fn list_revisions(
    State(app): State<AppState>,
    _: Authorized<Viewer>,
    Path(site): Path<SiteId>,
) -> Result<Json<Vec<Revision>>, AppError> {
    Ok(Json(app.service.revisions(&site).await?))
}
