//! `audit`: one row per write, in the write's transaction.

use async_trait::async_trait;

use super::{Connection, Session, WriteTx, parse_text, parse_time};
use crate::domain::audit::AuditEntry;
use crate::domain::time::time_text;
use crate::store::{AuditReads, AuditWrites, StoreResult};

#[async_trait]
impl<C: Connection> AuditReads for Session<C> {
    async fn audit(&mut self, site_id: &str, limit: Option<u32>) -> StoreResult<Vec<AuditEntry>> {
        let rows: Vec<(String, String, String, String, String)> = sqlx::query_as(
            "SELECT at, by, action, target, detail FROM audit
             WHERE site_id = $1 OR site_id IS NULL ORDER BY id DESC LIMIT $2",
        )
        .bind(site_id)
        // LIMIT NULL is none.
        .bind(limit.map(i64::from))
        .fetch_all(self.conn())
        .await?;
        rows.into_iter()
            .map(|(at, by, action, target, detail)| {
                Ok(AuditEntry {
                    at: parse_time(&at)?,
                    by,
                    action: parse_text(&action)?,
                    target,
                    detail,
                })
            })
            .collect()
    }
}

#[async_trait]
impl AuditWrites for Session<WriteTx> {
    async fn record_audit(&mut self, site_id: Option<&str>, entry: &AuditEntry) -> StoreResult<()> {
        sqlx::query(
            "INSERT INTO audit (site_id, at, by, action, target, detail)
             VALUES ($1, $2, $3, $4, $5, $6)",
        )
        .bind(site_id)
        .bind(time_text(&entry.at))
        .bind(&entry.by)
        .bind(entry.action.as_ref())
        .bind(&entry.target)
        .bind(&entry.detail)
        .execute(self.conn())
        .await?;
        Ok(())
    }
}
