//! `predictions`: the one prediction a site serves.
//!
//! One source for both backends (SQLite reads `$N` placeholders too), built into
//! `sqlite` and `postgres` by `#[path]` on each one's `Session`.

use async_trait::async_trait;

use super::{Connection, Session, WriteTx};
use crate::domain::prediction::Prediction;
use crate::domain::time::time_text;
use crate::store::{PredictionReads, PredictionWrites, StoreResult};

#[async_trait]
impl<C: Connection> PredictionReads for Session<C> {
    async fn prediction_json(&mut self, site_id: &str) -> StoreResult<Option<String>> {
        Ok(
            sqlx::query_scalar("SELECT body FROM predictions WHERE site_id = $1")
                .bind(site_id)
                .fetch_optional(self.conn())
                .await?,
        )
    }
}

#[async_trait]
impl PredictionWrites for Session<WriteTx> {
    async fn put_prediction(
        &mut self,
        site_id: &str,
        prediction: &Prediction,
        json: &str,
    ) -> StoreResult<()> {
        sqlx::query(
            "INSERT INTO predictions (site_id, reading_id, site_revision, body, computed_at)
             VALUES ($1, $2, $3, $4, $5)
             ON CONFLICT (site_id) DO UPDATE SET reading_id = excluded.reading_id,
                 site_revision = excluded.site_revision, body = excluded.body,
                 computed_at = excluded.computed_at",
        )
        .bind(site_id)
        .bind(prediction.reading_id)
        .bind(prediction.site_revision)
        .bind(json)
        .bind(time_text(&prediction.computed_at))
        .execute(self.conn())
        .await?;
        self.notify(&format!("site {site_id}")).await
    }

    async fn delete_prediction(&mut self, site_id: &str) -> StoreResult<()> {
        sqlx::query("DELETE FROM predictions WHERE site_id = $1")
            .bind(site_id)
            .execute(self.conn())
            .await?;
        self.notify(&format!("site {site_id}")).await
    }
}
