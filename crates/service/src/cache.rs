//! What every poll would otherwise read from the database: each site's stored
//! prediction (as the JSON text stored) and the role of each token presented.
//!
//! The database stays the truth. A writer calls `changed` after its commit; a
//! reader that missed fills the cache only if that key did not change since it looked, so
//! an answer read before a commit is never kept after it.

use std::borrow::Borrow;
use std::collections::HashMap;
use std::hash::Hash;
use std::sync::{Arc, RwLock};
use std::time::{Duration, Instant};

use base64::Engine;
use base64::engine::general_purpose::URL_SAFE_NO_PAD;
use bytes::Bytes;
use sha2::{Digest, Sha256};

use caisson_domain::access::{Caller, TokenHash};
use caisson_domain::site::SiteId;
use caisson_domain::time::SharedClock;

pub struct Cache<K, V> {
    inner: RwLock<Inner<K, V>>,
    /// How long an entry is believed without reading the database again; `None`:
    /// until a change of this process says otherwise.
    ttl: Option<Duration>,
    /// What an entry's age is read on.
    clock: SharedClock,
}

struct Inner<K, V> {
    /// Counts the changes, so a fill can tell one happened while it read.
    generation: u64,
    /// The generation of the last `clear`.
    cleared: u64,
    /// Each key's last change (its generation) and its value, if kept, with when
    /// it entered. Per key, so that a change of one site, which with several
    /// processes arrives many times a second, does not turn away every other
    /// site's fill.
    entries: HashMap<K, (u64, Option<(V, Instant)>)>,
}

/// Whether the key was there, and if not, the generation to fill it with.
pub enum Lookup<V> {
    Hit(V),
    Miss(u64),
}

impl<K: Eq + Hash, V: Clone> Cache<K, V> {
    /// With `ttl`: for a database that other processes change too, whose
    /// notifications could be lost, so what is kept is at most `ttl` old.
    pub fn with_ttl(ttl: Option<Duration>, clock: SharedClock) -> Self {
        Self {
            inner: RwLock::new(Inner {
                generation: 0,
                cleared: 0,
                entries: HashMap::new(),
            }),
            ttl,
            clock,
        }
    }

    pub fn get<Q: Hash + Eq + ?Sized>(&self, key: &Q) -> Lookup<V>
    where
        K: Borrow<Q>,
    {
        let inner = self.inner.read().unwrap_or_else(|p| p.into_inner());
        match inner.entries.get(key) {
            Some((_, Some((v, at))))
                if self
                    .ttl
                    .is_none_or(|ttl| self.clock.instant().duration_since(*at) < ttl) =>
            {
                Lookup::Hit(v.clone())
            }
            _ => Lookup::Miss(inner.generation),
        }
    }

    /// Keeps `value`, read from the database after `get` answered `Miss(seen)`,
    /// unless `key` changed (or everything was cleared) since.
    pub fn fill(&self, key: K, value: V, seen: u64) {
        let mut inner = self.inner.write().unwrap_or_else(|p| p.into_inner());
        let changed = inner.entries.get(&key).map_or(0, |(at, _)| *at);
        if inner.cleared <= seen && changed <= seen {
            inner
                .entries
                .insert(key, (changed, Some((value, self.clock.instant()))));
        }
    }

    /// After a commit that changed `key`'s value.
    pub fn changed(&self, key: K) {
        let mut inner = self.inner.write().unwrap_or_else(|p| p.into_inner());
        inner.generation += 1;
        let generation = inner.generation;
        inner.entries.insert(key, (generation, None));
    }

    /// After a commit that made `value` `key`'s value: kept, so the next reader
    /// need not look.
    pub fn replaced(&self, key: K, value: V) {
        let mut inner = self.inner.write().unwrap_or_else(|p| p.into_inner());
        inner.generation += 1;
        let generation = inner.generation;
        inner
            .entries
            .insert(key, (generation, Some((value, self.clock.instant()))));
    }

    /// After a commit that may have changed any value.
    pub fn clear(&self) {
        let mut inner = self.inner.write().unwrap_or_else(|p| p.into_inner());
        inner.generation += 1;
        inner.cleared = inner.generation;
        inner.entries.clear();
    }
}

