//! `rejected`: what a feed could not store for good, newest first.

use async_trait::async_trait;
use caisson_domain::site::SiteId;

use crate::sql::{Sql, SqlWrite, sql};
use crate::{RejectedReads, RejectedWrites, StoreResult};
use crate::{parse_text, parse_time};
use caisson_domain::feed::Rejected;
use caisson_domain::time::time_text;

#[async_trait]
impl<S: Sql> RejectedReads for S {
    async fn rejected(&mut self, site_id: &SiteId, limit: u32) -> StoreResult<Vec<Rejected>> {
        let rows: Vec<(String, String, String, String, String)> =
            sql("SELECT at, source, origin, error, payload FROM rejected
             WHERE site_id = $1 ORDER BY id DESC LIMIT $2")
            .bind(site_id.as_str())
            .bind(i64::from(limit))
            .fetch_all(self.conn())
            .await?;
        rows.into_iter()
            .map(|(at, source, origin, error, payload)| {
                Ok(Rejected {
                    at: parse_time(&at)?,
                    source: parse_text(&source)?,
                    origin,
                    error: serde_json::from_str(&error)?,
                    payload,
                })
            })
            .collect()
    }
}

#[async_trait]
impl<S: SqlWrite> RejectedWrites for S {
    async fn record_rejected(&mut self, site_id: &SiteId, rejected: &Rejected) -> StoreResult<()> {
        sql(
            "INSERT INTO rejected (site_id, at, source, origin, error, payload)
             VALUES ($1, $2, $3, $4, $5, $6)",
        )
        .bind(site_id.as_str())
        .bind(time_text(&rejected.at))
        .bind(rejected.source.as_ref())
        .bind(&rejected.origin)
        .bind(serde_json::to_string(&rejected.error)?)
        .bind(&rejected.payload)
        .execute(self.conn())
        .await?;
        Ok(())
    }
}
