//! `readings`, `reading_volumes` and `reading_counts`.

use std::collections::BTreeMap;

use crate::parse_time;
#[cfg(feature = "postgres")]
use crate::postgres;
use crate::rows::{Filter, NewRows, ReadingRow, order_key, readings_of};
use crate::sql::{Conn, Dialect, Elements, Query, Sql, SqlWrite, sql};
#[cfg(feature = "sqlite")]
use crate::sqlite;
use crate::{HistoryWrites, ReadingReads, ReadingWrites, StoreError, StoreResult};
use async_trait::async_trait;
use caisson_domain::actor::Actor;
use caisson_domain::history::Derived;
use caisson_domain::reading::{
    NewReading, Position, Reading, ReadingsPage, StoredVolume, Void, VolumeNeighbours,
};
use caisson_domain::site::{Site, SiteId};
use caisson_domain::time::time_text;
use chrono::{DateTime, FixedOffset};

/// The chamber `c.value`'s latest counted volume taken at or before `$2` on the
/// site `$1`, and its first after `$3`.
const VOLUME_BEFORE: &str = "FROM reading_volumes v
     WHERE v.site_id = $1 AND v.chamber_id = c.value AND v.taken_at_us <= $2 AND v.void = 0
     ORDER BY v.taken_at_us DESC, v.reading_id DESC LIMIT 1";
const VOLUME_AFTER: &str = "FROM reading_volumes v
     WHERE v.site_id = $1 AND v.chamber_id = c.value AND v.taken_at_us > $3 AND v.void = 0
     ORDER BY v.taken_at_us, v.reading_id LIMIT 1";

/// The id the next reading inserted is to have, asked ahead (PostgreSQL).
const NEXT_READING_ID: &str = "SELECT nextval(pg_get_serial_sequence('readings', 'id'))";

/// Rows per INSERT of JSON rows, each a JSON array of rows bound as one value
/// (`insert_as_json`); an import's are inserted by each backend's bulk path
/// (`sqlite::bulk`, `postgres::bulk`).
#[cfg(feature = "postgres")]
const READINGS_PER_INSERT: usize = 5_000;

/// Each reading's volumes as one JSON array of three (their positions, chamber
/// ids and volumes), each backend's aggregate: one row a reading, where a join
/// read every column of a reading once per volume (16 rows a reading for 16
/// chambers, most of an export's cost). In no order (sorting each reading's
/// volumes cost SQLite a third of the query); both backends write a REAL into
/// JSON as text that reads back as the same number (PostgreSQL's `float8out`
/// writes the shortest exact text, as sqlx sets `extra_float_digits`). NULL where
/// a reading has no volume, on PostgreSQL.
const VOLUMES: Dialect = Dialect {
    sqlite: "(SELECT json_array(json_group_array(v.position), json_group_array(v.chamber_id),
                                json_group_array(v.excavated_m3))
              FROM reading_volumes v WHERE v.reading_id = r.id)",
    postgres: "(SELECT json_build_array(array_agg(v.position), array_agg(v.chamber_id),
                                        array_agg(v.excavated_m3))::text
                FROM reading_volumes v WHERE v.reading_id = r.id HAVING count(*) > 0)",
};

/// The start of a statement reading whole readings (a `ReadingRow` each) from
/// `r`, the readings of the site `$1` that the conditions appended next choose:
/// `… LIMIT n) r ORDER BY …` ends it.
pub(super) fn whole_readings<'q>() -> Query<'q> {
    let mut q = sql(
        "SELECT r.id, r.site_revision, r.client_id, r.taken_at, r.received_at, r.depth_m,
                r.tilt_ns_deg, r.tilt_ew_deg, r.note, r.recorded_by, r.void_at, r.void_by,
                r.void_reason, r.void_user_id, r.void_user_name, ",
    );
    q.push_dialect(VOLUMES)
        .push(" AS volumes FROM (SELECT * FROM readings WHERE site_id = $1");
    q
}

