//! Who did what on a site (API.md, "Readings that can be corrected, and who did what").

use axum::extract::{Path, Query, State};
use axum::http::header;
use axum::response::{IntoResponse, Response};
use serde::Deserialize;
use utoipa::IntoParams;
use utoipa_axum::router::OpenApiRouter;
use utoipa_axum::routes;

use crate::AppState;
use crate::error::{AppError, ErrorBody};
use crate::export::{Encoding, json_rows, paged};
use crate::extract::{Authorized, Viewer};
use caisson_domain::audit::AuditEntry;
use caisson_domain::site::SiteId;
use caisson_service::PAGE;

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
    Path(site): Path<SiteId>,
    Query(page): Query<AuditPage>,
) -> Result<Response, AppError> {
    let first_page = page.limit.unwrap_or(PAGE).min(PAGE);
    let first = app.service.audit_page(&site, None, first_page).await?;
    let encoding = Encoding {
        head: b"[".to_vec(),
        tail: b"]".to_vec(),
        rows: Box::new(|rows: &[(i64, AuditEntry)], first| {
            let entries: Vec<&AuditEntry> = rows.iter().map(|(_, e)| e).collect();
            json_rows(&entries, first)
        }),
        cursor: |(id, _)| *id,
    };
    let service = app.service.clone();
    let body = paged(first, page.limit, encoding, move |before, n| {
        let (service, site) = (service.clone(), site.clone());
        async move { service.audit_page(&site, before, n).await }
    });
    Ok(([(header::CONTENT_TYPE, "application/json")], body).into_response())
}
