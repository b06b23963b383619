//! Persistence, and nothing else: each table has one module that writes it, rows
//! come back as domain types, and errors are the store's own.
//!
//! This is the seam a second backend plugs into. The service asks a `Backend` for
//! a site's lock, a read session or a write transaction, and speaks to them only
//! through the traits below, so it holds no SQL of any dialect. A write
//! transaction spans everything one site write stores (a reading, its prediction,
//! alert rows, events and their deliveries) and is rolled back when dropped
//! uncommitted. Two backends: the embedded SQLite file (`sqlite`), served by one
//! process, and PostgreSQL (`postgres`), which several processes may serve at once.

#[cfg(not(any(feature = "sqlite", feature = "postgres")))]
compile_error!("the store needs a backend: its `sqlite` feature, `postgres`, or both");

#[cfg(feature = "postgres")]
pub mod postgres;
mod process_locks;
mod read_ahead;
mod rows;
mod sql;
#[cfg(feature = "sqlite")]
pub mod sqlite;
mod tables;
mod unit;

use std::collections::BTreeMap;
use std::ops::Deref;
use std::str::FromStr;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};

use async_trait::async_trait;
use bytes::Bytes;
use chrono::{DateTime, FixedOffset, TimeDelta};
#[cfg(feature = "sqlite")]
use sqlx::error::DatabaseError as _;

use caisson_domain::access::{StoredToken, TokenInfo};
use caisson_domain::alert::{Acknowledgement, Alert, AlertKind, Level, Transition};
use caisson_domain::audit::AuditEntry;
use caisson_domain::channel::Channel;
use caisson_domain::daily::DailyMail;
use caisson_domain::duty::Duty;
use caisson_domain::feed::Rejected;
use caisson_domain::forecast::{Issued, Observed, ScoredShift};
use caisson_domain::history::{Derived, Span};
use caisson_domain::people::{OidcLink, StoredSession, User};
use caisson_domain::prediction::Prediction;
use caisson_domain::reading::{
    NewReading, Position, Reading, ReadingsPage, StoredVolume, Void, VolumeNeighbours,
};
use caisson_domain::secret::StoredSecret;
use caisson_domain::silence::{Silence, SilencedKinds};
use caisson_domain::site::{CalibrationResult, Revision, Site};
use caisson_domain::time::SharedClock;
use caisson_domain::webhook::{Delivery, DueDelivery, Tried, Webhook};

pub use read_ahead::ReadAhead;
pub use unit::{Observer, Rehearsal, SiteTx, SiteWrite, Unloaded};

#[derive(Debug, thiserror::Error)]
pub enum StoreError {
    /// The database cannot be reached now: refused, lost, or no connection within
    /// the pool's timeout. Nothing of the write was committed.
    #[error("database unavailable: {0}")]
    Unavailable(String),
    /// The disk under the database is full. Nothing of the write was committed.
    #[error("the disk under the database is full: {0}")]
    Full(String),
    /// A commit was sent and its answer was lost with the connection: it may have
    /// landed or not.
    #[error("commit sent, outcome unknown: {0}")]
    OutcomeUnknown(String),
    /// The write's deadline (`within_deadline`) had passed at its commit, so it was
    /// rolled back: its request has been answered already.
    #[error("the write's deadline passed before its commit; rolled back")]
    DeadlinePassed,
    /// A row that this backend cannot hold as it is (`caisson-watch copy`).
    #[error("{0}")]
    Unstorable(String),
    /// The database refused a statement.
    #[error("database: {0}")]
    Database(#[source] Box<dyn std::error::Error + Send + Sync>),
    /// What the service stored cannot be read back as it was written.
    #[error("data in the database cannot be read: {0}")]
    Corrupt(String),
}

pub type StoreResult<T> = Result<T, StoreError>;

/// SQLite's primary result code for a full disk (`SQLITE_FULL`).
const SQLITE_FULL: i32 = 13;
/// SQLite's code when the WAL's shared-memory file cannot grow
/// (`SQLITE_IOERR_SHMSIZE`): at the open of a file on a full disk.
const SQLITE_IOERR_SHMSIZE: i32 = 4874;

impl From<sqlx::Error> for StoreError {
    fn from(e: sqlx::Error) -> Self {
        match &e {
            sqlx::Error::PoolTimedOut => {
                StoreError::Unavailable("no database connection within the pool's timeout".into())
            }
            sqlx::Error::PoolClosed | sqlx::Error::Io(_) | sqlx::Error::Tls(_) => {
                StoreError::Unavailable(e.to_string())
            }
            sqlx::Error::Database(db) => {
                #[cfg(feature = "sqlite")]
                let sqlite_code = db
                    .try_downcast_ref::<sqlx::sqlite::SqliteError>()
                    .and_then(|e| e.code()?.parse::<i32>().ok());
                #[cfg(not(feature = "sqlite"))]
                let sqlite_code: Option<i32> = None;
                match (sqlite_code, db.code().as_deref()) {
                    // Extended codes carry the primary one in their low byte.
                    (Some(code), _)
                        if code & 0xff == SQLITE_FULL || code == SQLITE_IOERR_SHMSIZE =>
                    {
                        StoreError::Full(e.to_string())
                    }
                    (Some(_), _) => StoreError::Database(Box::new(e)),
                    // PostgreSQL: disk_full, and the connection or server going away.
                    (None, Some("53100")) => StoreError::Full(e.to_string()),
                    (None, Some(code)) if code.starts_with("08") || code.starts_with("57P") => {
                        StoreError::Unavailable(e.to_string())
                    }
                    _ => StoreError::Database(Box::new(e)),
                }
            }
            _ => StoreError::Database(Box::new(e)),
        }
    }
}

impl StoreError {
    /// What a failed `COMMIT` means: an answer of the database says it did not
    /// commit; a lost connection says nothing either way.
    fn of_commit(e: sqlx::Error) -> Self {
        match StoreError::from(e) {
            StoreError::Unavailable(why) => StoreError::OutcomeUnknown(why),
            other => other,
        }
    }
}

impl From<serde_json::Error> for StoreError {
    fn from(e: serde_json::Error) -> Self {
        StoreError::Corrupt(e.to_string())
    }
}

/// The deadline of a write that goes on after its request may have been answered
/// (`within_deadline`), and whether its commit was sent.
#[derive(Debug)]
pub struct Deadline {
    at: std::time::Instant,
    /// What `at` is read on.
    clock: SharedClock,
    commit_sent: AtomicBool,
}

impl Deadline {
    pub fn new(clock: SharedClock, at: std::time::Instant) -> Arc<Self> {
        Arc::new(Self {
            at,
            clock,
            commit_sent: AtomicBool::new(false),
        })
    }

