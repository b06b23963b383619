//! The PostgreSQL backend (`--db postgres://…`), for several processes on one
//! database: migrated at start (sqlx holds an advisory lock while it migrates, so
//! processes starting together take turns), one module per table group, each the
//! only writer of its tables, answering what the SQLite backend answers.
//!
//! Unlike SQLite, writers of different sites run at once: a site's writers take
//! turns by a transaction-scoped advisory lock on the site's id, which every
//! process on the database sees, and everything else a write touches is either
//! the site's own rows or rows keyed by fresh ids.

pub(crate) mod batch;
pub(super) mod bulk;
mod changes;
mod copy;
mod outage;

use caisson_domain::site::SiteId;
use std::ops::{Deref, DerefMut};
use std::sync::Arc;
use std::time::Duration;

use anyhow::Context;
use async_trait::async_trait;
use sqlx::pool::PoolConnection;
use sqlx::postgres::{PgConnectOptions, PgPoolOptions};
use sqlx::{Connection as _, PgConnection, PgPool, Postgres, Transaction};

use tokio::sync::{OwnedMutexGuard, mpsc};
use tokio_util::sync::CancellationToken;

use super::error::ends_the_connection;
use super::sql::{Conn, Sql, SqlWrite, sql};
use super::{
    Backend, Claim, Effects, Health, Reads, RemoteChange, SiteLock, Store, StoreError, StoreResult,
    Table, Writes, before_deadline, process_locks,
};
use batch::Batch;
use changes::{CHANGES, listen};
use outage::Outage;

/// Connections of the pool for reads and writes.
const MAX_CONNECTIONS: u32 = 16;
/// Connections that hold site locks: apart from the others, so that writers
/// waiting for sites can never take the connections the holders need to finish.
const MAX_LOCK_CONNECTIONS: u32 = 8;
/// The first key of claims' advisory locks (the second is the claimed name's
/// hash): locks of two keys are apart from sites' locks, of one (PostgreSQL's
/// docs), and two names of one hash take turns, nothing worse.
const CLAIMS: i32 = 1;
/// A pooled connection idle this long is pinged before it is lent.
const PING_AFTER_IDLE: Duration = Duration::from_secs(1);

/// Connects to the database at the `postgres://` URL `url` and migrates it.
/// `timeout`: how long a request waits for a connection (and the start for the
/// database to answer) before it is told the database is unavailable.
pub async fn open(url: &str, timeout: Duration) -> anyhow::Result<Store> {
    let name = crate::shown(url);
    let options: PgConnectOptions = url
        .parse()
        .with_context(|| format!("bad database URL {name}"))?;
    // One connection first, for its error: the pool retries a refused connection
    // until its timeout and then says only "pool timed out".
    let first = tokio::time::timeout(timeout, PgConnection::connect_with(&options))
        .await
        .map_err(|_| {
            anyhow::anyhow!(
                "cannot connect to {name}: no answer within {:.1} s",
                timeout.as_secs_f64()
            )
        })?
        .with_context(|| format!("cannot connect to {name}"))?;
    first.close().await.ok();
    let stop = CancellationToken::new();
    // Stopped again should the start fail.
    let stopping = stop.clone().drop_guard();
    let outage = Outage::watch(options.clone(), stop.clone());
    let pool_of = |size| {
        let lost = outage.lost();
        PgPoolOptions::new()
            .max_connections(size)
            .acquire_timeout(timeout)
            // No ping before each use, a round trip each: a connection a restart
            // may have ended is dropped by what the outage watch saw, and one idle
            // for longer than a busy site's posts leave it (as through an outage)
            // is pinged first.
            .test_before_acquire(false)
            .before_acquire(move |conn, made| {
                let outlived = lost.outlived(made.age);
                let idle = made.idle_for > PING_AFTER_IDLE;
                Box::pin(async move { Ok(!outlived && (!idle || conn.ping().await.is_ok())) })
            })
    };
    let pool = pool_of(MAX_CONNECTIONS)
        .connect_with(options.clone())
        .await
        .with_context(|| format!("cannot connect to {name}"))?;
    sqlx::migrate!("../../migrations/postgres")
        .run(&pool)
        .await
        .with_context(|| format!("cannot migrate {name}"))?;
    let locks = pool_of(MAX_LOCK_CONNECTIONS)
        .connect_with(options.clone())
        .await?;
    stopping.disarm();
    Ok(Store::new(PgStore {
        name,
        pool,
        locks,
        origin: uuid::Uuid::new_v4().to_string().into(),
        outage,
        stop,
        health: Arc::default(),
    }))
}

struct PgStore {
    /// Names the database in this process's site turns.
    name: String,
    pool: PgPool,
    locks: PgPool,
    /// This store's name on its notifications, so it does not act on its own.
    origin: Arc<str>,
    /// Whether the database is down, so that nothing waits for it then.
    outage: Outage,
    /// Stops the listener of `changes`, whose connection `close` waits for, and
    /// the watcher of `outage`.
    stop: CancellationToken,
    health: Arc<Health>,
}

