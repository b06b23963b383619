//! The statements of both backends, written once (`tables/`): `$N` placeholders,
//! which SQLite reads too; values bound as any type both drivers encode; rows read
//! as any type both decode. A backend hands its connection over as a [`Conn`], and
//! the few words its SQL says otherwise are [`Dialect`] pieces, each given as both
//! backends say it.

mod bounds;
mod dialect;

use std::borrow::Cow;
use std::fmt::Write as _;

use sqlx::AssertSqlSafe;
#[cfg(feature = "postgres")]
use sqlx::postgres::{PgArguments, PgConnection};
#[cfg(feature = "sqlite")]
use sqlx::sqlite::{SqliteArguments, SqliteConnection};

pub use bounds::{Arg, Row};
pub use dialect::{Dialect, Elements};

#[cfg(feature = "postgres")]
use super::postgres::batch::Batch;
use super::{Effects, StoreError, StoreResult};

/// A connection of either backend, for one statement; a PostgreSQL write
/// transaction's with what it sends together (`store::batch`).
pub enum Conn<'c> {
    #[cfg(feature = "sqlite")]
    Sqlite(&'c mut SqliteConnection),
    #[cfg(feature = "postgres")]
    Postgres(&'c mut PgConnection, Option<&'c mut Batch>),
}

impl Conn<'_> {
    fn is_postgres(&self) -> bool {
        #[cfg(feature = "postgres")]
        return matches!(self, Conn::Postgres(..));
        #[cfg(not(feature = "postgres"))]
        false
    }
}

/// What a backend's session gives the shared statements: its connection.
pub trait Sql: Send {
    fn conn(&mut self) -> Conn<'_>;
}

/// What a backend's write transaction gives besides: what it changed so far (for
/// its commit to answer), and the word to other processes at the commit.
#[async_trait::async_trait]
pub trait SqlWrite: Sql {
    fn effects(&mut self) -> &mut Effects;

    /// Tells the other processes serving the database, at the commit, that
    /// `what` changed (`site <id>` or `tokens`); a SQLite file is served by one
    /// process, which knows its own writes.
    async fn notify(&mut self, what: &str) -> StoreResult<()>;

    /// The channel and payload of `notify(what)`, for a statement to send itself
    /// (`pg_notify`), at no round trip of its own; `None` where nobody listens.
    fn notice(&self, what: &str) -> Option<(&'static str, String)>;
}

/// A piece of a statement: the same on both backends, or not.
enum Piece {
    Both(&'static str),
    Dialect(Dialect),
    Placeholder(usize),
}

/// A statement with its values, made of literals only (so it is safe to run).
pub struct Query<'q> {
    pieces: Vec<Piece>,
    args: Vec<Box<dyn Arg<'q> + 'q>>,
    /// Kept prepared on the connection, its plan made once for any values.
    prepared: bool,
}

/// A statement of `text`, its values bound in the order of their `$N`.
pub fn sql<'q>(text: &'static str) -> Query<'q> {
    Query {
        pieces: vec![Piece::Both(text)],
        args: Vec::new(),
        prepared: true,
    }
}

impl<'q> Query<'q> {
    /// Binds the value of the next `$N` written in the statement's text.
    pub fn bind(mut self, value: impl Arg<'q> + 'q) -> Self {
        self.args.push(Box::new(value));
        self
    }

    /// Plans it for its values at every run, not once for any: where a bound
    /// value decides the plan, as a page's `LIMIT` does on PostgreSQL (a generic
    /// plan sorted the rest of the site's readings for each page of an export, so
    /// a year's export cost the square of its pages).
    pub fn planned_for_its_values(&mut self) -> &mut Self {
        self.prepared = false;
        self
    }

    /// Appends literal SQL: a statement built of the conditions a filter has.
    pub fn push(&mut self, text: &'static str) -> &mut Self {
        self.pieces.push(Piece::Both(text));
        self
    }

    /// Appends what the backends say differently.
    pub fn push_dialect(&mut self, piece: Dialect) -> &mut Self {
        self.pieces.push(Piece::Dialect(piece));
        self
    }

