//! Statements sent together on a PostgreSQL write transaction, where each round
//! trip may be a network's (issue 36). Reads gathered ahead go as one statement
//! (each a sub-select aggregated as JSON) and are answered from it when asked,
//! until the next write; writes held go as one statement (data-modifying CTEs)
//! before the next statement or the commit. Values stay bound: each statement's
//! placeholders are renumbered after those before it.

use std::collections::HashMap;
use std::fmt::Write as _;

use serde::de::{DeserializeOwned, MapAccess, Visitor};
use serde::{Deserialize, Deserializer};
use sqlx::postgres::PgArguments;
use sqlx::{AssertSqlSafe, PgConnection};

use crate::StoreResult;

/// `json_build_array` takes at most 100 values: reads past them are not gathered.
const MOST_GATHERED: usize = 100;

/// Statements waiting to be sent together, and the answers read ahead.
#[derive(Default)]
pub struct Batch {
    gathering: bool,
    /// Each gathered read's key and its sub-select, in order.
    gathered: Vec<(String, String)>,
    gathered_args: Args,
    /// Rows read ahead (each its columns in order) by the key of their read.
    answers: HashMap<String, Vec<serde_json::Value>>,
    /// The writes held, renumbered, and whether each may be kept prepared.
    held: Vec<(String, bool)>,
    held_args: Args,
}

/// Values bound so far, and how many.
#[derive(Default)]
struct Args {
    values: PgArguments,
    count: usize,
}

impl Args {
    /// Adds a statement's `count` values with `add`; answers its text with its
    /// placeholders moved past those before.
    fn take(
        &mut self,
        text: &str,
        count: usize,
        add: impl FnOnce(&mut PgArguments) -> StoreResult<()>,
    ) -> StoreResult<String> {
        add(&mut self.values)?;
        let text = renumbered(text, self.count);
        self.count += count;
        Ok(text)
    }
}

impl Batch {
    /// From now until [`Batch::send_gathered`], reads are gathered, not sent.
    pub fn gather(&mut self) {
        self.gathering = true;
    }

    pub fn gathering(&self) -> bool {
        self.gathering && self.gathered.len() < MOST_GATHERED
    }

    /// Notes a read to send with the others: `text` with its `count` values,
    /// added by `add`.
    pub fn add_read(
        &mut self,
        key: String,
        text: &str,
        count: usize,
        add: impl FnOnce(&mut PgArguments) -> StoreResult<()>,
    ) -> StoreResult<()> {
        let text = self.gathered_args.take(text, count, add)?;
        self.gathered
            .push((key, format!("(SELECT json_agg(t) FROM ({text}) t)")));
        Ok(())
    }

    /// Sends the reads gathered as one statement and keeps their answers.
    pub async fn send_gathered(&mut self, conn: &mut PgConnection) -> StoreResult<()> {
        self.gathering = false;
        if self.gathered.is_empty() {
            return Ok(());
        }
        self.send_held(conn).await?;
        let gathered = std::mem::take(&mut self.gathered);
        let Args { values, .. } = std::mem::take(&mut self.gathered_args);
        let selects: Vec<&str> = gathered.iter().map(|(_, s)| s.as_str()).collect();
        let text = format!("SELECT json_build_array({})::text", selects.join(", "));
        let (json,): (String,) = sqlx::query_as_with(AssertSqlSafe(text), values)
            .fetch_one(&mut *conn)
            .await?;
        let answers: Vec<Option<Vec<Columns>>> = serde_json::from_str(&json)?;
        for ((key, _), rows) in gathered.into_iter().zip(answers) {
            let rows = rows.unwrap_or_default().into_iter();
            self.answers
                .insert(key, rows.map(|Columns(c)| c.into()).collect());
        }
        Ok(())
    }

    /// The rows read ahead for the read of `key` (made only when some are), once; `None` when it was not
    /// read ahead, or they do not decode as `R` (a value JSON cannot hold, as
    /// an infinity): it is then asked as it is.
    pub fn answer_to<R: DeserializeOwned>(
        &mut self,
        key: impl FnOnce() -> String,
    ) -> Option<Vec<R>> {
        if self.answers.is_empty() {
            return None;
        }
        let rows = self.answers.remove(&key())?;
        rows.into_iter()
            .map(|row| R::deserialize(row).ok())
            .collect()
    }

