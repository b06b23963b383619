//! `readings` and `reading_volumes`.

use std::collections::BTreeMap;

use async_trait::async_trait;
use chrono::{DateTime, FixedOffset};
use sqlx::SqliteConnection;

use super::{Connection, Session, WriteTx, parse_time};
use crate::domain::reading::{NewReading, Position, Reading, ReadingsPage, Void, VolumeNeighbours};
use crate::domain::site::Site;
use crate::domain::time::time_text;
use crate::store::rows::{Filter, ReadingRow, grouped, order_key};
use crate::store::{ReadingReads, ReadingWrites, StoreResult};

/// Rows of `reading_volumes` per INSERT, well within SQLite's 32766 parameters.
const VOLUMES_PER_INSERT: usize = 500;

async fn fetch(
    conn: &mut SqliteConnection,
    site_id: &str,
    filter: Filter<'_>,
) -> StoreResult<Vec<Reading>> {
    // Only the conditions this filter has, so SQLite plans an index lookup for an
    // id or a client_id: a `?2 IS NULL OR id = ?2` cannot use an index, and read
    // every reading of the site for each one fetched.
    let mut sql = String::from(
        "SELECT r.id, r.site_revision, r.client_id, r.taken_at, r.received_at, r.depth_m,
                r.tilt_ns_deg, r.tilt_ew_deg, r.note, r.recorded_by, r.void_at, r.void_by,
                r.void_reason, v.chamber_id, v.excavated_m3
         FROM (SELECT * FROM readings WHERE site_id = ?1",
    );
    if filter.id.is_some() {
        sql.push_str(" AND id = ?2");
    }
    if filter.client_id.is_some() {
        sql.push_str(" AND client_id = ?3");
    }
    if filter.after.is_some() {
        sql.push_str(
            " AND (taken_at_us, id) > (SELECT taken_at_us, id FROM readings WHERE id = ?4)",
        );
    }
    if filter.since_us.is_some() {
        sql.push_str(" AND taken_at_us >= ?6");
    }
    if filter.counted {
        sql.push_str(" AND void_at IS NULL");
    }
    sql.push_str(if filter.newest_first {
        " ORDER BY taken_at_us DESC, id DESC"
    } else {
        " ORDER BY taken_at_us, id"
    });
    sql.push_str(
        " LIMIT ?5) r
         LEFT JOIN reading_volumes v ON v.reading_id = r.id
         ORDER BY r.taken_at_us, r.id, v.position",
    );
    // Made of the literals above only.
    let rows: Vec<ReadingRow> = sqlx::query_as(sqlx::AssertSqlSafe(sql))
        .bind(site_id)
        .bind(filter.id)
        .bind(filter.client_id)
        .bind(filter.after)
        // SQLite reads a negative LIMIT as none.
        .bind(filter.limit.map_or(-1, i64::from))
        .bind(filter.since_us)
        .fetch_all(conn)
        .await?;
    grouped(rows)
}

async fn one(
    conn: &mut SqliteConnection,
    site_id: &str,
    filter: Filter<'_>,
) -> StoreResult<Option<Reading>> {
    Ok(fetch(conn, site_id, filter).await?.pop())
}

#[async_trait]
impl<C: Connection> ReadingReads for Session<C> {
    async fn reading(&mut self, site_id: &str, id: i64) -> StoreResult<Option<Reading>> {
        one(self.conn(), site_id, Filter::id(id)).await
    }

    async fn reading_by_client_id(
        &mut self,
        site_id: &str,
        client_id: &str,
    ) -> StoreResult<Option<Reading>> {
        one(self.conn(), site_id, Filter::client_id(client_id)).await
    }

    async fn readings(&mut self, site_id: &str, page: ReadingsPage) -> StoreResult<Vec<Reading>> {
        fetch(self.conn(), site_id, Filter::page(page)).await
    }

    async fn latest_reading(&mut self, site_id: &str) -> StoreResult<Option<Reading>> {
        one(self.conn(), site_id, Filter::latest()).await
    }

    async fn latest_taken_at(
        &mut self,
        site_id: &str,
    ) -> StoreResult<Option<(i64, DateTime<FixedOffset>)>> {
        let row: Option<(i64, String)> = sqlx::query_as(
            "SELECT id, taken_at FROM readings WHERE site_id = ? AND void_at IS NULL
             ORDER BY taken_at_us DESC, id DESC LIMIT 1",
        )
        .bind(site_id)
        .fetch_optional(self.conn())
        .await?;
        row.map(|(id, taken_at)| Ok((id, parse_time(&taken_at)?)))
            .transpose()
    }

    async fn first_reading_since(
        &mut self,
        site_id: &str,
        since: DateTime<FixedOffset>,
    ) -> StoreResult<Option<Reading>> {
        one(self.conn(), site_id, Filter::first_since(since)).await
    }

    async fn reading_count(&mut self, site_id: &str) -> StoreResult<i64> {
        Ok(sqlx::query_scalar(
            "SELECT COUNT(*) FROM readings WHERE site_id = ? AND void_at IS NULL",
        )
        .bind(site_id)
        .fetch_one(self.conn())
        .await?)
    }

    async fn volume_neighbours(
        &mut self,
        site_id: &str,
        r: &NewReading,
    ) -> StoreResult<Vec<VolumeNeighbours>> {
        if r.chambers.is_empty() {
            return Ok(Vec::new());
        }
        let ids: Vec<&str> = r.chambers.iter().map(|c| c.id.as_str()).collect();
        // Per chamber: its index, then the volume and `taken_at` before and after.
        type Row = (
            i64,
            Option<f64>,
            Option<String>,
            Option<f64>,
            Option<String>,
        );
        let rows: Vec<Row> = sqlx::query_as(
            "SELECT c.key, bv.excavated_m3, b.taken_at, av.excavated_m3, a.taken_at
             FROM json_each(?3) c
             LEFT JOIN readings b ON b.id =
                (SELECT v.reading_id FROM reading_volumes v
                 WHERE v.site_id = ?1 AND v.chamber_id = c.value AND v.taken_at_us <= ?2
                   AND v.void = 0
                 ORDER BY v.taken_at_us DESC, v.reading_id DESC LIMIT 1)
             LEFT JOIN reading_volumes bv ON bv.reading_id = b.id AND bv.chamber_id = c.value
             LEFT JOIN readings a ON a.id =
                (SELECT v.reading_id FROM reading_volumes v
                 WHERE v.site_id = ?1 AND v.chamber_id = c.value AND v.taken_at_us > ?2
                   AND v.void = 0
                 ORDER BY v.taken_at_us, v.reading_id LIMIT 1)
             LEFT JOIN reading_volumes av ON av.reading_id = a.id AND av.chamber_id = c.value
             ORDER BY c.key",
        )
        .bind(site_id)
        .bind(r.taken_at.timestamp_micros())
        .bind(serde_json::to_string(&ids)?)
        .fetch_all(self.conn())
        .await?;
        Ok(rows
            .into_iter()
            .map(
                |(index, before, before_at, after, after_at)| VolumeNeighbours {
                    index: index as usize,
                    before: before.zip(before_at),
                    after: after.zip(after_at),
                },
            )
            .collect())
    }

    async fn posted_volumes(
        &mut self,
        site_id: &str,
        chambers: &[&str],
        at: &[Position],
    ) -> StoreResult<Vec<BTreeMap<String, f64>>> {
        let keys: Vec<(i64, i64)> = at.iter().map(order_key).collect();
        // The latest volume up to a reading is the largest (volumes never fall).
        let rows: Vec<(i64, String, Option<f64>)> = sqlx::query_as(
            "SELECT k.key, c.value,
                (SELECT v.excavated_m3 FROM reading_volumes v
                 WHERE v.site_id = ?1 AND v.chamber_id = c.value
                   AND (v.taken_at_us, v.reading_id) <= (k.value ->> 0, k.value ->> 1)
                   AND v.void = 0
                 ORDER BY v.taken_at_us DESC, v.reading_id DESC LIMIT 1)
             FROM json_each(?2) k, json_each(?3) c",
        )
        .bind(site_id)
        .bind(serde_json::to_string(&keys)?)
        .bind(serde_json::to_string(chambers)?)
        .fetch_all(self.conn())
        .await?;
        let mut posted = vec![BTreeMap::new(); at.len()];
        for (i, chamber, volume) in rows {
            if let (Some(posted), Some(v)) = (posted.get_mut(i as usize), volume) {
                posted.insert(chamber, v);
            }
        }
        Ok(posted)
    }
}

#[async_trait]
impl ReadingWrites for Session<WriteTx> {
    async fn insert_reading(
        &mut self,
        site: &Site,
        r: &NewReading,
        received_at: DateTime<FixedOffset>,
        recorded_by: &str,
    ) -> StoreResult<Reading> {
        let id: i64 = sqlx::query_scalar(
            "INSERT INTO readings (site_id, site_revision, client_id, taken_at, taken_at_us,
                                   received_at, depth_m, tilt_ns_deg, tilt_ew_deg, note,
                                   recorded_by)
             VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?) RETURNING id",
        )
        .bind(&site.id)
        .bind(site.revision)
        .bind(&r.client_id)
        .bind(time_text(&r.taken_at))
        .bind(r.taken_at.timestamp_micros())
        .bind(time_text(&received_at))
        .bind(r.depth_m)
        .bind(r.tilt_ns_deg)
        .bind(r.tilt_ew_deg)
        .bind(&r.note)
        .bind(recorded_by)
        .fetch_one(self.conn())
        .await?;
        for (chunk_index, chunk) in r.chambers.chunks(VOLUMES_PER_INSERT).enumerate() {
            let mut insert = sqlx::QueryBuilder::<sqlx::Sqlite>::new(
                "INSERT INTO reading_volumes
                     (reading_id, position, chamber_id, excavated_m3, site_id, taken_at_us) ",
            );
            insert.push_values(chunk.iter().enumerate(), |mut row, (i, c)| {
                row.push_bind(id)
                    .push_bind((chunk_index * VOLUMES_PER_INSERT + i) as i64)
                    .push_bind(&c.id)
                    .push_bind(c.excavated_m3)
                    .push_bind(&site.id)
                    .push_bind(r.taken_at.timestamp_micros());
            });
            insert.build().execute(self.conn()).await?;
        }
        // As `fetch` would read it back: times are stored exactly, volumes in order.
        Ok(Reading::stored(
            id,
            r,
            received_at,
            site.revision,
            recorded_by,
        ))
    }

    async fn void_reading(&mut self, site_id: &str, id: i64, void: &Void) -> StoreResult<bool> {
        let voided = sqlx::query(
            "UPDATE readings SET void_at = ?, void_by = ?, void_reason = ?
             WHERE site_id = ? AND id = ? AND void_at IS NULL",
        )
        .bind(time_text(&void.at))
        .bind(&void.by)
        .bind(&void.reason)
        .bind(site_id)
        .bind(id)
        .execute(self.conn())
        .await?
        .rows_affected()
            == 1;
        if voided {
            sqlx::query("UPDATE reading_volumes SET void = 1 WHERE reading_id = ?")
                .bind(id)
                .execute(self.conn())
                .await?;
        }
        Ok(voided)
    }
}
