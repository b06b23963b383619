//! An import's readings and volumes on PostgreSQL, in a few round trips
//! whatever its size (issue 36): the readings as arrays bound in binary
//! (`UNNEST`), [`READINGS_PER_INSERT`] a statement, and every volume of the
//! import in one `COPY`, streamed as it is written. The JSON rows the shared
//! statement binds cost PostgreSQL a parse of each row's text and six `->>`
//! a volume (most of a year's import). An import's audit entries likewise, as
//! arrays, with the user behind each importer found once, not once an entry.

use std::fmt::Write as _;

use sqlx::PgConnection;

use crate::StoreResult;
use crate::rows::NewRows;
use caisson_domain::audit::AuditEntry;
use caisson_domain::reading::{NewReading, Void};
use caisson_domain::site::{Site, SiteId};
use caisson_domain::time::time_text;

/// Readings a statement: ten arrays of them bound, their ids answered.
const READINGS_PER_INSERT: usize = 10_000;
/// Bytes of `COPY` text sent at a time (about 20,000 volumes).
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
    let site_id = copy_text(site.id.as_str());
    let mut copy = conn
        .copy_in_raw(
            "COPY reading_volumes
                 (reading_id, position, chamber_id, excavated_m3, site_id, taken_at_us, void)
             FROM STDIN",
        )
        .await?;
    let mut text = String::with_capacity(COPY_SEND + 4096);
    for ((r, void), id) in rows.iter().zip(ids) {
        let (at_us, void) = (r.taken_at.timestamp_micros(), i64::from(void.is_some()));
        for (position, c) in r.chambers.iter().enumerate() {
            // A float's `Display` is the shortest text that reads back as it.
            let _ = writeln!(
                text,
                "{id}\t{position}\t{}\t{}\t{site_id}\t{at_us}\t{void}",
                copy_text(&c.id),
                c.excavated_m3
            );
        }
        if text.len() >= COPY_SEND {
            copy.send(text.as_bytes()).await?;
            text.clear();
        }
    }
    if !text.is_empty() {
        copy.send(text.as_bytes()).await?;
    }
    copy.finish().await?;
    Ok(())
}

/// `text` as a value of `COPY`'s text format: its backslashes, tabs and line
/// ends escaped.
fn copy_text(text: &str) -> std::borrow::Cow<'_, str> {
    if !text.contains(['\\', '\t', '\n', '\r']) {
        return text.into();
    }
    text.replace('\\', "\\\\")
        .replace('\t', "\\t")
        .replace('\n', "\\n")
        .replace('\r', "\\r")
        .into()
}

#[cfg(test)]
mod tests {
    use super::copy_text;

    #[test]
    fn a_copy_value_escapes_what_would_end_it() {
        assert_eq!(copy_text("C1"), "C1");
        assert_eq!(copy_text("a\\b\tc\nd\re"), "a\\\\b\\tc\\nd\\re");
    }
}
