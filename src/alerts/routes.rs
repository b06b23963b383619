//! `GET /sites/{site}/alerts`: what is open now and what was lately.

use axum::Json;
use axum::extract::{Path, Query, State};
use chrono::{DateTime, FixedOffset};
use serde::{Deserialize, Serialize};
use utoipa::{IntoParams, ToSchema};
use utoipa_axum::router::OpenApiRouter;
use utoipa_axum::routes;

use super::AlertKind;
use crate::app::AppState;
use crate::auth::{Authorized, Viewer};
use crate::db;
use crate::error::{AppError, ErrorBody};
use crate::routes::sites;

const DEFAULT_RECENT: u32 = 50;
const MAX_RECENT: u32 = 1000;

pub fn router() -> OpenApiRouter<AppState> {
    OpenApiRouter::new().routes(routes!(list_alerts))
}

/// One stay of a site in an alert state, from its raise to its clear.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct Alert {
    pub id: i64,
    pub kind: AlertKind,
    pub open: bool,
    pub limit: f64,
    pub raised_at: DateTime<FixedOffset>,
    /// `null` when not finite.
    pub raised_value: f64,
    pub raised_reading_id: Option<i64>,
    pub message: String,
    pub cleared_at: Option<DateTime<FixedOffset>>,
    pub cleared_value: Option<f64>,
    pub cleared_reading_id: Option<i64>,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct Alerts {
    /// Every state the site is in now, oldest first.
    pub open: Vec<Alert>,
    /// The latest cleared ones, newest first.
    pub recent: Vec<Alert>,
}

#[derive(Debug, Deserialize, IntoParams)]
#[into_params(parameter_in = Query)]
pub struct RecentParams {
    /// How many cleared alerts to list (50 unless given, at most 1000).
    pub limit: Option<u32>,
}

type AlertRow = (
    i64,
    String,
    f64,
    String,
    f64,
    Option<i64>,
    String,
    Option<String>,
    Option<f64>,
    Option<i64>,
);

/// A site's alerts (bound first), then `$tail`.
macro_rules! select_alerts {
    ($tail:literal) => {
        concat!(
            "SELECT id, kind, alert_limit, raised_at, raised_value, raised_reading_id, message,
                    cleared_at, cleared_value, cleared_reading_id
             FROM alerts WHERE site_id = ? AND ",
            $tail
        )
    };
}

fn alert_from_row(
    (
        id,
        kind,
        limit,
        raised_at,
        raised_value,
        raised_reading_id,
        message,
        cleared_at,
        cleared_value,
        cleared_reading_id,
    ): AlertRow,
) -> Result<Alert, AppError> {
    Ok(Alert {
        id,
        kind: kind.parse()?,
        open: cleared_at.is_none(),
        limit,
        raised_at: db::parse_time(&raised_at)?,
        raised_value,
        raised_reading_id,
        message,
        cleared_at: cleared_at.as_deref().map(db::parse_time).transpose()?,
        cleared_value,
        cleared_reading_id,
    })
}

/// Open alert states and the latest cleared ones.
#[utoipa::path(get, path = "/sites/{site}/alerts", tag = "alerts",
    params(("site" = String, Path, description = "Site id"), RecentParams),
    responses((status = 200, body = Alerts), (status = 404, body = ErrorBody)))]
async fn list_alerts(
    State(app): State<AppState>,
    _: Authorized<Viewer>,
    Path(site): Path<String>,
    Query(params): Query<RecentParams>,
) -> Result<Json<Alerts>, AppError> {
    let mut conn = app.db.acquire().await?;
    let site = sites::load(&mut conn, &site).await?;
    let rows: Vec<AlertRow> = sqlx::query_as(select_alerts!("cleared_at IS NULL ORDER BY id"))
        .bind(&site.id)
        .fetch_all(&mut *conn)
        .await?;
    let open = rows
        .into_iter()
        .map(alert_from_row)
        .collect::<Result<_, _>>()?;
    let rows: Vec<AlertRow> = sqlx::query_as(select_alerts!(
        "cleared_at IS NOT NULL ORDER BY id DESC LIMIT ?"
    ))
    .bind(&site.id)
    .bind(params.limit.unwrap_or(DEFAULT_RECENT).min(MAX_RECENT))
    .fetch_all(&mut *conn)
    .await?;
    let recent = rows
        .into_iter()
        .map(alert_from_row)
        .collect::<Result<_, _>>()?;
    Ok(Json(Alerts { open, recent }))
}
