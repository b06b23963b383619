//! The delivery worker: sends due deliveries from the outbox, records every try,
//! and schedules the next one. All its state is in the database, so a restart
//! picks up where it stopped; an attempt cut short by a stop is simply sent again,
//! under the same `webhook-id`, which is what receivers deduplicate by.

use std::collections::HashMap;
use std::net::{IpAddr, SocketAddr};
use std::sync::Arc;
use std::time::{Duration, Instant};

use anyhow::Context as _;
use backon::{ExponentialBuilder, Retryable};
use base64::Engine;
use base64::engine::general_purpose::STANDARD;
use chrono::{DateTime, FixedOffset};
use lettre::message::header::ContentType;
use lettre::message::{Attachment, Mailbox, MultiPart, SinglePart};
use lettre::transport::smtp::authentication::Credentials;
use lettre::transport::smtp::client::{Tls, TlsParameters};
use lettre::{AsyncSmtpTransport, AsyncTransport, Message, Tokio1Executor};
use percent_encoding::percent_decode_str;
use reqwest::header::{CONTENT_TYPE, RETRY_AFTER, USER_AGENT};
use tokio::sync::Notify;
use tokio::task::{Id, JoinSet};
use tokio_util::sync::CancellationToken;

use super::schedule::{Schedule, parse_retry_after};
use super::signing;
use caisson_domain::alert::{AlertEvent, Change, Level};
use caisson_domain::channel::{self, ChannelKind, ChannelSettings, Context};
use caisson_domain::daily::{DAILY_REPORT_EVENT, DailyMail};
use caisson_domain::duty::Person;
use caisson_domain::i18n::Lang;
use caisson_domain::prediction::Prediction;
use caisson_domain::secret::SigningSecret;
use caisson_domain::time::SharedClock;
use caisson_domain::webhook::{
    DeliveryStatus, DueDelivery, Tried, WebhookPolicy, accepted, blocked_address,
};
use caisson_store::{Store, StoreResult};

/// The outbox is looked at least this often, besides when woken after a commit.
const POLL: Duration = Duration::from_secs(1);
/// Tries started within `SLOW` that may be in flight at once.
const MAX_IN_FLIGHT: usize = 16;
/// A try in flight longer than this no longer holds one of the `MAX_IN_FLIGHT`
/// slots, so that receivers that never answer cannot take every slot and hold up
/// other sites' alerts (by more than this).
const SLOW: Duration = Duration::from_millis(500);
/// Tries in flight at once, slow ones included: each holds a socket.
const MAX_IN_FLIGHT_SLOW: usize = 256;
/// Tries in flight to one webhook at once, so that a receiver that never answers
/// holds up only its own deliveries, not every site's.
const MAX_IN_FLIGHT_PER_WEBHOOK: usize = 2;
/// A receiver that does not take the connection within this (or the try's
/// timeout, if shorter) has failed the try: a dead host fails fast.
const CONNECT_TIMEOUT: Duration = Duration::from_secs(3);

/// How long a claim on a delivery holds unless renewed: a process killed while it
/// tried one leaves it to another process after this. Renewed every third of it
/// while the try lasts, so no two live processes try one delivery at once.
const LEASE: Duration = Duration::from_secs(15);

/// How deliveries are tried.
#[derive(Debug, Clone)]
pub struct Settings {
    /// The waits before each retry (s), each jittered.
    pub retry_s: Vec<f64>,
    /// A receiver that has not answered within this has failed that try.
    pub timeout: Duration,
    pub policy: WebhookPolicy,
    /// `--public-url`, for the links in channels' messages.
    pub public_url: Option<String>,
    /// `--smtp-url` and `--smtp-from`, for email channels.
    pub smtp: Option<(String, String)>,
}

/// What a try came to.
struct Outcome {
    status_code: Option<u16>,
    error: Option<String>,
    retry_after: Option<Duration>,
    /// Done without an HTTP answer: an email the SMTP server took, an event not
    /// for this receiver (a channel's levels), or an SMS channel's list made into
    /// `fan_out`.
    finished: bool,
    /// The numbers to queue a delivery of the event each for, once this is recorded.
    fan_out: Vec<String>,
}

