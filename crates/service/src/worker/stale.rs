//! The timer that raises `stale`: a site that falls silent has no reading to
//! evaluate it, so the clock must.

use caisson_domain::alert::{remind_after, stale_measure, transitions};
use caisson_domain::silence::SilencedKinds;
use caisson_domain::site::SiteId;
use caisson_domain::time::{SharedClock, hours_since};
use std::sync::Arc;

use caisson_store::{Observer, Store, StoreResult};

/// Checks every site once, each in a write of its site told to `observer`;
/// answers how many events it queued.
pub async fn check(
    store: Store,
    observer: Arc<dyn Observer>,
    clock: SharedClock,
) -> StoreResult<usize> {
    let ids: Vec<SiteId> = store
        .read()
        .await?
        .sites()
        .await?
        .into_iter()
        .map(|s| s.id)
        .collect();
    let mut queued = 0;
    for id in ids {
        // As a reading does: the open states read are the ones written over.
        let Some((site, mut write)) = store.begin_site(&id, observer.clone()).await? else {
            continue;
        };
        // A site that never had a reading is not being sunk yet, so it cannot fall silent.
        let Some((reading_id, taken_at)) = write.reads().latest_taken_at(&id).await? else {
            continue;
        };
        let open = write.reads().open_alert_levels(&id).await?;
        let now = clock.now();
        let stale = stale_measure(&site.config.alerts, hours_since(taken_at, now));
        let changes = transitions(&open, stale.as_slice());
        if changes.is_empty() {
            continue;
        }
        let mut tx = write.transaction().await?;
        let silenced = SilencedKinds::of(&tx.silences(&id, now).await?);
        tx.record_transitions(
            &id,
            Some(reading_id),
            &changes,
            now,
            remind_after(&site.config.alerts),
            &silenced,
        )
        .await?;
        queued += tx.commit().await?.queued;
    }
    Ok(queued)
}
