//! `events`, `deliveries` and `delivery_attempts`: the outbox. An event holds the
//! exact payload, and gets one pending delivery per webhook of the site that wants
//! its kind, in the transaction of what caused it.

use crate::rows::{DeliveryRow, PendingRow, delivered};
use crate::sql::{Conn, Dialect, Elements, Sql, SqlWrite, sql};
use crate::{OutboxReads, OutboxWrites, StoreResult};
use async_trait::async_trait;
use caisson_domain::alert::AlertEvent;
use caisson_domain::daily::{DAILY_REPORT_EVENT, DailyMail};
use caisson_domain::site::SiteId;
use caisson_domain::time::time_text;
use caisson_domain::webhook::{Delivery, DeliveryStatus, DueDelivery, Tried};
use chrono::{DateTime, FixedOffset};

/// What a claim says of rows that another transaction is claiming: PostgreSQL
/// passes them over; SQLite has one writer at a time, so there are none.
const SKIP_LOCKED: Dialect = Dialect {
    sqlite: "",
    postgres: " FOR UPDATE SKIP LOCKED",
};

/// Stores `event` and queues it for every webhook of its site that wants its kind;
/// `silenced`: held back by a silence, listed, never sent, and finished as it is
/// stored.
pub(super) async fn enqueue(
    tx: &mut impl SqlWrite,
    event: &AlertEvent,
    silenced: bool,
) -> StoreResult<()> {
    let at = time_text(&event.at);
    sql(
        "INSERT INTO events (id, site_id, alert_id, type, kind, body, created_at)
         VALUES ($1, $2, $3, $4, $5, $6, $7)",
    )
    .bind(&event.id)
    .bind(event.site.as_str())
    .bind(event.alert_id)
    .bind(event.change.as_ref())
    .bind(event.kind.as_ref())
    .bind(serde_json::to_string(event)?)
    .bind(&at)
    .execute(tx.conn())
    .await?;
    let (status, finished_at) = match silenced {
        true => (DeliveryStatus::Silenced, Some(&at)),
        false => (DeliveryStatus::Pending, None),
    };
    let mut q = sql(
        "INSERT INTO deliveries (event_id, webhook_id, status, next_attempt_us, created_at,
                                 finished_at)
         SELECT $1, id, $6, $2, $3, $7 FROM webhooks
         WHERE site_id = $4 AND deleted_at IS NULL
           AND (kinds IS NULL OR $5 IN (SELECT value FROM ",
    )
    .bind(&event.id)
    .bind(event.at.timestamp_micros())
    .bind(&at)
    .bind(event.site.as_str())
    .bind(event.kind.as_ref())
    .bind(status.as_ref())
    .bind(finished_at);
    q.push_json_rows_of(Elements::Texts, "kinds").push(" e))");
    q.execute(tx.conn()).await?;
    Ok(())
}

/// Cancels what was still to be delivered to a webhook being deleted.
pub(super) async fn cancel_for_webhook(
    conn: Conn<'_>,
    webhook_id: &str,
    at: DateTime<FixedOffset>,
) -> StoreResult<()> {
    sql(
        "UPDATE deliveries SET status = 'cancelled', finished_at = $1
         WHERE webhook_id = $2 AND status = 'pending'",
    )
    .bind(time_text(&at))
    .bind(webhook_id)
    .execute(conn)
    .await?;
    Ok(())
}

#[async_trait]
impl<S: Sql> OutboxReads for S {
    async fn deliveries(&mut self, site_id: &SiteId, limit: u32) -> StoreResult<Vec<Delivery>> {
        let rows: Vec<DeliveryRow> = sql(
            "SELECT d.id, d.event_id, d.webhook_id, e.type AS change, e.kind, e.alert_id, d.status,
                    d.created_at, d.next_attempt_us, d.finished_at, d.recipient,
                    a.attempt, a.started_at, a.duration_ms, a.status_code, a.error
             FROM (SELECT d.* FROM deliveries d JOIN events e ON e.id = d.event_id
                   WHERE e.site_id = $1 AND e.alert_id IS NOT NULL
                   ORDER BY d.id DESC LIMIT $2) d
             JOIN events e ON e.id = d.event_id
             LEFT JOIN delivery_attempts a ON a.delivery_id = d.id
             ORDER BY d.id DESC, a.attempt",
        )
        .bind(site_id.as_str())
        .bind(i64::from(limit))
        .fetch_all(self.conn())
        .await?;
        delivered(rows)
    }

    async fn pending_deliveries(
        &mut self,
        limit: usize,
        per_webhook: usize,
    ) -> StoreResult<Vec<DueDelivery>> {
        let rows: Vec<PendingRow> = sql(
            "SELECT d.id, d.webhook_id, d.attempts, d.next_attempt_us, e.id AS event_id,
                    e.type AS event_type, e.body,
                    w.url, w.secret, w.channel_settings, d.recipient
             FROM (SELECT d.*, ROW_NUMBER() OVER (PARTITION BY d.webhook_id
                                                  ORDER BY d.next_attempt_us, d.id) AS nth
                   FROM deliveries d WHERE d.status = 'pending') d
             JOIN events e ON e.id = d.event_id
             JOIN webhooks w ON w.id = d.webhook_id
             WHERE d.nth <= $1
             ORDER BY d.next_attempt_us, d.id LIMIT $2",
        )
        .bind(per_webhook as i64)
        .bind(limit as i64)
        .fetch_all(self.conn())
        .await?;
        Ok(rows.into_iter().map(DueDelivery::from).collect())
    }

    async fn event_exists(&mut self, id: &str) -> StoreResult<bool> {
        Ok(sql("SELECT EXISTS (SELECT 1 FROM events WHERE id = $1)")
            .bind(id)
            .scalar(self.conn())
            .await?)
    }

    async fn tries_by_status(&mut self) -> StoreResult<Vec<(Option<u16>, i64)>> {
        // PostgreSQL holds the code as an INTEGER, which reads as no u16.
        let rows: Vec<(Option<i64>, i64)> = sql(
            "SELECT CAST(status_code AS BIGINT), COUNT(*) FROM delivery_attempts
             GROUP BY status_code",
        )
        .fetch_all(self.conn())
        .await?;
        Ok(rows
            .into_iter()
            .map(|(code, n)| (code.and_then(|c| u16::try_from(c).ok()), n))
            .collect())
    }
}

#[async_trait]
impl<S: SqlWrite> OutboxWrites for S {
    async fn record_try(&mut self, tried: &Tried) -> StoreResult<()> {
        sql(
            "INSERT INTO delivery_attempts (delivery_id, attempt, started_at, duration_ms,
                                            status_code, error)
             VALUES ($1, $2, $3, $4, $5, $6)",
        )
        .bind(tried.delivery_id)
        .bind(tried.attempt)
        .bind(time_text(&tried.started_at))
        .bind(tried.duration_ms)
        .bind(tried.status_code.map(i32::from))
        .bind(&tried.error)
        .execute(self.conn())
        .await?;
        // Only while pending: a webhook deleted meanwhile has cancelled it.
        sql(
            "UPDATE deliveries SET attempts = $1, status = $2, next_attempt_us = $3,
                 finished_at = CASE WHEN $2 = 'pending' THEN NULL ELSE $4 END,
                 claim_id = NULL, claim_until_us = NULL
             WHERE id = $5 AND status = 'pending'",
        )
        .bind(tried.attempt)
        .bind(tried.status.as_ref())
        .bind(tried.next_attempt_us)
        .bind(time_text(&tried.finished_at))
        .bind(tried.delivery_id)
        .execute(self.conn())
        .await?;
        Ok(())
    }

    async fn queue_daily_mail(
        &mut self,
        mail: &DailyMail,
        channel_id: &str,
        at: DateTime<FixedOffset>,
    ) -> StoreResult<bool> {
        let at_text = time_text(&at);
        let queued = sql(
            "INSERT INTO events (id, site_id, alert_id, type, kind, body, created_at)
             VALUES ($1, $2, NULL, $3, 'daily_report', $4, $5) ON CONFLICT (id) DO NOTHING",
        )
        .bind(&mail.id)
        .bind(&mail.site)
        .bind(DAILY_REPORT_EVENT)
        .bind(serde_json::to_string(mail)?)
        .bind(&at_text)
        .execute(self.conn())
        .await?;
        if queued == 0 {
            return Ok(false);
        }
        sql(
            "INSERT INTO deliveries (event_id, webhook_id, status, next_attempt_us, created_at)
             VALUES ($1, $2, 'pending', $3, $4)",
        )
        .bind(&mail.id)
        .bind(channel_id)
        .bind(at.timestamp_micros())
        .bind(&at_text)
        .execute(self.conn())
        .await?;
        Ok(true)
    }

    async fn fan_out(
        &mut self,
        delivery_id: i64,
        recipients: &[String],
        at: DateTime<FixedOffset>,
    ) -> StoreResult<()> {
        // Only once it is delivered: a channel deleted meanwhile has cancelled it.
        let mut q = sql(
            "INSERT INTO deliveries (event_id, webhook_id, status, next_attempt_us, created_at,
                                     recipient)
             SELECT d.event_id, d.webhook_id, 'pending', $1, $2, r.value
             FROM deliveries d, ",
        )
        .bind(at.timestamp_micros())
        .bind(time_text(&at));
        q.push_json_rows(Elements::Texts, serde_json::to_string(recipients)?)
            .push(" r WHERE d.id = ")
            .push_bind(delivery_id)
            .push(" AND d.status = 'delivered'");
        q.execute(self.conn()).await?;
        Ok(())
    }

    async fn claim_deliveries(
        &mut self,
        ids: &[i64],
        claimant: &str,
        now_us: i64,
        until_us: i64,
    ) -> StoreResult<Vec<i64>> {
        // Rows another process is claiming at this moment are passed over, not
        // waited for (Convoy's queue does the same): they are that process's.
        let mut q = sql("UPDATE deliveries SET claim_id = $1, claim_until_us = $2
             WHERE id IN (SELECT id FROM deliveries
                   WHERE id IN (SELECT CAST(value AS BIGINT) FROM ")
        .bind(claimant)
        .bind(until_us);
        q.push_json_rows(Elements::Texts, serde_json::to_string(ids)?)
            .push(
                " ids) AND status = 'pending' AND next_attempt_us <= $4
                     AND (claim_id IS NULL OR claim_id = $1 OR claim_until_us < $4)",
            )
            .push_dialect(SKIP_LOCKED)
            .push(") RETURNING id");
        q.bind(now_us).scalars(self.conn()).await
    }

    async fn renew_claims(&mut self, claimant: &str, until_us: i64) -> StoreResult<()> {
        sql("UPDATE deliveries SET claim_until_us = $2 WHERE claim_id = $1 AND status = 'pending'")
            .bind(claimant)
            .bind(until_us)
            .execute(self.conn())
            .await?;
        Ok(())
    }
}
