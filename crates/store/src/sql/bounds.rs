//! What a value and a row must be for a statement of both backends: bound by
//! either driver, read by either, with a key for a read gathered ahead.

#[cfg(feature = "postgres")]
use std::fmt::Write as _;

use serde::de::DeserializeOwned;
use sqlx::error::BoxDynError;
#[cfg(feature = "postgres")]
use sqlx::postgres::{PgArguments, PgRow, Postgres};
#[cfg(feature = "sqlite")]
use sqlx::sqlite::{Sqlite, SqliteArguments, SqliteRow};
use sqlx::{Arguments as _, Encode, FromRow, Type};

/// A value either backend can bind, borrowed for `'q`.
pub trait Arg<'q>: Send + Sync {
    #[cfg(feature = "sqlite")]
    fn add_sqlite(&self, args: &mut SqliteArguments) -> Result<(), BoxDynError>;
    #[cfg(feature = "postgres")]
    fn add_postgres(&self, args: &mut PgArguments) -> Result<(), BoxDynError>;
    /// Writes the value as a read's key has it (`store::batch`).
    #[cfg(feature = "postgres")]
    fn key(&self, out: &mut String);
}

impl<'q, T> Arg<'q> for T
where
    T: on_sqlite::Binds<'q> + on_postgres::Binds<'q> + Send + Sync + std::fmt::Debug,
{
    #[cfg(feature = "sqlite")]
    fn add_sqlite(&self, args: &mut SqliteArguments) -> Result<(), BoxDynError> {
        args.add(self)
    }

    #[cfg(feature = "postgres")]
    fn add_postgres(&self, args: &mut PgArguments) -> Result<(), BoxDynError> {
        args.add(self)
    }

    #[cfg(feature = "postgres")]
    fn key(&self, out: &mut String) {
        let _ = write!(out, "\u{1f}{self:?}");
    }
}

/// A row either backend can read, and a read gathered ahead as JSON
/// (`store::batch`): its columns in order.
pub trait Row: on_sqlite::Reads + on_postgres::Reads + DeserializeOwned + Send + Unpin {}

impl<T> Row for T where T: on_sqlite::Reads + on_postgres::Reads + DeserializeOwned + Send + Unpin {}

/// What a value and a row must be for a driver (`$db`, its rows `$row`) when its
/// feature is built in, and nothing when it is not: `Arg` and `Row` ask it of each.
macro_rules! driver_bounds {
    ($module:ident, $feature:tt, $db:ident, $row:ident) => {
        mod $module {
            #[cfg(feature = $feature)]
            use super::{Encode, FromRow, Type, $db, $row};

            #[cfg(feature = $feature)]
            pub trait Binds<'q>: Encode<'q, $db> + Type<$db> {}
            #[cfg(feature = $feature)]
            impl<'q, T: Encode<'q, $db> + Type<$db>> Binds<'q> for T {}
            #[cfg(feature = $feature)]
            pub trait Reads: for<'r> FromRow<'r, $row> {}
            #[cfg(feature = $feature)]
            impl<T: for<'r> FromRow<'r, $row>> Reads for T {}

            #[cfg(not(feature = $feature))]
            pub trait Binds<'q> {}
            #[cfg(not(feature = $feature))]
            impl<T> Binds<'_> for T {}
            #[cfg(not(feature = $feature))]
            pub trait Reads {}
            #[cfg(not(feature = $feature))]
            impl<T> Reads for T {}
        }
    };
}

driver_bounds!(on_sqlite, "sqlite", Sqlite, SqliteRow);
driver_bounds!(on_postgres, "postgres", Postgres, PgRow);
