//! Alert webhooks per site, and what was delivered to them.

use super::{Service, ServiceError, ServiceResult, load};
use caisson_domain::actor::Actor;
use caisson_domain::audit::{Action, AuditEntry};
use caisson_domain::secret::SigningSecret;
use caisson_domain::site::SiteId;
use caisson_domain::webhook::{CreatedWebhook, Delivery, NewWebhook, Webhook};

/// What the outbox delivers to.
#[derive(Debug, Clone, Copy)]
pub(super) enum Receiver {
    Webhook,
    Channel,
}

const DEFAULT_DELIVERIES: u32 = 100;
const MAX_DELIVERIES: u32 = 1000;

impl Service {
    /// Registers a webhook: from now on it gets every raise and clear of the site
    /// (of its `kinds`), signed with its secret (made here when not given).
    pub async fn create_webhook(
        &self,
        site_id: &SiteId,
        input: NewWebhook,
        by: &Actor,
    ) -> ServiceResult<CreatedWebhook> {
        input.validate(self.webhook_policy.allow_private)?;
        let secret = input.secret.clone().unwrap_or_else(SigningSecret::generate);
        let stored = secret.stored(self.webhook_policy.seal_key.as_ref());
        let (service, site_id, by) = (self.clone(), site_id.clone(), by.clone());
        self.detached(async move {
            let mut tx = service.store.write().await?;
            let site = load(&mut *tx, &site_id).await?;
            let now = service.clock.now();
            let webhook = input.register(&site.id, now);
            tx.insert_webhook(&webhook, &stored).await?;
            let entry = AuditEntry::new(
                now,
                &by,
                Action::WebhookCreated,
                &webhook.id,
                webhook.host(),
            );
            tx.record_audit(Some(&site.id), &entry).await?;
            tx.commit().await?;
            tracing::info!(site = %webhook.site, webhook = %webhook.id, "webhook registered");
            Ok(CreatedWebhook {
                webhook,
                secret: secret.reveal(),
            })
        })
        .await
    }

    pub async fn webhooks(&self, site_id: &SiteId) -> ServiceResult<Vec<Webhook>> {
        let mut conn = self.store.read().await?;
        let site = load(&mut *conn, site_id).await?;
        Ok(conn.webhooks(&site.id).await?)
    }

    /// Deletes a webhook; what was still to be delivered to it is cancelled.
    pub async fn delete_webhook(
        &self,
        site_id: &SiteId,
        id: &str,
        by: &Actor,
    ) -> ServiceResult<()> {
        self.delete_receiver(site_id, id, by, Receiver::Webhook)
            .await
    }

    /// Deletes a webhook or a channel (each only as what it is), cancelling what
    /// was still to be delivered to it.
    pub(super) async fn delete_receiver(
        &self,
        site_id: &SiteId,
        id: &str,
        by: &Actor,
        receiver: Receiver,
    ) -> ServiceResult<()> {
        let (service, site_id, id, by) =
            (self.clone(), site_id.clone(), id.to_string(), by.clone());
        let (what, action) = match receiver {
            Receiver::Webhook => ("webhook", Action::WebhookDeleted),
            Receiver::Channel => ("channel", Action::ChannelDeleted),
        };
        self.detached(async move {
            let mut tx = service.store.write().await?;
            let site = load(&mut *tx, &site_id).await?;
            let now = service.clock.now();
            let known = match receiver {
                Receiver::Webhook => tx.webhooks(&site.id).await?.iter().any(|w| w.id == id),
                Receiver::Channel => tx.channels(&site.id).await?.iter().any(|c| c.id == id),
            };
            if !known || !tx.delete_webhook(&site.id, &id, now).await? {
                return Err(ServiceError::not_found(format!("{what} {id:?}")));
            }
            let entry = AuditEntry::new(now, &by, action, &id, "");
            tx.record_audit(Some(&site.id), &entry).await?;
            tx.commit().await?;
            tracing::info!(site = %site.id, receiver = %id, "{what} deleted");
            Ok(())
        })
        .await
    }

    /// The site's latest `limit` deliveries (100 unless given, at most 1000).
    pub async fn deliveries(
        &self,
        site_id: &SiteId,
        limit: Option<u32>,
    ) -> ServiceResult<Vec<Delivery>> {
        let mut conn = self.store.read().await?;
        let site = load(&mut *conn, site_id).await?;
        let limit = limit.unwrap_or(DEFAULT_DELIVERIES).min(MAX_DELIVERIES);
        Ok(conn.deliveries(&site.id, limit).await?)
    }
}
