//! Alert channels per site (issue 31): chat robots and an SMS gateway, receivers
//! of the outbox beside webhooks.

use base64::Engine;
use base64::engine::general_purpose::STANDARD;
use chrono::FixedOffset;

use super::webhooks::Receiver;
use super::{Service, ServiceError, ServiceResult, load};
use caisson_domain::actor::Actor;
use caisson_domain::audit::{Action, AuditEntry};
use caisson_domain::channel::{Channel, NewChannel};
use caisson_domain::daily::{DailyMail, report_due};
use caisson_domain::daily_sheet;
use caisson_domain::duty::Duty;
use caisson_domain::i18n::{self, Lang};
use caisson_domain::secret::StoredSecret;
use caisson_domain::site::SiteId;

impl Service {
    /// Registers a channel: from now on it gets the site's events (of its `kinds`
    /// and `levels`) and its daily reports, its secret sealed as a webhook's and
    /// never answered.
    pub async fn create_channel(
        &self,
        site_id: &SiteId,
        input: NewChannel,
        by: &Actor,
    ) -> ServiceResult<Channel> {
        input.validate(self.webhook_policy.allow_private)?;
        let seal_key = self.webhook_policy.seal_key.clone();
        let (service, site_id, by) = (self.clone(), site_id.clone(), by.clone());
        let channel = self
            .detached(async move {
                let mut tx = service.store.write().await?;
                let site = load(&mut *tx, &site_id).await?;
                let now = service.clock.now();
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
            .await?;
        // Its daily report is due at once when its hour has come today.
        if channel.settings.daily_report_at.is_some()
            && let Err(e) = self.queue_daily_reports().await
        {
            tracing::warn!(error = %e, "cannot queue the daily reports yet");
        }
        Ok(channel)
    }

    pub async fn channels(&self, site_id: &SiteId) -> ServiceResult<Vec<Channel>> {
        let mut conn = self.store.read().await?;
        let site = load(&mut *conn, site_id).await?;
        Ok(conn.channels(&site.id).await?)
    }

    /// Replaces who is on duty at the site: from now on events go to the people
    /// of the shift in force.
    pub async fn put_duty(&self, site_id: &SiteId, duty: Duty, by: &Actor) -> ServiceResult<Duty> {
        duty.validate()?;
        let (service, site_id, by) = (self.clone(), site_id.clone(), by.clone());
        self.detached(async move {
            let mut tx = service.store.write().await?;
            let site = load(&mut *tx, &site_id).await?;
            let now = service.clock.now();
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
    pub async fn delete_channel(
        &self,
        site_id: &SiteId,
        id: &str,
        by: &Actor,
    ) -> ServiceResult<()> {
        self.delete_receiver(site_id, id, by, Receiver::Channel)
            .await
    }

    /// Queues the previous day's report for each email channel with a
    /// `daily_report_at` that has come today on the duty's clock (UTC without a
    /// duty), once a channel and day: answers how many it queued.
    pub async fn queue_daily_reports(&self) -> ServiceResult<usize> {
        let now = self.clock.now();
        let mut due = Vec::new();
        {
            let mut conn = self.store.read().await?;
            for site in conn.sites().await? {
                let channels = conn.channels(&site.id).await?;
                if channels
                    .iter()
                    .all(|c| c.settings.daily_report_at.is_none())
                {
                    continue;
                }
                let duty = conn.duty(&site.id).await?;
                let offset = duty
                    .as_ref()
                    .and_then(|d| d.utc_offset.parse::<FixedOffset>().ok())
                    .unwrap_or_else(|| FixedOffset::east_opt(0).expect("UTC is an offset"));
                let lang = duty.map(|d| d.lang).unwrap_or_default();
                for channel in channels {
                    let Some(at) = &channel.settings.daily_report_at else {
                        continue;
                    };
                    let Some(date) = report_due(now, offset, at) else {
                        continue;
                    };
                    let id = DailyMail::id_of(&channel.id, date);
                    if !conn.event_exists(&id).await? {
                        due.push((site.id.clone(), channel.id, id, date, lang));
                    }
                }
            }
        }
        let mut queued = 0;
        for (site_id, channel_id, id, date, lang) in due {
            let mail = match self.daily_mail(&site_id, id, date, lang).await {
                Ok(mail) => mail,
                Err(e) => {
                    tracing::error!(site = %site_id, %date, error = %e, "cannot make the daily report");
                    continue;
                }
            };
            let mut tx = self.store.write().await?;
            if tx.queue_daily_mail(&mail, &channel_id, now).await? {
                queued += 1;
            }
            tx.commit().await?;
        }
        Ok(queued)
    }

    /// The report of `date` as an email: the printable page and its workbook.
    async fn daily_mail(
        &self,
        site_id: &SiteId,
        id: String,
        date: chrono::NaiveDate,
        lang: Lang,
    ) -> ServiceResult<DailyMail> {
        let report = self.daily_report(site_id, date).await?;
        let xlsx = daily_sheet::xlsx(&report, lang).map_err(|e| {
            ServiceError::Internal(anyhow::anyhow!("the workbook cannot be made: {e}"))
        })?;
        let subject = i18n::format(
            lang,
            "message.daily_subject",
            &[("site", &report.site_name), ("date", &date)],
        );
        Ok(DailyMail {
            id,
            site: report.site.clone(),
            date,
            subject,
            html: daily_sheet::html(&report, lang),
            xlsx: STANDARD.encode(xlsx),
        })
    }
}
