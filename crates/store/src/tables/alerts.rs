//! `alerts`: one row per stay of a site in an alert state, from raise to clear,
//! with its level, acknowledgement and the time its next reminder is due.

use async_trait::async_trait;
use caisson_domain::site::SiteId;
use chrono::{DateTime, FixedOffset, TimeDelta};

use super::outbox;
use crate::parse_text;
use crate::rows::{AlertRow, select_alerts};
use crate::sql::{Conn, Sql, SqlWrite, sql};
use crate::{AlertReads, AlertWrites, StoreResult};
use caisson_domain::alert::{
    Acknowledgement, Alert, AlertEvent, AlertKind, Change, Level, Transition,
};
use caisson_domain::silence::SilencedKinds;
use caisson_domain::time::time_text;

async fn alert_of(conn: Conn<'_>, site_id: &SiteId, id: i64) -> StoreResult<Option<Alert>> {
    let row: Option<AlertRow> = sql(select_alerts!("id = $2"))
        .bind(site_id.as_str())
        .bind(id)
        .fetch_optional(conn)
        .await?;
    row.map(AlertRow::alert).transpose()
}

/// Queues `change` (an acknowledgement or a reminder) of alert `id` as it is now.
async fn queue_about(
    tx: &mut impl SqlWrite,
    site_id: &SiteId,
    id: i64,
    change: Change,
    at: DateTime<FixedOffset>,
    silenced: &SilencedKinds,
) -> StoreResult<Option<Alert>> {
    let Some(alert) = alert_of(tx.conn(), site_id, id).await? else {
        return Ok(None);
    };
    queue(
        tx,
        &AlertEvent::about(site_id, &alert, change, at),
        silenced,
    )
    .await?;
    Ok(Some(alert))
}

/// Stores `event` in the outbox, for the webhooks that want it.
async fn queue(
    tx: &mut impl SqlWrite,
    event: &AlertEvent,
    silenced: &SilencedKinds,
) -> StoreResult<()> {
    outbox::enqueue(tx, event, silenced.holds(event.kind)).await?;
    tx.effects().queued += 1;
    tracing::info!(site = %event.site, kind = %event.kind, event = %event.id, "{}", event.message);
    Ok(())
}

#[async_trait]
impl<S: Sql> AlertReads for S {
    async fn open_alert_levels(
        &mut self,
        site_id: &SiteId,
    ) -> StoreResult<Vec<(AlertKind, Level)>> {
        let open: Vec<(String, String)> =
            sql("SELECT kind, level FROM alerts WHERE site_id = $1 AND cleared_at IS NULL")
                .bind(site_id.as_str())
                .fetch_all(self.conn())
                .await?;
        open.iter()
            .map(|(k, l)| Ok((parse_text(k)?, parse_text(l)?)))
            .collect()
    }

    async fn open_alerts(&mut self, site_id: &SiteId) -> StoreResult<Vec<Alert>> {
        let rows: Vec<AlertRow> = sql(select_alerts!("cleared_at IS NULL ORDER BY id"))
            .bind(site_id.as_str())
            .fetch_all(self.conn())
            .await?;
        rows.into_iter().map(AlertRow::alert).collect()
    }

    async fn recent_alerts(&mut self, site_id: &SiteId, limit: u32) -> StoreResult<Vec<Alert>> {
        let rows: Vec<AlertRow> = sql(select_alerts!(
            "cleared_at IS NOT NULL ORDER BY id DESC LIMIT $2"
        ))
        .bind(site_id.as_str())
        .bind(i64::from(limit))
        .fetch_all(self.conn())
        .await?;
        rows.into_iter().map(AlertRow::alert).collect()
    }

    async fn alert(&mut self, site_id: &SiteId, id: i64) -> StoreResult<Option<Alert>> {
        alert_of(self.conn(), site_id, id).await
    }

