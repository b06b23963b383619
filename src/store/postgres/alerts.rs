//! `alerts`: one row per stay of a site in an alert state, from raise to clear.

use async_trait::async_trait;
use chrono::{DateTime, FixedOffset};

use super::{Connection, Session, WriteTx, outbox, parse_text};
use crate::domain::alert::{Alert, AlertEvent, AlertKind, Change, Transition};
use crate::domain::time::time_text;
use crate::store::rows::{AlertRow, alert_from_row, select_alerts};
use crate::store::{AlertReads, AlertWrites, StoreResult};

#[async_trait]
impl<C: Connection> AlertReads for Session<C> {
    async fn open_alert_kinds(&mut self, site_id: &str) -> StoreResult<Vec<AlertKind>> {
        let open: Vec<String> =
            sqlx::query_scalar("SELECT kind FROM alerts WHERE site_id = $1 AND cleared_at IS NULL")
                .bind(site_id)
                .fetch_all(self.conn())
                .await?;
        open.iter().map(|k| parse_text(k)).collect()
    }

    async fn open_alerts(&mut self, site_id: &str) -> StoreResult<Vec<Alert>> {
        let rows: Vec<AlertRow> = sqlx::query_as(select_alerts!("cleared_at IS NULL ORDER BY id"))
            .bind(site_id)
            .fetch_all(self.conn())
            .await?;
        rows.into_iter().map(alert_from_row).collect()
    }

    async fn recent_alerts(&mut self, site_id: &str, limit: u32) -> StoreResult<Vec<Alert>> {
        let rows: Vec<AlertRow> = sqlx::query_as(select_alerts!(
            "cleared_at IS NOT NULL ORDER BY id DESC LIMIT $2"
        ))
        .bind(site_id)
        .bind(i64::from(limit))
        .fetch_all(self.conn())
        .await?;
        rows.into_iter().map(alert_from_row).collect()
    }
}

#[async_trait]
impl AlertWrites for Session<WriteTx> {
    async fn record_transitions(
        &mut self,
        site_id: &str,
        reading_id: Option<i64>,
        transitions: &[Transition],
        at: DateTime<FixedOffset>,
    ) -> StoreResult<usize> {
        let at_text = time_text(&at);
        for t in transitions {
            let kind = t.measure.kind;
            let alert_id: i64 = match t.change {
                Change::Raised => {
                    sqlx::query_scalar(
                        "INSERT INTO alerts (site_id, kind, alert_limit, raised_at, raised_value,
                                             raised_reading_id, message)
                         VALUES ($1, $2, $3, $4, $5, $6, $7) RETURNING id",
                    )
                    .bind(site_id)
                    .bind(kind.as_ref())
                    .bind(t.measure.limit)
                    .bind(&at_text)
                    .bind(t.measure.value)
                    .bind(reading_id)
                    .bind(t.message())
                    .fetch_one(self.conn())
                    .await?
                }
                Change::Cleared => sqlx::query_scalar(
                    "UPDATE alerts SET cleared_at = $1, cleared_value = $2, cleared_reading_id = $3
                         WHERE site_id = $4 AND kind = $5 AND cleared_at IS NULL RETURNING id",
                )
                .bind(&at_text)
                .bind(t.measure.value)
                .bind(reading_id)
                .bind(site_id)
                .bind(kind.as_ref())
                .fetch_one(self.conn())
                .await?,
            };
            let event = AlertEvent::new(site_id, alert_id, reading_id, t, at);
            outbox::enqueue(self.conn(), &event).await?;
            tracing::info!(site = site_id, %kind, event = %event.id, "{}", event.message);
        }
        Ok(transitions.len())
    }
}
