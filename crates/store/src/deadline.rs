//! A write's deadline: a write whose request was answered is rolled back, not committed.

use super::*;
use caisson_domain::time::SharedClock;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};

/// The deadline of a write that goes on after its request may have been answered
/// (`within_deadline`), and whether its commit was sent.
#[derive(Debug)]
pub struct Deadline {
    at: std::time::Instant,
    /// What `at` is read on.
    clock: SharedClock,
    commit_sent: AtomicBool,
}

impl Deadline {
    pub fn new(clock: SharedClock, at: std::time::Instant) -> Arc<Self> {
        Arc::new(Self {
            at,
            clock,
            commit_sent: AtomicBool::new(false),
        })
    }

    pub fn at(&self) -> std::time::Instant {
        self.at
    }

    /// Whether a commit of the write was sent: if so it may land, else none will.
    pub fn commit_sent(&self) -> bool {
        self.commit_sent.load(Ordering::SeqCst)
    }
}

tokio::task_local! {
    static DEADLINE: Arc<Deadline>;
}

/// Runs `write` under `deadline`: a commit asked for after it is not sent, and
/// the transaction is rolled back (`StoreError::DeadlinePassed`). For a write
/// that goes on after its request was answered, so an answer of "not stored"
/// stays true.
pub async fn within_deadline<F: Future>(deadline: Arc<Deadline>, write: F) -> F::Output {
    DEADLINE.scope(deadline, write).await
}

/// Refuses a commit past the deadline of `within_deadline`, if one is set, and
/// notes that it is sent otherwise.
pub(crate) fn before_deadline() -> StoreResult<()> {
    DEADLINE
        .try_with(|d| {
            // Checked and noted as one step, so the answer and the commit agree.
            if d.clock.instant() >= d.at {
                return Err(StoreError::DeadlinePassed);
            }
            d.commit_sent.store(true, Ordering::SeqCst);
            Ok(())
        })
        .unwrap_or(Ok(()))
}
