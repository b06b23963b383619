//! The embedded SQLite database: opened, tuned and migrated at start.

use std::str::FromStr;
use std::time::Duration;

use anyhow::Context;
use chrono::{DateTime, FixedOffset, SecondsFormat, Utc};
use sqlx::sqlite::{SqliteConnectOptions, SqliteJournalMode, SqlitePoolOptions, SqliteSynchronous};
use sqlx::{Sqlite, SqlitePool, Transaction};

use crate::error::AppError;

/// Opens (creating when absent) and migrates the database named by a file path
/// or a `sqlite:` URL.
pub async fn connect(db: &str) -> anyhow::Result<SqlitePool> {
    let options = if db.starts_with("sqlite:") {
        SqliteConnectOptions::from_str(db).with_context(|| format!("bad database URL {db}"))?
    } else {
        SqliteConnectOptions::new().filename(db)
    }
    .create_if_missing(true)
    // WAL lets dashboards read while a reading is written; FULL syncs the WAL on
    // every commit, so a 201 survives a power cut, not only a crash of the process.
    .journal_mode(SqliteJournalMode::Wal)
    .synchronous(SqliteSynchronous::Full)
    .foreign_keys(true)
    .busy_timeout(Duration::from_secs(5));
    let pool = SqlitePoolOptions::new()
        .max_connections(8)
        .connect_with(options)
        .await
        .with_context(|| format!("cannot open database {db}"))?;
    sqlx::migrate!()
        .run(&pool)
        .await
        .with_context(|| format!("cannot migrate database {db}"))?;
    Ok(pool)
}

/// A write transaction that takes the write lock at once, so two concurrent writers
/// queue on the busy timeout instead of failing when a read lock would upgrade.
pub async fn begin_write(pool: &SqlitePool) -> sqlx::Result<Transaction<'static, Sqlite>> {
    pool.begin_with("BEGIN IMMEDIATE").await
}

/// Now, as stored and served: RFC 3339 with an explicit `+00:00` offset.
pub fn now() -> DateTime<FixedOffset> {
    Utc::now().fixed_offset()
}

pub fn time_text(t: &DateTime<FixedOffset>) -> String {
    t.to_rfc3339_opts(SecondsFormat::AutoSi, false)
}

pub fn parse_time(text: &str) -> Result<DateTime<FixedOffset>, AppError> {
    DateTime::parse_from_rfc3339(text)
        .with_context(|| format!("bad time {text:?} in the database"))
        .map_err(AppError::Internal)
}