    /// Appends the rows (`key`, `value`) of the JSON array `json`, bound: a list
    /// that is one value on either backend.
    pub fn push_json_rows(&mut self, elements: Elements, json: String) -> &mut Self {
        self.push_dialect(elements.start())
            .push_bind(json)
            .push_dialect(elements.end())
    }

    /// Appends the rows of the JSON array held as text in `column`.
    pub fn push_json_rows_of(&mut self, elements: Elements, column: &'static str) -> &mut Self {
        self.push_dialect(elements.start())
            .push(column)
            .push_dialect(elements.end())
    }

    /// Appends the placeholder of `value`, bound after those before it.
    pub fn push_bind(&mut self, value: impl Arg<'q> + 'q) -> &mut Self {
        self.args.push(Box::new(value));
        self.pieces.push(Piece::Placeholder(self.args.len()));
        self
    }

    /// The statement's text on `conn`'s backend.
    fn text(&self, conn: &Conn<'_>) -> AssertSqlSafe<Cow<'static, str>> {
        AssertSqlSafe(self.text_of(conn.is_postgres()))
    }

    /// The statement's text on PostgreSQL (`postgres`) or SQLite.
    fn text_of(&self, postgres: bool) -> Cow<'static, str> {
        if let [Piece::Both(text)] = self.pieces[..] {
            return Cow::Borrowed(text);
        }
        let mut text = String::new();
        for piece in &self.pieces {
            match (piece, postgres) {
                (Piece::Both(t), _) => text.push_str(t),
                (Piece::Dialect(d), false) => text.push_str(d.sqlite),
                (Piece::Dialect(d), true) => text.push_str(d.postgres),
                (Piece::Placeholder(n), _) => {
                    let _ = write!(text, "${n}");
                }
            }
        }
        // Made of the literals of this crate and placeholders only.
        Cow::Owned(text)
    }

    #[cfg(feature = "sqlite")]
    fn sqlite_args(&self) -> StoreResult<SqliteArguments> {
        let mut args = SqliteArguments::default();
        for arg in &self.args {
            arg.add_sqlite(&mut args).map_err(StoreError::Database)?;
        }
        Ok(args)
    }

    #[cfg(feature = "postgres")]
    fn postgres_args(&self) -> StoreResult<PgArguments> {
        let mut args = PgArguments::default();
        self.add_postgres(&mut args)?;
        Ok(args)
    }

    #[cfg(feature = "postgres")]
    fn add_postgres(&self, args: &mut PgArguments) -> StoreResult<()> {
        for arg in &self.args {
            arg.add_postgres(args).map_err(StoreError::Database)?;
        }
        Ok(())
    }

    /// What a read is known by among those gathered: its text and values.
    #[cfg(feature = "postgres")]
    fn key(&self, text: &str) -> String {
        let mut key = text.to_string();
        for arg in &self.args {
            arg.key(&mut key);
        }
        key
    }

    /// A statement on a PostgreSQL write transaction: a read is noted and
    /// answered with no rows while reads are gathered (a write is not made then),
    /// else answered with its rows if it was read ahead, after the writes held
    /// are sent; `None`: to be asked.
    #[cfg(feature = "postgres")]
    async fn in_batch<R: Row>(
        &self,
        text: &str,
        conn: &mut PgConnection,
        batch: &mut Batch,
    ) -> StoreResult<Option<Vec<R>>> {
        // A statement that writes (`INSERT … RETURNING`) is not gathered, and
        // what was read ahead may be stale after it.
        let reads = text.trim_start().starts_with("SELECT");
        if batch.gathering() {
            if reads {
                let key = self.key(text);
                batch.add_read(key, text, self.args.len(), |args| self.add_postgres(args))?;
            }
            return Ok(Some(Vec::new()));
        }
        batch.send_held(conn).await?;
        if !reads {
            batch.forget_answers();
            return Ok(None);
        }
        Ok(batch.answer_to(|| self.key(text)))
    }

    /// Noted while reads are gathered (no rows, `Some`); else its rows if it was
    /// read ahead, never asked now (`None`).
    pub async fn ahead<R: Row>(self, conn: Conn<'_>) -> StoreResult<Option<Vec<R>>> {
        match conn {
            #[cfg(feature = "postgres")]
            Conn::Postgres(c, Some(batch)) => self.in_batch(&self.text_of(true), c, batch).await,
            _ => Ok(None),
        }
    }

