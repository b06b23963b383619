//! The rows of alarms: alerts, their deliveries to webhooks and channels, and
//! silences.

use chrono::DateTime;

use super::owner_of;
use crate::{StoreResult, parse_text, parse_time};
use caisson_domain::alert::{Acknowledgement, Alert};
use caisson_domain::secret::StoredSecret;
use caisson_domain::silence::Silence;
use caisson_domain::webhook::{Attempt, Delivery, DeliveryStatus, DueDelivery};

#[derive(sqlx::FromRow, serde::Deserialize)]
pub(crate) struct DeliveryRow {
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
    recipient: String,
    attempt: Option<i64>,
    started_at: Option<String>,
    duration_ms: Option<i64>,
    status_code: Option<i64>,
    error: Option<String>,
}

#[derive(sqlx::FromRow, serde::Deserialize)]
pub(crate) struct PendingRow {
    id: i64,
    webhook_id: String,
    attempts: i64,
    next_attempt_us: i64,
    event_id: String,
    event_type: String,
    body: String,
    url: String,
    secret: String,
    channel_settings: Option<String>,
    recipient: String,
}

/// Deliveries joined with their tries (newest delivery first, tries in order),
/// one delivery each.
pub(crate) fn delivered(rows: Vec<DeliveryRow>) -> StoreResult<Vec<Delivery>> {
    let mut out: Vec<Delivery> = Vec::new();
    for row in rows {
        if out.last().is_none_or(|d| d.id != row.id) {
            let status: DeliveryStatus = parse_text(&row.status)?;
            out.push(Delivery {
                id: row.id,
                event_id: row.event_id,
                webhook_id: row.webhook_id,
                change: parse_text(&row.change)?,
                kind: parse_text(&row.kind)?,
                alert_id: row.alert_id,
                status,
                created_at: parse_time(&row.created_at)?,
                next_attempt_at: (status == DeliveryStatus::Pending)
                    .then(|| DateTime::from_timestamp_micros(row.next_attempt_us))
                    .flatten()
                    .map(|t| t.fixed_offset()),
                finished_at: row.finished_at.as_deref().map(parse_time).transpose()?,
                recipient: Some(row.recipient).filter(|r| !r.is_empty()),
                attempts: Vec::new(),
            });
        }
        if let (Some(attempt), Some(started_at), Some(delivery)) =
            (row.attempt, row.started_at, out.last_mut())
        {
            delivery.attempts.push(Attempt {
                attempt,
                at: parse_time(&started_at)?,
                duration_ms: row.duration_ms.unwrap_or(0),
                status_code: row.status_code.and_then(|c| u16::try_from(c).ok()),
                error: row.error,
            });
        }
    }
    Ok(out)
}

impl From<PendingRow> for DueDelivery {
    fn from(r: PendingRow) -> Self {
        DueDelivery {
            id: r.id,
            webhook_id: r.webhook_id,
            attempts: r.attempts,
            next_attempt_us: r.next_attempt_us,
            event_id: r.event_id,
            event_type: r.event_type,
            body: r.body,
            url: r.url,
            secret: StoredSecret::new(r.secret),
            // A channel's settings that do not read back fail its tries, not the outbox.
            channel: r
                .channel_settings
                .map(|s| serde_json::from_str(&s).map_err(|e| e.to_string())),
            recipient: Some(r.recipient).filter(|r| !r.is_empty()),
        }
    }
}

#[derive(sqlx::FromRow, serde::Deserialize)]
pub(crate) struct AlertRow {
    id: i64,
    kind: String,
    level: String,
    alert_limit: f64,
    raised_at: String,
    raised_value: f64,
    raised_reading_id: Option<i64>,
    message: String,
    level_since: String,
    level_value: f64,
    level_reading_id: Option<i64>,
    acknowledged_at: Option<String>,
    acknowledged_by: Option<String>,
    acknowledged_comment: Option<String>,
    acknowledged_user_id: Option<String>,
    acknowledged_user_name: Option<String>,
    next_reminder_us: Option<i64>,
    cleared_at: Option<String>,
    cleared_value: Option<f64>,
    cleared_reading_id: Option<i64>,
}

/// A site's alerts (bound as `$1`, which SQLite reads too), then `$tail`.
macro_rules! select_alerts {
    ($tail:literal) => {
        concat!(
            "SELECT id, kind, level, alert_limit, raised_at, raised_value, raised_reading_id,
                    message, level_since, level_value, level_reading_id, acknowledged_at,
                    acknowledged_by, acknowledged_comment, acknowledged_user_id,
                    acknowledged_user_name, next_reminder_us,
                    cleared_at, cleared_value, cleared_reading_id
             FROM alerts WHERE site_id = $1 AND ",
            $tail
        )
    };
}
pub(crate) use select_alerts;

impl AlertRow {
    pub(crate) fn alert(self) -> StoreResult<Alert> {
        let acknowledged = match (self.acknowledged_at, self.acknowledged_by) {
            (Some(at), Some(by)) => Some(Acknowledgement {
                at: parse_time(&at)?,
                by,
                comment: self.acknowledged_comment.unwrap_or_default(),
                user: owner_of(self.acknowledged_user_id, self.acknowledged_user_name),
            }),
            _ => None,
        };
        Ok(Alert {
            id: self.id,
            kind: parse_text(&self.kind)?,
            open: self.cleared_at.is_none(),
            level: parse_text(&self.level)?,
            limit: self.alert_limit,
            raised_at: parse_time(&self.raised_at)?,
            raised_value: self.raised_value,
            raised_reading_id: self.raised_reading_id,
            message: self.message,
            level_since: parse_time(&self.level_since)?,
            level_value: self.level_value,
            level_reading_id: self.level_reading_id,
            acknowledged,
            next_reminder_at: self
                .next_reminder_us
                .and_then(DateTime::from_timestamp_micros)
                .map(|t| t.fixed_offset()),
            cleared_at: self.cleared_at.as_deref().map(parse_time).transpose()?,
            cleared_value: self.cleared_value,
            cleared_reading_id: self.cleared_reading_id,
        })
    }
}

#[derive(sqlx::FromRow, serde::Deserialize)]
pub(crate) struct SilenceRow {
    id: String,
    kinds: Option<String>,
    reason: String,
    created_by: String,
    created_at: String,
    until: String,
    ended_at: Option<String>,
    ended_by: Option<String>,
    created_user_id: Option<String>,
    created_user_name: Option<String>,
}

/// A site's silences (bound as `$1`), then `$tail`.
macro_rules! select_silences {
    ($tail:literal) => {
        concat!(
            "SELECT id, kinds, reason, created_by, created_at, until, ended_at, ended_by,
                    created_user_id, created_user_name
             FROM silences WHERE site_id = $1 AND ",
            $tail
        )
    };
}
pub(crate) use select_silences;

impl SilenceRow {
    pub(crate) fn silence(self) -> StoreResult<Silence> {
        Ok(Silence {
            id: self.id,
            until: parse_time(&self.until)?,
            kinds: self
                .kinds
                .as_deref()
                .map(serde_json::from_str)
                .transpose()?,
            reason: self.reason,
            by: self.created_by,
            user: owner_of(self.created_user_id, self.created_user_name),
            at: parse_time(&self.created_at)?,
            ended_at: self.ended_at.as_deref().map(parse_time).transpose()?,
            ended_by: self.ended_by,
        })
    }
}
