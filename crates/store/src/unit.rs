//! A site write as one unit of work, the same for the use cases and the workers:
//! begun with the site's lock held, the site loaded and a read session open (for
//! the checks and the model's input); then one write transaction; its commit
//! answers what it changed and tells the write's [`Observer`] before the lock
//! passes on, so that whatever is kept beside the database (the poll cache, the
//! workers' wake-ups) follows every commit, and no write picks what to tell.

use std::marker::PhantomData;
use std::ops::{Deref, DerefMut};
use std::sync::Arc;

use super::{Effects, Reads, SiteLock, Store, StoreResult, Writes};
use caisson_domain::site::{Site, SiteId};

/// Told of each commit of a site write, with the site's lock still held.
pub trait Observer: Send + Sync {
    /// `Some`: what a commit changed. `None`: a commit whose outcome is not known
    /// (it reported an error, yet may have landed), so nothing kept of the site
    /// can be trusted.
    fn committed(&self, site_id: &SiteId, effects: Option<&Effects>);
}

/// What a site write holds from its beginning to its commit.
struct LockedSite {
    store: Store,
    site_id: SiteId,
    observer: Arc<dyn Observer>,
    _lock: SiteLock,
}

/// A site write begun: the site's lock and a read session.
pub struct SiteWrite {
    /// Boxed: a use case's answer holds a site write or a stored reading, as big.
    session: Box<Session>,
    held: LockedSite,
}

/// What a site write reads in until its transaction.
enum Session {
    /// A session of its own, ended when the transaction begins (SQLite).
    Apart(Box<dyn Reads>),
    /// The transaction that holds the lock, read in and then written in
    /// (PostgreSQL: see `Backend::lock_site_in_write`).
    Locked(Box<dyn Writes>),
}

/// The write transaction of a site write; rolled back when dropped uncommitted.
pub struct SiteTx {
    writes: Box<dyn Writes>,
    held: LockedSite,
}

impl Store {
    /// Begins a write of the site: takes its lock (a lock that cannot be taken
    /// fails the write) and loads it; `None` when there is no such site.
    pub async fn begin_site(
        &self,
        site_id: &SiteId,
        observer: Arc<dyn Observer>,
    ) -> StoreResult<Option<(Site, SiteWrite)>> {
        self.lock_for_write(site_id, observer).await?.site().await
    }

    /// Begins a write of the site as [`Store::begin_site`] does, up to loading
    /// it: what the write reads next may be read with the site (gathered ahead).
    pub async fn lock_for_write(
        &self,
        site_id: &SiteId,
        observer: Arc<dyn Observer>,
    ) -> StoreResult<Unloaded> {
        let (lock, session) = match self.lock_site_in_write(site_id).await? {
            Some((lock, tx)) => (lock, Session::Locked(tx)),
            None => (
                self.lock_site(site_id).await?,
                Session::Apart(self.read().await?),
            ),
        };
        Ok(Unloaded(SiteWrite {
            session: Box::new(session),
            held: self.held(site_id, observer, lock),
        }))
    }

    fn held(&self, site_id: &SiteId, observer: Arc<dyn Observer>, lock: SiteLock) -> LockedSite {
        LockedSite {
            store: self.clone(),
            site_id: site_id.clone(),
            observer,
            _lock: lock,
        }
    }

    /// Begins the write that creates the site `site_id`: its lock, so that two
    /// creations of one id take turns, and the transaction at once.
    pub async fn begin_new_site(
        &self,
        site_id: &SiteId,
        observer: Arc<dyn Observer>,
    ) -> StoreResult<SiteTx> {
        let (lock, writes) = match self.lock_site_in_write(site_id).await? {
            Some(locked) => locked,
            None => (self.lock_site(site_id).await?, self.write().await?),
        };
        Ok(SiteTx {
            writes,
            held: self.held(site_id, observer, lock),
        })
    }
}

/// A site write begun, its site not loaded yet.
pub struct Unloaded(SiteWrite);

impl Unloaded {
    pub fn reads(&mut self) -> &mut dyn Reads {
        self.0.reads()
    }

    /// Loads the site; `None` when there is no such site.
    pub async fn site(mut self) -> StoreResult<Option<(Site, SiteWrite)>> {
        let site_id = self.0.held.site_id.clone();
        Ok(self
            .reads()
            .site(&site_id)
            .await?
            .map(|site| (site, self.0)))
    }
}

impl SiteWrite {
    /// The read session the site was loaded with: the site's lock keeps what it
    /// reads as it is until the commit.
    pub fn reads(&mut self) -> &mut dyn Reads {
        self.session.reads()
    }

    /// A write transaction that cannot commit, beside the read session: what the
    /// write would leave, read before the model runs outside any transaction (a
    /// writer holds every other site's writes). Ended by [`Rehearsal::end`].
    /// It borrows the write, so it is over before the write's transaction begins.
    pub async fn rehearsal(&mut self) -> StoreResult<Rehearsal<'_>> {
        Ok(Rehearsal(self.held.store.write().await?, PhantomData))
    }

    /// Ends the read session and begins the write transaction.
    pub async fn transaction(self) -> StoreResult<SiteTx> {
        let Self { session, held } = self;
        let writes = match *session {
            Session::Apart(reads) => {
                // Its connection goes back to the pool before the transaction
                // takes one.
                drop(reads);
                held.store.write().await?
            }
            Session::Locked(tx) => tx,
        };
        Ok(SiteTx { writes, held })
    }
}

impl Session {
    fn reads(&mut self) -> &mut dyn Reads {
        match self {
            Self::Apart(reads) => &mut **reads,
            Self::Locked(tx) => &mut **tx,
        }
    }
}

impl SiteTx {
    /// Commits, tells the observer what changed (or that the outcome is not
    /// known), then lets the site's lock go.
    pub async fn commit(self) -> StoreResult<Effects> {
        let Self { writes, held } = self;
        let committed = writes.commit().await;
        held.observer
            .committed(&held.site_id, committed.as_ref().ok());
        committed
    }
}

impl Deref for SiteTx {
    type Target = dyn Writes;

    fn deref(&self) -> &Self::Target {
        &*self.writes
    }
}

impl DerefMut for SiteTx {
    fn deref_mut(&mut self) -> &mut Self::Target {
        &mut *self.writes
    }
}

/// See [`SiteWrite::rehearsal`].
pub struct Rehearsal<'w>(Box<dyn Writes>, PhantomData<&'w mut SiteWrite>);

impl Rehearsal<'_> {
    /// Rolls it back now, so that its row locks are gone before the write's own
    /// transaction takes them (on PostgreSQL a dropped one keeps them until its
    /// connection is used again).
    pub async fn end(self) -> StoreResult<()> {
        self.0.rollback().await
    }
}

impl Deref for Rehearsal<'_> {
    type Target = dyn Writes;

    fn deref(&self) -> &Self::Target {
        &*self.0
    }
}

impl DerefMut for Rehearsal<'_> {
    fn deref_mut(&mut self) -> &mut Self::Target {
        &mut *self.0
    }
}
