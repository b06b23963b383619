//! `caisson-watch copy` on SQLite: tables read and written row by row, each value
//! in its storage class.

use sqlx::{AssertSqlSafe, Row, SqliteConnection, TypeInfo, ValueRef};

use super::{SqliteStore, begin_write};
use crate::{Cell, NOT_COPIED, StoreError, StoreResult, TABLES, Table};

impl SqliteStore {
    pub(super) async fn export_tables(&self) -> StoreResult<Vec<Table>> {
        let mut tx = self.pool.begin().await?;
        let present: Vec<String> = sqlx::query_scalar(
            "SELECT name FROM sqlite_master WHERE type = 'table' \
             AND name NOT LIKE 'sqlite_%' AND name <> '_sqlx_migrations'",
        )
        .fetch_all(&mut *tx)
        .await?;
        if let Some(unknown) = present
            .iter()
            .find(|t| !TABLES.contains(&t.as_str()) && !NOT_COPIED.contains(&t.as_str()))
        {
            return Err(StoreError::Corrupt(format!(
                "table {unknown} is not one the copy knows"
            )));
        }
        let mut tables = Vec::with_capacity(TABLES.len());
        for name in TABLES {
            tables.push(export_table(&mut tx, name).await?);
        }
        tx.commit().await?;
        Ok(tables)
    }

    pub(super) async fn import_tables(&self, tables: &[Table]) -> StoreResult<()> {
        let mut tx = begin_write(&self.pool, &self.health).await?;
        for table in tables {
            table.check_names()?;
            let sql = format!(
                "INSERT INTO {} ({}) VALUES ({})",
                table.name,
                table.columns.join(", "),
                vec!["?"; table.columns.len()].join(", ")
            );
            for row in &table.rows {
                let mut query = sqlx::query(AssertSqlSafe(sql.as_str()));
                for cell in row {
                    query = match cell {
                        Cell::Null => query.bind(None::<i64>),
                        Cell::Int(v) => query.bind(*v),
                        Cell::Real(v) => query.bind(*v),
                        Cell::Text(v) => query.bind(v.as_str()),
                        Cell::Blob(v) => query.bind(v.as_slice()),
                    };
                }
                query.execute(&mut *tx.tx).await?;
            }
        }
        tx.tx.commit().await?;
        Ok(())
    }
}

async fn export_table(conn: &mut SqliteConnection, name: &str) -> StoreResult<Table> {
    let columns: Vec<String> =
        sqlx::query_scalar("SELECT name FROM pragma_table_info(?) ORDER BY cid")
            .bind(name)
            .fetch_all(&mut *conn)
            .await?;
    let sql = format!("SELECT {} FROM {name} ORDER BY rowid", columns.join(", "));
    // The names are the catalog's, of a table in `TABLES`.
    let rows = sqlx::query(AssertSqlSafe(sql))
        .fetch_all(&mut *conn)
        .await?;
    let rows = rows
        .iter()
        .map(|row| (0..columns.len()).map(|i| cell(row, i)).collect())
        .collect::<StoreResult<_>>()?;
    Ok(Table {
        name: name.to_string(),
        columns,
        rows,
    })
}

fn cell(row: &sqlx::sqlite::SqliteRow, i: usize) -> StoreResult<Cell> {
    let raw = row.try_get_raw(i)?;
    if raw.is_null() {
        return Ok(Cell::Null);
    }
    let class = raw.type_info().name().to_string();
    Ok(match class.as_str() {
        "INTEGER" => Cell::Int(row.try_get(i)?),
        "REAL" => Cell::Real(row.try_get(i)?),
        "TEXT" => Cell::Text(row.try_get(i)?),
        "BLOB" => Cell::Blob(row.try_get(i)?),
        other => return Err(StoreError::Corrupt(format!("a value of type {other}"))),
    })
}
