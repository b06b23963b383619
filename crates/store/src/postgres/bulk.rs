//! An import's readings and volumes on PostgreSQL, in a few round trips
//! whatever its size (issue 36): the readings as arrays bound in binary
//! (`UNNEST`), [`READINGS_PER_INSERT`] a statement, and every volume of the
//! import in one binary `COPY`, streamed as it is written. The JSON rows the shared
//! statement binds cost PostgreSQL a parse of each row's text and six `->>`
//! a volume (most of a year's import). An import's audit entries likewise, as
//! arrays, with the user behind each importer found once, not once an entry.

use bytes::BufMut;
use sqlx::PgConnection;

use crate::rows::NewRows;
use crate::{StoreError, StoreResult};
use caisson_domain::audit::AuditEntry;
use caisson_domain::reading::{NewReading, Void};
use caisson_domain::site::{Site, SiteId};
use caisson_domain::time::time_text;

/// Readings a statement: ten arrays of them bound, their ids answered.
const READINGS_PER_INSERT: usize = 10_000;
/// Bytes of `COPY` data sent at a time (about 12,000 volumes).
const COPY_SEND: usize = 1 << 20;

/// Inserts `rows` (each with its void, if void) as readings of `site`, and their
/// volumes; answers their ids in the order of `rows`.
pub(crate) async fn insert_readings(
    conn: &mut PgConnection,
    new: &NewRows<'_>,
) -> StoreResult<Vec<i64>> {
    let (site, received_at, recorded_by) = (new.site, &new.received_at, new.recorded_by);
    let mut ids = Vec::with_capacity(new.rows.len());
    for chunk in new.rows.chunks(READINGS_PER_INSERT) {
        let text = |f: fn(&NewReading) -> Option<&str>| -> Vec<Option<String>> {
            chunk.iter().map(|(r, _)| f(r).map(String::from)).collect()
        };
        let void = |f: fn(&Void) -> Option<String>| -> Vec<Option<String>> {
            chunk.iter().map(|(_, v)| v.and_then(f)).collect()
        };
        let number =
            |f: fn(&NewReading) -> f64| -> Vec<f64> { chunk.iter().map(|(r, _)| f(r)).collect() };
        let taken_at: Vec<String> = chunk.iter().map(|(r, _)| time_text(&r.taken_at)).collect();
        let taken_at_us: Vec<i64> = chunk
            .iter()
            .map(|(r, _)| r.taken_at.timestamp_micros())
            .collect();
        // Numbered as they are selected, in the order of `rows`; RETURNING's
        // own order is not promised.
        let mut chunk_ids: Vec<i64> = sqlx::query_scalar(
            "INSERT INTO readings (site_id, site_revision, client_id, taken_at, taken_at_us,
                                   received_at, depth_m, tilt_ns_deg, tilt_ew_deg, note,
                                   recorded_by, void_at, void_by, void_reason, void_user_id,
                                   void_user_name)
             SELECT $1, $2, u.client_id, u.taken_at, u.taken_at_us, $3, u.depth_m,
                    u.tilt_ns_deg, u.tilt_ew_deg, u.note, $4, u.void_at, u.void_by, u.void_reason,
                    u.void_user_id, u.void_user_name
             FROM UNNEST($5::text[], $6::text[], $7::int8[], $8::float8[], $9::float8[],
                         $10::float8[], $11::text[], $12::text[], $13::text[], $14::text[],
                         $15::text[], $16::text[])
                  WITH ORDINALITY AS u (client_id, taken_at, taken_at_us, depth_m, tilt_ns_deg,
                                        tilt_ew_deg, note, void_at, void_by, void_reason,
                                        void_user_id, void_user_name, n)
             ORDER BY u.n RETURNING id",
        )
        .bind(site.id.as_str())
        .bind(site.revision)
        .bind(received_at.as_str())
        .bind(recorded_by)
        .bind(text(|r| r.client_id.as_deref()))
        .bind(taken_at)
        .bind(taken_at_us)
        .bind(number(|r| r.depth_m))
        .bind(number(|r| r.tilt_ns_deg))
        .bind(number(|r| r.tilt_ew_deg))
        .bind(text(|r| r.note.as_deref()))
        .bind(void(|v| Some(time_text(&v.at))))
        .bind(void(|v| Some(v.by.clone())))
        .bind(void(|v| Some(v.reason.clone())))
        .bind(void(|v| v.user.as_ref().map(|u| u.id.clone())))
        .bind(void(|v| v.user.as_ref().map(|u| u.name.clone())))
        .fetch_all(&mut *conn)
        .await?;
        chunk_ids.sort_unstable();
        ids.extend(chunk_ids);
    }
    copy_volumes(conn, site, new.rows, &ids).await?;
    Ok(ids)
}

