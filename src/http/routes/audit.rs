//! Who did what on a site (API.md, "Readings that can be corrected, and who did what").

use axum::Json;
use axum::extract::{Path, Query, State};
use serde::Deserialize;
use utoipa::IntoParams;
use utoipa_axum::router::OpenApiRouter;
use utoipa_axum::routes;

use crate::domain::audit::AuditEntry;
use crate::http::AppState;
use crate::http::error::{AppError, ErrorBody};
use crate::http::extract::{Authorized, Viewer};

pub fn router() -> OpenApiRouter<AppState> {
    OpenApiRouter::new().routes(routes!(list_audit))
}

#[derive(Debug, Deserialize, IntoParams)]
#[into_params(parameter_in = Query)]
pub struct AuditPage {
    /// At most this many entries, the latest (all when absent).
    #[param(format = Int64, maximum = 4294967295_u64)]
    pub limit: Option<u32>,
}

/// Every write of the site, newest first: site created and revised, readings
/// recorded and voided, plans set, calibrations, webhooks; and the tokens created
/// and revoked, which act on every site.
#[utoipa::path(get, path = "/sites/{site}/audit", tag = "audit",
    params(("site" = String, Path, description = "Site id"), AuditPage),
    responses(
        (status = 200, body = Vec<AuditEntry>),
        (status = 404, body = ErrorBody),
    ))]
async fn list_audit(
    State(app): State<AppState>,
    _: Authorized<Viewer>,
    Path(site): Path<String>,
    Query(page): Query<AuditPage>,
) -> Result<Json<Vec<AuditEntry>>, AppError> {
    Ok(Json(app.service.audit(&site, page.limit).await?))
}
