//! The use cases: what each request of a user, and the first start, does with the
//! store, the model and the caches, each as one function that reads top to bottom.
//! Names the store, the domain and the model; knows nothing of HTTP or SQL.

mod access;
mod alerts;
mod cache;
mod calibration;
mod channels;
mod clock;
mod compute;
mod dashboard;
mod error;
mod feeds;
mod forecast;
mod history;
mod mqtt;
mod oidc;
mod people;
mod prediction;
mod readings;
mod seed;
mod sites;
mod webhooks;
pub mod worker;

use std::collections::HashMap;
use std::future::Future;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::{Arc, Mutex, Weak};
use std::time::Duration;

use chrono::{DateTime, FixedOffset};
use tokio::sync::Notify;
use tokio::sync::mpsc::UnboundedReceiver;

pub use cache::Polled;
pub use clock::SystemClock;
pub use compute::ModelLoad;
pub use error::{ServiceError, ServiceResult};
pub use feeds::FeedStatus;
pub use history::{ChartData, PAGE};
pub use mqtt::MqttFeed;
pub use oidc::{Oidc, OidcSettings, SignOnError};
pub use people::SessionCaller;
pub use seed::{DEMO_SITE_ID, Seeded};

use caisson_domain::access::{TokenHash, hash};
use caisson_domain::people::{PasswordCost, Passwords};
use caisson_domain::site::{Site, SiteId};
use caisson_domain::time::SharedClock;
use caisson_domain::webhook::WebhookPolicy;
use caisson_model::{SimulationRequest, SimulationResponse, simulate_until};
use caisson_store::{
    Deadline, Effects, Observer, Reads, RemoteChange, SiteWrite, Store, within_deadline,
};

/// The service: the store and what is kept beside it. Cheap to clone.
#[derive(Clone)]
pub struct Service {
    store: Store,
    /// What every time the service reads or waits for is read on.
    clock: SharedClock,
    /// Of `CAISSON_WATCH_ADMIN_TOKEN`, which is never stored.
    admin_token_hash: Option<TokenHash>,
    /// Stored predictions as polled; a site write replaces or drops its entry.
    predictions: Arc<cache::Predictions>,
    /// The same, and the workers' wake-ups, as every site write's commit tells.
    after_commit: Arc<AfterCommit>,
    /// Roles of stored tokens; cleared when one is revoked.
    tokens: Arc<cache::Tokens>,
    /// What the background jobs wait on; `after_commit` wakes them after a commit that
    /// left them work.
    jobs: Arc<Notify>,
    webhook_policy: WebhookPolicy,
    model_runs: Arc<compute::ModelRuns>,
    /// A write (of a site, a token, a webhook) not committed within this is
    /// rolled back (`detached`).
    write_timeout: Duration,
    /// Writes of `detached` still running, their requests answered or not.
    writes_running: Arc<AtomicUsize>,
    /// What the feeds did.
    feeds: Arc<FeedStatus>,
    /// Each site as this process's last post to it loaded it: what the next
    /// post's reads gathered ahead are guessed from (a wrong guess costs only
    /// those reads).
    sites_seen: Arc<std::sync::Mutex<std::collections::HashMap<SiteId, Site>>>,
    /// How passwords are hashed and checked.
    passwords: Arc<Passwords>,
    /// When each token's last use was written (`note_token_use`).
    token_uses: Arc<Mutex<HashMap<String, DateTime<FixedOffset>>>>,
    /// The single sign-on provider, when `--oidc-issuer` names one.
    oidc: Option<Arc<Oidc>>,
}

/// How long a write's answer waits, past its deadline, for a commit that was
/// sent to be confirmed, before it answers that the outcome is unknown.
const COMMIT_GRACE: Duration = Duration::from_secs(2);

/// How long `/health` waits for the database: a load balancer's check needs an
/// answer within 2 s.
const PING_DEADLINE: Duration = Duration::from_millis(1500);

/// How the store has fared, for `/metrics`.
#[derive(Debug, Clone, Copy)]
pub struct StorageState {
    /// The last write failed for a full disk, and none has succeeded since.
    pub full: bool,
    /// Webhook tries sent whose outcome could not be recorded even after retries.
    pub unrecorded_tries: u64,
}

/// The most a cached answer may lag behind a change another process committed,
/// as API.md promises ("within 1 s").
const SHARED_STALENESS: Duration = Duration::from_secs(1);

