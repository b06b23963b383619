//! An import's readings and volumes on SQLite (issue 30): bound as values, many
//! rows a statement, with `?` placeholders, which SQLite numbers as it reads
//! them (a `$N` it looks up by name among those before it). The JSON rows the
//! shared statement binds cost SQLite a parse of each chunk and six `->>` a
//! volume: a third of a year's volumes.

use caisson_domain::site::SiteId;
use sqlx::{AssertSqlSafe, SqliteConnection};

use crate::StoreResult;
use crate::rows::NewRows;
use caisson_domain::reading::{NewReading, Void};
use caisson_domain::time::time_text;

/// Rows a statement: 16,000 and 7,000 values bound (SQLite takes 32,766).
const READINGS_PER_INSERT: usize = 1_000;
const VOLUMES_PER_INSERT: usize = 1_000;

/// `INSERT INTO {into} VALUES` with `rows` rows of `columns` placeholders: the
/// same text for every full chunk, prepared once a connection.
fn insert_of(into: &str, columns: usize, rows: usize) -> AssertSqlSafe<String> {
    let row = format!("({})", vec!["?"; columns].join(", "));
    AssertSqlSafe(format!(
        "INSERT INTO {into} VALUES {}",
        vec![row; rows].join(", ")
    ))
}

/// Inserts `rows` (each with its void, if void) as readings of `site`, and their
/// volumes; answers their ids in the order of `rows`.
pub(crate) async fn insert_readings(
    conn: &mut SqliteConnection,
    new: &NewRows<'_>,
) -> StoreResult<Vec<i64>> {
    let (site, received_at, recorded_by) = (new.site, &new.received_at, new.recorded_by);
    let mut ids = Vec::with_capacity(new.rows.len());
    for chunk in new.rows.chunks(READINGS_PER_INSERT) {
        let AssertSqlSafe(mut text) = insert_of(
            "readings (site_id, site_revision, client_id, taken_at, taken_at_us, received_at,
                       depth_m, tilt_ns_deg, tilt_ew_deg, note, recorded_by, void_at, void_by,
                       void_reason, void_user_id, void_user_name)",
            16,
            chunk.len(),
        );
        text.push_str(" RETURNING id");
        let mut insert = sqlx::query_scalar(AssertSqlSafe(text));
        for (r, void) in chunk {
            let user = void.and_then(|v| v.user.as_ref());
            insert = insert
                .bind(site.id.as_str())
                .bind(site.revision)
                .bind(r.client_id.as_deref())
                .bind(time_text(&r.taken_at))
                .bind(r.taken_at.timestamp_micros())
                .bind(received_at.as_str())
                .bind(r.depth_m)
                .bind(r.tilt_ns_deg)
                .bind(r.tilt_ew_deg)
                .bind(r.note.as_deref())
                .bind(recorded_by)
                .bind(void.map(|v| time_text(&v.at)))
                .bind(void.map(|v| v.by.as_str()))
                .bind(void.map(|v| v.reason.as_str()))
                .bind(user.map(|u| u.id.as_str()))
                .bind(user.map(|u| u.name.as_str()));
        }
        // SQLite numbers the rows as it inserts them, in their order; RETURNING's
        // own order is not promised.
        let mut chunk_ids: Vec<i64> = insert.fetch_all(&mut *conn).await?;
        chunk_ids.sort_unstable();
        insert_volumes(conn, &site.id, chunk, &chunk_ids).await?;
        ids.extend(chunk_ids);
    }
    Ok(ids)
}

/// The volumes of `rows`, stored as `ids`.
async fn insert_volumes(
    conn: &mut SqliteConnection,
    site_id: &SiteId,
    rows: &[(&NewReading, Option<&Void>)],
    ids: &[i64],
) -> StoreResult<()> {
    let volumes: Vec<(i64, usize, &str, f64, i64, i64)> = rows
        .iter()
        .zip(ids)
        .flat_map(|((r, void), &id)| {
            let (at_us, void) = (r.taken_at.timestamp_micros(), i64::from(void.is_some()));
            r.chambers.iter().enumerate().map(move |(position, c)| {
                (id, position, c.id.as_str(), c.excavated_m3, at_us, void)
            })
        })
        .collect();
    for part in volumes.chunks(VOLUMES_PER_INSERT) {
        let mut insert = sqlx::query(insert_of(
            "reading_volumes (reading_id, position, chamber_id, excavated_m3, site_id,
                              taken_at_us, void)",
            7,
            part.len(),
        ));
        for &(reading_id, position, chamber_id, excavated_m3, at_us, void) in part {
            insert = insert
                .bind(reading_id)
                .bind(position as i64)
                .bind(chamber_id)
                .bind(excavated_m3)
                .bind(site_id.as_str())
                .bind(at_us)
                .bind(void);
        }
        insert.execute(&mut *conn).await?;
    }
    Ok(())
}
