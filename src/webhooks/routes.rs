//! Webhook endpoints per site (admin), and what was delivered to them (any role).

use axum::Json;
use axum::extract::{Path, Query, State};
use axum::http::StatusCode;
use chrono::{DateTime, FixedOffset};
use serde::{Deserialize, Serialize};
use utoipa::{IntoParams, ToSchema};
use utoipa_axum::router::OpenApiRouter;
use utoipa_axum::routes;

use super::DeliveryStatus;
use crate::alerts::{AlertKind, Change};
use crate::app::AppState;
use crate::auth::{Admin, Authorized, Viewer};
use crate::db;
use crate::error::{AppError, ErrorBody};
use crate::extract::JsonBody;
use crate::routes::sites;

const MAX_URL_CHARS: usize = 2048;
const MAX_SECRET_CHARS: usize = 1024;
const DEFAULT_DELIVERIES: u32 = 100;
const MAX_DELIVERIES: u32 = 1000;

pub fn router() -> OpenApiRouter<AppState> {
    OpenApiRouter::new()
        .routes(routes!(create_webhook, list_webhooks))
        .routes(routes!(delete_webhook))
        .routes(routes!(list_deliveries))
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct NewWebhook {
    /// `http` or `https`, without credentials in it.
    pub url: String,
    /// Keys the signature with its UTF-8 bytes, as given; never shown again.
    pub secret: String,
    /// Only these kinds are sent; all of them when absent.
    #[serde(default)]
    pub kinds: Option<Vec<AlertKind>>,
}

/// A registered webhook; its secret is not shown.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct Webhook {
    pub id: String,
    pub site: String,
    pub url: String,
    /// `null`: every kind.
    pub kinds: Option<Vec<AlertKind>>,
    pub created_at: DateTime<FixedOffset>,
}

fn validate(w: &NewWebhook) -> Result<(), AppError> {
    if w.url.chars().count() > MAX_URL_CHARS {
        return Err(AppError::invalid(
            "url",
            format!("must be at most {MAX_URL_CHARS} characters"),
        ));
    }
    let url = reqwest::Url::parse(&w.url)
        .map_err(|e| AppError::invalid("url", format!("is not a URL: {e}")))?;
    if !matches!(url.scheme(), "http" | "https") {
        return Err(AppError::invalid(
            "url",
            format!("must be http or https, not {}", url.scheme()),
        ));
    }
    if url.host().is_none() {
        return Err(AppError::invalid("url", "must name a host"));
    }
    // Credentials in a URL end up in logs and proxies; the signature is the credential.
    if !url.username().is_empty() || url.password().is_some() {
        return Err(AppError::invalid(
            "url",
            "must not carry a user name or password",
        ));
    }
    if w.secret.is_empty() || w.secret.chars().count() > MAX_SECRET_CHARS {
        return Err(AppError::invalid(
            "secret",
            format!("must be 1 to {MAX_SECRET_CHARS} characters"),
        ));
    }
    if w.kinds.as_ref().is_some_and(Vec::is_empty) {
        return Err(AppError::invalid(
            "kinds",
            "would send nothing; leave it out to send every kind",
        ));
    }
    Ok(())
}

type WebhookRow = (String, String, String, Option<String>, String);

fn webhook_from_row((id, site, url, kinds, created_at): WebhookRow) -> Result<Webhook, AppError> {
    Ok(Webhook {
        id,
        site,
        url,
        kinds: kinds.as_deref().map(serde_json::from_str).transpose()?,
        created_at: db::parse_time(&created_at)?,
    })
}

/// Registers a webhook: from now on it gets every raise and clear of the site
/// (of its `kinds`), signed with its secret.
#[utoipa::path(post, path = "/sites/{site}/webhooks", tag = "webhooks",
    params(("site" = String, Path, description = "Site id")),
    request_body = NewWebhook,
    responses(
        (status = 201, body = Webhook),
        (status = 400, description = "Malformed JSON", body = ErrorBody),
        (status = 404, body = ErrorBody),
        (status = 422, description = "A bad URL, secret or kind; `field` names it", body = ErrorBody),
    ))]