async fn fetch(conn: Conn<'_>, site_id: &SiteId, filter: Filter<'_>) -> StoreResult<Vec<Reading>> {
    // Only the conditions this filter has, so an id or a client_id is an index
    // lookup: a `$2 IS NULL OR id = $2` cannot use an index, and read every
    // reading of the site for each one fetched (PostgreSQL also refuses a bound
    // value the statement does not use).
    let mut q = whole_readings().bind(site_id.as_str());
    if let Some(id) = filter.id {
        q.push(" AND id = ").push_bind(id);
    }
    if let Some(client_id) = filter.client_id {
        q.push(" AND client_id = ").push_bind(client_id);
    }
    if let Some(after) = filter.after {
        q.push(" AND (taken_at_us, id) > (SELECT taken_at_us, id FROM readings WHERE id = ")
            .push_bind(after)
            .push(")");
    }
    if let Some(since_us) = filter.since_us {
        q.push(" AND taken_at_us >= ").push_bind(since_us);
    }
    if filter.counted {
        q.push(" AND void_at IS NULL");
    }
    q.push(if filter.newest_first {
        " ORDER BY taken_at_us DESC, id DESC"
    } else {
        " ORDER BY taken_at_us, id"
    });
    if filter.limit.is_some_and(|limit| limit > 1) {
        q.planned_for_its_values();
    }
    q.push(" LIMIT ")
        .push_bind(filter.limit.map_or(i64::MAX, i64::from))
        .push(") r ORDER BY r.taken_at_us, r.id");
    let rows: Vec<ReadingRow> = q.fetch_all(conn).await?;
    readings_of(rows)
}

async fn one(conn: Conn<'_>, site_id: &SiteId, filter: Filter<'_>) -> StoreResult<Option<Reading>> {
    Ok(fetch(conn, site_id, filter).await?.pop())
}

#[async_trait]
impl<S: Sql> ReadingReads for S {
    async fn reading(&mut self, site_id: &SiteId, id: i64) -> StoreResult<Option<Reading>> {
        one(self.conn(), site_id, Filter::id(id)).await
    }

    async fn reading_by_client_id(
        &mut self,
        site_id: &SiteId,
        client_id: &str,
    ) -> StoreResult<Option<Reading>> {
        one(self.conn(), site_id, Filter::client_id(client_id)).await
    }