/// A stored prediction as polled: its JSON text and the entity tag of that text,
/// computed once when it enters the cache, so a poll that has it answers 304
/// without hashing or sending 15 KiB.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Polled {
    pub body: Bytes,
    /// A strong entity tag, quoted as in the header: the first 128 bits of the
    /// SHA-256 of `body`, so equal bytes (after a restart too) get equal tags.
    pub etag: Arc<str>,
}

impl Polled {
    pub fn new(body: Bytes) -> Self {
        let digest = Sha256::digest(&body);
        let etag = format!("\"{}\"", URL_SAFE_NO_PAD.encode(&digest[..16]));
        Self {
            body,
            etag: etag.into(),
        }
    }
}

/// Site id → the stored prediction as polled.
pub type Predictions = Cache<SiteId, Polled>;

/// Hash of a stored token → who holds it; only tokens found valid are kept, and a
/// revocation clears them all.
pub type Tokens = Cache<TokenHash, Caller>;

#[cfg(test)]
mod tests {
    use super::*;
    use crate::SystemClock;

    #[test]
    fn a_polled_body_is_tagged_by_its_bytes() {
        let a = Polled::new(Bytes::from_static(b"{\"depth_m\":8.2}"));
        assert_eq!(a, Polled::new(Bytes::from_static(b"{\"depth_m\":8.2}")));
        assert_ne!(
            a.etag,
            Polled::new(Bytes::from_static(b"{\"depth_m\":8.3}")).etag
        );
        assert!(a.etag.starts_with('"') && a.etag.ends_with('"'));
    }

    #[test]
    fn a_value_read_before_a_change_is_not_kept_after_it() {
        let cache: Cache<&str, u32> = Cache::with_ttl(None, SystemClock::shared());
        let Lookup::Miss(seen) = cache.get(&"a") else {
            panic!("an empty cache has nothing")
        };
        cache.changed("a");
        cache.fill("a", 1, seen);
        assert!(matches!(cache.get(&"a"), Lookup::Miss(_)));
    }

    #[test]
    fn a_value_read_before_a_replacement_does_not_overwrite_it() {
        let cache: Cache<&str, u32> = Cache::with_ttl(None, SystemClock::shared());
        let Lookup::Miss(seen) = cache.get(&"a") else {
            panic!("an empty cache has nothing")
        };
        cache.replaced("a", 2);
        cache.fill("a", 1, seen);
        assert!(matches!(cache.get(&"a"), Lookup::Hit(2)));
    }

    #[test]
    fn a_value_is_read_again_once_its_time_to_live_has_passed() {
        let cache: Cache<&str, u32> =
            Cache::with_ttl(Some(Duration::from_millis(30)), SystemClock::shared());
        cache.replaced("a", 1);
        assert!(matches!(cache.get(&"a"), Lookup::Hit(1)));
        std::thread::sleep(Duration::from_millis(40));
        assert!(matches!(cache.get(&"a"), Lookup::Miss(_)));
    }

    #[test]
    fn a_value_read_with_nothing_changed_is_kept_until_the_next_change() {
        let cache: Cache<&str, u32> = Cache::with_ttl(None, SystemClock::shared());
        let Lookup::Miss(seen) = cache.get(&"a") else {
            panic!("an empty cache has nothing")
        };
        cache.fill("a", 1, seen);
        assert!(matches!(cache.get(&"a"), Lookup::Hit(1)));
        cache.changed("a");
        assert!(matches!(cache.get(&"a"), Lookup::Miss(_)));
    }

    #[test]
    fn a_change_of_another_key_does_not_turn_away_a_fill() {
        let cache: Cache<&str, u32> = Cache::with_ttl(None, SystemClock::shared());
        let Lookup::Miss(seen) = cache.get(&"a") else {
            panic!("an empty cache has nothing")
        };
        cache.changed("b");
        cache.replaced("c", 3);
        cache.fill("a", 1, seen);
        assert!(matches!(cache.get(&"a"), Lookup::Hit(1)));
    }

    #[test]
    fn a_value_read_before_a_clear_is_not_kept_after_it() {
        let cache: Cache<&str, u32> = Cache::with_ttl(None, SystemClock::shared());
        let Lookup::Miss(seen) = cache.get(&"a") else {
            panic!("an empty cache has nothing")
        };
        cache.clear();
        cache.fill("a", 1, seen);
        assert!(matches!(cache.get(&"a"), Lookup::Miss(_)));
    }
}
