//! Alert channels per site (issue 31): chat robots and an SMS gateway, receivers
//! of the outbox beside webhooks.

use super::webhooks::Receiver;
use super::{Service, ServiceError, ServiceResult, load};
use crate::domain::audit::{Action, AuditEntry};
use crate::domain::channel::{Channel, NewChannel};
use crate::domain::duty::Duty;
use crate::domain::secret::StoredSecret;
use crate::domain::site::SiteId;
use crate::domain::time;

impl Service {
    /// Registers a channel: from now on it gets the site's events (of its `kinds`
    /// and `levels`), its secret sealed as a webhook's and never answered.
    pub async fn create_channel(
        &self,
        site_id: &SiteId,
        input: NewChannel,
        by: &str,
    ) -> ServiceResult<Channel> {
        input.validate(self.webhook_policy.allow_private)?;
        let seal_key = self.webhook_policy.seal_key.clone();
        let (service, site_id, by) = (self.clone(), site_id.clone(), by.to_string());
        self.detached(async move {
            let mut tx = service.store.write().await?;
            let site = load(&mut *tx, &site_id).await?;
            let now = time::now();
            let (channel, secret) = input.register(&site.id, now);
            let stored = match secret {
                Some(secret) => secret.stored(seal_key.as_ref()),
                None => StoredSecret::new(String::new()),
            };
            tx.insert_channel(&channel, &stored).await?;
            let detail = format!("{:?} {}", channel.settings.kind, channel.settings.name);
            let entry = AuditEntry::new(now, &by, Action::ChannelCreated, &channel.id, detail);
            tx.record_audit(Some(&site.id), &entry).await?;
            tx.commit().await?;
            tracing::info!(site = %channel.site, channel = %channel.id, "channel registered");
            Ok(channel)
        })
        .await
    }

    pub async fn channels(&self, site_id: &SiteId) -> ServiceResult<Vec<Channel>> {
        let mut conn = self.store.read().await?;
        let site = load(&mut *conn, site_id).await?;
        Ok(conn.channels(&site.id).await?)
    }

    /// Replaces who is on duty at the site: from now on events go to the people
    /// of the shift in force.
    pub async fn put_duty(&self, site_id: &SiteId, duty: Duty, by: &str) -> ServiceResult<Duty> {
        duty.validate()?;
        let (service, site_id, by) = (self.clone(), site_id.clone(), by.to_string());
        self.detached(async move {
            let mut tx = service.store.write().await?;
            let site = load(&mut *tx, &site_id).await?;
            let now = time::now();
            tx.put_duty(&site.id, &duty, now).await?;
            let detail = format!("{} shifts", duty.shifts.len());
            let entry = AuditEntry::new(now, &by, Action::DutySet, &site.id, detail);
            tx.record_audit(Some(&site.id), &entry).await?;
            tx.commit().await?;
            Ok(duty)
        })
        .await
    }

    pub async fn duty(&self, site_id: &SiteId) -> ServiceResult<Duty> {
        let mut conn = self.store.read().await?;
        let site = load(&mut *conn, site_id).await?;
        conn.duty(&site.id)
            .await?
            .ok_or_else(|| ServiceError::not_found(format!("duty of {:?}", site.id)))
    }

    /// Deletes a channel; what was still to be delivered to it is cancelled.
    pub async fn delete_channel(&self, site_id: &SiteId, id: &str, by: &str) -> ServiceResult<()> {
        self.delete_receiver(site_id, id, by, Receiver::Channel)
            .await
    }
}
