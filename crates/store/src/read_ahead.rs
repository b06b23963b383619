//! Reads gathered ahead, for a backend that can send them as one statement
//! (PostgreSQL's write transactions, `postgres::batch`); elsewhere each read goes
//! as it is asked.

use super::StoreResult;
#[cfg(feature = "postgres")]
use super::sql::Conn;
use super::sql::Sql;

/// Reads sent together ahead of their asking, where each statement is a round
/// trip (a PostgreSQL write transaction).
#[async_trait::async_trait]
pub trait ReadAhead: Send {
    /// Starts gathering the reads that follow: each is noted and answers no rows
    /// until [`ReadAhead::send_gathered`]. `false` where reads are not gathered:
    /// nothing changes, and reads made to be gathered would be made as they are.
    fn gather(&mut self) -> bool;
    /// Sends the reads gathered as one statement: each is answered from it when
    /// asked again (once, with the same values), until the next write.
    async fn send_gathered(&mut self) -> StoreResult<()>;
}

#[async_trait::async_trait]
impl<S: Sql> ReadAhead for S {
    fn gather(&mut self) -> bool {
        match self.conn() {
            #[cfg(feature = "postgres")]
            Conn::Postgres(_, Some(batch)) => {
                batch.gather();
                true
            }
            _ => false,
        }
    }

    async fn send_gathered(&mut self) -> StoreResult<()> {
        match self.conn() {
            #[cfg(feature = "postgres")]
            Conn::Postgres(conn, Some(batch)) => batch.send_gathered(conn).await,
            _ => Ok(()),
        }
    }
}
