//! The tasks beside the service, on the store and the domain: the delivery of the
//! webhook outbox, the timer that raises `stale` when a site falls silent, and the
//! timers of reminders and silences' ends.

pub mod delivery;
pub mod schedule;
pub mod signing;
pub mod stale;
pub mod timers;

use std::future::Future;
use std::sync::Arc;
use std::time::Duration;

use tokio::sync::Notify;
use tokio_util::sync::CancellationToken;

use crate::store::{Store, StoreResult};

/// Runs `check` (`what`, for the log) on `store` every `every` until cancelled,
/// waking the outbox when it queued events.
pub async fn every<F, Fut>(
    what: &'static str,
    every: Duration,
    store: Store,
    outbox: Arc<Notify>,
    cancel: CancellationToken,
    check: F,
) where
    F: Fn(Store) -> Fut,
    Fut: Future<Output = StoreResult<usize>>,
{
    let mut tick = tokio::time::interval(every);
    tick.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Delay);
    loop {
        tokio::select! {
            () = cancel.cancelled() => return,
            _ = tick.tick() => {}
        }
        match check(store.clone()).await {
            Ok(0) => {}
            Ok(_) => outbox.notify_one(),
            Err(e) => tracing::error!(error = %e, "{what} failed"),
        }
    }
}