/// Inserts `entries` as audit entries of `site_id` (of no site: `None`), in
/// their order, each with the user its `by` names now (as
/// `tables::audit` finds them): each `by` looked up once.
pub(crate) async fn insert_audits(
    conn: &mut PgConnection,
    site_id: Option<&SiteId>,
    entries: &[AuditEntry],
) -> StoreResult<()> {
    let text = |f: fn(&AuditEntry) -> &str| -> Vec<&str> { entries.iter().map(f).collect() };
    let at: Vec<String> = entries.iter().map(|e| time_text(&e.at)).collect();
    sqlx::query(
        "INSERT INTO audit (site_id, at, by, action, target, detail, user_id, user_name)
         SELECT $1, e.at, e.by, e.action, e.target, e.detail, w.id, w.name
         FROM UNNEST($2::text[], $3::text[], $4::text[], $5::text[], $6::text[])
              WITH ORDINALITY AS e (at, by, action, target, detail, n)
         LEFT JOIN (SELECT b.by, u.id, u.name
                    FROM (SELECT DISTINCT by FROM UNNEST($3::text[]) AS b (by)) b
                    JOIN users u
                      ON u.id = (SELECT t.owner FROM tokens t WHERE t.id = b.by)
                      OR 'user:' || u.name = b.by) w
           ON w.by = e.by
         ORDER BY e.n",
    )
    .bind(site_id.map(SiteId::as_str))
    .bind(at)
    .bind(text(|e| &e.by))
    .bind(text(|e| e.action.as_ref()))
    .bind(text(|e| &e.target))
    .bind(text(|e| &e.detail))
    .execute(&mut *conn)
    .await?;
    Ok(())
}

/// `COPY`'s binary format (PostgreSQL's docs, "COPY", "Binary Format"): the
/// signature, no flags, no header extension; then each row as its field count
/// and each field's length and bytes (integers and floats big-endian, text as
/// UTF-8), and -1 at the end. PostgreSQL reads it without parsing each value's
/// text (a seventh of the backend's work in a year's `COPY`, measured), and the
/// service writes no float's text.
const COPY_SIGNATURE: &[u8] = b"PGCOPY\n\xff\r\n\0\0\0\0\0\0\0\0\0";
const COPY_END: i16 = -1;
/// The fields of a row of `reading_volumes` as copied.
const VOLUME_FIELDS: i16 = 7;

/// Every volume of `rows` (stored as `ids`) in one `COPY`.
async fn copy_volumes(
    conn: &mut PgConnection,
    site: &Site,
    rows: &[(&NewReading, Option<&Void>)],
    ids: &[i64],
) -> StoreResult<()> {
    if rows.iter().all(|(r, _)| r.chambers.is_empty()) {
        return Ok(());
    }
    let mut copy = conn
        .copy_in_raw(
            "COPY reading_volumes
                 (reading_id, position, chamber_id, excavated_m3, site_id, taken_at_us, void)
             FROM STDIN (FORMAT binary)",
        )
        .await?;
    let mut data = Vec::with_capacity(COPY_SEND + 4096);
    data.put_slice(COPY_SIGNATURE);
    for ((r, void), &id) in rows.iter().zip(ids) {
        let (at_us, void) = (r.taken_at.timestamp_micros(), i64::from(void.is_some()));
        for (position, c) in r.chambers.iter().enumerate() {
            data.put_i16(VOLUME_FIELDS);
            put_int8(&mut data, id);
            put_int8(&mut data, position as i64);
            put_text(&mut data, &c.id)?;
            data.put_i32(8);
            data.put_f64(c.excavated_m3);
            put_text(&mut data, site.id.as_str())?;
            put_int8(&mut data, at_us);
            put_int8(&mut data, void);
        }
        if data.len() >= COPY_SEND {
            copy.send(data.as_slice()).await?;
            data.clear();
        }
    }
    data.put_i16(COPY_END);
    copy.send(data.as_slice()).await?;
    copy.finish().await?;
    Ok(())
}

/// A `bigint` field of a binary `COPY` row.
fn put_int8(data: &mut Vec<u8>, value: i64) {
    data.put_i32(8);
    data.put_i64(value);
}

/// A `text` field of a binary `COPY` row.
fn put_text(data: &mut Vec<u8>, text: &str) -> StoreResult<()> {
    let len = i32::try_from(text.len())
        .map_err(|_| StoreError::Database(format!("a text of {} bytes", text.len()).into()))?;
    data.put_i32(len);
    data.put_slice(text.as_bytes());
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::{put_int8, put_text};

    #[test]
    fn a_copy_field_is_its_length_then_its_bytes_big_endian() {
        let mut data = Vec::new();
        put_int8(&mut data, 258);
        put_text(&mut data, "C1").unwrap();
        assert_eq!(
            data,
            [
                &[0, 0, 0, 8, 0, 0, 0, 0, 0, 0, 1, 2][..],
                &[0, 0, 0, 2, b'C', b'1']
            ]
            .concat()
        );
    }
}
