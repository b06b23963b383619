//! The model's runs: CPU work of milliseconds to seconds, run on blocking threads,
//! at most a fixed number at once so that a burst of simulations cannot take
//! every core (tokio would start up to 512 blocking threads); the rest wait in
//! turn.

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};

use tokio::sync::Semaphore;

use super::ServiceResult;

pub struct ModelRuns {
    limit: usize,
    permits: Arc<Semaphore>,
    waiting: AtomicUsize,
}

/// How busy the model is now.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ModelLoad {
    pub running: usize,
    pub waiting: usize,
}

impl ModelRuns {
    /// `limit`: runs at once, at least one.
    pub fn new(limit: usize) -> Self {
        let limit = limit.max(1);
        Self {
            limit,
            permits: Arc::new(Semaphore::new(limit)),
            waiting: AtomicUsize::new(0),
        }
    }

    /// Runs `work` once a run is free. If the caller stops waiting for it (its
    /// request timed out), the flag `work` is given is raised, so a model run
    /// can stop early; its turn is held until it has really stopped.
    pub async fn run<T, W>(&self, work: W) -> ServiceResult<T>
    where
        T: Send + 'static,
        W: FnOnce(&AtomicBool) -> T + Send + 'static,
    {
        let permit = {
            let _waiting = Counted::new(&self.waiting);
            Arc::clone(&self.permits)
                .acquire_owned()
                .await
                .expect("the semaphore is never closed")
        };
        let stop = Arc::new(AtomicBool::new(false));
        let _raise = RaiseOnDrop(Arc::clone(&stop));
        Ok(tokio::task::spawn_blocking(move || {
            let _permit = permit;
            work(&stop)
        })
        .await?)
    }

    pub fn load(&self) -> ModelLoad {
        ModelLoad {
            running: self.limit - self.permits.available_permits(),
            waiting: self.waiting.load(Ordering::Relaxed),
        }
    }
}

/// Counts itself in while it lives.
struct Counted<'a>(&'a AtomicUsize);

impl<'a> Counted<'a> {
    fn new(count: &'a AtomicUsize) -> Self {
        count.fetch_add(1, Ordering::Relaxed);
        Self(count)
    }
}

impl Drop for Counted<'_> {
    fn drop(&mut self) {
        self.0.fetch_sub(1, Ordering::Relaxed);
    }
}

/// Raises the flag when the waiting future is dropped (or is done: harmless then).
struct RaiseOnDrop(Arc<AtomicBool>);

impl Drop for RaiseOnDrop {
    fn drop(&mut self) {
        self.0.store(true, Ordering::Relaxed);
    }
}