    pub fn at(&self) -> std::time::Instant {
        self.at
    }

    /// Whether a commit of the write was sent: if so it may land, else none will.
    pub fn commit_sent(&self) -> bool {
        self.commit_sent.load(Ordering::SeqCst)
    }
}

tokio::task_local! {
    static DEADLINE: Arc<Deadline>;
}

/// Runs `write` under `deadline`: a commit asked for after it is not sent, and
/// the transaction is rolled back (`StoreError::DeadlinePassed`). For a write
/// that goes on after its request was answered, so an answer of "not stored"
/// stays true.
pub async fn within_deadline<F: Future>(deadline: Arc<Deadline>, write: F) -> F::Output {
    DEADLINE.scope(deadline, write).await
}

/// Refuses a commit past the deadline of `within_deadline`, if one is set, and
/// notes that it is sent otherwise.
fn before_deadline() -> StoreResult<()> {
    DEADLINE
        .try_with(|d| {
            // Checked and noted as one step, so the answer and the commit agree.
            if d.clock.instant() >= d.at {
                return Err(StoreError::DeadlinePassed);
            }
            d.commit_sent.store(true, Ordering::SeqCst);
            Ok(())
        })
        .unwrap_or(Ok(()))
}

/// How the store has fared, for `/health` and `/metrics`: set by the backends'
/// commits and by the webhook worker, read by anyone.
#[derive(Debug, Default)]
pub struct Health {
    /// The last commit failed for a full disk, and none has succeeded since.
    full: AtomicBool,
    /// Webhook tries sent whose outcome could not be recorded even after retries.
    unrecorded_tries: AtomicU64,
}

impl Health {
    pub fn storage_full(&self) -> bool {
        self.full.load(Ordering::Relaxed)
    }

    pub fn unrecorded_tries(&self) -> u64 {
        self.unrecorded_tries.load(Ordering::Relaxed)
    }

    pub fn count_unrecorded_try(&self) {
        self.unrecorded_tries.fetch_add(1, Ordering::Relaxed);
    }