    async fn due_reminders(
        &mut self,
        now: DateTime<FixedOffset>,
    ) -> StoreResult<Vec<(SiteId, i64, i64)>> {
        let due: Vec<(String, i64, i64)> = sql("SELECT site_id, id, next_reminder_us FROM alerts
             WHERE next_reminder_us <= $1 ORDER BY next_reminder_us")
        .bind(now.timestamp_micros())
        .fetch_all(self.conn())
        .await?;
        Ok(due
            .into_iter()
            .map(|(site, id, due_us)| (site.into(), id, due_us))
            .collect())
    }
}

#[async_trait]
impl<S: SqlWrite> AlertWrites for S {
    async fn record_transitions(
        &mut self,
        site_id: &SiteId,
        reading_id: Option<i64>,
        transitions: &[Transition],
        at: DateTime<FixedOffset>,
        remind_after: Option<TimeDelta>,
        silenced: &SilencedKinds,
    ) -> StoreResult<usize> {
        let at_text = time_text(&at);
        let remind_us = remind_after.map(|after| (at + after).timestamp_micros());
        for t in transitions {
            // Red and new to red: reminded from now; any other level: not.
            let next_reminder_us = remind_us.filter(|_| t.level == Level::Red);
            let alert_id: i64 = match t.change {
                Change::Raised => {
                    sql(
                        "INSERT INTO alerts (site_id, kind, level, alert_limit, raised_at,
                                             raised_value, raised_reading_id, message,
                                             level_since, level_value, level_reading_id,
                                             next_reminder_us)
                         VALUES ($1, $2, $3, $4, $5, $6, $7, $8, $5, $6, $7, $9) RETURNING id",
                    )
                    .bind(site_id.as_str())
                    .bind(t.kind.as_ref())
                    .bind(t.level.as_ref())
                    .bind(t.limit)
                    .bind(&at_text)
                    .bind(t.value)
                    .bind(reading_id)
                    .bind(t.message())
                    .bind(next_reminder_us)
                    .scalar(self.conn())
                    .await?
                }
                // An escalation calls for a new look: its acknowledgement goes.
                Change::Escalated | Change::Deescalated => {
                    sql(
                        "UPDATE alerts SET level = $1, alert_limit = $2, level_since = $3,
                             level_value = $4, level_reading_id = $5, next_reminder_us = $6,
                             acknowledged_at = CASE WHEN $7 THEN NULL ELSE acknowledged_at END,
                             acknowledged_by = CASE WHEN $8 THEN NULL ELSE acknowledged_by END,
                             acknowledged_comment =
                                 CASE WHEN $9 THEN NULL ELSE acknowledged_comment END,
                             acknowledged_user_id =
                                 CASE WHEN $7 THEN NULL ELSE acknowledged_user_id END,
                             acknowledged_user_name =
                                 CASE WHEN $7 THEN NULL ELSE acknowledged_user_name END
                         WHERE site_id = $10 AND kind = $11 AND cleared_at IS NULL RETURNING id",
                    )
                    .bind(t.level.as_ref())
                    .bind(t.limit)
                    .bind(&at_text)
                    .bind(t.value)
                    .bind(reading_id)
                    .bind(next_reminder_us)
                    .bind(t.change == Change::Escalated)
                    .bind(t.change == Change::Escalated)
                    .bind(t.change == Change::Escalated)
                    .bind(site_id.as_str())
                    .bind(t.kind.as_ref())
                    .scalar(self.conn())
                    .await?
                }
                _ => {
                    sql("UPDATE alerts SET cleared_at = $1, cleared_value = $2,
                             cleared_reading_id = $3, next_reminder_us = NULL
                         WHERE site_id = $4 AND kind = $5 AND cleared_at IS NULL RETURNING id")
                    .bind(&at_text)
                    .bind(t.value)
                    .bind(reading_id)
                    .bind(site_id.as_str())
                    .bind(t.kind.as_ref())
                    .scalar(self.conn())
                    .await?
                }
            };
            let event = AlertEvent::new(site_id, alert_id, reading_id, t, at);
            queue(self, &event, silenced).await?;
        }
        Ok(transitions.len())
    }

    async fn acknowledge(
        &mut self,
        site_id: &SiteId,
        alert_id: i64,
        ack: &Acknowledgement,
        silenced: &SilencedKinds,
    ) -> StoreResult<Option<Alert>> {
        let done = sql(
            "UPDATE alerts SET acknowledged_at = $1, acknowledged_by = $2,
                 acknowledged_comment = $3, next_reminder_us = NULL,
                 acknowledged_user_id = $6, acknowledged_user_name = $7
             WHERE site_id = $4 AND id = $5 AND cleared_at IS NULL",
        )
        .bind(time_text(&ack.at))
        .bind(&ack.by)
        .bind(&ack.comment)
        .bind(site_id.as_str())
        .bind(alert_id)
        .bind(ack.user.as_ref().map(|u| u.id.as_str()))
        .bind(ack.user.as_ref().map(|u| u.name.as_str()))
        .execute(self.conn())
        .await?;
        if done == 0 {
            return Ok(None);
        }
        queue_about(
            self,
            site_id,
            alert_id,
            Change::Acknowledged,
            ack.at,
            silenced,
        )
        .await
    }

    async fn send_reminder(
        &mut self,
        site_id: &SiteId,
        alert_id: i64,
        due_us: i64,
        next: Option<DateTime<FixedOffset>>,
        at: DateTime<FixedOffset>,
        silenced: &SilencedKinds,
    ) -> StoreResult<bool> {
        // The claim: whoever moves `next_reminder_us` off `due_us` sends it.
        let claimed = sql("UPDATE alerts SET next_reminder_us = $1
             WHERE site_id = $2 AND id = $3 AND next_reminder_us = $4 AND cleared_at IS NULL
               AND level = 'red' AND acknowledged_at IS NULL")
        .bind(next.map(|t| t.timestamp_micros()))
        .bind(site_id.as_str())
        .bind(alert_id)
        .bind(due_us)
        .execute(self.conn())
        .await?;
        if claimed == 0 {
            return Ok(false);
        }
        Ok(
            queue_about(self, site_id, alert_id, Change::Reminder, at, silenced)
                .await?
                .is_some(),
        )
    }

    async fn remind(
        &mut self,
        site_id: &SiteId,
        alert_ids: &[i64],
        at: DateTime<FixedOffset>,
        silenced: &SilencedKinds,
    ) -> StoreResult<usize> {
        let mut queued = 0;
        for &id in alert_ids {
            if queue_about(self, site_id, id, Change::Reminder, at, silenced)
                .await?
                .is_some()
            {
                queued += 1;
            }
        }
        Ok(queued)
    }
}