    async fn stored_client_ids(
        &mut self,
        site_id: &SiteId,
        client_ids: &[&str],
    ) -> StoreResult<Vec<String>> {
        if client_ids.is_empty() {
            return Ok(Vec::new());
        }
        let mut q = sql("SELECT client_id FROM readings WHERE site_id = $1
             AND client_id IN (SELECT value FROM ")
        .bind(site_id.as_str());
        q.push_json_rows(Elements::Texts, serde_json::to_string(client_ids)?)
            .push(" c)");
        q.scalars(self.conn()).await
    }

    async fn readings(
        &mut self,
        site_id: &SiteId,
        page: ReadingsPage,
    ) -> StoreResult<Vec<Reading>> {
        fetch(self.conn(), site_id, Filter::page(page)).await
    }

    async fn reserve_reading_id(&mut self) -> StoreResult<()> {
        sql(NEXT_READING_ID).ahead::<(i64,)>(self.conn()).await?;
        Ok(())
    }

    async fn latest_reading(&mut self, site_id: &SiteId) -> StoreResult<Option<Reading>> {
        one(self.conn(), site_id, Filter::latest()).await
    }

    async fn latest_taken_at(
        &mut self,
        site_id: &SiteId,
    ) -> StoreResult<Option<(i64, DateTime<FixedOffset>)>> {
        let row: Option<(i64, String)> = sql(
            "SELECT id, taken_at FROM readings WHERE site_id = $1 AND void_at IS NULL
             ORDER BY taken_at_us DESC, id DESC LIMIT 1",
        )
        .bind(site_id.as_str())
        .fetch_optional(self.conn())
        .await?;
        row.map(|(id, taken_at)| Ok((id, parse_time(&taken_at)?)))
            .transpose()
    }

    async fn first_reading_since(
        &mut self,
        site_id: &SiteId,
        since: DateTime<FixedOffset>,
    ) -> StoreResult<Option<Reading>> {
        one(self.conn(), site_id, Filter::first_since(since)).await
    }

    async fn reading_count(&mut self, site_id: &SiteId) -> StoreResult<i64> {
        let counted = sql("SELECT counted FROM reading_counts WHERE site_id = $1")
            .bind(site_id.as_str())
            .optional_scalar(self.conn())
            .await?;
        Ok(counted.unwrap_or(0))
    }

    async fn volume_neighbours(
        &mut self,
        site_id: &SiteId,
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
        // Each a scalar subquery, so each is an index seek on both backends: joined
        // on a subquery's result, PostgreSQL hashed every reading of every site
        // (4–8 ms a row of an import of a few thousand).
        let at_us = r.taken_at.timestamp_micros();
        let mut q = sql("SELECT CAST(c.key AS BIGINT), (SELECT v.excavated_m3 ")
            .bind(site_id.as_str())
            .bind(at_us)
            .bind(at_us);
        q.push(VOLUME_BEFORE)
            .push("), (SELECT b.taken_at FROM readings b WHERE b.id = (SELECT v.reading_id ")
            .push(VOLUME_BEFORE)
            .push(")), (SELECT v.excavated_m3 ")
            .push(VOLUME_AFTER)
            .push("), (SELECT a.taken_at FROM readings a WHERE a.id = (SELECT v.reading_id ")
            .push(VOLUME_AFTER)
            .push(")) FROM ")
            .push_json_rows(Elements::Texts, serde_json::to_string(&ids)?)
            .push(" c ORDER BY c.key");
        let rows: Vec<Row> = q.fetch_all(self.conn()).await?;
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

    async fn volumes_around(
        &mut self,
        site_id: &SiteId,
        chambers: &[&str],
        from_us: i64,
        to_us: i64,
    ) -> StoreResult<Vec<StoredVolume>> {
        // The volumes of the readings within the span, an index range, and of
        // the readings of each chamber's neighbours outside it (their other
        // chambers' volumes lie outside the span too, so they change no check).
        let mut q = sql(
            "SELECT v.chamber_id, v.taken_at_us, v.reading_id, v.excavated_m3, r.taken_at
             FROM readings r JOIN reading_volumes v ON v.reading_id = r.id
             WHERE r.site_id = $1 AND r.void_at IS NULL
               AND r.taken_at_us > $2 AND r.taken_at_us <= $3
             UNION ALL
             SELECT v.chamber_id, v.taken_at_us, v.reading_id, v.excavated_m3, r.taken_at
             FROM readings r JOIN reading_volumes v ON v.reading_id = r.id
             WHERE r.id IN (SELECT (SELECT v.reading_id ",
        )
        .bind(site_id.as_str())
        .bind(from_us)
        .bind(to_us);
        let chambers = serde_json::to_string(chambers)?;
        q.push(VOLUME_BEFORE)
            .push(") FROM ")
            .push_json_rows(Elements::Texts, chambers.clone())
            .push(" c UNION SELECT (SELECT v.reading_id ")
            .push(VOLUME_AFTER)
            .push(") FROM ")
            .push_json_rows(Elements::Texts, chambers)
            .push(" c)");
        let rows: Vec<(String, i64, i64, f64, String)> = q.fetch_all(self.conn()).await?;
        Ok(rows
            .into_iter()
            .map(
                |(chamber_id, taken_at_us, reading_id, excavated_m3, taken_at)| StoredVolume {
                    chamber_id,
                    taken_at_us,
                    reading_id,
                    excavated_m3,
                    taken_at,
                },
            )
            .collect())
    }

    async fn posted_volumes(
        &mut self,
        site_id: &SiteId,
        chambers: &[&str],
        at: &[Position],
    ) -> StoreResult<Vec<BTreeMap<String, f64>>> {
        let keys: Vec<(i64, i64)> = at.iter().map(order_key).collect();
        // The latest volume up to a reading is the largest (volumes never fall).
        let mut q = sql("SELECT CAST(k.key AS BIGINT), c.value,
                (SELECT v.excavated_m3 FROM reading_volumes v
                 WHERE v.site_id = $1 AND v.chamber_id = c.value
                   AND (v.taken_at_us, v.reading_id)
                       <= (CAST(k.value ->> 0 AS BIGINT), CAST(k.value ->> 1 AS BIGINT))
                   AND v.void = 0
                 ORDER BY v.taken_at_us DESC, v.reading_id DESC LIMIT 1)
             FROM ")
        .bind(site_id.as_str());
        q.push_json_rows(Elements::Values, serde_json::to_string(&keys)?)
            .push(" k, ")
            .push_json_rows(Elements::Texts, serde_json::to_string(chambers)?)
            .push(" c");
        let rows: Vec<(i64, String, Option<f64>)> = q.fetch_all(self.conn()).await?;
        let mut posted = vec![BTreeMap::new(); at.len()];
        for (i, chamber, volume) in rows {
            if let (Some(posted), Some(v)) = (posted.get_mut(i as usize), volume) {
                posted.insert(chamber, v);
            }
        }
        Ok(posted)
    }
}

/// Adds `by` to the site's count of counted readings.
async fn count<S: SqlWrite>(tx: &mut S, site_id: &SiteId, by: i64) -> StoreResult<()> {
    sql(
        "INSERT INTO reading_counts (site_id, counted) VALUES ($1, $2)
         ON CONFLICT (site_id) DO UPDATE SET counted = reading_counts.counted + $2",
    )
    .bind(site_id.as_str())
    .bind(by)
    .later(tx.conn())
    .await
}

/// Holds the reading `r` under its reserved `id`, derived already when `derived`
/// is given, its volumes and its count, to go with the write's next statement:
/// a post's insert waits for no answer.
async fn hold_reading<S: SqlWrite>(
    tx: &mut S,
    site: &Site,
    r: &NewReading,
    id: i64,
    received_at: DateTime<FixedOffset>,
    recorded_by: &Actor,
    derived: Option<Derived>,
) -> StoreResult<()> {
    let at_us = r.taken_at.timestamp_micros();
    sql(
        "INSERT INTO readings (id, site_id, site_revision, client_id, taken_at, taken_at_us,
                               received_at, depth_m, tilt_ns_deg, tilt_ew_deg, note,
                               recorded_by, derived, ks, excavated_total_m3)
         VALUES ($1, $2, $3, $4, $5, $6, $7, $8, $9, $10, $11, $12, $13, $14, $15)",
    )
    .bind(id)
    .bind(site.id.as_str())
    .bind(site.revision)
    .bind(r.client_id.as_deref())
    .bind(time_text(&r.taken_at))
    .bind(at_us)
    .bind(time_text(&received_at))
    .bind(r.depth_m)
    .bind(r.tilt_ns_deg)
    .bind(r.tilt_ew_deg)
    .bind(r.note.as_deref())
    .bind(recorded_by.as_str())
    .bind(i64::from(derived.is_some()))
    .bind(derived.and_then(|d| d.ks))
    .bind(derived.map(|d| d.excavated_total_m3))
    .later(tx.conn())
    .await?;
    if !r.chambers.is_empty() {
        let volumes: Vec<(&str, f64)> = r
            .chambers
            .iter()
            .map(|c| (c.id.as_str(), c.excavated_m3))
            .collect();
        let mut insert = sql("INSERT INTO reading_volumes
                 (reading_id, position, chamber_id, excavated_m3, site_id, taken_at_us, void)
             SELECT $1, CAST(v.key AS BIGINT), v.value ->> 0,
                    CAST(v.value ->> 1 AS DOUBLE PRECISION), $2, $3, 0
             FROM ")
        .bind(id)
        .bind(site.id.as_str())
        .bind(at_us);
        insert
            .push_json_rows(Elements::Values, serde_json::to_string(&volumes)?)
            .push(" v");
        insert.later(tx.conn()).await?;
    }
    count(tx, &site.id, 1).await
}

/// Inserts `rows` as readings of `site` with their volumes, as JSON rows bound
/// (a PostgreSQL post's one reading: each backend's import has a bulk path of
/// its own); answers their ids in the order of `rows`.
#[cfg(feature = "postgres")]
async fn insert_as_json<S: SqlWrite>(tx: &mut S, new: &NewRows<'_>) -> StoreResult<Vec<i64>> {
    let (site, received_at, recorded_by) = (new.site, &new.received_at, new.recorded_by);
    let mut ids = Vec::with_capacity(new.rows.len());
    for chunk in new.rows.chunks(READINGS_PER_INSERT) {
        let values: Vec<serde_json::Value> = chunk
            .iter()
            .map(|(r, void)| {
                serde_json::json!([
                    r.client_id,
                    time_text(&r.taken_at),
                    r.taken_at.timestamp_micros(),
                    r.depth_m,
                    r.tilt_ns_deg,
                    r.tilt_ew_deg,
                    r.note,
                    void.map(|v| time_text(&v.at)),
                    void.map(|v| v.by.as_str()),
                    void.map(|v| v.reason.as_str()),
                    void.and_then(|v| v.user.as_ref()).map(|u| u.id.as_str()),
                    void.and_then(|v| v.user.as_ref()).map(|u| u.name.as_str()),
                ])
            })
            .collect();
        let mut insert = sql(
            "INSERT INTO readings (site_id, site_revision, client_id, taken_at, taken_at_us,
                                       received_at, depth_m, tilt_ns_deg, tilt_ew_deg, note,
                                       recorded_by, void_at, void_by, void_reason,
                                       void_user_id, void_user_name)
                 SELECT $1, $2, r.value ->> 0, r.value ->> 1, CAST(r.value ->> 2 AS BIGINT), $3,
                        CAST(r.value ->> 3 AS DOUBLE PRECISION),
                        CAST(r.value ->> 4 AS DOUBLE PRECISION),
                        CAST(r.value ->> 5 AS DOUBLE PRECISION), r.value ->> 6, $4,
                        r.value ->> 7, r.value ->> 8, r.value ->> 9, r.value ->> 10,
                        r.value ->> 11
                 FROM ",
        )
        .bind(site.id.as_str())
        .bind(site.revision)
        .bind(received_at.as_str())
        .bind(recorded_by);
        insert
            .push_json_rows(Elements::Values, serde_json::to_string(&values)?)
            .push(" r ORDER BY r.key RETURNING id");
        // Both backends number the rows as they insert them, in the order
        // selected; RETURNING's own order is not promised.
        let mut chunk_ids: Vec<i64> = insert.scalars(tx.conn()).await?;
        chunk_ids.sort_unstable();
        // The chunk's volumes, as tuples (JSON arrays) rather than a tree of
        // values: an import's whole year of them is never held at once.
        let volumes: Vec<(i64, usize, &str, f64, i64, i64)> = chunk
            .iter()
            .zip(&chunk_ids)
            .flat_map(|((r, void), &id)| {
                let at_us = r.taken_at.timestamp_micros();
                r.chambers.iter().enumerate().map(move |(position, c)| {
                    let void = i64::from(void.is_some());
                    (id, position, c.id.as_str(), c.excavated_m3, at_us, void)
                })
            })
            .collect();
        ids.extend(chunk_ids);
        let mut insert = sql("INSERT INTO reading_volumes
                     (reading_id, position, chamber_id, excavated_m3, site_id, taken_at_us, void)
                 SELECT CAST(v.value ->> 0 AS BIGINT), CAST(v.value ->> 1 AS BIGINT),
                        v.value ->> 2, CAST(v.value ->> 3 AS DOUBLE PRECISION), $1,
                        CAST(v.value ->> 4 AS BIGINT), CAST(v.value ->> 5 AS BIGINT)
                 FROM ")
        .bind(site.id.as_str());
        insert
            .push_json_rows(Elements::Values, serde_json::to_string(&volumes)?)
            .push(" v");
        insert.execute(tx.conn()).await?;
    }
    Ok(ids)
}

#[async_trait]
impl<S: SqlWrite> ReadingWrites for S {
    async fn insert_reading(
        &mut self,
        site: &Site,
        r: &NewReading,
        received_at: DateTime<FixedOffset>,
        recorded_by: &Actor,
        derived: &(dyn Fn(i64) -> Option<Derived> + Sync),
    ) -> StoreResult<Reading> {
        let reserved = sql(NEXT_READING_ID).ahead::<(i64,)>(self.conn()).await?;
        let id = match reserved.as_deref() {
            Some(&[(id,)]) => {
                hold_reading(self, site, r, id, received_at, recorded_by, derived(id)).await?;
                id
            }
            _ => {
                let [id] = self
                    .insert_readings(site, &[(r, None)], received_at, recorded_by)
                    .await?[..]
                else {
                    return Err(StoreError::Database(
                        "one reading inserted, not one id".into(),
                    ));
                };
                if let Some(derived) = derived(id) {
                    self.set_derived(&[derived]).await?;
                }
                id
            }
        };
        // As `fetch` would read it back: times are stored exactly, volumes in order.
        Ok(Reading::stored(
            id,
            r,
            received_at,
            site.revision,
            recorded_by,
        ))
    }

    async fn insert_readings(
        &mut self,
        site: &Site,
        rows: &[(&NewReading, Option<&Void>)],
        received_at: DateTime<FixedOffset>,
        recorded_by: &Actor,
    ) -> StoreResult<Vec<i64>> {
        let counted = rows.iter().filter(|(_, void)| void.is_none()).count();
        let new = NewRows {
            site,
            rows,
            received_at: time_text(&received_at),
            recorded_by: recorded_by.as_str(),
        };
        let ids = match (self.conn(), rows.len()) {
            #[cfg(feature = "sqlite")]
            (Conn::Sqlite(conn), _) => sqlite::bulk::insert_readings(conn, &new).await?,
            // A post's one reading stays two statements: a `COPY` is two round
            // trips (the JSON rows below).
            #[cfg(feature = "postgres")]
            (Conn::Postgres(conn, batch), 2..) => {
                // What the transaction holds goes first (`store::batch`).
                if let Some(batch) = batch {
                    batch.before_write(conn).await?;
                }
                postgres::bulk::insert_readings(conn, &new).await?
            }
            #[cfg(feature = "postgres")]
            (Conn::Postgres(..), _) => insert_as_json(self, &new).await?,
        };
        count(self, &site.id, counted as i64).await?;
        Ok(ids)
    }

    async fn void_reading(&mut self, site_id: &SiteId, id: i64, void: &Void) -> StoreResult<bool> {
        let voided = sql(
            "UPDATE readings SET void_at = $1, void_by = $2, void_reason = $3,
                                 void_user_id = $6, void_user_name = $7
             WHERE site_id = $4 AND id = $5 AND void_at IS NULL",
        )
        .bind(time_text(&void.at))
        .bind(&void.by)
        .bind(&void.reason)
        .bind(site_id.as_str())
        .bind(id)
        .bind(void.user.as_ref().map(|u| u.id.as_str()))
        .bind(void.user.as_ref().map(|u| u.name.as_str()))
        .execute(self.conn())
        .await?
            == 1;
        if voided {
            sql("UPDATE reading_volumes SET void = 1 WHERE reading_id = $1")
                .bind(id)
                .execute(self.conn())
                .await?;
            count(self, site_id, -1).await?;
        }
        Ok(voided)
    }
}