    /// Notes what a commit came to, and passes it on.
    fn committed(&self, result: StoreResult<()>) -> StoreResult<()> {
        match &result {
            Ok(()) => self.full.store(false, Ordering::Relaxed),
            Err(StoreError::Full(_)) => self.full.store(true, Ordering::Relaxed),
            Err(_) => {}
        }
        result
    }
}

/// A time as stored (RFC 3339 text with its offset).
fn parse_time(text: &str) -> StoreResult<DateTime<FixedOffset>> {
    DateTime::parse_from_rfc3339(text)
        .map_err(|e| StoreError::Corrupt(format!("bad time {text:?}: {e}")))
}

/// A value stored as its text (a role, a kind, a status).
fn parse_text<T: FromStr>(text: &str) -> StoreResult<T> {
    text.parse()
        .map_err(|_| StoreError::Corrupt(format!("unknown value {text:?}")))
}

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

/// A change another process committed to the database, as far as what this one
/// keeps beside it (the poll and token caches) is concerned.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum RemoteChange {
    /// What a poll of the site reads (its prediction) changed.
    Site(String),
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
    async fn lock_site(&self, site_id: &str) -> StoreResult<SiteLock>;
    /// Waits for `site_id`'s turn as `lock_site` does, with a write transaction
    /// that holds it, for a site write to read in and then write in: one
    /// connection and one transaction (PostgreSQL, whose lock is a transaction's;
    /// a round trip saved is a network's). `None` where the lock stands apart
    /// (SQLite, whose write transaction holds every site's writes, so it begins
    /// only once the model has run).
    async fn lock_site_in_write(
        &self,
        _site_id: &str,
    ) -> StoreResult<Option<(SiteLock, Box<dyn Writes>)>> {
        Ok(None)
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

/// Every table the service writes, each after those its rows refer to: the
/// order of `caisson-watch copy`.
pub const TABLES: &[&str] = &[
    "sites",
    "site_revisions",
    "users",
    "tokens",
    "readings",
    "reading_volumes",
    "reading_counts",
    "forecasts",
    "forecast_shifts",
    "predictions",
    "calibrations",
    "alerts",
    "webhooks",
    "events",
    "deliveries",
    "delivery_attempts",
    "audit",
    "silences",
    "refits",
    "duties",
    "rejected",
];

/// Tables a copy leaves behind: sessions are of the database they were signed in
/// to (API.md, "People").
pub const NOT_COPIED: &[&str] = &["sessions"];

/// One value of a row, in the types both backends store.
#[derive(Debug, Clone, PartialEq)]
pub enum Cell {
    Null,
    Int(i64),
    Real(f64),
    Text(String),
    Blob(Vec<u8>),
}

/// A table's rows, each with its cells in the order of `columns`.
#[derive(Debug, Clone, PartialEq)]
pub struct Table {
    pub name: String,
    pub columns: Vec<String>,
    pub rows: Vec<Vec<Cell>>,
}

impl Table {
    /// The names go into SQL as they are: a table of [`TABLES`], plain column names.
    pub fn check_names(&self) -> StoreResult<()> {
        let plain = |n: &str| {
            !n.is_empty()
                && n.bytes()
                    .all(|b| b.is_ascii_lowercase() || b.is_ascii_digit() || b == b'_')
        };
        if !TABLES.contains(&self.name.as_str()) || !self.columns.iter().all(|c| plain(c)) {
            return Err(StoreError::Corrupt(format!(
                "a table {:?} to copy",
                self.name
            )));
        }
        Ok(())
    }
}

/// The backend the service runs on.
/// Whether `db` names a PostgreSQL database rather than a SQLite file.
pub fn is_postgres_url(db: &str) -> bool {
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

/// Everything a session can read.
pub trait Reads:
    ReadAhead
    + SiteReads
    + ReadingReads
    + PredictionReads
    + CalibrationReads
    + AlertReads
    + SilenceReads
    + WebhookReads
    + OutboxReads
    + TokenReads
    + UserReads
    + AuditReads
    + HistoryReads
    + ForecastReads
    + RejectedReads
{
}

impl<T> Reads for T where
    T: ReadAhead
        + SiteReads
        + ReadingReads
        + HistoryReads
        + CalibrationReads
        + PredictionReads
        + AlertReads
        + SilenceReads
        + WebhookReads
        + OutboxReads
        + TokenReads
        + UserReads
        + AuditReads
        + ForecastReads
        + RejectedReads
{
}

/// A write transaction: it reads what it has written, and commits all or nothing.
#[async_trait]
pub trait Writes:
    Reads
    + SiteWrites
    + ReadingWrites
    + PredictionWrites
    + CalibrationWrites
    + AlertWrites
    + SilenceWrites
    + WebhookWrites
    + OutboxWrites
    + TokenWrites
    + UserWrites
    + AuditWrites
    + HistoryWrites
    + ForecastWrites
    + RejectedWrites
{
    /// Commits, and answers what the transaction changed besides its rows.
    async fn commit(self: Box<Self>) -> StoreResult<Effects>;

    /// Rolls back now. A transaction dropped uncommitted is rolled back too, but
    /// only when its connection is next used: until then it holds its row locks.
    async fn rollback(self: Box<Self>) -> StoreResult<()>;
}

/// What a write transaction changed that is kept or waited on beside the
/// database: recorded by the statements that change it, as they run, and answered
/// by the commit, so no caller has to say what it did.
#[derive(Debug, Default, Clone, PartialEq)]
pub struct Effects {
    /// The prediction each site now serves, as stored: its JSON, or `None` where
    /// it was deleted.
    pub predictions: Vec<(String, Option<Bytes>)>,
    /// Alert events queued for the webhooks.
    pub queued: usize,
    /// Work left for the background jobs: readings to derive, a re-fit requested.
    pub jobs: bool,
}

impl Effects {
    fn prediction(&mut self, site_id: &str, json: Option<&str>) {
        self.predictions.retain(|(id, _)| id != site_id);
        self.predictions.push((
            site_id.to_string(),
            json.map(|j| Bytes::copy_from_slice(j.as_bytes())),
        ));
    }
}

/// `sites`, `site_revisions` and `duties`.
#[async_trait]
pub trait SiteReads: Send {
    /// Who is on duty at the site, if it says.
    async fn duty(&mut self, site_id: &str) -> StoreResult<Option<Duty>>;
    /// The site with its current config.
    async fn site(&mut self, id: &str) -> StoreResult<Option<Site>>;
    /// Every site, oldest first.
    async fn sites(&mut self) -> StoreResult<Vec<Site>>;
    async fn site_exists(&mut self, id: &str) -> StoreResult<bool>;
    /// Every config the site had, oldest first.
    async fn revisions(&mut self, site_id: &str) -> StoreResult<Vec<Revision>>;
}

#[async_trait]
pub trait SiteWrites: Send {
    /// A new site at its first revision.
    async fn insert_site(&mut self, site: &Site) -> StoreResult<()>;
    /// `site.revision` with `site.config` becomes the site's current revision.
    async fn revise_site(&mut self, site: &Site) -> StoreResult<()>;
    /// Replaces who is on duty at the site.
    async fn put_duty(
        &mut self,
        site_id: &str,
        duty: &Duty,
        at: DateTime<FixedOffset>,
    ) -> StoreResult<()>;
}

/// `readings` and `reading_volumes`. A void reading is found by its id or
/// `client_id` and listed, but every other query passes over it: it counts for
/// nothing.
#[async_trait]
pub trait ReadingReads: Send {
    async fn reading(&mut self, site_id: &str, id: i64) -> StoreResult<Option<Reading>>;
    async fn reading_by_client_id(
        &mut self,
        site_id: &str,
        client_id: &str,
    ) -> StoreResult<Option<Reading>>;
    /// Which of `client_ids` the site's readings hold already, in one read.
    async fn stored_client_ids(
        &mut self,
        site_id: &str,
        client_ids: &[&str],
    ) -> StoreResult<Vec<String>>;
    /// In `taken_at` order, then arrival; void ones too.
    async fn readings(&mut self, site_id: &str, page: ReadingsPage) -> StoreResult<Vec<Reading>>;
    /// Asks, among the reads gathered ahead ([`ReadAhead`]), for the id of the
    /// next reading inserted (PostgreSQL's sequence), so that its insert waits
    /// for no answer; nothing elsewhere.
    async fn reserve_reading_id(&mut self) -> StoreResult<()>;
    /// The latest by `taken_at` (the last to arrive among equal ones).
    async fn latest_reading(&mut self, site_id: &str) -> StoreResult<Option<Reading>>;
    /// The latest reading's id and `taken_at`, without its volumes.
    async fn latest_taken_at(
        &mut self,
        site_id: &str,
    ) -> StoreResult<Option<(i64, DateTime<FixedOffset>)>>;
    /// The first taken at or after `since`.
    async fn first_reading_since(
        &mut self,
        site_id: &str,
        since: DateTime<FixedOffset>,
    ) -> StoreResult<Option<Reading>>;
    /// The site's counted (not void) readings: one row, kept as they are stored.
    async fn reading_count(&mut self, site_id: &str) -> StoreResult<i64>;
    /// For each chamber `r` posts, the stored volumes just before and after it.
    async fn volume_neighbours(
        &mut self,
        site_id: &str,
        r: &NewReading,
    ) -> StoreResult<Vec<VolumeNeighbours>>;
    /// The counted volumes of `chambers` that a batch of readings taken from
    /// `from_us` to `to_us` (UTC µs) is checked against: those taken within the
    /// span, and each chamber's latest at or before it and first after it, in one
    /// read (`domain::reading::VolumeOrder`).
    async fn volumes_around(
        &mut self,
        site_id: &str,
        chambers: &[&str],
        from_us: i64,
        to_us: i64,
    ) -> StoreResult<Vec<StoredVolume>>;
    /// At each position, each of `chambers`' latest stored volume up to there
    /// (absent when it was never posted); in one query.
    async fn posted_volumes(
        &mut self,
        site_id: &str,
        chambers: &[&str],
        at: &[Position],
    ) -> StoreResult<Vec<BTreeMap<String, f64>>>;
}

#[async_trait]
pub trait ReadingWrites: Send {
    /// Stores `r` (already checked) with the site's current revision, as posted by
    /// `recorded_by`, with what the charts draw of it when `derived` of its id
    /// says (else it is derived later).
    async fn insert_reading(
        &mut self,
        site: &Site,
        r: &NewReading,
        received_at: DateTime<FixedOffset>,
        recorded_by: &str,
        derived: &(dyn Fn(i64) -> Option<Derived> + Sync),
    ) -> StoreResult<Reading>;
    /// Stores a batch of readings (already checked), each void when it has a
    /// `Void`, in a statement per thousand rows; answers their ids in order.
    async fn insert_readings(
        &mut self,
        site: &Site,
        rows: &[(&NewReading, Option<&Void>)],
        received_at: DateTime<FixedOffset>,
        recorded_by: &str,
    ) -> StoreResult<Vec<i64>>;
    /// Voids a reading not void yet; `false` when there is none such.
    async fn void_reading(&mut self, site_id: &str, id: i64, void: &Void) -> StoreResult<bool>;
}

/// `predictions`: one per site.
#[async_trait]
pub trait PredictionReads: Send {
    /// The stored prediction as the JSON text it was stored as.
    async fn prediction_json(&mut self, site_id: &str) -> StoreResult<Option<String>>;
}

#[async_trait]
pub trait PredictionWrites: Send {
    /// Replaces the site's prediction; `json` is `prediction` as served.
    async fn put_prediction(
        &mut self,
        site_id: &str,
        prediction: &Prediction,
        json: &str,
    ) -> StoreResult<()>;
    /// The site has no prediction any more (no reading counts).
    async fn delete_prediction(&mut self, site_id: &str) -> StoreResult<()>;
}

/// `calibrations`: every back-analysis of a site.
#[async_trait]
pub trait CalibrationReads: Send {
    /// The site's latest back-analysis.
    async fn latest_calibration(&mut self, site_id: &str)
    -> StoreResult<Option<CalibrationResult>>;
}

#[async_trait]
pub trait CalibrationWrites: Send {
    /// Records a back-analysis, whose factors `result.site_revision` carries.
    async fn insert_calibration(
        &mut self,
        site_id: &str,
        result: &CalibrationResult,
        at: DateTime<FixedOffset>,
    ) -> StoreResult<()>;
}

/// `alerts`.
#[async_trait]
pub trait AlertReads: Send {
    /// The kind and level of each open one.
    async fn open_alert_levels(&mut self, site_id: &str) -> StoreResult<Vec<(AlertKind, Level)>>;
    /// Open ones, oldest first.
    async fn open_alerts(&mut self, site_id: &str) -> StoreResult<Vec<Alert>>;
    /// The latest `limit` cleared ones, newest first.
    async fn recent_alerts(&mut self, site_id: &str, limit: u32) -> StoreResult<Vec<Alert>>;
    async fn alert(&mut self, site_id: &str, id: i64) -> StoreResult<Option<Alert>>;
    /// Every site's alerts whose reminder is due at `now`: (site, alert, when it
    /// was due, UTC microseconds), the earliest first.
    async fn due_reminders(
        &mut self,
        now: DateTime<FixedOffset>,
    ) -> StoreResult<Vec<(String, i64, i64)>>;
}

#[async_trait]
pub trait AlertWrites: Send {
    /// Raises, moves or clears each alert, and queues its event for every webhook
    /// of the site that wants its kind (held back when `silenced` holds it, as
    /// every queuing write here is told); answers how many events were queued. An
    /// alert that turns red is reminded of `remind_after` later (none: never) and
    /// loses its acknowledgement; one that leaves red has no reminder due.
    async fn record_transitions(
        &mut self,
        site_id: &str,
        reading_id: Option<i64>,
        transitions: &[Transition],
        at: DateTime<FixedOffset>,
        remind_after: Option<TimeDelta>,
        silenced: &SilencedKinds,
    ) -> StoreResult<usize>;
    /// Acknowledges an open alert (again, if it was), stops its reminders and
    /// queues `alert.acknowledged`; `None` when the site has no such open alert.
    async fn acknowledge(
        &mut self,
        site_id: &str,
        alert_id: i64,
        ack: &Acknowledgement,
        silenced: &SilencedKinds,
    ) -> StoreResult<Option<Alert>>;
    /// Claims the reminder of an alert due at `due_us` (UTC microseconds), if it is
    /// still due then (open, red, not acknowledged, not claimed since), queues
    /// `alert.reminder` and makes `next` the next one; answers whether it did.
    async fn send_reminder(
        &mut self,
        site_id: &str,
        alert_id: i64,
        due_us: i64,
        next: Option<DateTime<FixedOffset>>,
        at: DateTime<FixedOffset>,
        silenced: &SilencedKinds,
    ) -> StoreResult<bool>;
    /// Queues `alert.reminder` of each of the site's alerts `alert_ids` still open,
    /// as it is now; answers how many were queued.
    async fn remind(
        &mut self,
        site_id: &str,
        alert_ids: &[i64],
        at: DateTime<FixedOffset>,
        silenced: &SilencedKinds,
    ) -> StoreResult<usize>;
}

/// `silences`.
#[async_trait]
pub trait SilenceReads: Send {
    /// The site's silences that hold at `now`, the first to end first.
    async fn silences(
        &mut self,
        site_id: &str,
        now: DateTime<FixedOffset>,
    ) -> StoreResult<Vec<Silence>>;
    async fn silence(&mut self, site_id: &str, id: &str) -> StoreResult<Option<Silence>>;
    /// Every site's silences that have ended by `now` and whose end was not sent
    /// yet: (site, silence).
    async fn ended_silences(
        &mut self,
        now: DateTime<FixedOffset>,
    ) -> StoreResult<Vec<(String, String)>>;
}

#[async_trait]
pub trait SilenceWrites: Send {
    async fn insert_silence(&mut self, site_id: &str, silence: &Silence) -> StoreResult<()>;
    /// Ends a silence that still holds at `at`; `false` when none such.
    async fn end_silence(
        &mut self,
        site_id: &str,
        id: &str,
        at: DateTime<FixedOffset>,
        by: &str,
    ) -> StoreResult<bool>;
    /// Claims the end of a silence that has ended by `at` and was not sent yet;
    /// answers the silence (`None`: not claimed, another did it or it has not
    /// ended). What its end sends is the caller's to queue (`remind`).
    async fn claim_silence_end(
        &mut self,
        site_id: &str,
        id: &str,
        at: DateTime<FixedOffset>,
    ) -> StoreResult<Option<Silence>>;
}

/// `webhooks`.
#[async_trait]
pub trait WebhookReads: Send {
    /// The site's webhooks not deleted, oldest first.
    async fn webhooks(&mut self, site_id: &str) -> StoreResult<Vec<Webhook>>;
    /// The site's channels not deleted, oldest first.
    async fn channels(&mut self, site_id: &str) -> StoreResult<Vec<Channel>>;
}

#[async_trait]
pub trait WebhookWrites: Send {
    async fn insert_webhook(&mut self, webhook: &Webhook, secret: &StoredSecret)
    -> StoreResult<()>;
    /// A channel, a receiver of the outbox as a webhook is (`secret`: empty for none).
    async fn insert_channel(&mut self, channel: &Channel, secret: &StoredSecret)
    -> StoreResult<()>;
    /// Deletes it and cancels what was still to be delivered to it; `false` when
    /// the site has no such webhook.
    async fn delete_webhook(
        &mut self,
        site_id: &str,
        id: &str,
        at: DateTime<FixedOffset>,
    ) -> StoreResult<bool>;
}

/// `events`, `deliveries` and `delivery_attempts`: the outbox.
#[async_trait]
pub trait OutboxReads: Send {
    /// The site's latest `limit` deliveries with their tries, newest first.
    async fn deliveries(&mut self, site_id: &str, limit: u32) -> StoreResult<Vec<Delivery>>;
    /// The `limit` pending deliveries due first, due or not, at most `per_webhook`
    /// of each webhook (so one that never answers cannot fill the list).
    async fn pending_deliveries(
        &mut self,
        limit: usize,
        per_webhook: usize,
    ) -> StoreResult<Vec<DueDelivery>>;
    /// How many tries of deliveries there have been, of every site, by the
    /// receiver's status code (`None`: no answer).
    async fn tries_by_status(&mut self) -> StoreResult<Vec<(Option<u16>, i64)>>;
    async fn event_exists(&mut self, id: &str) -> StoreResult<bool>;
}

#[async_trait]
pub trait OutboxWrites: Send {
    /// Records a try, and the delivery's state after it if it is still pending
    /// (a webhook deleted meanwhile has cancelled it); its claim is released.
    async fn record_try(&mut self, tried: &Tried) -> StoreResult<()>;
    /// Queues a delivered delivery's event for each of `recipients` (an SMS
    /// channel's numbers) in a pending delivery of its own, due at `at`; nothing
    /// when it is not delivered (cancelled meanwhile).
    /// Queues `mail` for the channel `channel_id`, due at `at`, unless an event of
    /// its id is queued already (`false`).
    async fn queue_daily_mail(
        &mut self,
        mail: &DailyMail,
        channel_id: &str,
        at: DateTime<FixedOffset>,
    ) -> StoreResult<bool>;
    async fn fan_out(
        &mut self,
        delivery_id: i64,
        recipients: &[String],
        at: DateTime<FixedOffset>,
    ) -> StoreResult<()>;
    /// Claims for `claimant` until `until_us` (UTC µs) those of `ids` that are
    /// pending, due at `now_us` and not held by another claimant's claim that has
    /// not expired; answers the ids it now holds. Several processes may serve one
    /// database: a delivery is tried only by the holder of its claim.
    async fn claim_deliveries(
        &mut self,
        ids: &[i64],
        claimant: &str,
        now_us: i64,
        until_us: i64,
    ) -> StoreResult<Vec<i64>>;
    /// Extends every claim `claimant` holds to `until_us`: its heartbeat.
    async fn renew_claims(&mut self, claimant: &str, until_us: i64) -> StoreResult<()>;
}

/// `tokens`.
#[async_trait]
pub trait TokenReads: Send {
    /// A token not revoked.
    async fn token(&mut self, id: &str) -> StoreResult<Option<StoredToken>>;
    /// Every token, oldest first.
    async fn tokens(&mut self) -> StoreResult<Vec<TokenInfo>>;
    async fn has_tokens(&mut self) -> StoreResult<bool>;
}

#[async_trait]
pub trait TokenWrites: Send {
    async fn insert_token(&mut self, token: &TokenInfo, hash: &[u8]) -> StoreResult<()>;
    /// Notes the token's latest use.
    async fn touch_token(&mut self, id: &str, at: DateTime<FixedOffset>) -> StoreResult<()>;
    /// `false` when there is no such token not revoked.
    async fn revoke_token(&mut self, id: &str, at: DateTime<FixedOffset>) -> StoreResult<bool>;
}

/// `users` and `sessions`.
#[async_trait]
pub trait UserReads: Send {
    /// Every user, by name.
    async fn users(&mut self) -> StoreResult<Vec<User>>;
    async fn user(&mut self, id: &str) -> StoreResult<Option<User>>;
    /// A user by the name they sign in with, and their password's hash.
    async fn user_by_name(&mut self, name: &str) -> StoreResult<Option<(User, Option<String>)>>;
    /// The user who signs on as this subject of this issuer.
    async fn user_by_subject(&mut self, link: &OidcLink) -> StoreResult<Option<User>>;
    /// The session whose secret has this hash, with its user.
    async fn session(&mut self, hash: &[u8]) -> StoreResult<Option<StoredSession>>;
}

#[async_trait]
pub trait UserWrites: Send {
    async fn insert_user(&mut self, user: &User, password_hash: Option<&str>) -> StoreResult<()>;
    /// Email and roles as `user` has them; the password only when one is given.
    async fn update_user(&mut self, user: &User, password_hash: Option<&str>) -> StoreResult<()>;
    /// Removes the user, their sessions, and revokes their tokens; `false` when
    /// there is no such user.
    async fn delete_user(&mut self, id: &str, at: DateTime<FixedOffset>) -> StoreResult<bool>;
    async fn insert_session(
        &mut self,
        hash: &[u8],
        user_id: &str,
        csrf: &str,
        at: DateTime<FixedOffset>,
    ) -> StoreResult<()>;
    /// Notes the session's latest use.
    async fn touch_session(&mut self, hash: &[u8], at: DateTime<FixedOffset>) -> StoreResult<()>;
    async fn delete_session(&mut self, hash: &[u8]) -> StoreResult<()>;
    /// Drops the sessions idle since `seen_before` or begun before `created_before`.
    async fn purge_sessions(
        &mut self,
        seen_before: DateTime<FixedOffset>,
        created_before: DateTime<FixedOffset>,
    ) -> StoreResult<()>;
    /// Signs the user out everywhere; how many sessions ended.
    async fn delete_sessions_of(&mut self, user_id: &str) -> StoreResult<u64>;
}

/// `audit`.
#[async_trait]
pub trait AuditReads: Send {
    /// The site's latest `limit` entries before the entry `before` (all when
    /// `None`), and those of no one site, newest first, each with its id.
    async fn audit(
        &mut self,
        site_id: &str,
        before: Option<i64>,
        limit: u32,
    ) -> StoreResult<Vec<(i64, AuditEntry)>>;
}

#[async_trait]
pub trait AuditWrites: Send {
    /// `site_id`: `None` for what is not of one site (tokens).
    async fn record_audit(&mut self, site_id: Option<&str>, entry: &AuditEntry) -> StoreResult<()>;
    /// Entries of one site (or of none) in their order, a statement per thousand.
    async fn record_audits(
        &mut self,
        site_id: Option<&str>,
        entries: &[AuditEntry],
    ) -> StoreResult<()>;
}

/// `rejected`: what a feed could not store for good.
#[async_trait]
pub trait RejectedReads: Send {
    /// The site's latest `limit`, newest first.
    async fn rejected(&mut self, site_id: &str, limit: u32) -> StoreResult<Vec<Rejected>>;
}

#[async_trait]
pub trait RejectedWrites: Send {
    async fn record_rejected(&mut self, site_id: &str, rejected: &Rejected) -> StoreResult<()>;
}

/// What the charts and the back-analysis read of a long history without reading
/// it whole (`readings`' derived columns), and the automatic re-fits (`refits`).
#[async_trait]
pub trait HistoryReads: Send {
    /// The counted readings taken from `from_us` to `to_us` (UTC µs, both
    /// included), in spans of `span_us` from `from_us`, oldest first: each
    /// reading its own when `span_us` is 1.
    async fn spans(
        &mut self,
        site_id: &str,
        from_us: i64,
        to_us: i64,
        span_us: i64,
    ) -> StoreResult<Vec<Span>>;
    /// How many counted readings were taken from `from_us` to `to_us`, and when
    /// the first of them was (UTC µs).
    async fn readings_between(
        &mut self,
        site_id: &str,
        from_us: i64,
        to_us: i64,
    ) -> StoreResult<(i64, Option<i64>)>;
    /// How many counted readings the site has, counting no further than
    /// `at_most`, and when the first and the latest were taken (UTC µs): what a
    /// back-analysis needs to know of its history, at the cost of `at_most` rows.
    async fn extent(
        &mut self,
        site_id: &str,
        at_most: i64,
    ) -> StoreResult<(i64, Option<(i64, i64)>)>;
    /// Every counted reading's position and survey (no volumes), oldest first.
    async fn surveys(&mut self, site_id: &str) -> StoreResult<Vec<Survey>>;
    /// The surveys of the counted readings sampled `apart_us` apart, oldest first:
    /// the first, each next the first taken at least `apart_us` after the one
    /// before, and the latest; each with how many counted readings it stands for
    /// (itself and those after it up to the next).
    async fn surveys_apart(
        &mut self,
        site_id: &str,
        apart_us: i64,
    ) -> StoreResult<Vec<(Survey, i64)>>;
    /// The counted readings taken from `from_us` until before `to_us`, oldest first.
    async fn counted_between(
        &mut self,
        site_id: &str,
        from_us: i64,
        to_us: i64,
    ) -> StoreResult<Vec<Reading>>;
    /// The latest counted reading taken before `to_us`.
    async fn last_before(&mut self, site_id: &str, to_us: i64) -> StoreResult<Option<Reading>>;
    /// Sites with counted readings whose derived values are not computed yet.
    async fn sites_to_derive(&mut self) -> StoreResult<Vec<String>>;
    /// The earliest counted reading of the site not derived yet, and the counted
    /// readings after it: `limit` in all, oldest first.
    async fn to_derive(&mut self, site_id: &str, limit: u32) -> StoreResult<Vec<Reading>>;
    /// How many counted readings of the site are not derived yet.
    async fn underived(&mut self, site_id: &str) -> StoreResult<i64>;
}

/// What the forecasts read of the record: the recent readings, the forecast in
/// force at an instant, the readings around one, and the scored shifts.
#[async_trait]
pub trait ForecastReads: Send {
    /// The counted readings taken from `from_us` on, oldest first.
    async fn observed_since(&mut self, site_id: &str, from_us: i64) -> StoreResult<Vec<Observed>>;
    /// The forecast of the latest counted reading at or before `at_us`: `None`
    /// where there is none, or its prediction was never stored (an imported row).
    async fn forecast_in_force(&mut self, site_id: &str, at_us: i64)
    -> StoreResult<Option<Issued>>;
    /// The latest counted reading at or before `at_us` and the first at or after
    /// it: `(taken_at_us, depth_m)`.
    async fn depths_around(
        &mut self,
        site_id: &str,
        at_us: i64,
    ) -> StoreResult<[Option<(i64, f64)>; 2]>;
    /// The latest `limit` scored shifts (every one for `None`), newest first.
    async fn scored_shifts(
        &mut self,
        site_id: &str,
        limit: Option<u32>,
    ) -> StoreResult<Vec<ScoredShift>>;
}

#[async_trait]
pub trait ForecastWrites: Send {
    /// What the prediction from the reading forecast (replacing what an earlier
    /// prediction from it did).
    async fn put_forecast(&mut self, reading_id: i64, issued: &Issued) -> StoreResult<()>;
    /// A shift scored; once (a shift scored already stays as it was).
    async fn record_shift(&mut self, site_id: &str, shift: &ScoredShift) -> StoreResult<()>;
}

/// A counted reading as a back-analysis first sees it: where it stands and what
/// was surveyed, without its volumes.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Survey {
    pub id: i64,
    pub taken_at_us: i64,
    pub depth_m: f64,
    pub tilt_ns_deg: f64,
    pub tilt_ew_deg: f64,
}

#[async_trait]
pub trait HistoryWrites: Send {
    async fn set_derived(&mut self, derived: &[Derived]) -> StoreResult<()>;
    /// The counted readings after `at` are to be derived again (a reading before
    /// them was stored late or voided, which changes the volumes they hold).
    async fn underive_after(&mut self, site_id: &str, at: &Position) -> StoreResult<()>;
    /// The site's automatic re-fit is due (once, however often asked before it runs).
    async fn request_refit(&mut self, site_id: &str, due_us: i64, by: &str) -> StoreResult<()>;
    /// Claims for `claimant` until `until_us` the re-fit due first that no live
    /// claim holds at `now_us`: its site and who asked for it.
    async fn claim_refit(
        &mut self,
        claimant: &str,
        now_us: i64,
        until_us: i64,
    ) -> StoreResult<Option<(String, String)>>;
    /// The re-fit `claimant` holds is done (`done`) or given back to be tried again.
    async fn end_refit(&mut self, site_id: &str, claimant: &str, done: bool) -> StoreResult<()>;
}
