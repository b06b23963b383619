//! Turns of sites within this process, for every backend: a writer waits here
//! holding no connection, so a burst of writes to one site cannot take every
//! connection of the pool while they queue.

use caisson_domain::site::SiteId;
use std::collections::HashMap;
use std::sync::{Arc, LazyLock, Mutex, Weak};

use tokio::sync::OwnedMutexGuard;

/// An async lock shared by everything that takes it.
pub(super) type ProcessLock = Arc<tokio::sync::Mutex<()>>;

/// Turns of sites by database and site id, while someone holds or awaits them.
type SiteTurns = HashMap<(String, String), Weak<tokio::sync::Mutex<()>>>;
static TURNS: LazyLock<Mutex<SiteTurns>> = LazyLock::new(Mutex::default);

/// A site's turn in this process: whatever changes a site (its readings, config,
/// plan) holds it from reading what it needs to committing, so the model can run
/// on what was read without the database's write lock.
///
/// Any id gets a turn, so a caller needs no query before it; the map keeps only
/// turns someone holds or waits for, so ids of sites that do not exist leave
/// nothing behind. `db` names the database, so two in one process do not share.
pub(super) async fn lock_in_process(db: &str, site_id: &SiteId) -> OwnedMutexGuard<()> {
    let key = (db.to_string(), site_id.to_string());
    let turn = {
        let mut turns = TURNS
            .lock()
            .unwrap_or_else(|poisoned| poisoned.into_inner());
        match turns.get(&key).and_then(Weak::upgrade) {
            Some(turn) => turn,
            None => {
                turns.retain(|_, turn| turn.strong_count() > 0);
                let turn = ProcessLock::default();
                turns.insert(key, Arc::downgrade(&turn));
                turn
            }
        }
    };
    turn.lock_owned().await
}

#[cfg(test)]
mod tests {
    use std::time::Duration;

    use super::*;

    fn turns_of(db: &str) -> Vec<String> {
        let mut ids: Vec<String> = TURNS
            .lock()
            .unwrap()
            .keys()
            .filter(|(d, _)| d == db)
            .map(|(_, id)| id.clone())
            .collect();
        ids.sort();
        ids
    }

    #[tokio::test]
    async fn a_site_turn_waits_for_the_holder_and_is_forgotten_when_nobody_holds_it() {
        let db = "turns-test-db";
        let held = lock_in_process(db, &"a".into()).await;
        let second =
            tokio::time::timeout(Duration::from_millis(50), lock_in_process(db, &"a".into())).await;
        assert!(second.is_err(), "a second writer waits for the turn");
        let other = lock_in_process(db, &"no-such-site".into()).await;
        drop((held, other));
        let _c = lock_in_process(db, &"c".into()).await;
        assert_eq!(turns_of(db), ["c"]);
    }
}
