//! The embedded SQLite backend: opened, tuned and migrated at start; one module per
//! table group, each the only writer of its tables.

pub(super) mod bulk;
mod copy;

use caisson_domain::site::SiteId;
use std::collections::HashMap;
use std::ffi::c_int;
use std::ops::{Deref, DerefMut};
use std::str::FromStr;
use std::sync::{Arc, LazyLock, Mutex};
use std::time::Duration;

use anyhow::Context;
use async_trait::async_trait;
use sqlx::pool::PoolConnection;
use sqlx::sqlite::{SqliteConnectOptions, SqliteJournalMode, SqlitePoolOptions, SqliteSynchronous};
use sqlx::{Sqlite, SqliteConnection, SqlitePool, Transaction};
use tokio::sync::OwnedMutexGuard;

use super::sql::{Conn, Sql, SqlWrite};
use super::{
    Backend, Effects, Health, Reads, SiteLock, Store, StoreError, StoreResult, Table, Writes,
    before_deadline, process_locks,
};

/// Opens (creating when absent) and migrates the database named by a file path
/// or a `sqlite:` URL.
pub async fn open(db: &str) -> anyhow::Result<Store> {
    Ok(Store::new(SqliteStore {
        pool: connect(db).await?,
        health: Arc::default(),
    }))
}

struct SqliteStore {
    pool: SqlitePool,
    health: Arc<Health>,
}

#[async_trait]
impl Backend for SqliteStore {
    async fn lock_site(&self, site_id: &SiteId) -> StoreResult<SiteLock> {
        Ok(SiteLock::new(
            process_locks::lock_in_process(&file_of(&self.pool), site_id).await,
        ))
    }

    async fn read(&self) -> StoreResult<Box<dyn Reads>> {
        Ok(Box::new(Session(self.pool.acquire().await?)))
    }

    async fn write(&self) -> StoreResult<Box<dyn Writes>> {
        Ok(Box::new(Session(
            begin_write(&self.pool, &self.health).await?,
        )))
    }

    async fn ping(&self) -> StoreResult<()> {
        sqlx::query("SELECT 1").execute(&self.pool).await?;
        Ok(())
    }

    async fn probe_write(&self) -> StoreResult<()> {
        // A commit of a page fits where a reading's does not (64-128 KiB of the
        // WAL on a young site), so the disk is first asked for room for several.
        if let Err(e) = room_beside(&file_of(&self.pool)).await {
            return self.health.probed(Err(e));
        }
        // Writing the header's user version (to what it is) dirties a page, which
        // the commit appends to the WAL: room on the disk is needed, nothing changes.
        let mut tx = Session(begin_write(&self.pool, &self.health).await?);
        let version: i64 = sqlx::query_scalar("PRAGMA user_version")
            .fetch_one(&mut *tx.0)
            .await?;
        sqlx::query(sqlx::AssertSqlSafe(format!(
            "PRAGMA user_version = {version}"
        )))
        .execute(&mut *tx.0)
        .await?;
        let committed = Box::new(tx).commit().await.map(drop);
        self.health.probed(committed)
    }

    fn health(&self) -> &Health {
        &self.health
    }

    async fn close(&self) {
        self.pool.close().await;
    }

    async fn export(&self) -> StoreResult<Vec<Table>> {
        self.export_tables().await
    }

    async fn import(&self, tables: &[Table]) -> StoreResult<()> {
        self.import_tables(tables).await
    }
}

/// A connection of the pool (a read session) or a write transaction, on which
/// the shared statements run (`store::tables`).
struct Session<C>(C);

/// What a session runs its statements on.
trait Connection: DerefMut<Target = SqliteConnection> + Send {}
impl Connection for PoolConnection<Sqlite> {}
impl Connection for WriteTx {}

impl<C: Connection> Sql for Session<C> {
    fn conn(&mut self) -> Conn<'_> {
        Conn::Sqlite(&mut self.0)
    }
}

#[async_trait]
impl SqlWrite for Session<WriteTx> {
    fn effects(&mut self) -> &mut Effects {
        &mut self.0.effects
    }

    /// A SQLite file is served by one process, which knows its own writes.
    async fn notify(&mut self, _what: &str) -> StoreResult<()> {
        Ok(())
    }

    fn notice(&self, _what: &str) -> Option<(&'static str, String)> {
        None
    }
}

#[async_trait]
impl Writes for Session<WriteTx> {
    async fn commit(self: Box<Self>) -> StoreResult<Effects> {
        // Past its deadline the write is dropped here, so rolled back.
        before_deadline()?;
        let WriteTx {
            tx,
            _turn,
            health,
            effects,
        } = self.0;
        health.committed(tx.commit().await.map_err(StoreError::of_commit))?;
        Ok(effects)
    }

