//! The delivery worker: sends due deliveries from the outbox, records every try,
//! and schedules the next one. All its state is in the database, so a restart
//! picks up where it stopped; an attempt cut short by a stop is simply sent again,
//! under the same `webhook-id`, which is what receivers deduplicate by.

use std::collections::HashMap;
use std::sync::Arc;
use std::time::{Duration, Instant};

use chrono::{DateTime, FixedOffset, Utc};
use reqwest::header::{CONTENT_TYPE, RETRY_AFTER, USER_AGENT};
use tokio::sync::Notify;
use tokio::task::{Id, JoinSet};
use tokio_util::sync::CancellationToken;

use super::schedule::{Schedule, parse_retry_after};
use super::signing;
use crate::domain::time;
use crate::domain::webhook::{DeliveryStatus, DueDelivery, Tried, accepted};
use crate::store::{Store, StoreResult};

/// The outbox is looked at least this often, besides when woken after a commit.
const POLL: Duration = Duration::from_secs(1);
/// Tries in flight at once, so that one slow receiver does not hold up the others.
const MAX_IN_FLIGHT: usize = 16;

/// How deliveries are tried.
#[derive(Debug, Clone)]
pub struct Settings {
    /// The waits before each retry (s), each jittered.
    pub retry_s: Vec<f64>,
    /// A receiver that has not answered within this has failed that try.
    pub timeout: Duration,
}

/// What a try came to.
struct Outcome {
    status_code: Option<u16>,
    error: Option<String>,
    retry_after: Option<Duration>,
}

impl Outcome {
    fn delivered(&self) -> bool {
        accepted(self.status_code)
    }
}

pub struct Worker {
    store: Store,
    client: reqwest::Client,
    schedule: Schedule,
    timeout: Duration,
}

impl Worker {
    pub fn new(store: Store, settings: &Settings) -> anyhow::Result<Self> {
        let timeout = settings.timeout;
        let client = reqwest::Client::builder()
            .timeout(timeout)
            // A redirect is an answer that is not 2xx: retried, never followed.
            .redirect(reqwest::redirect::Policy::none())
            .build()?;
        Ok(Self {
            store,
            client,
            schedule: Schedule::new(&settings.retry_s),
            timeout,
        })
    }

    /// Runs until `cancel`, woken early by `outbox` after a commit that queued events.
    pub async fn run(self, outbox: Arc<Notify>, cancel: CancellationToken) {
        let worker = Arc::new(self);
        let mut in_flight: JoinSet<()> = JoinSet::new();
        // Which delivery each task is trying, so it is not picked up twice.
        let mut busy: HashMap<Id, i64> = HashMap::new();
        loop {
            while let Some(done) = in_flight.try_join_next_with_id() {
                forget(&mut busy, done);
            }
            let wait = match worker.pending(busy.len() + MAX_IN_FLIGHT).await {
                Ok(pending) => {
                    let now = Utc::now().timestamp_micros();
                    let mut wait = POLL;
                    for p in pending {
                        if busy.values().any(|&id| id == p.id) {
                            continue;
                        }
                        if p.next_attempt_us > now {
                            let until = Duration::from_micros((p.next_attempt_us - now) as u64);
                            wait = wait.min(until);
                            break;
                        }
                        if busy.len() < MAX_IN_FLIGHT {
                            let delivery = p.id;
                            let worker = worker.clone();
                            let task = in_flight.spawn(async move { worker.attempt(p).await });
                            busy.insert(task.id(), delivery);
                        }
                    }
                    wait
                }
                Err(e) => {
                    tracing::error!(error = %e, "cannot read the webhook outbox");
                    POLL
                }
            };
            tokio::select! {
                () = cancel.cancelled() => break,
                () = outbox.notified() => {}
                () = tokio::time::sleep(wait) => {}
                Some(done) = in_flight.join_next_with_id(), if !in_flight.is_empty() => {
                    forget(&mut busy, done);
                }
            }
        }
        in_flight.abort_all();
    }
}

fn forget(busy: &mut HashMap<Id, i64>, done: Result<(Id, ()), tokio::task::JoinError>) {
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
    /// The earliest pending deliveries, due or not.
    async fn pending(&self, limit: usize) -> StoreResult<Vec<DueDelivery>> {
        self.store.read().await?.pending_deliveries(limit).await
    }

    async fn attempt(&self, p: DueDelivery) {
        let started_at = time::now();
        let clock = Instant::now();
        let outcome = self.send(&p).await;
        let took = clock.elapsed();
        if let Err(e) = self.finish(&p, &outcome, started_at, took).await {
            // The delivery stays due, so it is tried again at the next look.
            tracing::error!(delivery = p.id, error = %e, "cannot record a webhook try");
        }
    }

    async fn send(&self, p: &DueDelivery) -> Outcome {
        // Signed anew for each try: receivers reject old timestamps.
        let timestamp = Utc::now().timestamp();
        let signature = signing::sign(&p.secret, &p.event_id, timestamp, &p.body);
        let sent = self
            .client
            .post(&p.url)
            .header(CONTENT_TYPE, "application/json")
            .header(
                USER_AGENT,
                concat!("caisson-watch/", env!("CARGO_PKG_VERSION")),
            )
            .header("webhook-id", &p.event_id)
            .header("webhook-timestamp", timestamp.to_string())
            .header("webhook-signature", signature)
            .body(p.body.clone())
            .send()
            .await;
        match sent {
            Ok(response) => Outcome {
                status_code: Some(response.status().as_u16()),
                error: None,
                retry_after: response
                    .headers()
                    .get(RETRY_AFTER)
                    .and_then(|v| v.to_str().ok())
                    .and_then(|v| parse_retry_after(v, Utc::now())),
            },
            Err(e) => Outcome {
                status_code: None,
                error: Some(if e.is_timeout() {
                    format!("no answer within {:.1} s", self.timeout.as_secs_f64())
                } else {
                    // Without the URL: a URL may carry a secret, and viewers see this.
                    format!("{:#}", anyhow::Error::new(e.without_url()))
                }),
                retry_after: None,
            },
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
        let now = time::now();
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