impl Outcome {
    fn delivered(&self) -> bool {
        self.finished || (accepted(self.status_code) && self.error.is_none())
    }

    fn finished() -> Self {
        Outcome {
            status_code: None,
            error: None,
            retry_after: None,
            finished: true,
            fan_out: Vec::new(),
        }
    }

    fn failed(error: String) -> Self {
        Outcome {
            status_code: None,
            error: Some(error),
            retry_after: None,
            finished: false,
            fan_out: Vec::new(),
        }
    }
}

pub struct Worker {
    store: Store,
    /// This worker's name on its claims.
    claimant: String,
    /// What the outbox's times, the leases and the waits are read on.
    clock: SharedClock,
    client: reqwest::Client,
    schedule: Schedule,
    timeout: Duration,
    policy: WebhookPolicy,
    public_url: Option<String>,
    smtp: Option<Smtp>,
}

/// The SMTP server email channels go through, and who they are from.
struct Smtp {
    transport: AsyncSmtpTransport<Tokio1Executor>,
    from: Mailbox,
}

impl Smtp {
    /// `smtp://[user:pass@]host[:port]` (STARTTLS when the server offers it, port
    /// 25 unless given) or `smtps://…` (TLS from the start, port 465).
    fn new(url: &str, from: &str, timeout: Duration) -> anyhow::Result<Self> {
        let parsed = reqwest::Url::parse(url).context("--smtp-url is not a URL")?;
        let host = parsed.host_str().context("--smtp-url names no host")?;
        let tls = TlsParameters::new(host.to_string())?;
        let (tls, port) = match parsed.scheme() {
            "smtp" => (Tls::Opportunistic(tls), 25),
            "smtps" => (Tls::Wrapper(tls), 465),
            other => anyhow::bail!("--smtp-url must be smtp:// or smtps://, not {other}://"),
        };
        let mut transport = AsyncSmtpTransport::<Tokio1Executor>::builder_dangerous(host)
            .port(parsed.port().unwrap_or(port))
            .tls(tls)
            .timeout(Some(timeout));
        if !parsed.username().is_empty() {
            let decode = |s: &str| percent_decode_str(s).decode_utf8_lossy().into_owned();
            transport = transport.credentials(Credentials::new(
                decode(parsed.username()),
                decode(parsed.password().unwrap_or_default()),
            ));
        }
        Ok(Self {
            transport: transport.build(),
            from: from.parse().context("--smtp-from is not an address")?,
        })
    }
}

/// A name's addresses without those alerts may not go to: what the client
/// connects to is what was checked. No address left fails the try.
struct PublicOnly;

/// The try's error when an address is not one alerts may go to.
#[derive(Debug, thiserror::Error)]
#[error("blocked_address: {ip} is a {why} address (--webhook-allow-private allows it)")]
struct Blocked {
    ip: IpAddr,
    why: &'static str,
}

impl Blocked {
    fn check(ip: IpAddr) -> Result<(), Blocked> {
        match blocked_address(ip) {
            Some(why) => Err(Blocked { ip, why }),
            None => Ok(()),
        }
    }
}

impl reqwest::dns::Resolve for PublicOnly {
    fn resolve(&self, name: reqwest::dns::Name) -> reqwest::dns::Resolving {
        let host = name.as_str().to_string();
        Box::pin(async move {
            let all: Vec<SocketAddr> = tokio::net::lookup_host((host.as_str(), 0)).await?.collect();
            let public: Vec<SocketAddr> = all
                .iter()
                .copied()
                .filter(|a| blocked_address(a.ip()).is_none())
                .collect();
            match (public.is_empty(), all.first()) {
                (true, Some(first)) => Err(Box::new(Blocked::check(first.ip()).unwrap_err()) as _),
                _ => Ok(Box::new(public.into_iter()) as reqwest::dns::Addrs),
            }
        })
    }
}