async fn create_webhook(
    State(app): State<AppState>,
    _: Authorized<Admin>,
    Path(site): Path<String>,
    JsonBody(input): JsonBody<NewWebhook>,
) -> Result<(StatusCode, Json<Webhook>), AppError> {
    validate(&input)?;
    let mut tx = db::begin_write(&app.db).await?;
    let site = sites::load(&mut tx, &site).await?;
    let mut kinds = input.kinds;
    if let Some(kinds) = &mut kinds {
        kinds.sort_unstable();
        kinds.dedup();
    }
    let webhook = Webhook {
        id: format!("wh_{}", uuid::Uuid::new_v4().simple()),
        site: site.id,
        url: input.url,
        kinds,
        created_at: db::now(),
    };
    sqlx::query(
        "INSERT INTO webhooks (id, site_id, url, secret, kinds, created_at)
         VALUES (?, ?, ?, ?, ?, ?)",
    )
    .bind(&webhook.id)
    .bind(&webhook.site)
    .bind(&webhook.url)
    .bind(&input.secret)
    .bind(
        webhook
            .kinds
            .as_ref()
            .map(serde_json::to_string)
            .transpose()?,
    )
    .bind(db::time_text(&webhook.created_at))
    .execute(&mut *tx)
    .await?;
    tx.commit().await?;
    tracing::info!(site = %webhook.site, webhook = %webhook.id, "webhook registered");
    Ok((StatusCode::CREATED, Json(webhook)))
}

#[utoipa::path(get, path = "/sites/{site}/webhooks", tag = "webhooks",
    params(("site" = String, Path, description = "Site id")),
    responses((status = 200, body = Vec<Webhook>), (status = 404, body = ErrorBody)))]
async fn list_webhooks(
    State(app): State<AppState>,
    _: Authorized<Admin>,
    Path(site): Path<String>,
) -> Result<Json<Vec<Webhook>>, AppError> {
    let mut conn = app.db.acquire().await?;
    let site = sites::load(&mut conn, &site).await?;
    let rows: Vec<WebhookRow> = sqlx::query_as(
        "SELECT id, site_id, url, kinds, created_at FROM webhooks
         WHERE site_id = ? AND deleted_at IS NULL ORDER BY created_at, id",
    )
    .bind(&site.id)
    .fetch_all(&mut *conn)
    .await?;
    Ok(Json(
        rows.into_iter()
            .map(webhook_from_row)
            .collect::<Result<_, _>>()?,
    ))
}

/// Deletes a webhook; what was still to be delivered to it is cancelled.
#[utoipa::path(delete, path = "/sites/{site}/webhooks/{id}", tag = "webhooks",
    params(("site" = String, Path, description = "Site id"),
           ("id" = String, Path, description = "Webhook id")),
    responses((status = 204, description = "Deleted"), (status = 404, body = ErrorBody)))]
async fn delete_webhook(
    State(app): State<AppState>,
    _: Authorized<Admin>,
    Path((site, id)): Path<(String, String)>,
) -> Result<StatusCode, AppError> {
    let mut tx = db::begin_write(&app.db).await?;
    let site = sites::load(&mut tx, &site).await?;
    let now = db::time_text(&db::now());
    let deleted = sqlx::query(
        "UPDATE webhooks SET deleted_at = ? WHERE id = ? AND site_id = ? AND deleted_at IS NULL",
    )
    .bind(&now)
    .bind(&id)
    .bind(&site.id)
    .execute(&mut *tx)
    .await?;
    if deleted.rows_affected() == 0 {
        return Err(AppError::not_found(format!("webhook {id:?}")));
    }
    sqlx::query(
        "UPDATE deliveries SET status = 'cancelled', finished_at = ?
         WHERE webhook_id = ? AND status = 'pending'",
    )
    .bind(&now)
    .bind(&id)
    .execute(&mut *tx)
    .await?;
    tx.commit().await?;
    tracing::info!(site = %site.id, webhook = %id, "webhook deleted");
    Ok(StatusCode::NO_CONTENT)
}

