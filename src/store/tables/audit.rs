//! `audit`: one row per write, in the write's transaction.

use async_trait::async_trait;

use crate::domain::audit::AuditEntry;
use crate::domain::time::time_text;
use crate::store::sql::{Sql, SqlWrite, sql};
use crate::store::{AuditReads, AuditWrites, StoreResult};
use crate::store::{parse_text, parse_time};

#[async_trait]
impl<S: Sql> AuditReads for S {
    async fn audit(
        &mut self,
        site_id: &str,
        before: Option<i64>,
        limit: u32,
    ) -> StoreResult<Vec<(i64, AuditEntry)>> {
        // `id < MAX` rather than `$2 IS NULL OR …`, which would not use the index;
        // the site's entries and those of no site each read as one range of it,
        // then merged: under `site_id = $1 OR site_id IS NULL` SQLite read every
        // entry of the site to keep the latest `$3` (a third of a second at a year).
        let mut q = sql("SELECT id, at, by, action, target, detail FROM (
                 SELECT * FROM (SELECT * FROM audit WHERE site_id = $1 AND id < $2
                                ORDER BY id DESC LIMIT $3) site
                 UNION ALL
                 SELECT * FROM (SELECT * FROM audit WHERE site_id IS NULL AND id < $2
                                ORDER BY id DESC LIMIT $3) other
             ) a ORDER BY id DESC LIMIT $3");
        // A page's `LIMIT` decides between walking the index and sorting the rest.
        q.planned_for_its_values();
        let rows: Vec<(i64, String, String, String, String, String)> = q
            .bind(site_id)
            .bind(before.unwrap_or(i64::MAX))
            .bind(i64::from(limit))
            .fetch_all(self.conn())
            .await?;
        rows.into_iter()
            .map(|(id, at, by, action, target, detail)| {
                Ok((
                    id,
                    AuditEntry {
                        at: parse_time(&at)?,
                        by,
                        action: parse_text(&action)?,
                        target,
                        detail,
                    },
                ))
            })
            .collect()
    }
}

/// Entries per INSERT: 6 values each, within what a statement may bind.
const ENTRIES_PER_INSERT: usize = 1_000;

#[async_trait]
impl<S: SqlWrite> AuditWrites for S {
    async fn record_audit(&mut self, site_id: Option<&str>, entry: &AuditEntry) -> StoreResult<()> {
        self.record_audits(site_id, std::slice::from_ref(entry))
            .await
    }

    async fn record_audits(
        &mut self,
        site_id: Option<&str>,
        entries: &[AuditEntry],
    ) -> StoreResult<()> {
        for chunk in entries.chunks(ENTRIES_PER_INSERT) {
            let mut insert = sql("INSERT INTO audit (site_id, at, by, action, target, detail)
                 VALUES ");
            for (i, entry) in chunk.iter().enumerate() {
                insert
                    .push(if i == 0 { "(" } else { ", (" })
                    .push_bind(site_id)
                    .push(", ")
                    .push_bind(time_text(&entry.at))
                    .push(", ")
                    .push_bind(entry.by.as_str())
                    .push(", ")
                    .push_bind(entry.action.as_ref())
                    .push(", ")
                    .push_bind(entry.target.as_str())
                    .push(", ")
                    .push_bind(entry.detail.as_str())
                    .push(")");
            }
            insert.execute(self.conn()).await?;
        }
        Ok(())
    }
}