    /// Holds a write (INSERT, UPDATE or DELETE: a CTE that selects nothing would
    /// not run) to send with the others; what was read ahead may be stale now.
    pub fn hold(
        &mut self,
        text: &str,
        count: usize,
        prepared: bool,
        add: impl FnOnce(&mut PgArguments) -> StoreResult<()>,
    ) -> StoreResult<()> {
        self.forget_answers();
        let text = self.held_args.take(text, count, add)?;
        self.held.push((text, prepared));
        Ok(())
    }

    /// Before a write of its own: the writes held go first, and what was read
    /// ahead may be stale after it.
    pub async fn before_write(&mut self, conn: &mut PgConnection) -> StoreResult<()> {
        self.forget_answers();
        self.send_held(conn).await
    }

    pub fn forget_answers(&mut self) {
        self.answers.clear();
    }

    /// Sends the writes held, as one statement.
    pub async fn send_held(&mut self, conn: &mut PgConnection) -> StoreResult<()> {
        let held = std::mem::take(&mut self.held);
        let Args { values, .. } = std::mem::take(&mut self.held_args);
        let prepared = held.iter().all(|(_, prepared)| *prepared);
        let text = match &held[..] {
            [] => return Ok(()),
            [(one, _)] => one.clone(),
            all => {
                let mut text = String::from("WITH ");
                for (i, (write, _)) in all.iter().enumerate() {
                    let comma = if i == 0 { "" } else { ", " };
                    let _ = write!(text, "{comma}w{i} AS ({write})");
                }
                text.push_str(" SELECT 1");
                text
            }
        };
        sqlx::query_with(AssertSqlSafe(text), values)
            .persistent(prepared)
            .execute(&mut *conn)
            .await?;
        Ok(())
    }
}

/// `text` with each placeholder `$N` made `$(N + base)`.
fn renumbered(text: &str, base: usize) -> String {
    if base == 0 {
        return text.to_string();
    }
    let mut out = String::with_capacity(text.len() + 16);
    let mut rest = text;
    while let Some(at) = rest.find('$') {
        out.push_str(&rest[..=at]);
        rest = &rest[at + 1..];
        let digits = rest.bytes().take_while(u8::is_ascii_digit).count();
        match rest[..digits].parse::<usize>() {
            Ok(n) => {
                let _ = write!(out, "{}", n + base);
            }
            Err(_) => out.push_str(&rest[..digits]),
        }
        rest = &rest[digits..];
    }
    out.push_str(rest);
    out
}

/// A row as `json_agg` writes it, an object of its columns: their values in
/// order (names may repeat, as unnamed expressions' do), to be read as a tuple.
struct Columns(Vec<serde_json::Value>);

impl<'de> Deserialize<'de> for Columns {
    fn deserialize<D: Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        struct InOrder;
        impl<'de> Visitor<'de> for InOrder {
            type Value = Columns;

            fn expecting(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
                f.write_str("a row as a JSON object")
            }

            fn visit_map<A: MapAccess<'de>>(self, mut map: A) -> Result<Columns, A::Error> {
                let mut values = Vec::new();
                while let Some((_, value)) = map.next_entry::<serde::de::IgnoredAny, _>()? {
                    values.push(value);
                }
                Ok(Columns(values))
            }
        }
        d.deserialize_map(InOrder)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn placeholders_are_moved_past_those_before() {
        assert_eq!(renumbered("a = $1 AND b = $12", 0), "a = $1 AND b = $12");
        assert_eq!(renumbered("a = $1 AND b = $12", 3), "a = $4 AND b = $15");
        assert_eq!(renumbered("$ $x $2", 1), "$ $x $3");
    }

    #[test]
    fn a_row_is_read_as_its_columns_in_order_names_repeated_or_not() {
        let rows: Vec<Columns> = serde_json::from_str(r#"[{"a":1,"b":"x","a":null}]"#).unwrap();
        let row: (i64, String, Option<f64>) =
            serde_json::from_value(rows.into_iter().next().unwrap().0.into()).unwrap();
        assert_eq!(row, (1, "x".into(), None));
    }
}
