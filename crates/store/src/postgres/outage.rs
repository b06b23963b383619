//! Whether the database is down, as a connection of its own asks it every second:
//! while it is, whatever would wait for the database (a site's turn, a
//! connection of the pools) is answered `Unavailable` at once. Without it each
//! write queued behind a site's turn waited its own pool timeout after the one
//! before it had waited its, and posts were answered 29 s into an outage.
//!
//! It also stands in for the pool's ping before each use of a connection (a round
//! trip each, to a database on another machine): whenever it finds its own
//! connection lost, the pools' connections made before then are dropped when
//! next asked for (`Outage::outlived`), as a restarted database ended them too.

use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use sqlx::postgres::PgConnectOptions;
use sqlx::{Connection as _, PgConnection};
use tokio::sync::watch;
use tokio_util::sync::CancellationToken;

use crate::{StoreError, StoreResult};

/// How often the database is asked while it answers.
const EVERY_UP: Duration = Duration::from_secs(1);
/// How often while it does not: writes come back within this of its return.
const EVERY_DOWN: Duration = Duration::from_millis(250);
/// An answer later than this counts as none: a healthy database answers
/// `SELECT 1` in milliseconds even when busy, a lost one never.
const ANSWER_WITHIN: Duration = Duration::from_secs(2);

/// What the watcher last saw.
pub(super) struct Outage {
    down: watch::Receiver<bool>,
    lost: Lost,
}

/// When the watcher last found its connection lost (or none answering).
#[derive(Clone, Default)]
pub(super) struct Lost(Arc<Mutex<Option<Instant>>>);

impl Lost {
    /// A loss now: the pools lend no connection made before it.
    pub(super) fn now(&self) {
        *self.0.lock().unwrap_or_else(|e| e.into_inner()) = Some(Instant::now());
    }

    /// Whether a connection `age` old was made before the last loss.
    pub(super) fn outlived(&self, age: Duration) -> bool {
        let lost = *self.0.lock().unwrap_or_else(|e| e.into_inner());
        lost.is_some_and(|at| {
            Instant::now()
                .checked_sub(age)
                .is_none_or(|made| made <= at)
        })
    }
}

impl Outage {
    /// Watches the database at `options` until `stop`.
    pub(super) fn watch(options: PgConnectOptions, stop: CancellationToken) -> Self {
        let (seen, down) = watch::channel(false);
        let lost = Lost::default();
        let losses = lost.clone();
        tokio::spawn(async move {
            let mut conn = None;
            loop {
                let answered = tokio::select! {
                    () = stop.cancelled() => break,
                    answered = tokio::time::timeout(ANSWER_WITHIN, ask(&options, &mut conn, &losses)) => answered,
                };
                let is_down = !matches!(answered, Ok(Ok(())));
                if is_down {
                    losses.now();
                }
                seen.send_if_modified(|was| {
                    if *was == is_down {
                        return false;
                    }
                    match answered {
                        Ok(Ok(())) => tracing::info!("the database answers again"),
                        Ok(Err(e)) => tracing::warn!(error = %e, "the database is down"),
                        Err(_) => tracing::warn!(
                            "the database is down: no answer within {:.1} s",
                            ANSWER_WITHIN.as_secs_f64()
                        ),
                    }
                    *was = is_down;
                    true
                });
                let wait = if is_down { EVERY_DOWN } else { EVERY_UP };
                tokio::select! {
                    () = stop.cancelled() => break,
                    () = tokio::time::sleep(wait) => {}
                }
            }
            if let Some(conn) = conn {
                conn.close().await.ok();
            }
        });
        Self { down, lost }
    }

    /// The watcher's losses, for the pools' check of a connection before its use.
    pub(super) fn lost(&self) -> Lost {
        self.lost.clone()
    }

    /// Waits for the watcher to end after its `stop`, its connection closed.
    pub(super) async fn ended(&self) {
        let mut down = self.down.clone();
        // The watcher holds the only sender, so it has ended once that is gone.
        while down.changed().await.is_ok() {}
    }

    /// `waited`, unless the database is down or goes down before it is done.
    pub(super) async fn unless_down<F: Future>(&self, waited: F) -> StoreResult<F::Output> {
        let mut down = self.down.clone();
        let gone = async move {
            // A watcher that has stopped (the store closing) leaves waits as they are.
            if down.wait_for(|down| *down).await.is_err() {
                std::future::pending::<()>().await;
            }
        };
        tokio::select! {
            // First, so that nobody starts waiting once it is known to be down.
            biased;
            () = gone => Err(StoreError::Unavailable(
                "the database is down (it does not answer the service's check)".into(),
            )),
            done = waited => Ok(done),
        }
    }
}

/// Asks the database `SELECT 1` on the watcher's connection, and on a new one
/// when that fails or there is none: a connection lost by itself (a restart
/// between two checks) does not make the database down, but is a loss.
async fn ask(
    options: &PgConnectOptions,
    conn: &mut Option<PgConnection>,
    lost: &Lost,
) -> sqlx::Result<()> {
    if let Some(mut held) = conn.take() {
        if select_1(&mut held).await.is_ok() {
            *conn = Some(held);
            return Ok(());
        }
        lost.now();
    }
    let mut fresh = PgConnection::connect_with(options).await?;
    select_1(&mut fresh).await?;
    *conn = Some(fresh);
    Ok(())
}

async fn select_1(conn: &mut PgConnection) -> sqlx::Result<()> {
    sqlx::query("SELECT 1").execute(conn).await.map(drop)
}
