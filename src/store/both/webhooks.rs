//! `webhooks`: kept after deletion, so that past deliveries still name them.
//!
//! One source for both backends (SQLite reads `$N` placeholders too), built into
//! `sqlite` and `postgres` by `#[path]` on each one's `Session`.

use async_trait::async_trait;
use chrono::{DateTime, FixedOffset};

use super::{Connection, Session, WriteTx, outbox};
use crate::domain::secret::StoredSecret;
use crate::domain::time::time_text;
use crate::domain::webhook::Webhook;
use crate::store::rows::{WebhookRow, webhook_from_row};
use crate::store::{StoreResult, WebhookReads, WebhookWrites};

#[async_trait]
impl<C: Connection> WebhookReads for Session<C> {
    async fn webhooks(&mut self, site_id: &str) -> StoreResult<Vec<Webhook>> {
        let rows: Vec<WebhookRow> = sqlx::query_as(
            "SELECT id, site_id, url, kinds, created_at FROM webhooks
             WHERE site_id = $1 AND deleted_at IS NULL ORDER BY created_at, id",
        )
        .bind(site_id)
        .fetch_all(self.conn())
        .await?;
        rows.into_iter().map(webhook_from_row).collect()
    }
}

#[async_trait]
impl WebhookWrites for Session<WriteTx> {
    async fn insert_webhook(
        &mut self,
        webhook: &Webhook,
        secret: &StoredSecret,
    ) -> StoreResult<()> {
        sqlx::query(
            "INSERT INTO webhooks (id, site_id, url, secret, kinds, created_at)
             VALUES ($1, $2, $3, $4, $5, $6)",
        )
        .bind(&webhook.id)
        .bind(&webhook.site)
        .bind(&webhook.url)
        .bind(secret.as_str())
        .bind(
            webhook
                .kinds
                .as_ref()
                .map(serde_json::to_string)
                .transpose()?,
        )
        .bind(time_text(&webhook.created_at))
        .execute(self.conn())
        .await?;
        Ok(())
    }

    async fn delete_webhook(
        &mut self,
        site_id: &str,
        id: &str,
        at: DateTime<FixedOffset>,
    ) -> StoreResult<bool> {
        let deleted = sqlx::query(
            "UPDATE webhooks SET deleted_at = $1 WHERE id = $2 AND site_id = $3 AND deleted_at IS NULL",
        )
        .bind(time_text(&at))
        .bind(id)
        .bind(site_id)
        .execute(self.conn())
        .await?;
        if deleted.rows_affected() == 0 {
            return Ok(false);
        }
        outbox::cancel_for_webhook(self.conn(), id, at).await?;
        Ok(true)
    }
}
