//! Failed authentications per address (API.md, "Access, headers and limits"):
//! after 20 in a minute from one address, that address is refused with 429 for a
//! minute, so tokens cannot be guessed at speed.

use std::collections::HashMap;
use std::net::IpAddr;
use std::sync::Mutex;
use std::time::{Duration, Instant};

const MAX_FAILURES: u32 = 20;
const WINDOW: Duration = Duration::from_secs(60);
/// Addresses kept at most before the old ones are forgotten, so a scan from many
/// addresses cannot grow the map without bound.
const MAX_ADDRESSES: usize = 10_000;

#[derive(Default)]
pub struct FailedAuth {
    by_address: Mutex<HashMap<IpAddr, Failures>>,
}

struct Failures {
    since: Instant,
    count: u32,
    blocked_until: Option<Instant>,
}

impl FailedAuth {
    /// How long `ip` is still refused, if it is.
    pub fn blocked(&self, ip: IpAddr) -> Option<Duration> {
        let now = Instant::now();
        let map = self.by_address.lock().unwrap_or_else(|p| p.into_inner());
        let until = map.get(&ip)?.blocked_until?;
        (until > now).then(|| until - now)
    }

    /// Counts a presented token that grants nothing.
    pub fn failed(&self, ip: IpAddr) {
        let now = Instant::now();
        let mut map = self.by_address.lock().unwrap_or_else(|p| p.into_inner());
        if map.len() >= MAX_ADDRESSES {
            map.retain(|_, f| now - f.since < WINDOW || f.blocked_until.is_some_and(|u| u > now));
        }
        let f = map.entry(ip).or_insert(Failures {
            since: now,
            count: 0,
            blocked_until: None,
        });
        if now - f.since >= WINDOW {
            (f.since, f.count) = (now, 0);
        }
        f.count += 1;
        if f.count >= MAX_FAILURES {
            f.blocked_until = Some(now + WINDOW);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_twentieth_failure_in_a_minute_blocks_the_address_and_no_other() {
        let throttle = FailedAuth::default();
        let (a, b): (IpAddr, IpAddr) = ("192.0.2.1".parse().unwrap(), "192.0.2.2".parse().unwrap());
        for _ in 0..19 {
            throttle.failed(a);
        }
        assert_eq!(throttle.blocked(a), None);
        throttle.failed(a);
        let left = throttle.blocked(a).unwrap();
        assert!(left > Duration::from_secs(59) && left <= WINDOW, "{left:?}");
        assert_eq!(throttle.blocked(b), None);
    }
}