/// One event to one webhook, with every try.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct Delivery {
    pub id: i64,
    /// The payload's `id` and the `webhook-id` header.
    pub event_id: String,
    /// The webhook's id (its URL is for admins: `GET .../webhooks`).
    pub webhook_id: String,
    #[serde(rename = "type")]
    pub change: Change,
    pub kind: AlertKind,
    pub alert_id: i64,
    pub status: DeliveryStatus,
    pub created_at: DateTime<FixedOffset>,
    /// When pending: when it is tried next.
    pub next_attempt_at: Option<DateTime<FixedOffset>>,
    /// When it was delivered, failed for good, or cancelled.
    pub finished_at: Option<DateTime<FixedOffset>>,
    pub attempts: Vec<Attempt>,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct Attempt {
    /// 1 for the first try.
    pub attempt: i64,
    pub at: DateTime<FixedOffset>,
    pub duration_ms: i64,
    /// The receiver's status code, when it answered.
    pub status_code: Option<u16>,
    /// Why there was no answer (timeout, connection refused, …).
    pub error: Option<String>,
}

#[derive(Debug, Deserialize, IntoParams)]
#[into_params(parameter_in = Query)]
pub struct DeliveriesParams {
    /// How many deliveries, newest first (100 unless given, at most 1000).
    pub limit: Option<u32>,
}

#[derive(sqlx::FromRow)]
struct DeliveryRow {
    id: i64,
    event_id: String,
    webhook_id: String,
    change: String,
    kind: String,
    alert_id: i64,
    status: String,
    created_at: String,
    next_attempt_us: i64,
    finished_at: Option<String>,
    attempt: Option<i64>,
    started_at: Option<String>,
    duration_ms: Option<i64>,
    status_code: Option<u16>,
    error: Option<String>,
}

/// What was sent for the site's alerts, to which webhook, and how each try went.
#[utoipa::path(get, path = "/sites/{site}/deliveries", tag = "webhooks",
    params(("site" = String, Path, description = "Site id"), DeliveriesParams),
    responses((status = 200, description = "Newest first", body = Vec<Delivery>),
               (status = 404, body = ErrorBody)))]
async fn list_deliveries(
    State(app): State<AppState>,
    _: Authorized<Viewer>,
    Path(site): Path<String>,
    Query(params): Query<DeliveriesParams>,
) -> Result<Json<Vec<Delivery>>, AppError> {
    let mut conn = app.db.acquire().await?;
    let site = sites::load(&mut conn, &site).await?;
    let rows: Vec<DeliveryRow> = sqlx::query_as(
        "SELECT d.id, d.event_id, d.webhook_id, e.type AS change, e.kind, e.alert_id, d.status,
                d.created_at, d.next_attempt_us, d.finished_at,
                a.attempt, a.started_at, a.duration_ms, a.status_code, a.error
         FROM (SELECT d.* FROM deliveries d JOIN events e ON e.id = d.event_id
               WHERE e.site_id = ? ORDER BY d.id DESC LIMIT ?) d
         JOIN events e ON e.id = d.event_id
         LEFT JOIN delivery_attempts a ON a.delivery_id = d.id
         ORDER BY d.id DESC, a.attempt",
    )
    .bind(&site.id)
    .bind(
        params
            .limit
            .unwrap_or(DEFAULT_DELIVERIES)
            .min(MAX_DELIVERIES),
    )
    .fetch_all(&mut *conn)
    .await?;
    let mut out: Vec<Delivery> = Vec::new();
    for row in rows {
        if out.last().is_none_or(|d| d.id != row.id) {
            let status: DeliveryStatus = row.status.parse()?;
            out.push(Delivery {
                id: row.id,
                event_id: row.event_id,
                webhook_id: row.webhook_id,
                change: row.change.parse()?,
                kind: row.kind.parse()?,
                alert_id: row.alert_id,
                status,
                created_at: db::parse_time(&row.created_at)?,
                next_attempt_at: (status == DeliveryStatus::Pending)
                    .then(|| chrono::DateTime::from_timestamp_micros(row.next_attempt_us))
                    .flatten()
                    .map(|t| t.fixed_offset()),
                finished_at: row.finished_at.as_deref().map(db::parse_time).transpose()?,
                attempts: Vec::new(),
            });
        }
        if let (Some(attempt), Some(started_at), Some(delivery)) =
            (row.attempt, row.started_at, out.last_mut())
        {
            delivery.attempts.push(Attempt {
                attempt,
                at: db::parse_time(&started_at)?,
                duration_ms: row.duration_ms.unwrap_or(0),
                status_code: row.status_code,
                error: row.error,
            });
        }
    }
    Ok(Json(out))
}
