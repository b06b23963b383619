//! The MQTT feed (API.md, "Feeds"): `{prefix}/{site}/readings` subscribed with
//! QoS 1 in a persistent session; a message is the JSON of `POST …/readings`,
//! one reading or an array of them. A message is acknowledged only once its
//! readings are committed or it is refused for good (kept as rejected); one the
//! database could not take is tried again, unacknowledged, so that a restart of
//! the broker or of the service loses nothing. A message delivered again stores
//! nothing new: its readings' `client_id`s, or `mqtt:<taken_at in UTC>`. Arrays
//! of one topic waiting behind each other (a backlog published as arrays) are
//! stored as one import.

use std::sync::Arc;
use std::time::Duration;

use backon::{BackoffBuilder, ExponentialBuilder};
use rumqttc::{
    AsyncClient, ConnectionError, Event, EventLoop, MqttOptions, Packet, Publish, QoS,
    TlsConfiguration, Transport,
};
use tokio::sync::mpsc;
use tokio_rustls::rustls::ClientConfig;
use tokio_util::sync::CancellationToken;

use super::{Service, ServiceError, ServiceResult, feeds};
use caisson_domain::actor::Actor;
use caisson_domain::feed::FeedSource;
use caisson_domain::json::{self, JsonError};
use caisson_domain::reading::{ImportRow, NewReading};
use caisson_domain::site::SiteId;
use caisson_domain::time::time_text;

/// Who the audit trail says recorded a reading of the feed.
const BY_MQTT: &Actor = &Actor::service("feed:mqtt");
/// The waits before reconnecting, and before retrying a message the database
/// did not take: doubled from the first to the last.
const BACKOFF: (Duration, Duration) = (Duration::from_millis(250), Duration::from_secs(10));
const KEEP_ALIVE: Duration = Duration::from_secs(30);
/// Arrays waiting on one topic stored as one import, at most (each at most
/// `max_bytes`): a bound on the import's memory.
const ARRAYS_TOGETHER: usize = 16;

/// Where the feed subscribes, and as whom.
#[derive(Clone)]
pub struct MqttFeed {
    pub host: String,
    pub port: u16,
    /// `mqtts://`: the TLS configuration to reach the broker with.
    pub tls: Option<Arc<ClientConfig>>,
    pub credentials: Option<(String, String)>,
    pub prefix: String,
    pub client_id: String,
    /// Several processes share the subscription under this group
    /// (`$share/{group}/…`): the broker gives each message to one of them.
    pub share: Option<String>,
    /// The largest message taken (the CSV import's limit).
    pub max_bytes: usize,
}

impl MqttFeed {
    /// What is subscribed to.
    pub fn filter(&self) -> String {
        let topics = format!("{}/+/readings", self.prefix);
        match &self.share {
            Some(group) => format!("$share/{group}/{topics}"),
            None => topics,
        }
    }

    /// The site a message's topic is of: `{prefix}/{site}/readings`.
    fn site_of(&self, topic: &str) -> Option<SiteId> {
        topic
            .strip_prefix(self.prefix.as_str())?
            .strip_prefix('/')?
            .strip_suffix("/readings")
            .filter(|site| !site.is_empty() && !site.contains('/'))
            .map(SiteId::from)
    }
}

/// Doubling waits from `BACKOFF.0` up to `BACKOFF.1`, for as long as it takes;
/// built anew to start from the first again.
const RECONNECT: ExponentialBuilder = ExponentialBuilder::new()
    .with_min_delay(BACKOFF.0)
    .with_max_delay(BACKOFF.1)
    .without_max_times();

/// The next wait of `waits` (never ends: `RECONNECT` has no most tries).
fn wait_of(waits: &mut impl Iterator<Item = Duration>) -> Duration {
    waits.next().unwrap_or(BACKOFF.1)
}

impl Service {
    /// Follows the broker of `feed` until `cancel`: connects (again after each
    /// loss, with backoff), subscribes, and hands each message to one task that
    /// stores them in their order and acknowledges each when it is done.
    pub async fn follow_mqtt(self, feed: MqttFeed, cancel: CancellationToken) {
        self.feeds.mqtt(false, self.clock.now());
        let mut options = MqttOptions::new(&feed.client_id, &feed.host, feed.port);
        options
            .set_clean_session(false)
            .set_manual_acks(true)
            .set_keep_alive(KEEP_ALIVE)
            .set_max_packet_size(feed.max_bytes, 64 << 10);
        if let Some((user, password)) = &feed.credentials {
            options.set_credentials(user, password);
        }
        if let Some(tls) = &feed.tls {
            options.set_transport(Transport::tls_with_config(TlsConfiguration::Rustls(
                tls.clone(),
            )));
        }
        let (client, events) = AsyncClient::new(options, 64);
        // Unbounded, yet bounded by the broker: it sends no more than its in-flight
        // window of messages unacknowledged.
        let (messages, mut received) = mpsc::unbounded_channel::<Publish>();
        let taker = {
            let (service, feed, client, cancel) =
                (self.clone(), feed.clone(), client.clone(), cancel.clone());
            tokio::spawn(async move {
                let mut next = None;
                while let Some(first) = match next.take() {
                    Some(message) => Some(message),
                    None => tokio::select! {
                        () = cancel.cancelled() => None,
                        m = received.recv() => m,
                    },
                } {
                    // The arrays of one topic waiting behind it are stored with
                    // it, as one import: a backlog published as many arrays costs
                    // one transaction and one model run, not one each.
                    let mut messages = vec![first];
                    while is_array(&messages[0].payload) && messages.len() < ARRAYS_TOGETHER {
                        match received.try_recv() {
                            Ok(m) if m.topic == messages[0].topic && is_array(&m.payload) => {
                                messages.push(m)
                            }
                            Ok(other) => {
                                next = Some(other);
                                break;
                            }
                            Err(_) => break,
                        }
                    }
                    if !service.take_messages(&feed, &messages, &cancel).await {
                        return;
                    }
                    for message in &messages {
                        if let Err(e) = client.ack(message).await {
                            tracing::warn!(error = %e, "an MQTT acknowledgement could not be queued");
                        }
                    }
                }
            })
        };
        tokio::select! {
            () = cancel.cancelled() => {}
            () = self.poll_broker(&feed, &client, events, messages) => {}
        }
        self.feeds.mqtt(false, self.clock.now());
        taker.abort();
    }

