//! `silences`: planned work during which a site's alerts of some kinds send
//! nothing; each row's end is a timer, sent once by whoever claims it.

use async_trait::async_trait;
use caisson_domain::site::SiteId;
use chrono::{DateTime, FixedOffset};

use crate::rows::{SilenceRow, select_silences};
use crate::sql::{Conn, Sql, SqlWrite, sql};
use crate::{SilenceReads, SilenceWrites, StoreResult};
use caisson_domain::actor::Actor;
use caisson_domain::silence::Silence;
use caisson_domain::time::time_text;

async fn holding(
    conn: Conn<'_>,
    site_id: &SiteId,
    now: DateTime<FixedOffset>,
) -> StoreResult<Vec<Silence>> {
    let rows: Vec<SilenceRow> = sql(select_silences!("ends_us > $2 ORDER BY ends_us"))
        .bind(site_id.as_str())
        .bind(now.timestamp_micros())
        .fetch_all(conn)
        .await?;
    rows.into_iter().map(SilenceRow::silence).collect()
}

async fn silence_of(conn: Conn<'_>, site_id: &SiteId, id: &str) -> StoreResult<Option<Silence>> {
    let row: Option<SilenceRow> = sql(select_silences!("id = $2"))
        .bind(site_id.as_str())
        .bind(id)
        .fetch_optional(conn)
        .await?;
    row.map(SilenceRow::silence).transpose()
}

#[async_trait]
impl<S: Sql> SilenceReads for S {
    async fn silences(
        &mut self,
        site_id: &SiteId,
        now: DateTime<FixedOffset>,
    ) -> StoreResult<Vec<Silence>> {
        holding(self.conn(), site_id, now).await
    }

    async fn silence(&mut self, site_id: &SiteId, id: &str) -> StoreResult<Option<Silence>> {
        silence_of(self.conn(), site_id, id).await
    }

    async fn ended_silences(
        &mut self,
        now: DateTime<FixedOffset>,
    ) -> StoreResult<Vec<(SiteId, String)>> {
        let ended: Vec<(String, String)> = sql(
            "SELECT site_id, id FROM silences WHERE end_sent = 0 AND ends_us <= $1
             ORDER BY ends_us",
        )
        .bind(now.timestamp_micros())
        .fetch_all(self.conn())
        .await?;
        Ok(ended
            .into_iter()
            .map(|(site, id)| (site.into(), id))
            .collect())
    }
}

#[async_trait]
impl<S: SqlWrite> SilenceWrites for S {
    async fn insert_silence(&mut self, site_id: &SiteId, silence: &Silence) -> StoreResult<()> {
        sql(
            "INSERT INTO silences (id, site_id, kinds, reason, created_by, created_at, until,
                                   ends_us, created_user_id, created_user_name)
             VALUES ($1, $2, $3, $4, $5, $6, $7, $8, $9, $10)",
        )
        .bind(&silence.id)
        .bind(site_id.as_str())
        .bind(
            silence
                .kinds
                .as_ref()
                .map(serde_json::to_string)
                .transpose()?,
        )
        .bind(&silence.reason)
        .bind(&silence.by)
        .bind(time_text(&silence.at))
        .bind(time_text(&silence.until))
        .bind(silence.ends().timestamp_micros())
        .bind(silence.user.as_ref().map(|u| u.id.as_str()))
        .bind(silence.user.as_ref().map(|u| u.name.as_str()))
        .execute(self.conn())
        .await?;
        Ok(())
    }

    async fn end_silence(
        &mut self,
        site_id: &SiteId,
        id: &str,
        at: DateTime<FixedOffset>,
        by: &Actor,
    ) -> StoreResult<bool> {
        let ended = sql(
            "UPDATE silences SET ended_at = $1, ended_by = $2, ends_us = $3
             WHERE site_id = $4 AND id = $5 AND ends_us > $6",
        )
        .bind(time_text(&at))
        .bind(by.as_str())
        .bind(at.timestamp_micros())
        .bind(site_id.as_str())
        .bind(id)
        .bind(at.timestamp_micros())
        .execute(self.conn())
        .await?;
        Ok(ended == 1)
    }

    async fn claim_silence_end(
        &mut self,
        site_id: &SiteId,
        id: &str,
        at: DateTime<FixedOffset>,
    ) -> StoreResult<Option<Silence>> {
        let claimed = sql("UPDATE silences SET end_sent = 1
             WHERE site_id = $1 AND id = $2 AND end_sent = 0 AND ends_us <= $3")
        .bind(site_id.as_str())
        .bind(id)
        .bind(at.timestamp_micros())
        .execute(self.conn())
        .await?;
        if claimed == 0 {
            return Ok(None);
        }
        silence_of(self.conn(), site_id, id).await
    }
}
