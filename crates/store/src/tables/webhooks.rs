//! `webhooks`: kept after deletion, so that past deliveries still name them.

use async_trait::async_trait;
use caisson_domain::site::SiteId;
use chrono::{DateTime, FixedOffset};

use super::outbox;
use crate::rows::{WebhookRow, webhook_from_row};
use crate::sql::{Sql, SqlWrite, sql};
use crate::{StoreResult, WebhookReads, WebhookWrites};
use caisson_domain::channel::Channel;
use caisson_domain::secret::StoredSecret;
use caisson_domain::time::time_text;
use caisson_domain::webhook::Webhook;

#[async_trait]
impl<S: Sql> WebhookReads for S {
    async fn webhooks(&mut self, site_id: &SiteId) -> StoreResult<Vec<Webhook>> {
        let rows: Vec<WebhookRow> = sql("SELECT id, site_id, url, kinds, created_at FROM webhooks
             WHERE site_id = $1 AND deleted_at IS NULL AND channel IS NULL
             ORDER BY created_at, id")
        .bind(site_id.as_str())
        .fetch_all(self.conn())
        .await?;
        rows.into_iter().map(webhook_from_row).collect()
    }

    async fn channels(&mut self, site_id: &SiteId) -> StoreResult<Vec<Channel>> {
        let rows: Vec<(String, String, String, Option<String>, String, String)> = sql(
            "SELECT id, site_id, url, kinds, created_at, channel_settings FROM webhooks
             WHERE site_id = $1 AND deleted_at IS NULL AND channel IS NOT NULL
             ORDER BY created_at, id",
        )
        .bind(site_id.as_str())
        .fetch_all(self.conn())
        .await?;
        rows.into_iter()
            .map(|(id, site, url, kinds, created_at, settings)| {
                let Webhook {
                    id,
                    site,
                    url,
                    kinds,
                    created_at,
                } = webhook_from_row((id, site, url, kinds, created_at))?;
                Ok(Channel {
                    id,
                    site,
                    // Email has none, stored as an empty text.
                    url: Some(url).filter(|u| !u.is_empty()),
                    kinds,
                    settings: serde_json::from_str(&settings)?,
                    created_at,
                })
            })
            .collect()
    }
}

#[async_trait]
impl<S: SqlWrite> WebhookWrites for S {
    async fn insert_webhook(
        &mut self,
        webhook: &Webhook,
        secret: &StoredSecret,
    ) -> StoreResult<()> {
        sql(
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

    async fn insert_channel(
        &mut self,
        channel: &Channel,
        secret: &StoredSecret,
    ) -> StoreResult<()> {
        let kinds = channel
            .kinds
            .as_ref()
            .map(serde_json::to_string)
            .transpose()?;
        let kind = serde_json::to_value(channel.settings.kind)?;
        sql(
            "INSERT INTO webhooks (id, site_id, url, secret, kinds, created_at, channel,
                                   channel_settings)
             VALUES ($1, $2, $3, $4, $5, $6, $7, $8)",
        )
        .bind(&channel.id)
        .bind(&channel.site)
        .bind(channel.url.as_deref().unwrap_or_default())
        .bind(secret.as_str())
        .bind(kinds)
        .bind(time_text(&channel.created_at))
        .bind(kind.as_str().unwrap_or_default().to_string())
        .bind(serde_json::to_string(&channel.settings)?)
        .execute(self.conn())
        .await?;
        Ok(())
    }

    async fn delete_webhook(
        &mut self,
        site_id: &SiteId,
        id: &str,
        at: DateTime<FixedOffset>,
    ) -> StoreResult<bool> {
        let deleted = sql(
            "UPDATE webhooks SET deleted_at = $1 WHERE id = $2 AND site_id = $3 AND deleted_at IS NULL",
        )
        .bind(time_text(&at))
        .bind(id)
        .bind(site_id.as_str())
        .execute(self.conn())
        .await?;
        if deleted == 0 {
            return Ok(false);
        }
        outbox::cancel_for_webhook(self.conn(), id, at).await?;
        Ok(true)
    }
}
