//! A long history read in bounded pieces: `readings`' derived columns, chart
//! spans, surveys for a back-analysis and its sample, windows of readings; and
//! `refits`.

use async_trait::async_trait;
use caisson_domain::site::SiteId;

use super::readings::whole_readings;
use crate::rows::{ReadingRow, order_key, readings_of};
use crate::sql::{Dialect, Elements, Query, Sql, SqlWrite, sql};
use crate::{HistoryReads, HistoryWrites, StoreResult, Survey};
use caisson_domain::actor::Actor;
use caisson_domain::history::{Derived, Span};
use caisson_domain::reading::{Position, Reading};

/// Whole readings (with their volumes) of the site `$1` that are counted and meet
/// `condition`, in `order`, the first `$2` of them; then in `taken_at` order.
fn with_volumes<'q>(condition: &'static str, order: &'static str) -> Query<'q> {
    let mut q = whole_readings();
    q.planned_for_its_values()
        .push(" AND void_at IS NULL AND ")
        .push(condition)
        .push(" ORDER BY ")
        .push(order)
        .push(" LIMIT $2) r ORDER BY r.taken_at_us, r.id");
    q
}

/// `id, taken_at_us, depth_m, tilt_ns_deg, tilt_ew_deg`.
type SurveyRow = (i64, i64, f64, f64, f64);

fn survey((id, taken_at_us, depth_m, tilt_ns_deg, tilt_ew_deg): SurveyRow) -> Survey {
    Survey {
        id,
        taken_at_us,
        depth_m,
        tilt_ns_deg,
        tilt_ew_deg,
    }
}

type SpanRow = (
    i64,
    i64,
    i64,
    f64,
    f64,
    Option<f64>,
    Option<f64>,
    Option<f64>,
    Option<f64>,
);

#[async_trait]
impl<S: Sql> HistoryReads for S {
    async fn spans(
        &mut self,
        site_id: &SiteId,
        from_us: i64,
        to_us: i64,
        span_us: i64,
    ) -> StoreResult<Vec<Span>> {
        let rows: Vec<SpanRow> = sql(
            "SELECT MIN(taken_at_us), MAX(taken_at_us), COUNT(*), MIN(depth_m), MAX(depth_m),
                    MIN(ks), MAX(ks), MIN(excavated_total_m3), MAX(excavated_total_m3)
             FROM readings
             WHERE site_id = $1 AND void_at IS NULL AND taken_at_us >= $2 AND taken_at_us <= $3
             GROUP BY (taken_at_us - $2) / $4 ORDER BY 1",
        )
        .bind(site_id.as_str())
        .bind(from_us)
        .bind(to_us)
        .bind(span_us.max(1))
        .fetch_all(self.conn())
        .await?;
        Ok(rows
            .into_iter()
            .map(
                |(first, last, n, d_lo, d_hi, k_lo, k_hi, e_lo, e_hi)| Span {
                    first_us: first,
                    last_us: last,
                    readings: n,
                    depth_m: (d_lo, d_hi),
                    ks: k_lo.zip(k_hi),
                    excavated_m3: e_lo.zip(e_hi),
                },
            )
            .collect())
    }

