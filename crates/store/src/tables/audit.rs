//! `audit`: one row per write, in the write's transaction.

use async_trait::async_trait;
use caisson_domain::site::SiteId;

#[cfg(feature = "postgres")]
use crate::postgres;
#[cfg(feature = "postgres")]
use crate::sql::Conn;
use crate::sql::{Elements, Sql, SqlWrite, sql};
use crate::{AuditReads, AuditWrites, StoreResult};
use crate::{parse_text, parse_time};
use caisson_domain::audit::AuditEntry;
use caisson_domain::people::UserRef;
use caisson_domain::time::time_text;

#[async_trait]
impl<S: Sql> AuditReads for S {
    async fn audit(
        &mut self,
        site_id: &SiteId,
        before: Option<i64>,
        limit: u32,
    ) -> StoreResult<Vec<(i64, AuditEntry)>> {
        // `id < MAX` rather than `$2 IS NULL OR …`, which would not use the index;
        // the site's entries and those of no site each read as one range of it,
        // then merged: under `site_id = $1 OR site_id IS NULL` SQLite read every
        // entry of the site to keep the latest `$3` (a third of a second at a year).
        let mut q = sql(
            "SELECT id, at, by, action, target, detail, user_id, user_name FROM (
                 SELECT * FROM (SELECT * FROM audit WHERE site_id = $1 AND id < $2
                                ORDER BY id DESC LIMIT $3) site
                 UNION ALL
                 SELECT * FROM (SELECT * FROM audit WHERE site_id IS NULL AND id < $2
                                ORDER BY id DESC LIMIT $3) other
             ) a ORDER BY id DESC LIMIT $3",
        );
        // A page's `LIMIT` decides between walking the index and sorting the rest.
        q.planned_for_its_values();
        let rows: Vec<AuditRow> = q
            .bind(site_id.as_str())
            .bind(before.unwrap_or(i64::MAX))
            .bind(i64::from(limit))
            .fetch_all(self.conn())
            .await?;
        rows.into_iter()
            .map(|(id, at, by, action, target, detail, user_id, user_name)| {
                Ok((
                    id,
                    AuditEntry {
                        at: parse_time(&at)?,
                        by,
                        action: parse_text(&action)?,
                        target,
                        detail,
                        user: user_id
                            .zip(user_name)
                            .map(|(id, name)| UserRef { id, name }),
                    },
                ))
            })
            .collect()
    }
}

type AuditRow = (
    i64,
    String,
    String,
    String,
    String,
    String,
    Option<String>,
    Option<String>,
);

/// Entries per INSERT on SQLite, as one JSON array bound (see `tables::readings`);
/// PostgreSQL has a bulk path of its own (`postgres::bulk`).
const ENTRIES_PER_INSERT: usize = 5_000;

#[async_trait]
impl<S: SqlWrite> AuditWrites for S {
    async fn record_audit(
        &mut self,
        site_id: Option<&SiteId>,
        entry: &AuditEntry,
    ) -> StoreResult<()> {
        self.record_audits(site_id, std::slice::from_ref(entry))
            .await
    }

    async fn record_audits(
        &mut self,
        site_id: Option<&SiteId>,
        entries: &[AuditEntry],
    ) -> StoreResult<()> {
        // A write's one entry goes with its next statement (`store::batch`).
        #[cfg(feature = "postgres")]
        if let (Conn::Postgres(conn, batch), 2..) = (self.conn(), entries.len()) {
            if let Some(batch) = batch {
                batch.before_write(conn).await?;
            }
            return postgres::bulk::insert_audits(conn, site_id, entries).await;
        }
        for chunk in entries.chunks(ENTRIES_PER_INSERT) {
            let values: Vec<serde_json::Value> = chunk
                .iter()
                .map(|e| {
                    serde_json::json!([
                        time_text(&e.at),
                        e.by,
                        e.action.as_ref(),
                        e.target,
                        e.detail
                    ])
                })
                .collect();
            let mut insert = sql(
                "INSERT INTO audit (site_id, at, by, action, target, detail, user_id, user_name)
                 SELECT $1, a.value ->> 0, a.value ->> 1, a.value ->> 2, a.value ->> 3,
                        a.value ->> 4, u.id, u.name
                 FROM ",
            )
            .bind(site_id.map(SiteId::as_str));
            insert
                .push_json_rows(Elements::Values, serde_json::to_string(&values)?)
                // Who acted, as `by` names them now: the owner of its token, or the
                // user of its session (`user:<name>`); kept should they be removed.
                .push(
                    " a LEFT JOIN users u
                       ON u.id = (SELECT t.owner FROM tokens t WHERE t.id = a.value ->> 1)
                       OR 'user:' || u.name = a.value ->> 1
                     ORDER BY a.key",
                );
            insert.later(self.conn()).await?;
        }
        Ok(())
    }
}
