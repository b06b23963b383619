//! The seam a backend plugs into: a site's lock, read sessions, write transactions, and
//! what other processes change.

use super::*;
use async_trait::async_trait;
use caisson_domain::site::SiteId;
use std::ops::Deref;
use std::sync::Arc;

/// Held while a site's state is read, computed on and written, so that two writers
/// of one site take turns; released when dropped.
pub struct SiteLock {
    _guard: Box<dyn Send + Sync>,
}

impl SiteLock {
    pub fn new(guard: impl Send + Sync + 'static) -> Self {
        Self {
            _guard: Box::new(guard),
        }
    }
}

/// A claim of a name among the processes serving one database, held as a
/// site's lock is: released when dropped, or when its process dies.
pub type Claim = SiteLock;

/// A change another process committed to the database, as far as what this one
/// keeps beside it (the poll and token caches) is concerned.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum RemoteChange {
    /// What a poll of the site reads (its prediction) changed.
    Site(SiteId),
    /// A token was revoked.
    Tokens,
    /// Changes may have gone unheard (the connection that hears them was lost):
    /// anything may have changed.
    Missed,
}

#[async_trait]
pub trait Backend: Send + Sync + 'static {
    /// What other processes serving the same database change, from now on; `None`
    /// where no other process writes it (a SQLite file is served by one).
    fn changes(&self) -> Option<tokio::sync::mpsc::UnboundedReceiver<RemoteChange>> {
        None
    }
    /// Waits for `site_id`'s turn. Any id gets one, so no query is needed before.
    /// Fails only when the database cannot be reached (PostgreSQL).
    async fn lock_site(&self, site_id: &SiteId) -> StoreResult<SiteLock>;
    /// Waits for `site_id`'s turn as `lock_site` does, with a write transaction
    /// that holds it, for a site write to read in and then write in: one
    /// connection and one transaction (PostgreSQL, whose lock is a transaction's;
    /// a round trip saved is a network's). `None` where the lock stands apart
    /// (SQLite, whose write transaction holds every site's writes, so it begins
    /// only once the model has run).
    async fn lock_site_in_write(
        &self,
        _site_id: &SiteId,
    ) -> StoreResult<Option<(SiteLock, Box<dyn Writes>)>> {
        Ok(None)
    }
    /// The claim of `key` (a dropped file) for this process, until it is
    /// dropped; `None` while another process holds it. Always granted where one
    /// process serves the database (a SQLite file).
    async fn claim(&self, _key: &str) -> StoreResult<Option<Claim>> {
        Ok(Some(Claim::new(())))
    }
    /// A session that sees every commit before it began.
    async fn read(&self) -> StoreResult<Box<dyn Reads>>;
    /// A write transaction that sees every commit before it. SQLite: writers of the
    /// whole database queue for it in order; PostgreSQL: they run at once, a site's
    /// writers taking turns by `lock_site`.
    async fn write(&self) -> StoreResult<Box<dyn Writes>>;
    /// Answers once the database answers a query.
    async fn ping(&self) -> StoreResult<()>;
    /// Commits a write that needs room on the disk, to learn whether a full one
    /// has room again (SQLite: room for several readings' writes, not a page's).
    async fn probe_write(&self) -> StoreResult<()>;
    /// How its commits have fared.
    fn health(&self) -> &Health;
    /// Closes every connection (SQLite: checkpoints the WAL into the file).
    async fn close(&self);
    /// Every row of every table in [`TABLES`], read in one transaction; refused
    /// when the database has a table that [`TABLES`] lacks, so that a copy
    /// never leaves one behind.
    async fn export(&self) -> StoreResult<Vec<Table>>;
    /// Writes `tables` (as [`Backend::export`] gives them) in one transaction,
    /// each row with its own ids.
    async fn import(&self, tables: &[Table]) -> StoreResult<()>;
}

/// The backend the service runs on.
/// Whether `db` names a PostgreSQL database rather than a SQLite file.
fn is_postgres_url(db: &str) -> bool {
    db.starts_with("postgres://") || db.starts_with("postgresql://")
}

/// The store `db` names, opened and migrated: a `postgres://` (or
/// `postgresql://`) URL, or else a SQLite file. `timeout`: how long a request
/// waits for a PostgreSQL connection before it is told the database is
/// unavailable.
#[cfg_attr(not(feature = "postgres"), allow(unused_variables))]
pub async fn open(db: &str, timeout: std::time::Duration) -> anyhow::Result<Store> {
    if is_postgres_url(db) {
        #[cfg(feature = "postgres")]
        return postgres::open(db, timeout).await;
        #[cfg(not(feature = "postgres"))]
        anyhow::bail!(
            "{db} is a PostgreSQL database, and this build has no PostgreSQL (its `postgres` feature)"
        );
    }
    #[cfg(feature = "sqlite")]
    return sqlite::open(db).await;
    #[cfg(not(feature = "sqlite"))]
    anyhow::bail!(
        "{db} is not a postgres:// URL, and this build has no SQLite (its `sqlite` feature)"
    );
}

/// A consistent copy of the SQLite file `db`, which may be serving, to the new
/// file `dest`.
pub async fn backup(db: &str, dest: &std::path::Path) -> anyhow::Result<()> {
    if is_postgres_url(db) {
        // Its operators' own tools do it, consistently, while it serves.
        anyhow::bail!("a PostgreSQL database is backed up with pg_dump (or its managed backups)");
    }
    #[cfg(feature = "sqlite")]
    return sqlite::backup(db, dest).await;
    #[cfg(not(feature = "sqlite"))]
    anyhow::bail!(
        "this build has no SQLite (its `sqlite` feature) to back {db} up to {}",
        dest.display()
    );
}

/// `db` as it may be logged: a URL's password masked.
pub fn shown(db: &str) -> String {
    match url::Url::parse(db) {
        Ok(mut parsed) if parsed.password().is_some() => {
            parsed.set_password(Some("***")).ok();
            parsed.to_string()
        }
        _ => db.to_string(),
    }
}

#[derive(Clone)]
pub struct Store(Arc<dyn Backend>);

impl Store {
    pub fn new(backend: impl Backend) -> Self {
        Self(Arc::new(backend))
    }
}

impl Deref for Store {
    type Target = dyn Backend;

    fn deref(&self) -> &(dyn Backend + 'static) {
        &*self.0
    }
}
