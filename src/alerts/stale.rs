//! The timer that raises `stale`: a site that falls silent has no reading to
//! evaluate it, so the clock must.

use std::sync::Arc;
use std::time::Duration;

use sqlx::SqlitePool;
use tokio::sync::Notify;
use tokio_util::sync::CancellationToken;

use super::store;
use crate::db;
use crate::error::AppError;
use crate::routes::sites;

/// Checks every site once; answers how many events it queued.
pub async fn check(pool: &SqlitePool) -> Result<usize, AppError> {
    let mut tx = db::begin_write(pool).await?;
    let ids: Vec<String> = sqlx::query_scalar("SELECT id FROM sites ORDER BY id")
        .fetch_all(&mut *tx)
        .await?;
    let mut queued = 0;
    for id in ids {
        let site = sites::load(&mut tx, &id).await?;
        queued += store::check_stale(&mut tx, &site).await?;
    }
    tx.commit().await?;
    Ok(queued)
}

/// Runs `check` every `every` until cancelled, waking the outbox when it queued.
pub async fn watch(
    pool: SqlitePool,
    every: Duration,
    outbox: Arc<Notify>,
    cancel: CancellationToken,
) {
    let mut tick = tokio::time::interval(every);
    tick.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Delay);
    loop {
        tokio::select! {
            () = cancel.cancelled() => return,
            _ = tick.tick() => {}
        }
        match check(&pool).await {
            Ok(0) => {}
            Ok(_) => outbox.notify_one(),
            Err(e) => tracing::error!(error = %e, "stale check failed"),
        }
    }
}
