//! The clock a `TestApp` runs on, which its test turns: the system's time plus
//! the turns so far, so that what no test turns (a request, a socket, a pool)
//! goes on as in production, while a reminder due in 13 s is seen by turning
//! the clock 13 s rather than by waiting for it.

use std::collections::HashMap;
use std::sync::Mutex;
use std::sync::atomic::{AtomicU64, Ordering};
use std::time::{Duration, Instant};

use caisson_watch::domain::time::{Clock, Wait};
use chrono::{DateTime, FixedOffset, Utc};
use tokio::sync::watch;

/// The most `turn` waits for the tasks it woke: past it something is stuck, and
/// the test's own checks will say what.
const SETTLE_WITHIN: Duration = Duration::from_secs(5);

#[derive(Debug)]
pub struct TurnedClock {
    /// How far it has been turned; a turn wakes every wait.
    turned: watch::Sender<Duration>,
    /// The waits under way, by a number of their own: until when each waits.
    waits: Mutex<HashMap<u64, Instant>>,
    next_wait: AtomicU64,
}

impl Default for TurnedClock {
    fn default() -> Self {
        Self {
            turned: watch::Sender::new(Duration::ZERO),
            waits: Mutex::default(),
            next_wait: AtomicU64::new(0),
        }
    }
}

impl TurnedClock {
    /// Turns the clock `by` and answers once every task whose wait it ended has
    /// done what it woke for and waits again (a timer's check committed, the
    /// outbox looked at), or after `SETTLE_WITHIN`.
    pub async fn turn(&self, by: Duration) {
        let waiting = self.waits().len();
        self.turned.send_modify(|turned| *turned += by);
        let settle_by = Instant::now() + SETTLE_WITHIN;
        // Seen settled a few looks in a row: a task woken between two looks has
        // had the time to take up its wait again.
        let mut settled = 0;
        while settled < 3 && Instant::now() < settle_by {
            tokio::time::sleep(Duration::from_millis(5)).await;
            let now = self.instant();
            let waits = self.waits();
            if waits.len() >= waiting && waits.values().all(|at| *at > now) {
                settled += 1;
            } else {
                settled = 0;
            }
        }
    }

    fn turned(&self) -> Duration {
        *self.turned.borrow()
    }

    fn waits(&self) -> std::sync::MutexGuard<'_, HashMap<u64, Instant>> {
        self.waits.lock().unwrap_or_else(|e| e.into_inner())
    }
}

/// A wait under way, forgotten when it ends or is dropped.
struct Waiting<'a> {
    clock: &'a TurnedClock,
    id: u64,
}

impl Drop for Waiting<'_> {
    fn drop(&mut self) {
        self.clock.waits().remove(&self.id);
    }
}

impl Clock for TurnedClock {
    fn now(&self) -> DateTime<FixedOffset> {
        let turned = chrono::TimeDelta::from_std(self.turned()).unwrap();
        (Utc::now() + turned).fixed_offset()
    }

    fn instant(&self) -> Instant {
        Instant::now() + self.turned()
    }

    fn sleep_until(&self, at: Instant) -> Wait<'_> {
        Box::pin(async move {
            let id = self.next_wait.fetch_add(1, Ordering::Relaxed);
            self.waits().insert(id, at);
            let _waiting = Waiting { clock: self, id };
            let mut turns = self.turned.subscribe();
            loop {
                turns.borrow_and_update();
                let left = at.saturating_duration_since(self.instant());
                if left.is_zero() {
                    return;
                }
                tokio::select! {
                    () = tokio::time::sleep(left) => {}
                    _ = turns.changed() => {}
                }
            }
        })
    }
}