impl Worker {
    pub fn new(store: Store, clock: SharedClock, settings: &Settings) -> anyhow::Result<Self> {
        let timeout = settings.timeout;
        let mut client = reqwest::Client::builder()
            .timeout(timeout)
            .connect_timeout(timeout.min(CONNECT_TIMEOUT))
            // A redirect is an answer that is not 2xx: retried, never followed.
            .redirect(reqwest::redirect::Policy::none())
            // A proxy would be what is connected to, not the checked address.
            .no_proxy();
        if !settings.policy.allow_private {
            client = client.dns_resolver(PublicOnly);
        }
        Ok(Self {
            store,
            claimant: uuid::Uuid::new_v4().to_string(),
            clock,
            client: client.build()?,
            schedule: Schedule::new(&settings.retry_s),
            timeout,
            policy: settings.policy.clone(),
            public_url: settings.public_url.clone(),
            smtp: settings
                .smtp
                .as_ref()
                .map(|(url, from)| Smtp::new(url, from, timeout))
                .transpose()?,
        })
    }

    /// Runs until `cancel`, woken early by `outbox` after a commit that queued events.
    pub async fn run(self, outbox: Arc<Notify>, cancel: CancellationToken) {
        // The name its claims bear in the database, for an operator looking there.
        tracing::info!(claimant = %self.claimant, "webhook worker started");
        let worker = Arc::new(self);
        let mut in_flight: JoinSet<()> = JoinSet::new();
        // Which delivery (and webhook) each task is trying, so it is not picked up
        // twice, and since when.
        let mut busy: HashMap<Id, Busy> = HashMap::new();
        let clock = worker.clock.clone();
        let mut renewed = clock.instant();
        loop {
            while let Some(done) = in_flight.try_join_next_with_id() {
                forget(&mut busy, done);
            }
            // Each webhook has at most `per_webhook` rows, so this reaches past
            // every busy webhook's to the others'.
            let limit = 2 * MAX_IN_FLIGHT_PER_WEBHOOK * (busy.len() + MAX_IN_FLIGHT);
            let wait = match worker.pending(limit).await {
                Ok(pending) => {
                    let now = clock.now().timestamp_micros();
                    let mut wait = POLL;
                    let mut fresh = 0;
                    for b in busy.values() {
                        if let Some(left) = SLOW.checked_sub(clock.instant() - b.since) {
                            fresh += 1;
                            // Looked at again when it turns slow and frees its slot.
                            wait = wait.min(left);
                        }
                    }
                    let mut chosen: Vec<DueDelivery> = Vec::new();
                    for p in pending {
                        let to_webhook = busy.values().map(|b| &b.webhook_id);
                        let to_webhook = to_webhook.chain(chosen.iter().map(|c| &c.webhook_id));
                        if busy.values().any(|b| b.delivery_id == p.id)
                            || to_webhook.filter(|w| **w == p.webhook_id).count()
                                >= MAX_IN_FLIGHT_PER_WEBHOOK
                        {
                            continue;
                        }
                        if p.next_attempt_us > now {
                            let until = Duration::from_micros((p.next_attempt_us - now) as u64);
                            wait = wait.min(until);
                            break;
                        }
                        if fresh + chosen.len() < MAX_IN_FLIGHT
                            && busy.len() + chosen.len() < MAX_IN_FLIGHT_SLOW
                        {
                            chosen.push(p);
                        }
                    }
                    // Only those claimed: another process may be trying the rest.
                    for p in worker.claim(chosen).await {
                        let tried = Busy {
                            delivery_id: p.id,
                            webhook_id: p.webhook_id.clone(),
                            since: clock.instant(),
                        };
                        let worker = worker.clone();
                        let task = in_flight.spawn(async move { worker.attempt(p).await });
                        busy.insert(task.id(), tried);
                    }
                    wait
                }
                Err(e) => {
                    tracing::error!(error = %e, "cannot read the webhook outbox");
                    POLL
                }
            };
            if !busy.is_empty() && clock.instant() - renewed >= LEASE / 3 {
                worker.renew().await;
                renewed = clock.instant();
            }
            tokio::select! {
                () = cancel.cancelled() => break,
                () = outbox.notified() => {}
                () = clock.sleep(wait) => {}
                Some(done) = in_flight.join_next_with_id(), if !in_flight.is_empty() => {
                    forget(&mut busy, done);
                }
            }
        }
        in_flight.abort_all();
    }
}

