//! `sites`, `site_revisions` and `duties`.

use async_trait::async_trait;

use chrono::{DateTime, FixedOffset};

use crate::parse_time;
use crate::rows::{SiteRow, select_sites, site_from_row};
use crate::sql::{Sql, SqlWrite, sql};
use crate::{SiteReads, SiteWrites, StoreResult};
use caisson_domain::duty::Duty;
use caisson_domain::site::{Revision, Site, SiteId};
use caisson_domain::time::time_text;

#[async_trait]
impl<S: Sql> SiteReads for S {
    async fn duty(&mut self, site_id: &SiteId) -> StoreResult<Option<Duty>> {
        let json: Option<String> = sql("SELECT duty FROM duties WHERE site_id = $1")
            .bind(site_id.as_str())
            .optional_scalar(self.conn())
            .await?;
        Ok(json.as_deref().map(serde_json::from_str).transpose()?)
    }

    async fn site(&mut self, id: &SiteId) -> StoreResult<Option<Site>> {
        let row: Option<SiteRow> = sql(select_sites!("WHERE s.id = $1"))
            .bind(id.as_str())
            .fetch_optional(self.conn())
            .await?;
        row.map(site_from_row).transpose()
    }

    async fn sites(&mut self) -> StoreResult<Vec<Site>> {
        let rows: Vec<SiteRow> = sql(select_sites!("ORDER BY s.created_at, s.id"))
            .fetch_all(self.conn())
            .await?;
        rows.into_iter().map(site_from_row).collect()
    }

    async fn site_exists(&mut self, id: &SiteId) -> StoreResult<bool> {
        Ok(sql("SELECT EXISTS (SELECT 1 FROM sites WHERE id = $1)")
            .bind(id.as_str())
            .scalar(self.conn())
            .await?)
    }

    async fn revisions(&mut self, site_id: &SiteId) -> StoreResult<Vec<Revision>> {
        let rows: Vec<(i64, String, String)> = sql(
            "SELECT revision, created_at, config FROM site_revisions WHERE site_id = $1
             ORDER BY revision",
        )
        .bind(site_id.as_str())
        .fetch_all(self.conn())
        .await?;
        rows.into_iter()
            .map(|(revision, created_at, config)| {
                Ok(Revision {
                    revision,
                    created_at: parse_time(&created_at)?,
                    config: serde_json::from_str(&config)?,
                })
            })
            .collect()
    }
}

#[async_trait]
impl<S: SqlWrite> SiteWrites for S {
    async fn put_duty(
        &mut self,
        site_id: &SiteId,
        duty: &Duty,
        at: DateTime<FixedOffset>,
    ) -> StoreResult<()> {
        sql(
            "INSERT INTO duties (site_id, duty, updated_at) VALUES ($1, $2, $3)
             ON CONFLICT (site_id) DO UPDATE SET duty = excluded.duty,
                 updated_at = excluded.updated_at",
        )
        .bind(site_id.as_str())
        .bind(serde_json::to_string(duty)?)
        .bind(time_text(&at))
        .execute(self.conn())
        .await?;
        Ok(())
    }

    async fn insert_site(&mut self, site: &Site) -> StoreResult<()> {
        sql("INSERT INTO sites (id, revision, created_at, updated_at) VALUES ($1, $2, $3, $4)")
            .bind(site.id.as_str())
            .bind(site.revision)
            .bind(time_text(&site.created_at))
            .bind(time_text(&site.updated_at))
            .execute(self.conn())
            .await?;
        insert_revision(self, site).await
    }

    async fn revise_site(&mut self, site: &Site) -> StoreResult<()> {
        insert_revision(self, site).await?;
        sql("UPDATE sites SET revision = $1, updated_at = $2 WHERE id = $3")
            .bind(site.revision)
            .bind(time_text(&site.updated_at))
            .bind(site.id.as_str())
            .execute(self.conn())
            .await?;
        Ok(())
    }
}

/// The site's current revision, made when the site was last updated.
async fn insert_revision(tx: &mut impl SqlWrite, site: &Site) -> StoreResult<()> {
    sql(
        "INSERT INTO site_revisions (site_id, revision, config, created_at)
             VALUES ($1, $2, $3, $4)",
    )
    .bind(site.id.as_str())
    .bind(site.revision)
    .bind(serde_json::to_string(&site.config)?)
    .bind(time_text(&site.updated_at))
    .execute(tx.conn())
    .await?;
    Ok(())
}
