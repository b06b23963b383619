//! The tasks beside the service, on the store and the domain: the delivery of the
//! webhook outbox, the timer that raises `stale` when a site falls silent, and the
//! timers of reminders and silences' ends; and `every`, the loop of these timers
//! and of the morning's daily reports (a use case of the service, which
//! `startup` hands it).

pub mod delivery;
pub mod schedule;
pub mod signing;
pub mod stale;
pub mod timers;

use std::future::Future;
use std::time::Duration;

use tokio_util::sync::CancellationToken;

use caisson_domain::time::SharedClock;

/// Runs `check` (`what`, for the log) every `every` on `clock`, the first at
/// once, until cancelled; it answers how many events it queued (its writes'
/// commits wake the outbox). A check that ends late (or a clock turned past
/// several) is followed by the next `every` after it, not by the ones missed.
pub async fn every<F, Fut, E>(
    what: &'static str,
    every: Duration,
    clock: SharedClock,
    cancel: CancellationToken,
    check: F,
) where
    F: Fn() -> Fut,
    Fut: Future<Output = Result<usize, E>>,
    E: std::fmt::Display,
{
    let mut next = clock.instant();
    loop {
        tokio::select! {
            () = cancel.cancelled() => return,
            () = clock.sleep_until(next) => {}
        }
        next += every;
        let woke = clock.instant();
        if next <= woke {
            next = woke + every;
        }
        match check().await {
            Ok(0) => {}
            Ok(queued) => tracing::debug!(queued, "{what}"),
            Err(e) => tracing::error!(error = %e, "{what} failed"),
        }
    }
}
