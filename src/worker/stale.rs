//! The timer that raises `stale`: a site that falls silent has no reading to
//! evaluate it, so the clock must.

use crate::domain::alert::{remind_after, stale_measure, transitions};
use crate::domain::time::{self, hours_since};
use crate::store::{Store, StoreResult};

/// Checks every site once; answers how many events it queued.
pub async fn check(store: &Store) -> StoreResult<usize> {
    let ids: Vec<String> = store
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
        let _lock = store.lock_site(&id).await?;
        let mut conn = store.read().await?;
        // A site that never had a reading is not being sunk yet, so it cannot fall silent.
        let (Some(site), Some((reading_id, taken_at))) =
            (conn.site(&id).await?, conn.latest_taken_at(&id).await?)
        else {
            continue;
        };
        let open = conn.open_alert_levels(&id).await?;
        drop(conn);
        let now = time::now();
        let stale = stale_measure(&site.config.alerts, hours_since(taken_at, now));
        let changes = transitions(&open, &[stale]);
        if changes.is_empty() {
            continue;
        }
        let mut tx = store.write().await?;
        queued += tx
            .record_transitions(
                &id,
                Some(reading_id),
                &changes,
                now,
                remind_after(&site.config.alerts),
            )
            .await?;
        tx.commit().await?;
    }
    Ok(queued)
}
