//! Alert states: evaluated after every prediction, listed, acknowledged, and
//! silenced for planned work.

use super::{Service, ServiceError, ServiceResult, load};
use caisson_domain::access::Caller;
use caisson_domain::actor::Actor;
use caisson_domain::alert::{AckRequest, Acknowledgement, Alert, AlertKind, Alerts, Transition};
use caisson_domain::audit::{Action, AuditEntry};
use caisson_domain::reading::checked_text;
use caisson_domain::silence::{NewSilence, Silence, SilencedKinds};
use caisson_domain::site::SiteId;
use caisson_domain::time::time_text;
use caisson_store::Writes;
use chrono::{DateTime, FixedOffset};

const DEFAULT_RECENT: u32 = 50;
const MAX_RECENT: u32 = 1000;

impl Service {
    /// Open alert states, and the latest `limit` cleared ones (50 unless given, at
    /// most 1000).
    pub async fn alerts(&self, site_id: &SiteId, limit: Option<u32>) -> ServiceResult<Alerts> {
        let mut conn = self.store.read().await?;
        let site = load(&mut *conn, site_id).await?;
        let open = conn.open_alerts(&site.id).await?;
        let limit = limit.unwrap_or(DEFAULT_RECENT).min(MAX_RECENT);
        let recent = conn.recent_alerts(&site.id, limit).await?;
        Ok(Alerts { open, recent })
    }

    /// Acknowledges an open alert: who, when and what they said are kept and shown,
    /// its reminders stop, and `alert.acknowledged` is sent. A cleared one: 409.
    pub async fn acknowledge(
        &self,
        site_id: &SiteId,
        alert_id: i64,
        input: AckRequest,
        by: &Caller,
    ) -> ServiceResult<Alert> {
        let ack = Acknowledgement {
            at: self.clock.now(),
            by: by.by.to_string(),
            comment: checked_text("comment", &input.comment)?.to_string(),
            user: by.user.clone(),
        };
        let (service, site_id, by) = (self.clone(), site_id.clone(), by.by.clone());
        self.detached(async move {
            let (site, mut write) = service.begin(&site_id).await?;
            let alert = write
                .reads()
                .alert(&site.id, alert_id)
                .await?
                .ok_or_else(|| ServiceError::not_found(format!("alert {alert_id}")))?;
            if let Some(cleared_at) = alert.cleared_at {
                return Err(ServiceError::Conflict(format!(
                    "alert {alert_id} cleared at {}",
                    time_text(&cleared_at)
                )));
            }
            let mut tx = write.transaction().await?;
            let silenced = SilencedKinds::of(&tx.silences(&site.id, ack.at).await?);
            let alert = tx
                .acknowledge(&site.id, alert_id, &ack, &silenced)
                .await?
                .ok_or_else(|| ServiceError::internal("an open alert could not be acknowledged"))?;
            let detail = format!("{} {}: {}", alert.level, alert.kind, ack.comment);
            let entry = AuditEntry::new(ack.at, &by, Action::AlertAcknowledged, alert_id, detail);
            tx.record_audit(Some(&site.id), &entry).await?;
            tx.commit().await?;
            tracing::info!(site = %site.id, alert = alert_id, by = %ack.by, "alert acknowledged");
            Ok(alert)
        })
        .await
    }

    /// Sets a silence: until it ends, events of its kinds are stored as `silenced`
    /// and not sent.
    pub async fn create_silence(
        &self,
        site_id: &SiteId,
        input: NewSilence,
        by: &Caller,
    ) -> ServiceResult<Silence> {
        let silence = input.set(by, self.clock.now())?;
        let (service, site_id, by) = (self.clone(), site_id.clone(), by.by.clone());
        self.detached(async move {
            let (site, write) = service.begin(&site_id).await?;
            let mut tx = write.transaction().await?;
            tx.insert_silence(&site.id, &silence).await?;
            let kinds = match &silence.kinds {
                Some(kinds) => kinds
                    .iter()
                    .map(AlertKind::to_string)
                    .collect::<Vec<_>>()
                    .join(", "),
                None => "every kind".into(),
            };
            let detail = format!(
                "until {}, {kinds}: {}",
                time_text(&silence.until),
                silence.reason
            );
            let entry =
                AuditEntry::new(silence.at, &by, Action::SilenceCreated, &silence.id, detail);
            tx.record_audit(Some(&site.id), &entry).await?;
            tx.commit().await?;
            tracing::info!(site = %site.id, silence = %silence.id, "silence set");
            Ok(silence)
        })
        .await
    }

    /// The site's silences that hold now, the first to end first.
    pub async fn silences(&self, site_id: &SiteId) -> ServiceResult<Vec<Silence>> {
        let mut conn = self.store.read().await?;
        let site = load(&mut *conn, site_id).await?;
        Ok(conn.silences(&site.id, self.clock.now()).await?)
    }

    /// Ends a silence early; each alert of its kinds still open is sent once, as
    /// `alert.reminder`. One that has ended already: 409.
    pub async fn end_silence(&self, site_id: &SiteId, id: &str, by: &Actor) -> ServiceResult<()> {
        let (service, site_id) = (self.clone(), site_id.clone());
        let (id, by) = (id.to_string(), by.clone());
        self.detached(async move {
            let (site, mut write) = service.begin(&site_id).await?;
            let silence = write
                .reads()
                .silence(&site.id, &id)
                .await?
                .ok_or_else(|| ServiceError::not_found(format!("silence {id:?}")))?;
            let now = service.clock.now();
            let mut tx = write.transaction().await?;
            if !tx.end_silence(&site.id, &id, now, &by).await? {
                return Err(ServiceError::Conflict(format!(
                    "silence {id} ended at {}",
                    time_text(&silence.ends())
                )));
            }
            let queued = send_silence_end(&mut *tx, &site.id, &id, now).await?;
            let entry = AuditEntry::new(now, &by, Action::SilenceEnded, &id, &silence.reason);
            tx.record_audit(Some(&site.id), &entry).await?;
            tx.commit().await?;
            tracing::info!(site = %site.id, silence = %id, queued, "silence ended");
            Ok(())
        })
        .await
    }
}

/// What the site's silences in force at `at` hold back of the events
/// `transitions` queue; asked only when they queue some.
pub(super) async fn silenced_for(
    tx: &mut dyn Writes,
    site_id: &SiteId,
    at: DateTime<FixedOffset>,
    transitions: &[Transition],
) -> ServiceResult<SilencedKinds> {
    if transitions.is_empty() {
        return Ok(SilencedKinds::default());
    }
    Ok(SilencedKinds::of(&tx.silences(site_id, at).await?))
}

/// Claims the end of the site's silence `id` and reminds each alert still open
/// that it held back (unless another silence holds it); answers how many.
async fn send_silence_end(
    tx: &mut dyn Writes,
    site_id: &SiteId,
    id: &str,
    now: DateTime<FixedOffset>,
) -> ServiceResult<usize> {
    let Some(ended) = tx.claim_silence_end(site_id, id, now).await? else {
        return Ok(0);
    };
    let reminded = ended.reminded_at_end(&tx.open_alerts(site_id).await?);
    let silenced = SilencedKinds::of(&tx.silences(site_id, now).await?);
    Ok(tx.remind(site_id, &reminded, now, &silenced).await?)
}
