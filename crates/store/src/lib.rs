//! Persistence, and nothing else: each table has one module that writes it, rows
//! come back as domain types, and errors are the store's own.
//!
//! This is the seam a second backend plugs into. The service asks a `Backend` for
//! a site's lock, a read session or a write transaction, and speaks to them only
//! through the traits below, so it holds no SQL of any dialect. A write
//! transaction spans everything one site write stores (a reading, its prediction,
//! alert rows, events and their deliveries) and is rolled back when dropped
//! uncommitted. Two backends: the embedded SQLite file (`sqlite`), served by one
//! process, and PostgreSQL (`postgres`), which several processes may serve at once.

#[cfg(not(any(feature = "sqlite", feature = "postgres")))]
compile_error!("the store needs a backend: its `sqlite` feature, `postgres`, or both");

#[cfg(feature = "postgres")]
pub mod postgres;
mod process_locks;
mod read_ahead;
mod rows;
mod sql;
#[cfg(feature = "sqlite")]
pub mod sqlite;
mod tables;
mod unit;

pub use read_ahead::ReadAhead;
pub use unit::{Observer, Rehearsal, SiteTx, SiteWrite, Unloaded};

mod alarms;
mod backend;
mod copying;
mod deadline;
mod error;
mod health;
mod people;
mod record;
mod session;

pub use alarms::*;
pub use backend::*;
pub use copying::*;
pub use deadline::*;
pub use error::*;
pub use health::*;
pub use people::*;
pub use record::*;
pub use session::*;