#[async_trait]
impl Backend for PgStore {
    async fn lock_site(&self, site_id: &SiteId) -> StoreResult<SiteLock> {
        let (turn, held) = self.held(site_id).await?;
        // Dropped in this order: the transaction ends (releasing the lock) before
        // this process's next writer goes.
        Ok(SiteLock::new((held, turn)))
    }

    async fn lock_site_in_write(
        &self,
        site_id: &SiteId,
    ) -> StoreResult<Option<(SiteLock, Box<dyn Writes>)>> {
        let (turn, tx) = self.held(site_id).await?;
        let write = Session {
            conn: WriteTx {
                tx,
                effects: Effects::default(),
                batch: Batch::default(),
            },
            origin: self.origin.clone(),
            health: self.health.clone(),
        };
        // The site write ends its transaction (committed or dropped) before it
        // lets the turn go.
        Ok(Some((SiteLock::new(turn), Box::new(write))))
    }

    async fn claim(&self, key: &str) -> StoreResult<Option<Claim>> {
        // A transaction's lock, as a site's: a killed process holds none.
        let mut tx = self.connected(self.locks.begin()).await?;
        let held: bool = sqlx::query_scalar("SELECT pg_try_advisory_xact_lock($1, hashtext($2))")
            .bind(CLAIMS)
            .bind(key)
            .fetch_one(&mut *tx)
            .await?;
        Ok(held.then(|| Claim::new(tx)))
    }

    fn changes(&self) -> Option<mpsc::UnboundedReceiver<RemoteChange>> {
        let (heard, changes) = mpsc::unbounded_channel();
        let (pool, origin, stop) = (self.pool.clone(), self.origin.clone(), self.stop.clone());
        tokio::spawn(async move {
            tokio::select! {
                () = listen(&pool, &origin, &heard) => {}
                () = stop.cancelled() => {}
            }
        });
        Some(changes)
    }

    async fn read(&self) -> StoreResult<Box<dyn Reads>> {
        Ok(Box::new(Session {
            conn: self.outage.unless_down(self.pool.acquire()).await??,
            origin: self.origin.clone(),
            health: self.health.clone(),
        }))
    }

    async fn write(&self) -> StoreResult<Box<dyn Writes>> {
        Ok(Box::new(Session {
            conn: WriteTx {
                tx: self.connected(self.pool.begin()).await?,
                effects: Effects::default(),
                batch: Batch::default(),
            },
            origin: self.origin.clone(),
            health: self.health.clone(),
        }))
    }

    async fn export(&self) -> StoreResult<Vec<Table>> {
        self.export_tables().await
    }

    async fn import(&self, tables: &[Table]) -> StoreResult<()> {
        self.import_tables(tables).await
    }

    async fn ping(&self) -> StoreResult<()> {
        self.connected(sqlx::query("SELECT 1").execute(&self.pool))
            .await
            .map(drop)
    }

    async fn probe_write(&self) -> StoreResult<()> {
        // A transaction id makes the commit write its record to the WAL.
        let mut tx = self.outage.unless_down(self.pool.begin()).await??;
        sqlx::query("SELECT pg_current_xact_id()")
            .execute(&mut *tx)
            .await?;
        self.health
            .probed(tx.commit().await.map_err(StoreError::of_commit))
    }

    fn health(&self) -> &Health {
        &self.health
    }

    async fn close(&self) {
        self.stop.cancel();
        self.outage.ended().await;
        self.locks.close().await;
        self.pool.close().await;
    }
}

impl PgStore {
    /// This process's turn of the site and the transaction holding its lock.
    async fn held(
        &self,
        site_id: &SiteId,
    ) -> StoreResult<(OwnedMutexGuard<()>, Transaction<'static, Postgres>)> {
        // This process's writers of the site queue here first, holding no
        // connection; the one whose turn it is waits for the other processes'.
        // Neither wait outlasts the database: in an outage, writers queued for a
        // site would each wait a pool timeout after the one before them.
        let turn = self
            .outage
            .unless_down(process_locks::lock_in_process(&self.name, site_id))
            .await?;
        let held = self.connected(site_lock(&self.locks, site_id)).await?;
        Ok((turn, held))
    }

    /// What `connecting` (which takes a connection of a pool) comes to, unless the
    /// database is down; a loss noted when it says the connection is gone (ended
    /// by a restart, or none to be made): the pools then lend no connection made
    /// before it. Within the second before the outage watch's next check, a
    /// connection a restart ended would otherwise be lent again, to the write after
    /// the one that met it.
    async fn connected<T>(
        &self,
        connecting: impl Future<Output = sqlx::Result<T>>,
    ) -> StoreResult<T> {
        let result = self.outage.unless_down(connecting).await?;
        if let Err(e) = &result
            && connection_lost(e)
        {
            self.outage.lost().now();
        }
        Ok(result?)
    }
}