    async fn readings_between(
        &mut self,
        site_id: &SiteId,
        from_us: i64,
        to_us: i64,
    ) -> StoreResult<(i64, Option<i64>)> {
        Ok(sql("SELECT COUNT(*), MIN(taken_at_us) FROM readings
             WHERE site_id = $1 AND void_at IS NULL AND taken_at_us >= $2 AND taken_at_us <= $3")
        .bind(site_id.as_str())
        .bind(from_us)
        .bind(to_us)
        .fetch_one(self.conn())
        .await?)
    }

    async fn extent(
        &mut self,
        site_id: &SiteId,
        at_most: i64,
    ) -> StoreResult<(i64, Option<(i64, i64)>)> {
        // Each an end of the counted readings' index; the count stops at `$2`.
        let (readings, first_us, last_us): (i64, Option<i64>, Option<i64>) = sql(
            "SELECT (SELECT COUNT(*) FROM (SELECT 1 FROM readings
                                           WHERE site_id = $1 AND void_at IS NULL LIMIT $2) c),
                    (SELECT MIN(taken_at_us) FROM readings WHERE site_id = $1 AND void_at IS NULL),
                    (SELECT MAX(taken_at_us) FROM readings WHERE site_id = $1 AND void_at IS NULL)",
        )
        .bind(site_id.as_str())
        .bind(at_most)
        .fetch_one(self.conn())
        .await?;
        Ok((readings, first_us.zip(last_us)))
    }

    async fn surveys(&mut self, site_id: &SiteId) -> StoreResult<Vec<Survey>> {
        let rows: Vec<SurveyRow> = sql(
            "SELECT id, taken_at_us, depth_m, tilt_ns_deg, tilt_ew_deg FROM readings
             WHERE site_id = $1 AND void_at IS NULL ORDER BY taken_at_us, id",
        )
        .bind(site_id.as_str())
        .fetch_all(self.conn())
        .await?;
        Ok(rows.into_iter().map(survey).collect())
    }

    async fn surveys_apart(
        &mut self,
        site_id: &SiteId,
        apart_us: i64,
    ) -> StoreResult<Vec<(Survey, i64)>> {
        // Each next reading one index step from the one before, and each count one
        // range of the index: a year's sample without reading the year.
        let rows: Vec<(i64, i64, f64, f64, f64, i64)> =
            sql("WITH RECURSIVE chain (id, taken_at_us) AS (
                 SELECT * FROM (SELECT id, taken_at_us FROM readings
                                WHERE site_id = $1 AND void_at IS NULL
                                ORDER BY taken_at_us, id LIMIT 1) first
                 UNION ALL
                 SELECT r.id, r.taken_at_us FROM chain c
                 JOIN readings r ON r.id = (SELECT n.id FROM readings n
                                            WHERE n.site_id = $1 AND n.void_at IS NULL
                                              AND n.taken_at_us >= c.taken_at_us + $2
                                            ORDER BY n.taken_at_us, n.id LIMIT 1)
             ),
             sample (id, taken_at_us) AS (
                 SELECT id, taken_at_us FROM chain
                 UNION
                 SELECT * FROM (SELECT id, taken_at_us FROM readings
                                WHERE site_id = $1 AND void_at IS NULL
                                ORDER BY taken_at_us DESC, id DESC LIMIT 1) latest
             ),
             bounded AS (
                 SELECT id, taken_at_us,
                        LEAD(taken_at_us) OVER (ORDER BY taken_at_us, id) AS next_us,
                        LEAD(id) OVER (ORDER BY taken_at_us, id) AS next_id
                 FROM sample
             )
             SELECT r.id, r.taken_at_us, r.depth_m, r.tilt_ns_deg, r.tilt_ew_deg,
                    CASE WHEN b.next_id IS NULL THEN 1 ELSE
                        (SELECT COUNT(*) FROM readings x
                         WHERE x.site_id = $1 AND x.void_at IS NULL
                           AND x.taken_at_us >= b.taken_at_us AND x.taken_at_us <= b.next_us
                           AND (x.taken_at_us, x.id) >= (b.taken_at_us, b.id)
                           AND (x.taken_at_us, x.id) < (b.next_us, b.next_id)) END
             FROM bounded b JOIN readings r ON r.id = b.id
             ORDER BY b.taken_at_us, b.id")
            .bind(site_id.as_str())
            .bind(apart_us)
            .fetch_all(self.conn())
            .await?;
        Ok(rows
            .into_iter()
            .map(|(id, taken_at_us, depth_m, ns, ew, stands_for)| {
                (survey((id, taken_at_us, depth_m, ns, ew)), stands_for)
            })
            .collect())
    }

    async fn counted_between(
        &mut self,
        site_id: &SiteId,
        from_us: i64,
        to_us: i64,
    ) -> StoreResult<Vec<Reading>> {
        let rows: Vec<ReadingRow> =
            with_volumes("taken_at_us >= $3 AND taken_at_us < $4", "taken_at_us, id")
                .bind(site_id.as_str())
                .bind(i64::MAX)
                .bind(from_us)
                .bind(to_us)
                .fetch_all(self.conn())
                .await?;
        readings_of(rows)
    }

    async fn last_before(&mut self, site_id: &SiteId, to_us: i64) -> StoreResult<Option<Reading>> {
        let rows: Vec<ReadingRow> = with_volumes("taken_at_us < $3", "taken_at_us DESC, id DESC")
            .bind(site_id.as_str())
            .bind(1_i64)
            .bind(to_us)
            .fetch_all(self.conn())
            .await?;
        Ok(readings_of(rows)?.pop())
    }

    async fn sites_to_derive(&mut self) -> StoreResult<Vec<SiteId>> {
        let sites: Vec<String> = sql(
            "SELECT DISTINCT site_id FROM readings WHERE derived = 0 AND void_at IS NULL
             ORDER BY site_id",
        )
        .scalars(self.conn())
        .await?;
        Ok(sites.into_iter().map(SiteId::from).collect())
    }

    async fn to_derive(&mut self, site_id: &SiteId, limit: u32) -> StoreResult<Vec<Reading>> {
        let rows: Vec<ReadingRow> = with_volumes(
            "(taken_at_us, id) >= (SELECT taken_at_us, id FROM readings
                                   WHERE site_id = $1 AND derived = 0 AND void_at IS NULL
                                   ORDER BY taken_at_us, id LIMIT 1)",
            "taken_at_us, id",
        )
        .bind(site_id.as_str())
        .bind(i64::from(limit))
        .fetch_all(self.conn())
        .await?;
        readings_of(rows)
    }

    async fn underived(&mut self, site_id: &SiteId) -> StoreResult<i64> {
        // SQLite, without statistics, chose the chart's index and read every
        // reading of the site (30 ms a year, each scrape of /metrics).
        let mut q = sql("SELECT COUNT(*) FROM readings ");
        q.push_dialect(Dialect {
            sqlite: "INDEXED BY readings_to_derive ",
            postgres: "",
        })
        .push("WHERE site_id = $1 AND derived = 0 AND void_at IS NULL");
        Ok(q.bind(site_id.as_str()).scalar(self.conn()).await?)
    }
}

