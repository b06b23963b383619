//! An import's volumes on SQLite (issue 30): bound as values, many rows a
//! statement, with `?` placeholders, which SQLite numbers as it reads them (a
//! `$N` it looks up by name among those before it). The JSON rows the shared
//! statement binds cost SQLite a parse of each chunk and six `->>` a volume: a
//! third of a year's volumes.

use sqlx::{AssertSqlSafe, SqliteConnection};

use crate::store::StoreResult;

/// Volumes a statement: 7,000 values bound (SQLite takes 32,766).
const VOLUMES_PER_INSERT: usize = 1_000;

/// A volume as `reading_volumes` holds it: its reading's id, its position in
/// the reading, its chamber, its volume, its reading's `taken_at_us` and void.
pub type VolumeRow<'a> = (i64, usize, &'a str, f64, i64, i64);

/// Inserts `volumes` of readings of the site `site_id`.
pub(in crate::store) async fn insert_volumes(
    conn: &mut SqliteConnection,
    site_id: &str,
    volumes: &[VolumeRow<'_>],
) -> StoreResult<()> {
    for part in volumes.chunks(VOLUMES_PER_INSERT) {
        // The same text for every full chunk: prepared once a connection.
        let mut text = String::from(
            "INSERT INTO reading_volumes
                 (reading_id, position, chamber_id, excavated_m3, site_id, taken_at_us, void)
             VALUES ",
        );
        for i in 0..part.len() {
            text.push_str(if i == 0 { "" } else { ", " });
            text.push_str("(?, ?, ?, ?, ?, ?, ?)");
        }
        let mut insert = sqlx::query(AssertSqlSafe(text));
        for &(reading_id, position, chamber_id, excavated_m3, at_us, void) in part {
            insert = insert
                .bind(reading_id)
                .bind(position as i64)
                .bind(chamber_id)
                .bind(excavated_m3)
                .bind(site_id)
                .bind(at_us)
                .bind(void);
        }
        insert.execute(&mut *conn).await?;
    }
    Ok(())
}
