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

/// Runs `check` (`what`, for the log) every `every` until cancelled; it answers
/// how many events it queued (its writes' commits wake the outbox).
pub async fn every<F, Fut, E>(
    what: &'static str,
    every: Duration,
    cancel: CancellationToken,
    check: F,
) where
    F: Fn() -> Fut,
    Fut: Future<Output = Result<usize, E>>,
    E: std::fmt::Display,
{
    let mut tick = tokio::time::interval(every);
    tick.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Delay);
    loop {
        tokio::select! {
            () = cancel.cancelled() => return,
            _ = tick.tick() => {}
        }
        match check().await {
            Ok(0) => {}
            Ok(queued) => tracing::debug!(queued, "{what}"),
            Err(e) => tracing::error!(error = %e, "{what} failed"),
        }
    }
}