/// Drops from the caches what other processes changed, while the service lives.
async fn forget_changed(
    mut changes: UnboundedReceiver<RemoteChange>,
    predictions: Weak<cache::Predictions>,
    tokens: Weak<cache::Tokens>,
) {
    while let Some(heard) = changes.recv().await {
        let (Some(predictions), Some(tokens)) = (predictions.upgrade(), tokens.upgrade()) else {
            return;
        };
        match heard {
            RemoteChange::Site(id) => predictions.changed(id),
            RemoteChange::Tokens => tokens.clear(),
            RemoteChange::Missed => {
                predictions.clear();
                tokens.clear();
            }
        }
    }
}

/// What the service keeps beside the database, brought up to date by the commit
/// of every site write before the site's lock passes on.
struct AfterCommit {
    predictions: Arc<cache::Predictions>,
    outbox: Arc<Notify>,
    jobs: Arc<Notify>,
}

impl Observer for AfterCommit {
    fn committed(&self, site_id: &SiteId, effects: Option<&Effects>) {
        let Some(effects) = effects else {
            self.predictions.changed(site_id.clone());
            return;
        };
        for (site, json) in &effects.predictions {
            match json {
                Some(json) => self
                    .predictions
                    .replaced(site.clone(), cache::Polled::new(json.clone())),
                None => self.predictions.changed(site.clone()),
            }
        }
        // The worker looks for deliveries only when some were queued.
        if effects.queued > 0 {
            self.outbox.notify_one();
        }
        if effects.jobs {
            self.jobs.notify_one();
        }
    }
}

/// How a service is set up, from the configuration.
pub struct Settings<'a> {
    /// Accepted as admin besides the stored tokens; an empty one (an unset
    /// variable in a compose file) grants nothing.
    pub admin_token: Option<&'a str>,
    pub webhook_policy: WebhookPolicy,
    /// Runs of the model at once.
    pub model_runs: usize,
    /// A write not committed within it is rolled back.
    pub write_timeout: Duration,
    pub password_cost: PasswordCost,
}

impl Service {
    /// `outbox` is notified when alert events are queued; `clock`: what its times
    /// are read on (`SystemClock` but in the tests).
    pub fn new(
        store: Store,
        clock: SharedClock,
        outbox: Arc<Notify>,
        settings: Settings<'_>,
    ) -> Self {
        let Settings {
            admin_token,
            webhook_policy,
            model_runs,
            write_timeout,
            password_cost,
        } = settings;
        let changes = store.changes();
        // Other processes' changes are heard within milliseconds; should one go
        // unheard, nothing older than this is served.
        let ttl = changes.as_ref().map(|_| SHARED_STALENESS);
        let predictions = Arc::new(cache::Cache::with_ttl(ttl, clock.clone()));
        let tokens = Arc::new(cache::Cache::with_ttl(ttl, clock.clone()));
        let jobs = Arc::new(Notify::new());
        let after_commit = Arc::new(AfterCommit {
            predictions: predictions.clone(),
            outbox,
            jobs: jobs.clone(),
        });
        let service = Self {
            store,
            clock,
            admin_token_hash: admin_token.filter(|t| !t.is_empty()).map(hash),
            predictions,
            after_commit,
            tokens,
            jobs,
            webhook_policy,
            model_runs: Arc::new(compute::ModelRuns::new(model_runs)),
            write_timeout,
            writes_running: Arc::default(),
            feeds: Arc::default(),
            sites_seen: Arc::default(),
            passwords: Arc::new(Passwords::new(password_cost)),
            token_uses: Arc::default(),
            oidc: None,
        };
        if let Some(changes) = changes {
            tokio::spawn(forget_changed(
                changes,
                Arc::downgrade(&service.predictions),
                Arc::downgrade(&service.tokens),
            ));
        }
        service
    }

    /// What the workers' site writes tell, as the service's own do: the poll
    /// cache and the wake-ups of the outbox and the background jobs.
    pub fn observer(&self) -> Arc<dyn Observer> {
        self.after_commit.clone()
    }

    /// What the service's times are read on, for the parts beside it.
    pub fn clock(&self) -> &SharedClock {
        &self.clock
    }

    /// What the feeds did, and what waits in the drop folder.
    pub fn feed_status(&self) -> &FeedStatus {
        &self.feeds
    }

