//! `predictions`: the one prediction a site serves.

use async_trait::async_trait;
use caisson_domain::site::SiteId;

use crate::sql::{Sql, SqlWrite, sql};
use crate::{PredictionReads, PredictionWrites, StoreResult};
use caisson_domain::prediction::Prediction;
use caisson_domain::time::time_text;

#[async_trait]
impl<S: Sql> PredictionReads for S {
    async fn prediction_json(&mut self, site_id: &SiteId) -> StoreResult<Option<String>> {
        Ok(sql("SELECT body FROM predictions WHERE site_id = $1")
            .bind(site_id.as_str())
            .optional_scalar(self.conn())
            .await?)
    }
}

#[async_trait]
impl<S: SqlWrite> PredictionWrites for S {
    async fn put_prediction(
        &mut self,
        site_id: &SiteId,
        prediction: &Prediction,
        json: &str,
    ) -> StoreResult<()> {
        // The other processes' word is sent by the same statement (`notice`).
        let mut upsert = sql(
            "INSERT INTO predictions (site_id, reading_id, site_revision, body, computed_at)
             SELECT $1, $2, $3, $4, $5",
        )
        .bind(site_id.as_str())
        .bind(prediction.reading_id)
        .bind(prediction.site_revision)
        .bind(json)
        .bind(time_text(&prediction.computed_at));
        if let Some((channel, payload)) = self.notice(&format!("site {site_id}")) {
            upsert
                .push(" FROM (SELECT pg_notify(")
                .push_bind(channel)
                .push(", ")
                .push_bind(payload)
                .push(")) notified");
        }
        // `WHERE true`: SQLite reads an `ON` after a `SELECT` as a join's without it.
        upsert.push(
            " WHERE true
             ON CONFLICT (site_id) DO UPDATE SET reading_id = excluded.reading_id,
                 site_revision = excluded.site_revision, body = excluded.body,
                 computed_at = excluded.computed_at",
        );
        upsert.later(self.conn()).await?;
        self.effects().prediction(site_id, Some(json));
        Ok(())
    }

    async fn delete_prediction(&mut self, site_id: &SiteId) -> StoreResult<()> {
        sql("DELETE FROM predictions WHERE site_id = $1")
            .bind(site_id.as_str())
            .execute(self.conn())
            .await?;
        self.effects().prediction(site_id, None);
        self.notify(&format!("site {site_id}")).await
    }
}
