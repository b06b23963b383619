//! The system's clock, which the service reads in production.

use std::time::Instant;

use chrono::{DateTime, FixedOffset, Utc};

use caisson_domain::time::{Clock, SharedClock, Wait};

/// Wall time and monotonic time as the system keeps them; waits are tokio's.
#[derive(Debug, Clone, Copy, Default)]
pub struct SystemClock;

impl SystemClock {
    pub fn shared() -> SharedClock {
        std::sync::Arc::new(Self)
    }
}

impl Clock for SystemClock {
    fn now(&self) -> DateTime<FixedOffset> {
        Utc::now().fixed_offset()
    }

    fn instant(&self) -> Instant {
        Instant::now()
    }

    fn sleep_until(&self, at: Instant) -> Wait<'_> {
        Box::pin(tokio::time::sleep_until(at.into()))
    }
}
