//! Failed authentications (API.md, "Access, headers and limits"): after 20 in a
//! minute from one address, or naming one token id, further failed attempts from
//! that address or naming that id answer 429 for a minute, so tokens cannot be
//! guessed at speed. A request whose token is good is never refused here: the
//! token is checked first, so one device behind a site office's NAT (or a proxy
//! in front of several clients) cannot lock everyone else out.
//!
//! The address is the peer's, or, when the peer is a trusted proxy
//! (`--trusted-proxy`), the nearest address in `X-Forwarded-For` that is not one.

use std::collections::HashMap;
use std::net::IpAddr;
use std::sync::Mutex;
use std::time::{Duration, Instant};

use ipnet::IpNet;

use caisson_domain::time::SharedClock;

const MAX_FAILURES: u32 = 20;
const WINDOW: Duration = Duration::from_secs(60);
/// Keys kept at most before the old ones are forgotten, so a scan from many
/// addresses cannot grow the map without bound.
const MAX_KEYS: usize = 10_000;

/// What failures are counted by.
#[derive(Debug, Clone, PartialEq, Eq, Hash)]
pub enum Key {
    Address(IpAddr),
    /// The id part of a `cw_<id>_<secret>` token that did not match.
    TokenId(String),
    /// A name signed in with a wrong password.
    Account(String),
}

pub struct FailedAuth {
    by_key: Mutex<HashMap<Key, Failures>>,
    /// Proxies whose `X-Forwarded-For` is believed.
    trusted_proxies: Vec<IpNet>,
    /// What the minutes are read on.
    clock: SharedClock,
}

struct Failures {
    since: Instant,
    count: u32,
    blocked_until: Option<Instant>,
}

impl FailedAuth {
    pub fn new(trusted_proxies: Vec<IpNet>, clock: SharedClock) -> Self {
        Self {
            by_key: Mutex::default(),
            trusted_proxies,
            clock,
        }
    }

    /// The client's address: `peer`, unless `peer` is a trusted proxy, then the
    /// nearest hop of `forwarded` (an `X-Forwarded-For` value) that is not one.
    /// Hops before a trusted proxy's are the client's own word, so never believed.
    pub fn client(&self, peer: IpAddr, forwarded: Option<&str>) -> IpAddr {
        let trusted = |ip: &IpAddr| self.trusted_proxies.iter().any(|net| net.contains(ip));
        let mut client = peer;
        if !trusted(&peer) {
            return client;
        }
        for hop in forwarded.unwrap_or("").rsplit(',') {
            let Ok(ip) = hop.trim().parse::<IpAddr>() else {
                break;
            };
            client = ip;
            if !trusted(&ip) {
                break;
            }
        }
        client
    }

    /// How long a failed attempt under any of `keys` is still refused, if it is.
    pub fn blocked(&self, keys: &[Key]) -> Option<Duration> {
        let now = self.clock.instant();
        let map = self.by_key.lock().unwrap_or_else(|p| p.into_inner());
        keys.iter()
            .filter_map(|key| map.get(key)?.blocked_until)
            .filter(|until| *until > now)
            .max()
            .map(|until| until - now)
    }

    /// Counts a presented token that grants nothing, under each of `keys`.
    pub fn failed(&self, keys: &[Key]) {
        let now = self.clock.instant();
        let mut map = self.by_key.lock().unwrap_or_else(|p| p.into_inner());
        if map.len() + keys.len() > MAX_KEYS {
            map.retain(|_, f| now - f.since < WINDOW || f.blocked_until.is_some_and(|u| u > now));
        }
        for key in keys {
            let f = map.entry(key.clone()).or_insert(Failures {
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
}

#[cfg(test)]
mod tests {
    use super::*;
    use caisson_service::SystemClock;

    fn ip(text: &str) -> IpAddr {
        text.parse().unwrap()
    }

    #[test]
    fn the_twentieth_failure_in_a_minute_blocks_the_key_and_no_other() {
        let throttle = FailedAuth::new(Vec::new(), SystemClock::shared());
        let (a, b) = (Key::Address(ip("192.0.2.1")), Key::Address(ip("192.0.2.2")));
        let id = Key::TokenId("abc".into());
        for _ in 0..19 {
            throttle.failed(&[a.clone(), id.clone()]);
        }
        assert_eq!(throttle.blocked(std::slice::from_ref(&a)), None);
        throttle.failed(&[a.clone(), id.clone()]);
        let left = throttle.blocked(std::slice::from_ref(&a)).unwrap();
        assert!(left > Duration::from_secs(59) && left <= WINDOW, "{left:?}");
        let by_id = throttle
            .blocked(&[b.clone(), id])
            .expect("blocked by the token id it shares");
        assert!(by_id <= left, "{by_id:?}: as long as the address, at most");
        assert_eq!(throttle.blocked(&[b]), None);
    }

    #[test]
    fn forwarded_for_is_believed_from_trusted_proxies_only() {
        let throttle = FailedAuth::new(vec!["10.0.0.0/8".parse().unwrap()], SystemClock::shared());
        let header = Some("198.51.100.9, 203.0.113.7, 10.1.1.1");
        // The nearest hop the trusted proxies did not add.
        assert_eq!(throttle.client(ip("10.0.0.2"), header), ip("203.0.113.7"));
        assert_eq!(throttle.client(ip("10.0.0.2"), None), ip("10.0.0.2"));
        assert_eq!(
            throttle.client(ip("10.0.0.2"), Some("junk")),
            ip("10.0.0.2")
        );
        // Anyone else could write any header.
        assert_eq!(throttle.client(ip("192.0.2.5"), header), ip("192.0.2.5"));
    }
}
