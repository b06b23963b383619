//! The reads and writes of alarms and their ways out: alerts, silences, webhooks and
//! the outbox.

use super::*;
use async_trait::async_trait;
use caisson_domain::actor::Actor;
use caisson_domain::alert::{Acknowledgement, Alert, AlertKind, Level, Transition};
use caisson_domain::channel::Channel;
use caisson_domain::daily::DailyMail;
use caisson_domain::secret::StoredSecret;
use caisson_domain::silence::{Silence, SilencedKinds};
use caisson_domain::site::SiteId;
use caisson_domain::webhook::{Delivery, DueDelivery, Tried, Webhook};
use chrono::{DateTime, FixedOffset, TimeDelta};

/// `alerts`.
#[async_trait]
pub trait AlertReads: Send {
    /// The kind and level of each open one.
    async fn open_alert_levels(&mut self, site_id: &SiteId)
    -> StoreResult<Vec<(AlertKind, Level)>>;
    /// Open ones, oldest first.
    async fn open_alerts(&mut self, site_id: &SiteId) -> StoreResult<Vec<Alert>>;
    /// The latest `limit` cleared ones, newest first.
    async fn recent_alerts(&mut self, site_id: &SiteId, limit: u32) -> StoreResult<Vec<Alert>>;
    async fn alert(&mut self, site_id: &SiteId, id: i64) -> StoreResult<Option<Alert>>;
    /// Every site's alerts whose reminder is due at `now`: (site, alert, when it
    /// was due, UTC microseconds), the earliest first.
    async fn due_reminders(
        &mut self,
        now: DateTime<FixedOffset>,
    ) -> StoreResult<Vec<(SiteId, i64, i64)>>;
}

#[async_trait]
pub trait AlertWrites: Send {
    /// Raises, moves or clears each alert, and queues its event for every webhook
    /// of the site that wants its kind (held back when `silenced` holds it, as
    /// every queuing write here is told); answers how many events were queued. An
    /// alert that turns red is reminded of `remind_after` later (none: never) and
    /// loses its acknowledgement; one that leaves red has no reminder due.
    async fn record_transitions(
        &mut self,
        site_id: &SiteId,
        reading_id: Option<i64>,
        transitions: &[Transition],
        at: DateTime<FixedOffset>,
        remind_after: Option<TimeDelta>,
        silenced: &SilencedKinds,
    ) -> StoreResult<usize>;
    /// Acknowledges an open alert (again, if it was), stops its reminders and
    /// queues `alert.acknowledged`; `None` when the site has no such open alert.
    async fn acknowledge(
        &mut self,
        site_id: &SiteId,
        alert_id: i64,
        ack: &Acknowledgement,
        silenced: &SilencedKinds,
    ) -> StoreResult<Option<Alert>>;
    /// Claims the reminder of an alert due at `due_us` (UTC microseconds), if it is
    /// still due then (open, red, not acknowledged, not claimed since), queues
    /// `alert.reminder` and makes `next` the next one; answers whether it did.
    async fn send_reminder(
        &mut self,
        site_id: &SiteId,
        alert_id: i64,
        due_us: i64,
        next: Option<DateTime<FixedOffset>>,
        at: DateTime<FixedOffset>,
        silenced: &SilencedKinds,
    ) -> StoreResult<bool>;
    /// Queues `alert.reminder` of each of the site's alerts `alert_ids` still open,
    /// as it is now; answers how many were queued.
    async fn remind(
        &mut self,
        site_id: &SiteId,
        alert_ids: &[i64],
        at: DateTime<FixedOffset>,
        silenced: &SilencedKinds,
    ) -> StoreResult<usize>;
}

/// `silences`.
#[async_trait]
pub trait SilenceReads: Send {
    /// The site's silences that hold at `now`, the first to end first.
    async fn silences(
        &mut self,
        site_id: &SiteId,
        now: DateTime<FixedOffset>,
    ) -> StoreResult<Vec<Silence>>;
    async fn silence(&mut self, site_id: &SiteId, id: &str) -> StoreResult<Option<Silence>>;
    /// Every site's silences that have ended by `now` and whose end was not sent
    /// yet: (site, silence).
    async fn ended_silences(
        &mut self,
        now: DateTime<FixedOffset>,
    ) -> StoreResult<Vec<(SiteId, String)>>;
}

