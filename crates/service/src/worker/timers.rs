//! The timers of alarm practice: reminders of red alerts nobody acknowledged, and
//! the ends of silences. Each is a row in the database, fired by a conditional
//! update in a write of its site, so that it fires once however often the service
//! restarts (or however many processes share the database), and one due while the
//! service was down fires once when it is back.

use std::sync::Arc;
use std::time::Duration;

use caisson_domain::alert::remind_after;
use caisson_domain::silence::SilencedKinds;
use caisson_domain::time::SharedClock;
use caisson_store::{Observer, Store, StoreResult};

/// How often the timers are looked at: reminders come in minutes, so a second late
/// is on time.
pub const POLL: Duration = Duration::from_secs(1);

/// Fires every timer due now, each in a write of its site told to `observer`;
/// answers how many events it queued.
pub async fn fire(
    store: Store,
    observer: Arc<dyn Observer>,
    clock: SharedClock,
) -> StoreResult<usize> {
    let now = clock.now();
    let (reminders, silences) = {
        let mut conn = store.read().await?;
        (
            conn.due_reminders(now).await?,
            conn.ended_silences(now).await?,
        )
    };
    let mut queued = 0;
    for (site_id, alert_id, due_us) in reminders {
        // As a reading does: the alert claimed is the one written over.
        let Some((site, write)) = store.begin_site(&site_id, observer.clone()).await? else {
            continue;
        };
        // From now: a reminder due while the service was down is sent once.
        let next = remind_after(&site.config.alerts).map(|after| now + after);
        let mut tx = write.transaction().await?;
        let silenced = SilencedKinds::of(&tx.silences(&site_id, now).await?);
        tx.send_reminder(&site_id, alert_id, due_us, next, now, &silenced)
            .await?;
        queued += tx.commit().await?.queued;
    }
    for (site_id, silence_id) in silences {
        let Some((_, write)) = store.begin_site(&site_id, observer.clone()).await? else {
            continue;
        };
        let mut tx = write.transaction().await?;
        // Each alert still open that it held back is reminded, unless another
        // silence holds it.
        if let Some(ended) = tx.claim_silence_end(&site_id, &silence_id, now).await? {
            let reminded = ended.reminded_at_end(&tx.open_alerts(&site_id).await?);
            let silenced = SilencedKinds::of(&tx.silences(&site_id, now).await?);
            tx.remind(&site_id, &reminded, now, &silenced).await?;
        }
        queued += tx.commit().await?.queued;
    }
    Ok(queued)
}