/// How a try's record is retried: from 0.2 s, doubling up to 4 s, jittered,
/// about 20 s in all (longer than a database's restart, and than the claim's
/// lease, which the worker renews while the try is busy).
fn record_retries() -> ExponentialBuilder {
    ExponentialBuilder::default()
        .with_min_delay(Duration::from_millis(200))
        .with_max_delay(Duration::from_secs(4))
        .with_max_times(8)
        .with_jitter()
}

/// The address a URL names directly, if it names one.
fn literal_ip(url: &str) -> Option<IpAddr> {
    match reqwest::Url::parse(url).ok()?.host()? {
        url::Host::Ipv4(v4) => Some(IpAddr::V4(v4)),
        url::Host::Ipv6(v6) => Some(IpAddr::V6(v6)),
        url::Host::Domain(_) => None,
    }
}

/// A try in flight.
struct Busy {
    delivery_id: i64,
    webhook_id: String,
    since: Instant,
}

fn forget(busy: &mut HashMap<Id, Busy>, done: Result<(Id, ()), tokio::task::JoinError>) {
    let id = match done {
        Ok((id, ())) => id,
        Err(e) => {
            tracing::error!(error = %e, "a webhook delivery task failed");
            e.id()
        }
    };
    busy.remove(&id);
}

impl Worker {
    /// The earliest pending deliveries, due or not: of each webhook, those it may
    /// have in flight and as many again.
    async fn pending(&self, limit: usize) -> StoreResult<Vec<DueDelivery>> {
        let per_webhook = 2 * MAX_IN_FLIGHT_PER_WEBHOOK;
        let mut conn = self.store.read().await?;
        conn.pending_deliveries(limit, per_webhook).await
    }

    /// Those of `due` this worker now holds the claim of; none when the database
    /// cannot say (they are looked at again at the next turn).
    async fn claim(&self, due: Vec<DueDelivery>) -> Vec<DueDelivery> {
        if due.is_empty() {
            return due;
        }
        let ids: Vec<i64> = due.iter().map(|p| p.id).collect();
        let now = self.clock.now().timestamp_micros();
        let until = now + LEASE.as_micros() as i64;
        let claimed = async {
            let mut tx = self.store.write().await?;
            let claimed = tx
                .claim_deliveries(&ids, &self.claimant, now, until)
                .await?;
            tx.commit().await?;
            StoreResult::Ok(claimed)
        };
        match claimed.await {
            Ok(claimed) => due
                .into_iter()
                .filter(|p| claimed.contains(&p.id))
                .collect(),
            Err(e) => {
                tracing::error!(error = %e, "cannot claim webhook deliveries");
                Vec::new()
            }
        }
    }

    /// The heartbeat of this worker's claims while it tries them.
    async fn renew(&self) {
        let until = self.clock.now().timestamp_micros() + LEASE.as_micros() as i64;
        let renewed = async {
            let mut tx = self.store.write().await?;
            tx.renew_claims(&self.claimant, until).await?;
            tx.commit().await
        };
        if let Err(e) = renewed.await {
            tracing::error!(error = %e, "cannot renew the claims on webhook deliveries");
        }
    }

    async fn attempt(&self, p: DueDelivery) {
        let started_at = self.clock.now();
        let started = self.clock.instant();
        let outcome = self.send(&p).await;
        let took = self.clock.instant() - started;
        // The try was sent: unrecorded, it would be sent again, so its record is
        // retried through a short outage (the claim is renewed meanwhile).
        let recorded = (|| self.finish(&p, &outcome, started_at, took))
            .retry(record_retries())
            .sleep(tokio::time::sleep)
            .notify(|e, wait| {
                tracing::warn!(delivery = p.id, error = %e, wait_s = wait.as_secs_f64(),
                    "cannot record a webhook try yet; retrying");
            })
            .await;
        if let Err(e) = recorded {
            // The delivery stays due, so it is tried again at the next look.
            self.store.health().count_unrecorded_try();
            tracing::error!(delivery = p.id, error = %e,
                "cannot record a webhook try; it will be sent again");
        }
    }