#[async_trait]
pub trait SilenceWrites: Send {
    async fn insert_silence(&mut self, site_id: &SiteId, silence: &Silence) -> StoreResult<()>;
    /// Ends a silence that still holds at `at`; `false` when none such.
    async fn end_silence(
        &mut self,
        site_id: &SiteId,
        id: &str,
        at: DateTime<FixedOffset>,
        by: &Actor,
    ) -> StoreResult<bool>;
    /// Claims the end of a silence that has ended by `at` and was not sent yet;
    /// answers the silence (`None`: not claimed, another did it or it has not
    /// ended). What its end sends is the caller's to queue (`remind`).
    async fn claim_silence_end(
        &mut self,
        site_id: &SiteId,
        id: &str,
        at: DateTime<FixedOffset>,
    ) -> StoreResult<Option<Silence>>;
}

/// `webhooks`.
#[async_trait]
pub trait WebhookReads: Send {
    /// The site's webhooks not deleted, oldest first.
    async fn webhooks(&mut self, site_id: &SiteId) -> StoreResult<Vec<Webhook>>;
    /// The site's channels not deleted, oldest first.
    async fn channels(&mut self, site_id: &SiteId) -> StoreResult<Vec<Channel>>;
}

#[async_trait]
pub trait WebhookWrites: Send {
    async fn insert_webhook(&mut self, webhook: &Webhook, secret: &StoredSecret)
    -> StoreResult<()>;
    /// A channel, a receiver of the outbox as a webhook is (`secret`: empty for none).
    async fn insert_channel(&mut self, channel: &Channel, secret: &StoredSecret)
    -> StoreResult<()>;
    /// Deletes it and cancels what was still to be delivered to it; `false` when
    /// the site has no such webhook.
    async fn delete_webhook(
        &mut self,
        site_id: &SiteId,
        id: &str,
        at: DateTime<FixedOffset>,
    ) -> StoreResult<bool>;
}

/// `events`, `deliveries` and `delivery_attempts`: the outbox.
#[async_trait]
pub trait OutboxReads: Send {
    /// The site's latest `limit` deliveries with their tries, newest first.
    async fn deliveries(&mut self, site_id: &SiteId, limit: u32) -> StoreResult<Vec<Delivery>>;
    /// The `limit` pending deliveries due first, due or not, at most `per_webhook`
    /// of each webhook (so one that never answers cannot fill the list).
    async fn pending_deliveries(
        &mut self,
        limit: usize,
        per_webhook: usize,
    ) -> StoreResult<Vec<DueDelivery>>;
    /// How many tries of deliveries there have been, of every site, by the
    /// receiver's status code (`None`: no answer).
    async fn tries_by_status(&mut self) -> StoreResult<Vec<(Option<u16>, i64)>>;
    async fn event_exists(&mut self, id: &str) -> StoreResult<bool>;
}

#[async_trait]
pub trait OutboxWrites: Send {
    /// Records a try, and the delivery's state after it if it is still pending
    /// (a webhook deleted meanwhile has cancelled it); its claim is released.
    async fn record_try(&mut self, tried: &Tried) -> StoreResult<()>;
    /// Queues a delivered delivery's event for each of `recipients` (an SMS
    /// channel's numbers) in a pending delivery of its own, due at `at`; nothing
    /// when it is not delivered (cancelled meanwhile).
    /// Queues `mail` for the channel `channel_id`, due at `at`, unless an event of
    /// its id is queued already (`false`).
    async fn queue_daily_mail(
        &mut self,
        mail: &DailyMail,
        channel_id: &str,
        at: DateTime<FixedOffset>,
    ) -> StoreResult<bool>;
    async fn fan_out(
        &mut self,
        delivery_id: i64,
        recipients: &[String],
        at: DateTime<FixedOffset>,
    ) -> StoreResult<()>;
    /// Claims for `claimant` until `until_us` (UTC µs) those of `ids` that are
    /// pending, due at `now_us` and not held by another claimant's claim that has
    /// not expired; answers the ids it now holds. Several processes may serve one
    /// database: a delivery is tried only by the holder of its claim.
    async fn claim_deliveries(
        &mut self,
        ids: &[i64],
        claimant: &str,
        now_us: i64,
        until_us: i64,
    ) -> StoreResult<Vec<i64>>;
    /// Extends every claim `claimant` holds to `until_us`: its heartbeat.
    async fn renew_claims(&mut self, claimant: &str, until_us: i64) -> StoreResult<()>;
}