    async fn rollback(self: Box<Self>) -> StoreResult<()> {
        Ok(self.0.tx.rollback().await?)
    }
}

/// Room on the disk that a probe asks for: several readings' commits.
const ROOM_FOR_WRITES: usize = 1 << 20;

/// Whether `ROOM_FOR_WRITES` bytes can be written on the disk of the database
/// file `db`: written to a file beside it, and removed again. Random bytes, so a
/// compressing filesystem cannot store them in less.
async fn room_beside(db: &str) -> StoreResult<()> {
    let probe = format!("{db}-room");
    let mut bytes = vec![0u8; ROOM_FOR_WRITES];
    rand::RngCore::fill_bytes(&mut rand::rng(), &mut bytes);
    let written = tokio::fs::write(&probe, bytes).await;
    // Removed whatever was written, lest the probe itself fill the disk.
    let removed = tokio::fs::remove_file(&probe).await;
    match written.and(removed) {
        Ok(()) => Ok(()),
        Err(e) if e.kind() == std::io::ErrorKind::StorageFull => Err(StoreError::Full(format!(
            "no room for {} KiB beside the database",
            ROOM_FOR_WRITES >> 10
        ))),
        Err(e) => Err(StoreError::Unavailable(format!(
            "cannot write beside the database: {e}"
        ))),
    }
}

/// Writes a consistent copy of the database `db` (which may be serving at the
/// moment) to the new file `dest`, with SQLite's `VACUUM INTO`: one read
/// transaction, so the copy holds every commit before it began and none after.
/// A copy of the files under WAL could be torn.
pub async fn backup(db: &str, dest: &std::path::Path) -> anyhow::Result<()> {
    if dest.exists() {
        anyhow::bail!(
            "{} exists already; a backup goes to a new file",
            dest.display()
        );
    }
    let dest_text = dest
        .to_str()
        .with_context(|| format!("{} is not a UTF-8 path", dest.display()))?;
    // The source is only read; it is not created, migrated or switched to WAL.
    let options = options_of(db)?.busy_timeout(Duration::from_secs(30));
    let mut conn = sqlx::ConnectOptions::connect(&options)
        .await
        .with_context(|| format!("cannot open database {db}"))?;
    sqlx::query("VACUUM INTO ?")
        .bind(dest_text)
        .execute(&mut conn)
        .await
        .with_context(|| format!("cannot back {db} up into {dest_text}"))?;
    sqlx::Connection::close(conn).await?;
    Ok(())
}

/// A file path, or a `sqlite:` URL.
fn options_of(db: &str) -> anyhow::Result<SqliteConnectOptions> {
    Ok(if db.starts_with("sqlite:") {
        SqliteConnectOptions::from_str(db).with_context(|| format!("bad database URL {db}"))?
    } else {
        SqliteConnectOptions::new().filename(db)
    })
}

async fn connect(db: &str) -> anyhow::Result<SqlitePool> {
    let options = options_of(db)?
        .create_if_missing(true)
        // WAL lets dashboards read while a reading is written; FULL syncs the WAL on
        // every commit, so a 201 survives a power cut, not only a crash of the process.
        .journal_mode(SqliteJournalMode::Wal)
        .synchronous(SqliteSynchronous::Full)
        .foreign_keys(true)
        .busy_timeout(Duration::from_secs(5));
    let pool = SqlitePoolOptions::new()
        .max_connections(8)
        .after_connect(|conn, _| Box::pin(keep_query_plans(conn)))
        .connect_with(options)
        .await
        .map_err(|e| unopened(db, "cannot open database", e))?;
    sqlx::migrate!("../../migrations/sqlite")
        .run(&pool)
        .await
        .map_err(|e| match e {
            sqlx::migrate::MigrateError::Execute(e) => unopened(db, "cannot migrate database", e),
            e => anyhow::Error::new(e).context(format!("cannot migrate database {db}")),
        })?;
    Ok(pool)
}

/// Why `db` could not be opened: a full disk said as such.
fn unopened(db: &str, what: &str, e: sqlx::Error) -> anyhow::Error {
    match StoreError::from(e) {
        e @ StoreError::Full(_) => anyhow::Error::new(e)
            .context(format!("{what} {db}: the disk under the database is full")),
        e => anyhow::Error::new(e).context(format!("{what} {db}")),
    }
}