    /// The connection's events, forever: each message to `messages`, a
    /// subscription at every connection, a wait after each loss.
    async fn poll_broker(
        &self,
        feed: &MqttFeed,
        client: &AsyncClient,
        mut events: EventLoop,
        messages: mpsc::UnboundedSender<Publish>,
    ) {
        let mut backoff = RECONNECT.build();
        let mut connected = false;
        loop {
            match events.poll().await {
                Ok(Event::Incoming(Packet::ConnAck(ack))) => {
                    tracing::info!(host = %feed.host, port = feed.port, session_present = ack.session_present, "connected to the MQTT broker");
                    backoff = RECONNECT.build();
                    // Kept by a persistent session, yet asked each time: the
                    // broker's session may have been lost with it.
                    if let Err(e) = client.try_subscribe(feed.filter(), QoS::AtLeastOnce) {
                        tracing::error!(error = %e, "the MQTT subscription could not be queued");
                    }
                }
                // Connected once subscribed: what is published from then on is
                // kept for the session.
                Ok(Event::Incoming(Packet::SubAck(_))) => {
                    connected = true;
                    self.feeds.mqtt(true, self.clock.now());
                }
                Ok(Event::Incoming(Packet::Publish(message))) => {
                    if messages.send(message).is_err() {
                        return;
                    }
                }
                Ok(_) => {}
                Err(e) => {
                    if connected {
                        self.feeds.mqtt(false, self.clock.now());
                        connected = false;
                    }
                    let wait = wait_of(&mut backoff);
                    if let ConnectionError::ConnectionRefused(code) = e {
                        tracing::error!(?code, "the MQTT broker refused the connection");
                    } else {
                        tracing::warn!(error = %e, retry_in_s = wait.as_secs_f64(), "the MQTT connection is lost");
                    }
                    self.clock.sleep(wait).await;
                }
            }
        }
    }

    /// Stores arrays of one topic as one import, trying again while the
    /// database cannot take them; should one be refused for good, each is
    /// taken alone, so that only that one is rejected. `false` when cancelled
    /// before they were done.
    async fn take_messages(
        &self,
        feed: &MqttFeed,
        messages: &[Publish],
        cancel: &CancellationToken,
    ) -> bool {
        let [first, _, ..] = messages else {
            return match messages.first() {
                Some(message) => self.take_message(feed, message, cancel).await,
                None => true,
            };
        };
        let Some(site) = feed.site_of(&first.topic) else {
            return self.take_each(feed, messages, cancel).await;
        };
        let mut backoff = RECONNECT.build();
        loop {
            match self.store_arrays(&site, messages).await {
                Ok(()) => break,
                Err(e) if feeds::passing(&e) => {
                    let wait = wait_of(&mut backoff);
                    tracing::warn!(topic = %first.topic, error = %e, retry_in_s = wait.as_secs_f64(), "MQTT messages wait for the database");
                    tokio::select! {
                        () = cancel.cancelled() => return false,
                        () = self.clock.sleep(wait) => {}
                    }
                }
                Err(_) => return self.take_each(feed, messages, cancel).await,
            }
        }
        for message in messages {
            // Counted as stored, as each would be alone.
            let _ = self
                .settle(
                    FeedSource::Mqtt,
                    Some(&site),
                    &message.topic,
                    &message.payload,
                    Ok(()),
                )
                .await;
        }
        true
    }

    /// Each message taken alone, so that only one refused is rejected; `false`
    /// when cancelled before they were done.
    async fn take_each(
        &self,
        feed: &MqttFeed,
        messages: &[Publish],
        cancel: &CancellationToken,
    ) -> bool {
        for message in messages {
            if !self.take_message(feed, message, cancel).await {
                return false;
            }
        }
        true
    }

