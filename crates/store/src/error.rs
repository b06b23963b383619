//! The store's own error, and what a database's errors mean as it.

use chrono::{DateTime, FixedOffset};
#[cfg(feature = "sqlite")]
use sqlx::error::DatabaseError as _;
use std::str::FromStr;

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
pub(crate) const SQLITE_FULL: i32 = 13;

/// SQLite's code when the WAL's shared-memory file cannot grow
/// (`SQLITE_IOERR_SHMSIZE`): at the open of a file on a full disk.
pub(crate) const SQLITE_IOERR_SHMSIZE: i32 = 4874;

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
                    (None, Some(code)) if ends_the_connection(code) => {
                        StoreError::Unavailable(e.to_string())
                    }
                    _ => StoreError::Database(Box::new(e)),
                }
            }
            _ => StoreError::Database(Box::new(e)),
        }
    }
}

/// Whether PostgreSQL's error `code` says the connection or the server went away
/// (`connection_exception`, `admin_shutdown`, `crash_shutdown`, …).
pub(crate) fn ends_the_connection(code: &str) -> bool {
    code.starts_with("08") || code.starts_with("57P")
}

impl StoreError {
    /// What a failed `COMMIT` means: an answer of the database says it did not
    /// commit; a lost connection says nothing either way.
    pub(crate) fn of_commit(e: sqlx::Error) -> Self {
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

/// A time as stored (RFC 3339 text with its offset).
pub(crate) fn parse_time(text: &str) -> StoreResult<DateTime<FixedOffset>> {
    DateTime::parse_from_rfc3339(text)
        .map_err(|e| StoreError::Corrupt(format!("bad time {text:?}: {e}")))
}

/// A value stored as its text (a role, a kind, a status).
pub(crate) fn parse_text<T: FromStr>(text: &str) -> StoreResult<T> {
    text.parse()
        .map_err(|_| StoreError::Corrupt(format!("unknown value {text:?}")))
}