    async fn send(&self, p: &DueDelivery) -> Outcome {
        let secret = match p.secret.open(self.policy.seal_key.as_ref()) {
            Ok(secret) => secret,
            Err(e) => return Outcome::failed(e.to_string()),
        };
        if let Some(channel) = &p.channel {
            return match channel {
                Ok(settings) => self.send_to_channel(p, settings, secret).await,
                Err(e) => Outcome::failed(format!("the channel's settings do not read: {e}")),
            };
        }
        // Signed anew for each try: receivers reject old timestamps.
        let timestamp = self.clock.now().timestamp();
        let signature = signing::sign(&secret, &p.event_id, timestamp, &p.body);
        let request = self
            .client
            .post(&p.url)
            .header("webhook-id", &p.event_id)
            .header("webhook-timestamp", timestamp.to_string())
            .header("webhook-signature", signature)
            .body(p.body.clone());
        self.post(&p.url, request, false).await
    }

    /// A channel's message of the event `p` carries: the robot's card, or the
    /// gateway's body; signed as the robot's documentation says.
    async fn send_to_channel(
        &self,
        p: &DueDelivery,
        settings: &ChannelSettings,
        secret: SigningSecret,
    ) -> Outcome {
        if p.event_type == DAILY_REPORT_EVENT {
            return match serde_json::from_str::<DailyMail>(&p.body) {
                Ok(mail) if settings.kind == ChannelKind::Email => {
                    self.send_daily_mail(&settings.to, mail).await
                }
                Ok(_) => Outcome::failed("only an email channel sends the daily report".into()),
                Err(e) => Outcome::failed(format!("the daily report does not read: {e}")),
            };
        }
        let event: AlertEvent = match serde_json::from_str(&p.body) {
            Ok(event) => event,
            Err(e) => return Outcome::failed(format!("the event does not read: {e}")),
        };
        if !channel::wants(settings, &event) {
            return Outcome {
                error: Some(format!("not sent: {} is not among its levels", event.level)),
                ..Outcome::finished()
            };
        }
        let (people, lang) = self.on_duty(&event).await;
        let reach = |of: fn(&Person) -> &Option<String>| {
            let mut all: Vec<String> = Vec::new();
            let theirs = people.iter().filter_map(|p| of(p).clone());
            for to in settings.to.iter().cloned().chain(theirs) {
                if !all.contains(&to) {
                    all.push(to);
                }
            }
            all
        };
        if settings.kind == ChannelKind::Email {
            return self.send_email(&reach(|p| &p.email), &event, lang).await;
        }
        // The secret's text is what the robots' signatures are keyed by.
        let secret = Some(secret.reveal()).filter(|s| !s.is_empty());
        let mut context = self.context(&event, lang).await;
        context.mentions = people.iter().filter_map(|p| p.mention.clone()).collect();
        let mut url = p.url.clone();
        let body = match settings.kind {
            ChannelKind::Sms => {
                // The gateway's `{to}` is one number: the list (its own and the
                // shift's) becomes a delivery for each, tried and retried apart.
                let Some(number) = &p.recipient else {
                    let numbers = reach(|p| &p.phone);
                    if numbers.is_empty() {
                        return Outcome::failed(
                            "nobody to send to: no number, no one on duty".into(),
                        );
                    }
                    return Outcome {
                        error: Some(format!("queued for each of {} numbers", numbers.len())),
                        fan_out: numbers,
                        ..Outcome::finished()
                    };
                };
                let template = settings.template.as_deref().unwrap_or("{}");
                let filled = channel::fill(template, number, &channel::short_text(&event, lang));
                return self
                    .post(&url, self.client.post(&url).body(filled), false)
                    .await;
            }
            ChannelKind::Dingtalk => {
                let body = channel::robot_body(settings.kind, &event, &context);
                if let Some(secret) = &secret {
                    let ms = self.clock.now().timestamp_millis();
                    let sign = channel::dingtalk_sign(secret, ms);
                    if let Ok(mut signed) = reqwest::Url::parse(&url) {
                        signed
                            .query_pairs_mut()
                            .append_pair("timestamp", &ms.to_string())
                            .append_pair("sign", &sign);
                        url = signed.into();
                    }
                }
                body
            }
            ChannelKind::Feishu => {
                let mut body = channel::robot_body(settings.kind, &event, &context);
                if let Some(secret) = &secret {
                    let s = self.clock.now().timestamp();
                    body["timestamp"] = s.to_string().into();
                    body["sign"] = channel::feishu_sign(secret, s).into();
                }
                body
            }
            ChannelKind::Wecom | ChannelKind::Email => {
                channel::robot_body(settings.kind, &event, &context)
            }
        };
        let request = self.client.post(&url).body(body.to_string());
        self.post(&url, request, true).await
    }