    /// The readings of several arrays of the site's topic, in their order, as
    /// one import.
    async fn store_arrays(&self, site: &SiteId, messages: &[Publish]) -> ServiceResult<()> {
        let mut readings = Vec::new();
        for message in messages {
            let array: Vec<NewReading> = json::parse(&message.payload).map_err(invalid)?;
            readings.extend(array);
        }
        self.import_array(site, readings).await
    }

    /// Stores one message, or keeps it as rejected, trying again while the
    /// database cannot take it; `false` when cancelled before it was done.
    async fn take_message(
        &self,
        feed: &MqttFeed,
        message: &Publish,
        cancel: &CancellationToken,
    ) -> bool {
        let mut backoff = RECONNECT.build();
        let topic = &message.topic;
        let site = feed.site_of(topic);
        loop {
            let outcome = self.store_message(site.as_ref(), &message.payload).await;
            let settled = self
                .settle(
                    FeedSource::Mqtt,
                    site.as_ref(),
                    topic,
                    &message.payload,
                    outcome,
                )
                .await;
            match settled {
                Ok(_) => return true,
                Err(e) => {
                    let wait = wait_of(&mut backoff);
                    tracing::warn!(topic = %topic, error = %e, retry_in_s = wait.as_secs_f64(), "an MQTT message waits for the database");
                    tokio::select! {
                        () = cancel.cancelled() => return false,
                        () = self.clock.sleep(wait) => {}
                    }
                }
            }
        }
    }

    /// A message's readings stored: one as a post is, an array as an import.
    async fn store_message(&self, site: Option<&SiteId>, payload: &[u8]) -> ServiceResult<()> {
        let Some(site_id) = site else {
            return Err(ServiceError::Invalid {
                field: Some("topic".into()),
                message: "the topic is not {prefix}/{site}/readings".into(),
            });
        };
        if is_array(payload) {
            let readings: Vec<NewReading> = json::parse(payload).map_err(invalid)?;
            self.import_array(site_id, readings).await
        } else {
            let reading: NewReading = json::parse(payload).map_err(invalid)?;
            self.record_reading(site_id, known(reading), BY_MQTT)
                .await?;
            Ok(())
        }
    }

    /// Readings of the site's topic as an import, numbered from 1.
    async fn import_array(&self, site_id: &SiteId, readings: Vec<NewReading>) -> ServiceResult<()> {
        let rows = readings
            .into_iter()
            .enumerate()
            .map(|(i, reading)| ImportRow {
                row: i + 1,
                reading: known(reading),
                void_reason: None,
            })
            .collect();
        self.import_readings(site_id, rows, BY_MQTT, None).await?;
        Ok(())
    }
}

/// Whether a message is an array of readings (else one reading).
fn is_array(payload: &[u8]) -> bool {
    payload
        .iter()
        .find(|b| !b.is_ascii_whitespace())
        .is_some_and(|&b| b == b'[')
}

/// A reading with its `client_id`, derived from its time when it has none, so
/// that a message delivered again stores nothing new.
fn known(mut reading: NewReading) -> NewReading {
    if reading.client_id.is_none() {
        let utc = reading.taken_at.with_timezone(&chrono::Utc).fixed_offset();
        reading.client_id = Some(format!("mqtt:{}", time_text(&utc)));
    }
    reading
}

fn invalid(e: JsonError) -> ServiceError {
    match e {
        JsonError::Syntax(_) => ServiceError::Invalid {
            field: None,
            message: e.to_string(),
        },
        JsonError::Data { field, message } => ServiceError::Invalid {
            field: Some(field),
            message,
        },
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn feed(share: Option<&str>) -> MqttFeed {
        MqttFeed {
            host: "localhost".into(),
            port: 1883,
            tls: None,
            credentials: None,
            prefix: "caisson".into(),
            client_id: "caisson-watch".into(),
            share: share.map(String::from),
            max_bytes: 1 << 20,
        }
    }

    #[test]
    fn a_topic_names_its_site_between_the_prefix_and_readings() {
        let feed = feed(None);
        assert_eq!(
            feed.site_of("caisson/SB-1/readings").as_deref(),
            Some("SB-1")
        );
        for other in [
            "caisson//readings",
            "caisson/a/b/readings",
            "caissonX/a/readings",
            "caisson/a/alerts",
        ] {
            assert_eq!(feed.site_of(other), None, "{other}");
        }
        assert_eq!(feed.filter(), "caisson/+/readings");
    }

    #[test]
    fn a_shared_subscription_names_its_group() {
        assert_eq!(
            feed(Some("caisson-watch")).filter(),
            "$share/caisson-watch/caisson/+/readings"
        );
    }

    #[test]
    fn reconnecting_waits_double_to_their_ceiling_and_never_give_up() {
        let mut backoff = RECONNECT.build();
        let waits: Vec<Duration> = (0..100).map(|_| wait_of(&mut backoff)).collect();
        assert_eq!(waits[0], BACKOFF.0);
        assert_eq!(waits[1], BACKOFF.0 * 2);
        assert_eq!(waits[7], BACKOFF.1);
        assert_eq!(waits[99], BACKOFF.1);
        assert_eq!(wait_of(&mut RECONNECT.build()), BACKOFF.0);
    }
}