/// Turns on SQLite's query planner stability guarantee for a new connection.
///
/// Without it SQLite marks every statement with a `col = ?` or `LIMIT ?` to be
/// re-planned when its bound value changes, and sqlx clears the bindings after each
/// run, so each cached statement was parsed and planned again on every use: 11 % of
/// the server's CPU under the load benchmark. Our plans never depend on the values.
async fn keep_query_plans(conn: &mut SqliteConnection) -> sqlx::Result<()> {
    let mut handle = conn.lock_handle().await?;
    let db = handle.as_raw_handle().as_ptr();
    // SAFETY: the locked handle gives this thread the open connection alone, and the
    // arguments are the ones SQLITE_DBCONFIG_ENABLE_QPSG documents (int, int*).
    let rc = unsafe {
        libsqlite3_sys::sqlite3_db_config(
            db,
            libsqlite3_sys::SQLITE_DBCONFIG_ENABLE_QPSG,
            1 as c_int,
            std::ptr::null_mut::<c_int>(),
        )
    };
    if rc == libsqlite3_sys::SQLITE_OK {
        Ok(())
    } else {
        Err(sqlx::Error::Configuration(
            format!("SQLite refused the query planner stability guarantee (code {rc})").into(),
        ))
    }
}

/// A write transaction that takes the write lock at once, so two concurrent writers
/// queue instead of failing when a read lock would upgrade.
///
/// Writers queue on an async lock of the database, in order and holding no
/// connection, before `BEGIN IMMEDIATE`. Left to SQLite's busy handler, each would
/// hold a pooled connection while it slept and retried (up to 100 ms a nap), so a
/// burst of readings took every connection from the dashboards and answered in
/// seconds.
async fn begin_write(pool: &SqlitePool, health: &Arc<Health>) -> sqlx::Result<WriteTx> {
    let turn = write_lock(pool).lock_owned().await;
    let tx = pool.begin_with("BEGIN IMMEDIATE").await?;
    Ok(WriteTx {
        tx,
        _turn: turn,
        health: health.clone(),
        effects: Effects::default(),
    })
}

use process_locks::ProcessLock;

/// The database file, which names its turns in this process.
fn file_of(pool: &SqlitePool) -> String {
    pool.connect_options()
        .get_filename()
        .to_string_lossy()
        .into_owned()
}

/// One lock per database file, shared by every pool on it in this process.
fn write_lock(pool: &SqlitePool) -> ProcessLock {
    static LOCKS: LazyLock<Mutex<HashMap<String, ProcessLock>>> = LazyLock::new(Mutex::default);
    let file = file_of(pool);
    LOCKS
        .lock()
        .unwrap_or_else(|poisoned| poisoned.into_inner())
        .entry(file)
        .or_default()
        .clone()
}

/// A write transaction holding its database's turn until it commits or is dropped
/// (which rolls it back). Used as the connection it derefs to.
struct WriteTx {
    // Declared first, so it is dropped (and rolled back) before the turn passes on.
    tx: Transaction<'static, Sqlite>,
    _turn: OwnedMutexGuard<()>,
    /// Of the store, told what the commit came to.
    health: Arc<Health>,
    effects: Effects,
}

impl Deref for WriteTx {
    type Target = SqliteConnection;

    fn deref(&self) -> &SqliteConnection {
        &self.tx
    }
}

impl DerefMut for WriteTx {
    fn deref_mut(&mut self) -> &mut SqliteConnection {
        &mut self.tx
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    async fn pool() -> (tempfile::TempDir, SqlitePool) {
        let dir = tempfile::tempdir().unwrap();
        let pool = connect(dir.path().join("t.db").to_str().unwrap())
            .await
            .unwrap();
        (dir, pool)
    }

    #[tokio::test]
    async fn every_connection_keeps_its_query_plans_across_bindings() {
        let (_dir, pool) = pool().await;
        // Two at once, so they are two connections.
        let mut conns = [pool.acquire().await.unwrap(), pool.acquire().await.unwrap()];
        for conn in &mut conns {
            let mut handle = conn.lock_handle().await.unwrap();
            let mut on: c_int = -1;
            // SAFETY: as in `keep_query_plans`; -1 only reads the setting into `on`.
            let rc = unsafe {
                libsqlite3_sys::sqlite3_db_config(
                    handle.as_raw_handle().as_ptr(),
                    libsqlite3_sys::SQLITE_DBCONFIG_ENABLE_QPSG,
                    -1 as c_int,
                    &mut on as *mut c_int,
                )
            };
            assert_eq!((rc, on), (libsqlite3_sys::SQLITE_OK, 1));
        }
    }
}
