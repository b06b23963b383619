//! The delivery worker: sends due deliveries from the outbox, records every try,
//! and schedules the next one. All its state is in the database, so a restart
//! picks up where it stopped; an attempt cut short by a stop is simply sent again,
//! under the same `webhook-id`, which is what receivers deduplicate by.

use std::collections::HashMap;
use std::sync::Arc;
use std::time::{Duration, Instant};

use axum::http::header::{CONTENT_TYPE, RETRY_AFTER, USER_AGENT};
use chrono::{DateTime, FixedOffset, Utc};
use sqlx::SqlitePool;
use tokio::sync::Notify;
use tokio::task::{Id, JoinSet};
use tokio_util::sync::CancellationToken;

use super::schedule::{Schedule, parse_retry_after};
use super::{DeliveryStatus, signing};
use crate::config::AlertSettings;
use crate::db;

/// The outbox is looked at least this often, besides when woken after a commit.
const POLL: Duration = Duration::from_secs(1);
/// Tries in flight at once, so that one slow receiver does not hold up the others.
const MAX_IN_FLIGHT: usize = 16;

/// A pending delivery with what it takes to send it.
#[derive(sqlx::FromRow)]
struct Pending {
    id: i64,
    attempts: i64,
    next_attempt_us: i64,
    event_id: String,
    body: String,
    url: String,
    secret: String,
}

/// What a try came to.
struct Outcome {
    status_code: Option<u16>,
    error: Option<String>,
    retry_after: Option<Duration>,
}

impl Outcome {
    fn delivered(&self) -> bool {
        self.status_code.is_some_and(|c| (200..300).contains(&c))
    }
}

pub struct Worker {
    pool: SqlitePool,
    client: reqwest::Client,
    schedule: Schedule,
    timeout: Duration,
}

impl Worker {
    pub fn new(pool: SqlitePool, settings: &AlertSettings) -> anyhow::Result<Self> {
        let timeout = settings.webhook_timeout();
        let client = reqwest::Client::builder()
            .timeout(timeout)
            // A redirect is an answer that is not 2xx: retried, never followed.
            .redirect(reqwest::redirect::Policy::none())
            .build()?;
        Ok(Self {
            pool,
            client,
            schedule: Schedule::new(&settings.webhook_retry_s),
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
    /// The earliest pending deliveries, due or not, of webhooks still there.
    async fn pending(&self, limit: usize) -> sqlx::Result<Vec<Pending>> {
        sqlx::query_as(
            "SELECT d.id, d.attempts, d.next_attempt_us, e.id AS event_id, e.body, w.url, w.secret
             FROM deliveries d
             JOIN events e ON e.id = d.event_id
             JOIN webhooks w ON w.id = d.webhook_id
             WHERE d.status = 'pending'
             ORDER BY d.next_attempt_us, d.id LIMIT ?",
        )
        .bind(limit as i64)
        .fetch_all(&self.pool)
        .await
    }

    async fn attempt(&self, p: Pending) {
        let started_at = db::now();
        let clock = Instant::now();
        let outcome = self.send(&p).await;
        let took = clock.elapsed();
        if let Err(e) = self.finish(&p, &outcome, started_at, took).await {
            // The delivery stays due, so it is tried again at the next look.
            tracing::error!(delivery = p.id, error = %e, "cannot record a webhook try");
        }
    }

    async fn send(&self, p: &Pending) -> Outcome {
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
        p: &Pending,
        outcome: &Outcome,
        started_at: DateTime<FixedOffset>,
        took: Duration,
    ) -> sqlx::Result<()> {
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
        let now = db::now();
        let next_attempt_us = retry.map_or(now.timestamp_micros(), |wait| {
            now.timestamp_micros() + wait.as_micros() as i64
        });
        let mut tx = db::begin_write(&self.pool).await?;
        sqlx::query(
            "INSERT INTO delivery_attempts (delivery_id, attempt, started_at, duration_ms,
                                            status_code, error)
             VALUES (?, ?, ?, ?, ?, ?)",
        )
        .bind(p.id)
        .bind(tried)
        .bind(db::time_text(&started_at))
        .bind(took.as_millis() as i64)
        .bind(outcome.status_code)
        .bind(&outcome.error)
        .execute(&mut *tx)
        .await?;
        // Only while pending: a webhook deleted meanwhile has cancelled it.
        sqlx::query(
            "UPDATE deliveries SET attempts = ?1, status = ?2, next_attempt_us = ?3,
                 finished_at = CASE WHEN ?2 = 'pending' THEN NULL ELSE ?4 END
             WHERE id = ?5 AND status = 'pending'",
        )
        .bind(tried)
        .bind(status.as_str())
        .bind(next_attempt_us)
        .bind(db::time_text(&now))
        .bind(p.id)
        .execute(&mut *tx)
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