#[async_trait]
impl<S: SqlWrite> HistoryWrites for S {
    async fn set_derived(&mut self, derived: &[Derived]) -> StoreResult<()> {
        // One statement for a batch (a round trip each is a network's, where the
        // database is on another machine), its rows bound as one JSON array; JSON
        // holds no infinity (a sum of hostile volumes), so such rows go alone, and
        // so does a post's one row, by its key.
        let (batch, alone): (Vec<&Derived>, Vec<&Derived>) = derived.iter().partition(|d| {
            derived.len() > 1 && d.excavated_total_m3.is_finite() && d.ks.is_none_or(f64::is_finite)
        });
        if !batch.is_empty() {
            let rows: Vec<(i64, Option<f64>, f64)> = batch
                .iter()
                .map(|d| (d.reading_id, d.ks, d.excavated_total_m3))
                .collect();
            let mut q = sql("UPDATE readings SET derived = 1,
                     ks = CAST(d.value ->> 1 AS DOUBLE PRECISION),
                     excavated_total_m3 = CAST(d.value ->> 2 AS DOUBLE PRECISION)
                 FROM ");
            q.push_json_rows(Elements::Values, serde_json::to_string(&rows)?)
                .push(" d WHERE readings.id = CAST(d.value ->> 0 AS BIGINT)");
            q.execute(self.conn()).await?;
        }
        for d in alone {
            sql("UPDATE readings SET derived = 1, ks = $1, excavated_total_m3 = $2 WHERE id = $3")
                .bind(d.ks)
                .bind(d.excavated_total_m3)
                .bind(d.reading_id)
                .execute(self.conn())
                .await?;
        }
        Ok(())
    }

    async fn underive_after(&mut self, site_id: &SiteId, at: &Position) -> StoreResult<()> {
        let (taken_at_us, id) = order_key(at);
        sql("UPDATE readings SET derived = 0
             WHERE site_id = $1 AND void_at IS NULL AND derived = 1
               AND (taken_at_us, id) > ($2, $3)")
        .bind(site_id.as_str())
        .bind(taken_at_us)
        .bind(id)
        .later(self.conn())
        .await?;
        self.effects().jobs = true;
        Ok(())
    }

    async fn request_refit(
        &mut self,
        site_id: &SiteId,
        due_us: i64,
        by: &Actor,
    ) -> StoreResult<()> {
        sql(
            "INSERT INTO refits (site_id, due_us, requested_by) VALUES ($1, $2, $3)
             ON CONFLICT (site_id) DO NOTHING",
        )
        .bind(site_id.as_str())
        .bind(due_us)
        .bind(by.as_str())
        .later(self.conn())
        .await?;
        self.effects().jobs = true;
        Ok(())
    }

    async fn claim_refit(
        &mut self,
        claimant: &str,
        now_us: i64,
        until_us: i64,
    ) -> StoreResult<Option<(SiteId, Actor)>> {
        // The condition is checked again on the row itself, so of two processes
        // that picked the same re-fit, one claims it.
        let claimed: Option<(String, String)> =
            sql("UPDATE refits SET claim_id = $1, claim_until_us = $3
             WHERE site_id = (SELECT site_id FROM refits
                              WHERE claim_until_us IS NULL OR claim_until_us < $2
                              ORDER BY due_us, site_id LIMIT 1)
               AND (claim_until_us IS NULL OR claim_until_us < $2)
             RETURNING site_id, requested_by")
            .bind(claimant)
            .bind(now_us)
            .bind(until_us)
            .fetch_optional(self.conn())
            .await?;
        Ok(claimed.map(|(site, by)| (site.into(), Actor::recorded(by))))
    }

    async fn end_refit(&mut self, site_id: &SiteId, claimant: &str, done: bool) -> StoreResult<()> {
        let statement = if done {
            "DELETE FROM refits WHERE site_id = $1 AND claim_id = $2"
        } else {
            "UPDATE refits SET claim_id = NULL, claim_until_us = NULL
             WHERE site_id = $1 AND claim_id = $2"
        };
        sql(statement)
            .bind(site_id.as_str())
            .bind(claimant)
            .execute(self.conn())
            .await?;
        Ok(())
    }
}
