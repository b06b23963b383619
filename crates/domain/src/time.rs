//! Times as the service stores and serves them, and the one clock they are read
//! from.

use std::future::Future;
use std::pin::Pin;
use std::sync::Arc;
use std::time::{Duration, Instant};

use chrono::{DateTime, FixedOffset, SecondsFormat, Utc};

/// A wait on a [`Clock`].
pub type Wait<'a> = Pin<Box<dyn Future<Output = ()> + Send + 'a>>;

/// Where the service reads the time, both clocks, and waits for one: the system's
/// in production (`service::SystemClock`); in the tests one they turn, so a
/// reminder due in 13 s is seen by turning it 13 s rather than by waiting. Time an
/// outside party keeps (a socket's timeout, sqlx's pool, a broker) is not read
/// here.
pub trait Clock: Send + Sync + std::fmt::Debug {
    /// Wall time, as stored and served: RFC 3339 with an explicit `+00:00` offset.
    fn now(&self) -> DateTime<FixedOffset>;
    /// Monotonic time, for durations and deadlines.
    fn instant(&self) -> Instant;
    /// Resolves once `instant()` has reached `at`.
    fn sleep_until(&self, at: Instant) -> Wait<'_>;
    /// Resolves once `wait` has passed on this clock.
    fn sleep(&self, wait: Duration) -> Wait<'_> {
        self.sleep_until(self.instant() + wait)
    }
}

/// The clock as it is handed down: cheap to clone, shared by every part.
pub type SharedClock = Arc<dyn Clock>;

/// As stored and served: every digit of the fraction that is not zero, so the text
/// reads back as the same instant.
pub fn time_text(t: &DateTime<FixedOffset>) -> String {
    t.to_rfc3339_opts(SecondsFormat::AutoSi, false)
}

pub fn hours_since(t: DateTime<FixedOffset>, now: DateTime<FixedOffset>) -> f64 {
    (now - t).as_seconds_f64() / 3600.0
}

/// A stored instant (UTC µs) as served; a value past chrono's range (never stored)
/// is the latest instant it has.
pub fn from_micros(us: i64) -> DateTime<FixedOffset> {
    DateTime::from_timestamp_micros(us)
        .unwrap_or(DateTime::<Utc>::MAX_UTC)
        .fixed_offset()
}
