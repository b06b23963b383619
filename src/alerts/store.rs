//! Open alert states and the outbox. A transition becomes, in the caller's
//! transaction, an alert row (raised or cleared), an event holding the exact
//! payload, and one pending delivery per webhook of the site that wants its kind,
//! so that an event is on disk exactly when the reading that caused it is.

use chrono::{DateTime, FixedOffset};
use serde::{Deserialize, Serialize};
use sqlx::SqliteConnection;
use utoipa::ToSchema;

use super::{
    AlertKind, Change, Measure, Transition, prediction_measures, stale_measure, transitions,
};
use crate::db;
use crate::error::AppError;
use crate::predict::Prediction;
use crate::routes::sites::Site;

/// The webhook payload (API.md, "Alert webhooks"), with `alert_id` and `message`
/// added after the fields the contract fixes.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct AlertEvent {
    /// Also the `webhook-id` header, the same on every retry.
    pub id: String,
    #[serde(rename = "type")]
    pub change: Change,
    pub site: String,
    pub kind: AlertKind,
    /// `K_s`, the gain (m), the level difference (m) or the hours since the latest
    /// reading; `null` when not finite.
    pub value: f64,
    pub limit: f64,
    /// The latest reading when it happened.
    pub reading_id: Option<i64>,
    pub at: DateTime<FixedOffset>,
    pub alert_id: i64,
    pub message: String,
}

/// The site's latest reading by `taken_at`: its id and when it was taken.
pub async fn latest_reading(
    conn: &mut SqliteConnection,
    site_id: &str,
) -> Result<Option<(i64, DateTime<FixedOffset>)>, AppError> {
    let row: Option<(i64, String)> = sqlx::query_as(
        "SELECT id, taken_at FROM readings WHERE site_id = ?
         ORDER BY taken_at_us DESC, id DESC LIMIT 1",
    )
    .bind(site_id)
    .fetch_optional(conn)
    .await?;
    row.map(|(id, taken_at)| Ok((id, db::parse_time(&taken_at)?)))
        .transpose()
}

fn hours_since(t: DateTime<FixedOffset>, now: DateTime<FixedOffset>) -> f64 {
    (now - t).as_seconds_f64() / 3600.0
}

/// Evaluates every kind against a prediction just stored and the age of the
/// reading it starts from (taken at `taken_at`); answers how many events it queued.
pub async fn after_prediction(
    conn: &mut SqliteConnection,
    site: &Site,
    prediction: &Prediction,
    taken_at: DateTime<FixedOffset>,
) -> Result<usize, AppError> {
    let limits = &site.config.alerts;
    let [ks, sudden, tilt] = prediction_measures(
        limits,
        &prediction.current,
        &prediction.simulation.trajectory,
        &prediction.simulation.warnings,
    );
    let now = db::now();
    let stale = stale_measure(limits, hours_since(taken_at, now));
    apply(
        conn,
        &site.id,
        Some(prediction.reading_id),
        &[ks, sudden, tilt, stale],
        now,
    )
    .await
}

/// Evaluates `stale` for a site by the clock alone; answers how many events it queued.
pub async fn check_stale(conn: &mut SqliteConnection, site: &Site) -> Result<usize, AppError> {
    // A site that never had a reading is not being sunk yet, so it cannot fall silent.
    let Some((reading_id, taken_at)) = latest_reading(conn, &site.id).await? else {
        return Ok(0);
    };
    let now = db::now();
    let stale = stale_measure(&site.config.alerts, hours_since(taken_at, now));
    apply(conn, &site.id, Some(reading_id), &[stale], now).await
}

async fn apply(
    conn: &mut SqliteConnection,
    site_id: &str,
    reading_id: Option<i64>,
    measures: &[Measure],
    now: DateTime<FixedOffset>,
) -> Result<usize, AppError> {
    let open: Vec<String> =
        sqlx::query_scalar("SELECT kind FROM alerts WHERE site_id = ? AND cleared_at IS NULL")
            .bind(site_id)
            .fetch_all(&mut *conn)
            .await?;
    let open = open
        .iter()
        .map(|k| k.parse())
        .collect::<anyhow::Result<Vec<AlertKind>>>()?;
    let changes = transitions(&open, measures);
    for t in &changes {
        record(conn, site_id, reading_id, t, now).await?;
    }
    Ok(changes.len())
}

async fn record(
    conn: &mut SqliteConnection,
    site_id: &str,
    reading_id: Option<i64>,
    t: &Transition,
    now: DateTime<FixedOffset>,
) -> Result<(), AppError> {
    let Measure { kind, value, limit } = t.measure;
    let message = t.message();
    let at = db::time_text(&now);
    let alert_id: i64 = match t.change {
        Change::Raised => {
            sqlx::query_scalar(
                "INSERT INTO alerts (site_id, kind, alert_limit, raised_at, raised_value,
                                     raised_reading_id, message)
                 VALUES (?, ?, ?, ?, ?, ?, ?) RETURNING id",
            )
            .bind(site_id)
            .bind(kind.as_str())
            .bind(limit)
            .bind(&at)
            .bind(value)
            .bind(reading_id)
            .bind(&message)
            .fetch_one(&mut *conn)
            .await?
        }
        Change::Cleared => {
            sqlx::query_scalar(
                "UPDATE alerts SET cleared_at = ?, cleared_value = ?, cleared_reading_id = ?
                 WHERE site_id = ? AND kind = ? AND cleared_at IS NULL RETURNING id",
            )
            .bind(&at)
            .bind(value)
            .bind(reading_id)
            .bind(site_id)
            .bind(kind.as_str())
            .fetch_one(&mut *conn)
            .await?
        }
    };
    let event = AlertEvent {
        id: format!("evt_{}", uuid::Uuid::new_v4().simple()),
        change: t.change,
        site: site_id.to_string(),
        kind,
        value,
        limit,
        reading_id,
        at: now,
        alert_id,
        message,
    };
    sqlx::query(
        "INSERT INTO events (id, site_id, alert_id, type, kind, body, created_at)
         VALUES (?, ?, ?, ?, ?, ?, ?)",
    )
    .bind(&event.id)
    .bind(site_id)
    .bind(alert_id)
    .bind(t.change.as_str())
    .bind(kind.as_str())
    .bind(serde_json::to_string(&event)?)
    .bind(&at)
    .execute(&mut *conn)
    .await?;
    sqlx::query(
        "INSERT INTO deliveries (event_id, webhook_id, status, next_attempt_us, created_at)
         SELECT ?1, id, 'pending', ?2, ?3 FROM webhooks
         WHERE site_id = ?4 AND deleted_at IS NULL
           AND (kinds IS NULL OR ?5 IN (SELECT value FROM json_each(kinds)))",
    )
    .bind(&event.id)
    .bind(now.timestamp_micros())
    .bind(&at)
    .bind(site_id)
    .bind(kind.as_str())
    .execute(&mut *conn)
    .await?;
    tracing::info!(site = site_id, %kind, event = %event.id, "{}", event.message);
    Ok(())
}