/// Whether `e` says the connection is gone: its socket failed, or the database
/// ended it or refused it.
fn connection_lost(e: &sqlx::Error) -> bool {
    match e {
        sqlx::Error::Io(_) => true,
        e => e
            .as_database_error()
            .and_then(|db| db.code())
            .is_some_and(|code| ends_the_connection(&code)),
    }
}

/// A transaction holding the advisory lock of `site_id` until it ends: committed
/// or dropped (sqlx rolls a dropped one back as its connection returns to the
/// pool), or the connection lost, so a killed process holds no site. One round
/// trip: the lock is taken in the statement that begins the transaction (a
/// simple query, which may hold two but binds nothing: the id is a literal).
async fn site_lock(
    locks: &PgPool,
    site_id: &SiteId,
) -> sqlx::Result<Transaction<'static, Postgres>> {
    // Two ids with one hash share a lock: they take turns, nothing worse.
    let begin = format!(
        "BEGIN; SELECT pg_advisory_xact_lock(hashtextextended({}, 0))",
        literal(site_id)
    );
    locks.begin_with(sqlx::AssertSqlSafe(begin)).await
}

/// `text` as a string literal, whatever `standard_conforming_strings` says:
/// `E'…'` with its backslashes and quotes doubled, and without NUL, which no text
/// of PostgreSQL holds.
fn literal(text: &str) -> String {
    let escaped = text
        .replace('\\', "\\\\")
        .replace('\'', "''")
        .replace('\0', "");
    format!("E'{escaped}'")
}

/// A connection of the pool (a read session) or a write transaction, on which
/// the shared statements run (`store::tables`).
struct Session<C> {
    conn: C,
    /// Of the store, for the notifications its writes send.
    origin: Arc<str>,
    /// Of the store, told what a commit came to.
    health: Arc<Health>,
}

/// A transaction, with what it changed so far for its commit to answer, and
/// what it sends together.
struct WriteTx {
    tx: Transaction<'static, Postgres>,
    effects: Effects,
    batch: Batch,
}

impl Deref for WriteTx {
    type Target = PgConnection;

    fn deref(&self) -> &PgConnection {
        &self.tx
    }
}

impl DerefMut for WriteTx {
    fn deref_mut(&mut self) -> &mut PgConnection {
        &mut self.tx
    }
}

/// What a session runs its statements on: a connection, and a write
/// transaction's statements sent together.
trait Connection: DerefMut<Target = PgConnection> + Send {
    fn conn(&mut self) -> Conn<'_>;
}

impl Connection for PoolConnection<Postgres> {
    fn conn(&mut self) -> Conn<'_> {
        Conn::Postgres(self, None)
    }
}

impl Connection for WriteTx {
    fn conn(&mut self) -> Conn<'_> {
        Conn::Postgres(&mut self.tx, Some(&mut self.batch))
    }
}

impl<C: Connection> Sql for Session<C> {
    fn conn(&mut self) -> Conn<'_> {
        self.conn.conn()
    }
}

#[async_trait]
impl SqlWrite for Session<WriteTx> {
    fn effects(&mut self) -> &mut Effects {
        &mut self.conn.effects
    }

    async fn notify(&mut self, what: &str) -> StoreResult<()> {
        let (channel, payload) = self.notice(what).unwrap_or_default();
        sql("SELECT pg_notify($1, $2)")
            .bind(channel)
            .bind(payload)
            .execute(self.conn())
            .await?;
        Ok(())
    }

    fn notice(&self, what: &str) -> Option<(&'static str, String)> {
        Some((CHANGES, format!("{} {what}", self.origin)))
    }
}

#[async_trait]
impl Writes for Session<WriteTx> {
    async fn commit(mut self: Box<Self>) -> StoreResult<Effects> {
        let WriteTx { tx, batch, .. } = &mut self.conn;
        batch.send_held(tx).await?;
        // Past its deadline the write is dropped here, so rolled back.
        before_deadline()?;
        let Session {
            conn: WriteTx { tx, effects, .. },
            health,
            ..
        } = *self;
        health.committed(tx.commit().await.map_err(StoreError::of_commit))?;
        Ok(effects)
    }

    async fn rollback(self: Box<Self>) -> StoreResult<()> {
        Ok(self.conn.tx.rollback().await?)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_site_id_is_written_as_a_literal_that_ends_where_it_does() {
        assert_eq!(literal("sb-1"), "E'sb-1'");
        assert_eq!(literal(r"a'b\'c"), r"E'a''b\\''c'");
        assert_eq!(literal("a\0b"), "E'ab'");
    }
}