    /// An email of the event to the channel's addresses: its subject the site,
    /// kind and level, its body plain and HTML.
    async fn send_email(&self, to: &[String], event: &AlertEvent, lang: Lang) -> Outcome {
        let context = self.context(event, lang).await;
        let body = MultiPart::alternative_plain_html(
            channel::markdown(event, &context),
            channel::html(event, &context),
        );
        self.mail(to, channel::title(event, lang), body).await
    }

    /// The daily report to the channel's addresses: the printable page, with its
    /// workbook attached.
    async fn send_daily_mail(&self, to: &[String], mail: DailyMail) -> Outcome {
        let xlsx = match STANDARD.decode(&mail.xlsx) {
            Ok(xlsx) => xlsx,
            Err(e) => return Outcome::failed(format!("the workbook does not read: {e}")),
        };
        let xlsx_type =
            ContentType::parse("application/vnd.openxmlformats-officedocument.spreadsheetml.sheet")
                .expect("a content type");
        let body = MultiPart::mixed()
            .singlepart(SinglePart::html(mail.html.clone()))
            .singlepart(Attachment::new(mail.file_name()).body(xlsx, xlsx_type));
        self.mail(to, mail.subject, body).await
    }

    async fn mail(&self, to: &[String], subject: String, body: MultiPart) -> Outcome {
        let Some(smtp) = &self.smtp else {
            return Outcome::failed("no --smtp-url: email cannot be sent".into());
        };
        if to.is_empty() {
            return Outcome::failed("nobody to send to: no address, no one on duty".into());
        }
        let mut message = Message::builder().from(smtp.from.clone()).subject(subject);
        for to in to {
            match to.parse::<Mailbox>() {
                Ok(to) => message = message.to(to),
                Err(e) => return Outcome::failed(format!("{to:?} is not an address: {e}")),
            }
        }
        let message = match message.multipart(body) {
            Ok(message) => message,
            Err(e) => return Outcome::failed(format!("the email cannot be made: {e}")),
        };
        match smtp.transport.send(message).await {
            Ok(_) => Outcome::finished(),
            Err(e) => Outcome::failed(format!("SMTP: {e}")),
        }
    }

    /// Who on duty `event` goes to: the shift in force at it, and the next one's
    /// people too for a reminder of a red alert left unacknowledged for the
    /// duty's `escalate_after_min` (none without a duty, or when it cannot be
    /// read); and the language of the site's messages (English without a duty).
    async fn on_duty(&self, event: &AlertEvent) -> (Vec<Person>, Lang) {
        let read = async {
            let mut conn = self.store.read().await?;
            let Some(duty) = conn.duty(&event.site).await? else {
                return StoreResult::Ok((Vec::new(), Lang::default()));
            };
            let escalated = match event.change {
                Change::Reminder if event.level == Level::Red => conn
                    .alert(&event.site, event.alert_id)
                    .await?
                    .is_some_and(|a| {
                        let red_min = (event.at - a.level_since).as_seconds_f64() / 60.0;
                        a.acknowledged.is_none() && red_min >= duty.escalate_after_min
                    }),
                _ => false,
            };
            let people = duty.people_at(event.at, escalated);
            Ok((people.into_iter().cloned().collect(), duty.lang))
        };
        read.await.unwrap_or_else(|e| {
            tracing::warn!(error = %e, "cannot read the duty; sending without it");
            (Vec::new(), Lang::default())
        })
    }

    /// The site's state now, for a message: its stored prediction (none when it
    /// cannot be read: the message goes without it).
    async fn context(&self, event: &AlertEvent, lang: Lang) -> Context {
        let page = self
            .public_url
            .as_ref()
            .map(|base| format!("{}/sites/{}", base.trim_end_matches('/'), event.site));
        let stored = async {
            let json = self
                .store
                .read()
                .await?
                .prediction_json(&event.site)
                .await?;
            StoreResult::Ok(json)
        };
        let prediction = match stored.await {
            Ok(Some(json)) => serde_json::from_str::<Prediction>(&json).ok(),
            _ => None,
        };
        Context {
            depth_m: prediction.as_ref().map(|p| p.state.depth_m),
            ks: prediction.as_ref().map(|p| p.current.ks),
            forecast_depth_m: prediction
                .as_ref()
                .map(|p| p.simulation.final_point.depth_m),
            page,
            mentions: Vec::new(),
            lang,
        }
    }

