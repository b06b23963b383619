//! `caisson-watch copy` on PostgreSQL: tables read and written row by row, each
//! value as the cells both backends share (integers, reals, text, bytes).

use sqlx::{AssertSqlSafe, PgConnection, Row};

use super::PgStore;
use crate::{Cell, NOT_COPIED, StoreError, StoreResult, TABLES, Table};

impl PgStore {
    pub(super) async fn export_tables(&self) -> StoreResult<Vec<Table>> {
        let mut tx = self.pool.begin().await?;
        // Every table as of one moment, though others write meanwhile.
        sqlx::query("SET TRANSACTION ISOLATION LEVEL REPEATABLE READ, READ ONLY")
            .execute(&mut *tx)
            .await?;
        let present: Vec<String> = sqlx::query_scalar(
            "SELECT table_name::text FROM information_schema.tables
             WHERE table_schema = current_schema() AND table_type = 'BASE TABLE'
               AND table_name <> '_sqlx_migrations'",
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
        for table in tables {
            carriable(table)?;
        }
        let mut tx = self.pool.begin().await?;
        for table in tables {
            table.check_names()?;
            for row in &table.rows {
                // A NULL as a literal: a bound one would need its column's type.
                let mut n = 0;
                let values: Vec<String> = row
                    .iter()
                    .map(|cell| match cell {
                        Cell::Null => "NULL".to_string(),
                        _ => {
                            n += 1;
                            format!("${n}")
                        }
                    })
                    .collect();
                let sql = format!(
                    "INSERT INTO {} ({}) VALUES ({})",
                    table.name,
                    table.columns.join(", "),
                    values.join(", ")
                );
                let mut query = sqlx::query(AssertSqlSafe(sql));
                for cell in row {
                    query = match cell {
                        Cell::Null => query,
                        Cell::Int(v) => query.bind(*v),
                        Cell::Real(v) => query.bind(*v),
                        Cell::Text(v) => query.bind(v.as_str()),
                        Cell::Blob(v) => query.bind(v.as_slice()),
                    };
                }
                query.execute(&mut *tx).await?;
            }
            // The ids were copied, so new rows go on after the largest.
            let sql = format!(
                "SELECT setval(pg_get_serial_sequence('{0}', 'id'), GREATEST(MAX(id), 1),
                               MAX(id) IS NOT NULL)
                 FROM {0}",
                table.name
            );
            if has_identity(&mut tx, &table.name).await? {
                sqlx::query(AssertSqlSafe(sql)).execute(&mut *tx).await?;
            }
        }
        tx.commit().await?;
        Ok(())
    }
}

/// Refuses, naming its table, row and column, a text that PostgreSQL cannot
/// store: one holding NUL (an SQLite file written before the service refused
/// control characters may have one).
fn carriable(table: &Table) -> StoreResult<()> {
    let id_column = table.columns.iter().position(|c| c == "id");
    for (i, row) in table.rows.iter().enumerate() {
        for (column, cell) in table.columns.iter().zip(row) {
            if let Cell::Text(text) = cell
                && text.contains('\0')
            {
                let id = id_column
                    .and_then(|c| match &row[c] {
                        Cell::Int(id) => Some(format!(" (id {id})")),
                        Cell::Text(id) => Some(format!(" (id {id:?})")),
                        _ => None,
                    })
                    .unwrap_or_default();
                return Err(StoreError::Unstorable(format!(
                    "table {}, row {}{id}, column {column}: the text holds a NUL character, \
                     which PostgreSQL cannot store; correct it in the source first",
                    table.name,
                    i + 1
                )));
            }
        }
    }
    Ok(())
}

async fn has_identity(conn: &mut PgConnection, table: &str) -> StoreResult<bool> {
    Ok(sqlx::query_scalar(
        "SELECT EXISTS (SELECT 1 FROM information_schema.columns
                        WHERE table_schema = current_schema() AND table_name = $1
                          AND column_name = 'id' AND is_identity = 'YES')",
    )
    .bind(table)
    .fetch_one(conn)
    .await?)
}

async fn export_table(conn: &mut PgConnection, name: &str) -> StoreResult<Table> {
    let columns: Vec<(String, String)> = sqlx::query_as(
        "SELECT column_name::text, data_type::text FROM information_schema.columns
         WHERE table_schema = current_schema() AND table_name = $1 ORDER BY ordinal_position",
    )
    .bind(name)
    .fetch_all(&mut *conn)
    .await?;
    let names: Vec<String> = columns.iter().map(|(c, _)| c.clone()).collect();
    // The names are the catalog's, of a table in `TABLES`; in the order of its key.
    let sql = format!("SELECT {} FROM {name} ORDER BY 1", names.join(", "));
    let rows = sqlx::query(AssertSqlSafe(sql))
        .fetch_all(&mut *conn)
        .await?;
    let rows = rows
        .iter()
        .map(|row| {
            columns
                .iter()
                .enumerate()
                .map(|(i, (_, data_type))| cell(row, i, data_type))
                .collect()
        })
        .collect::<StoreResult<_>>()?;
    Ok(Table {
        name: name.to_string(),
        columns: names,
        rows,
    })
}

fn cell(row: &sqlx::postgres::PgRow, i: usize, data_type: &str) -> StoreResult<Cell> {
    Ok(match data_type {
        "bigint" => row.try_get::<Option<i64>, _>(i)?.map(Cell::Int),
        "integer" => row
            .try_get::<Option<i32>, _>(i)?
            .map(|v| Cell::Int(v.into())),
        "double precision" => row.try_get::<Option<f64>, _>(i)?.map(Cell::Real),
        "text" => row.try_get::<Option<String>, _>(i)?.map(Cell::Text),
        "bytea" => row.try_get::<Option<Vec<u8>>, _>(i)?.map(Cell::Blob),
        other => return Err(StoreError::Corrupt(format!("a value of type {other}"))),
    }
    .unwrap_or(Cell::Null))
}