    /// Writes still running, whether or not their requests have been answered: a
    /// write answered "unavailable" may run on until its connection's wait ends.
    pub fn writes_running(&self) -> usize {
        self.writes_running.load(Ordering::SeqCst)
    }

    /// How busy the model is now.
    pub fn model_load(&self) -> ModelLoad {
        self.model_runs.load()
    }

    /// The stateless simulation, in turn with every other run of the model.
    pub async fn simulate(&self, request: SimulationRequest) -> ServiceResult<SimulationResponse> {
        let response = self
            .model_runs
            .run(move |stop| simulate_until(&request, stop))
            .await??;
        Ok(response)
    }

    /// Answers once the database answers a query, within `PING_DEADLINE`; after a
    /// write failed for a full disk, once a probe for room on it passes.
    pub async fn ping(&self) -> ServiceResult<()> {
        let full = self.store.health().storage_full();
        let checked = tokio::time::timeout(PING_DEADLINE, async {
            self.store.ping().await?;
            if full {
                self.store.probe_write().await?;
            }
            ServiceResult::Ok(())
        });
        checked.await.unwrap_or_else(|_| {
            Err(ServiceError::Unavailable(format!(
                "no answer within {:.1} s",
                PING_DEADLINE.as_secs_f64()
            )))
        })
    }

    /// Whether the disk is full, asked of the disk again while it was (a probe
    /// for room, within `PING_DEADLINE`), and the webhook tries left unrecorded.
    pub async fn storage_state(&self) -> StorageState {
        let health = self.store.health();
        if health.storage_full() {
            // Its outcome is what the flag now says.
            let _ = tokio::time::timeout(PING_DEADLINE, self.store.probe_write()).await;
        }
        StorageState {
            full: health.storage_full(),
            unrecorded_tries: health.unrecorded_tries(),
        }
    }

    /// Begins a write of the site (see `store::SiteWrite`): its lock, the site
    /// (404 when there is none) and a read session; its commit brings the poll
    /// cache and the workers up to date.
    async fn begin(&self, site_id: &SiteId) -> ServiceResult<(Site, SiteWrite)> {
        self.store
            .begin_site(site_id, self.after_commit.clone())
            .await?
            .ok_or_else(|| ServiceError::not_found(format!("site {site_id:?}")))
    }

    /// Runs a write (of a site, a token, a webhook) to its end even when the
    /// request is dropped (a tablet's link failing, the request timeout): a
    /// dropped handler could leave a transaction committed behind it and the cache
    /// stale.
    ///
    /// It has `write_timeout` to commit; a commit asked for later is refused and
    /// rolled back, so a write answered "unavailable" is never stored later (when
    /// the database comes back, say). A commit sent in time but not confirmed
    /// within `COMMIT_GRACE` after the deadline answers `OutcomeUnknown`: stored or
    /// not, which a retry with the same `client_id` finds out.
    async fn detached<T: Send + 'static>(
        &self,
        write: impl Future<Output = ServiceResult<T>> + Send + 'static,
    ) -> ServiceResult<T> {
        let at = self.clock.instant() + self.write_timeout;
        let deadline = Deadline::new(self.clock.clone(), at);
        let running = Running::new(self.writes_running.clone());
        let written = tokio::spawn(within_deadline(deadline.clone(), async move {
            let _running = running;
            write.await
        }));
        let answered = tokio::select! {
            joined = written => Some(joined),
            () = self.clock.sleep_until(at + COMMIT_GRACE) => None,
        };
        match answered {
            Some(joined) => joined?,
            None if deadline.commit_sent() => Err(ServiceError::OutcomeUnknown),
            None => Err(ServiceError::Unavailable(format!(
                "the write did not finish within {:.1} s; nothing was stored",
                self.write_timeout.as_secs_f64()
            ))),
        }
    }
}

/// A write counted in `writes_running` until it ends.
struct Running(Arc<AtomicUsize>);

impl Running {
    fn new(count: Arc<AtomicUsize>) -> Self {
        count.fetch_add(1, Ordering::SeqCst);
        Self(count)
    }
}

impl Drop for Running {
    fn drop(&mut self) {
        self.0.fetch_sub(1, Ordering::SeqCst);
    }
}

/// The site with its current config, or a 404.
async fn load(conn: &mut dyn Reads, id: &SiteId) -> ServiceResult<Site> {
    conn.site(id)
        .await?
        .ok_or_else(|| ServiceError::not_found(format!("site {id:?}")))
}