    /// Sends `request` (JSON) to `url`, which it is for; a robot's answer must also
    /// say it took the message.
    async fn post(&self, url: &str, request: reqwest::RequestBuilder, robot: bool) -> Outcome {
        // A name is checked by the resolver; an address in the URL is not resolved.
        if !self.policy.allow_private
            && let Some(ip) = literal_ip(url)
            && let Err(blocked) = Blocked::check(ip)
        {
            return Outcome::failed(blocked.to_string());
        }
        let sent = request
            .header(CONTENT_TYPE, "application/json")
            .header(
                USER_AGENT,
                concat!("caisson-watch/", env!("CARGO_PKG_VERSION")),
            )
            .send()
            .await;
        match sent {
            Ok(response) => {
                let status_code = Some(response.status().as_u16());
                let retry_after = response
                    .headers()
                    .get(RETRY_AFTER)
                    .and_then(|v| v.to_str().ok())
                    .and_then(|v| parse_retry_after(v, self.clock.now().to_utc()));
                let error = match robot && response.status().is_success() {
                    true => {
                        channel::robot_accepted(&response.text().await.unwrap_or_default()).err()
                    }
                    false => None,
                };
                Outcome {
                    status_code,
                    error,
                    retry_after,
                    finished: false,
                    fan_out: Vec::new(),
                }
            }
            Err(e) if e.is_timeout() => Outcome::failed(format!(
                "no answer within {:.1} s",
                self.timeout.as_secs_f64()
            )),
            Err(e) => {
                let e = anyhow::Error::new(e.without_url());
                match e.chain().find_map(|c| c.downcast_ref::<Blocked>()) {
                    Some(blocked) => Outcome::failed(blocked.to_string()),
                    // Without the URL: a URL may carry a secret, and viewers see this.
                    None => Outcome::failed(format!("{e:#}")),
                }
            }
        }
    }

    async fn finish(
        &self,
        p: &DueDelivery,
        outcome: &Outcome,
        started_at: DateTime<FixedOffset>,
        took: Duration,
    ) -> StoreResult<()> {
        let tried = p.attempts + 1;
        let retry = if outcome.delivered() {
            None
        } else {
            self.schedule.next(tried as usize, outcome.retry_after)
        };
        let status = match (outcome.delivered(), retry) {
            (true, _) => DeliveryStatus::Delivered,
            (false, Some(_)) => DeliveryStatus::Pending,
            (false, None) => DeliveryStatus::Failed,
        };
        let now = self.clock.now();
        let next_attempt_us = retry.map_or(now.timestamp_micros(), |wait| {
            now.timestamp_micros() + wait.as_micros() as i64
        });
        let mut tx = self.store.write().await?;
        tx.record_try(&Tried {
            delivery_id: p.id,
            attempt: tried,
            started_at,
            duration_ms: took.as_millis() as i64,
            status_code: outcome.status_code,
            error: outcome.error.clone(),
            status,
            next_attempt_us,
            finished_at: now,
        })
        .await?;
        if status == DeliveryStatus::Delivered && !outcome.fan_out.is_empty() {
            tx.fan_out(p.id, &outcome.fan_out, now).await?;
        }
        tx.commit().await?;
        let (event, code, error) = (&p.event_id, outcome.status_code, outcome.error.as_deref());
        match status {
            DeliveryStatus::Delivered => {
                tracing::info!(delivery = p.id, %event, tried, code, "webhook delivered");
            }
            DeliveryStatus::Pending => tracing::warn!(
                delivery = p.id, %event, tried, code, error,
                wait_s = retry.map(|w| w.as_secs_f64()),
                "webhook try failed; will retry"
            ),
            _ => tracing::error!(
                delivery = p.id, %event, tried, code, error,
                "webhook delivery failed after its last try"
            ),
        }
        Ok(())
    }
}