    /// Runs a write now, or on PostgreSQL's write transaction holds it to be
    /// sent with the next statement (an INSERT, UPDATE or DELETE only; its
    /// count of rows is not known then, and an error is the next statement's).
    pub async fn later(self, conn: Conn<'_>) -> StoreResult<()> {
        match conn {
            #[cfg(feature = "postgres")]
            Conn::Postgres(_, Some(batch)) => {
                let text = self.text_of(true);
                batch.hold(&text, self.args.len(), self.prepared, |args| {
                    self.add_postgres(args)
                })
            }
            conn => self.execute(conn).await.map(|_| ()),
        }
    }

    /// Runs it; answers the rows it changed.
    pub async fn execute(self, conn: Conn<'_>) -> StoreResult<u64> {
        let text = self.text(&conn);
        Ok(match conn {
            #[cfg(feature = "sqlite")]
            Conn::Sqlite(c) => sqlx::query_with(text, self.sqlite_args()?)
                .persistent(self.prepared)
                .execute(c)
                .await?
                .rows_affected(),
            #[cfg(feature = "postgres")]
            Conn::Postgres(c, batch) => {
                if let Some(batch) = batch {
                    batch.before_write(c).await?;
                }
                sqlx::query_with(text, self.postgres_args()?)
                    .persistent(self.prepared)
                    .execute(c)
                    .await?
                    .rows_affected()
            }
        })
    }

    pub async fn fetch_all<R: Row>(self, conn: Conn<'_>) -> StoreResult<Vec<R>> {
        let text = self.text(&conn);
        Ok(match conn {
            #[cfg(feature = "sqlite")]
            Conn::Sqlite(c) => {
                sqlx::query_as_with(text, self.sqlite_args()?)
                    .persistent(self.prepared)
                    .fetch_all(c)
                    .await?
            }
            #[cfg(feature = "postgres")]
            Conn::Postgres(c, batch) => {
                if let Some(batch) = batch
                    && let Some(rows) = self.in_batch(&text.0, c, batch).await?
                {
                    return Ok(rows);
                }
                sqlx::query_as_with(text, self.postgres_args()?)
                    .persistent(self.prepared)
                    .fetch_all(c)
                    .await?
            }
        })
    }

    pub async fn fetch_optional<R: Row>(self, conn: Conn<'_>) -> StoreResult<Option<R>> {
        let text = self.text(&conn);
        Ok(match conn {
            #[cfg(feature = "sqlite")]
            Conn::Sqlite(c) => {
                sqlx::query_as_with(text, self.sqlite_args()?)
                    .persistent(self.prepared)
                    .fetch_optional(c)
                    .await?
            }
            #[cfg(feature = "postgres")]
            Conn::Postgres(c, batch) => {
                if let Some(batch) = batch
                    && let Some(rows) = self.in_batch(&text.0, c, batch).await?
                {
                    return Ok(rows.into_iter().next());
                }
                sqlx::query_as_with(text, self.postgres_args()?)
                    .persistent(self.prepared)
                    .fetch_optional(c)
                    .await?
            }
        })
    }

    pub async fn fetch_one<R: Row>(self, conn: Conn<'_>) -> StoreResult<R> {
        self.fetch_optional(conn)
            .await?
            .ok_or_else(|| StoreError::Database(Box::new(sqlx::Error::RowNotFound)))
    }

    /// The one column of the one row it answers.
    pub async fn scalar<T>(self, conn: Conn<'_>) -> StoreResult<T>
    where
        (T,): Row,
    {
        Ok(self.fetch_one::<(T,)>(conn).await?.0)
    }

    /// The one column of each row it answers.
    pub async fn scalars<T>(self, conn: Conn<'_>) -> StoreResult<Vec<T>>
    where
        (T,): Row,
    {
        let rows = self.fetch_all::<(T,)>(conn).await?;
        Ok(rows.into_iter().map(|(t,)| t).collect())
    }

    /// The one column of the row it answers, if any.
    pub async fn optional_scalar<T>(self, conn: Conn<'_>) -> StoreResult<Option<T>>
    where
        (T,): Row,
    {
        Ok(self.fetch_optional::<(T,)>(conn).await?.map(|(t,)| t))
    }
}
