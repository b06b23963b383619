//! What the store knows of the database's health, for `/health` and `/metrics`.

use super::*;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};

/// How the store has fared, for `/health` and `/metrics`: set by the backends'
/// commits and by the webhook worker, read by anyone.
#[derive(Debug, Default)]
pub struct Health {
    /// A commit failed for a full disk, and no probe for room has passed since.
    full: AtomicBool,
    /// Webhook tries sent whose outcome could not be recorded even after retries.
    unrecorded_tries: AtomicU64,
}

impl Health {
    pub fn storage_full(&self) -> bool {
        self.full.load(Ordering::Relaxed)
    }

    pub fn unrecorded_tries(&self) -> u64 {
        self.unrecorded_tries.load(Ordering::Relaxed)
    }

    pub fn count_unrecorded_try(&self) {
        self.unrecorded_tries.fetch_add(1, Ordering::Relaxed);
    }

    /// Notes what a commit came to, and passes it on: failed for a full disk,
    /// the disk is full until a probe for room passes (`probed`). A commit that
    /// passes does not say so: a worker's few bytes fit where a reading's do not.
    pub(crate) fn committed(&self, result: StoreResult<()>) -> StoreResult<()> {
        if let Err(StoreError::Full(_)) = &result {
            self.full.store(true, Ordering::Relaxed);
        }
        result
    }

    /// Notes what a probe for room on the disk (`Backend::probe_write`) came to.
    pub(crate) fn probed(&self, result: StoreResult<()>) -> StoreResult<()> {
        match &result {
            Ok(()) => self.full.store(false, Ordering::Relaxed),
            Err(StoreError::Full(_)) => self.full.store(true, Ordering::Relaxed),
            Err(_) => {}
        }
        result
    }
}
