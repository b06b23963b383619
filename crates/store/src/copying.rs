//! The tables as a copy between databases sees them (`caisson-watch copy`).

use super::*;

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
