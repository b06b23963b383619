//! Answers of any length (readings as JSON or CSV, the audit trail) streamed from
//! pages read one after another, each read while the one before is sent, so that
//! the server holds two pages, whatever the history. A page that cannot be read
//! ends the body early: the client sees a broken answer, never a short one that
//! looks whole.

use std::future::Future;

use axum::body::{Body, Bytes};
use futures_util::{StreamExt, stream};
use tokio::task::JoinHandle;

use super::error::AppError;
use caisson_service::{PAGE, ServiceResult};

/// A page's rows as bytes, `first` when they are the first of the body.
pub type Rows<T> = Box<dyn Fn(&[T], bool) -> Result<Vec<u8>, AppError> + Send + Sync>;

/// How a page's rows become bytes of the body.
pub struct Encoding<T> {
    /// Before the first row (`[`, a CSV header).
    pub head: Vec<u8>,
    /// After the last row (`]`).
    pub tail: Vec<u8>,
    pub rows: Rows<T>,
    /// The cursor a row leaves for the next page.
    pub cursor: fn(&T) -> i64,
}

/// The next page read on a task of its own while the one before is encoded and
/// sent, so that the database and the encoding work at once (an export took their
/// sum); stopped when the body is dropped (the client gone).
struct ReadAhead<T>(JoinHandle<ServiceResult<Vec<T>>>);

impl<T> ReadAhead<T> {
    async fn page(mut self) -> Result<Vec<T>, AppError> {
        let read = (&mut self.0).await.map_err(anyhow::Error::from)?;
        Ok(read?)
    }
}

impl<T> Drop for ReadAhead<T> {
    fn drop(&mut self) {
        self.0.abort();
    }
}

/// Where the next page comes from: the first, read by the handler; then each
/// read ahead.
enum Next<T> {
    Read(Vec<T>),
    Ahead(ReadAhead<T>),
}

enum Step<T> {
    /// Before the head, with the first page.
    Head(Vec<T>),
    Rows {
        next: Next<T>,
        remaining: u64,
        first: bool,
    },
    Done,
}

/// The body of `first` (the first page, read by the handler so that its errors
/// are answers) and the pages `fetch` (from a cursor, at most so many rows)
/// reads after it, `limit` rows at most in all (every row when `None`). The
/// server holds two pages at most: the one being sent and the next.
pub fn paged<T, F, Fut>(first: Vec<T>, limit: Option<u32>, encoding: Encoding<T>, fetch: F) -> Body
where
    T: Send + 'static,
    F: Fn(Option<i64>, u32) -> Fut + Send + Sync + 'static,
    Fut: Future<Output = ServiceResult<Vec<T>>> + Send + 'static,
{
    let remaining = limit.map_or(u64::MAX, u64::from);
    let state = (Step::Head(first), encoding, fetch);
    let chunks = stream::unfold(state, move |(step, encoding, fetch)| async move {
        let (chunk, next) = match step {
            Step::Head(first) => (
                Ok(encoding.head.clone()),
                Step::Rows {
                    next: Next::Read(first),
                    remaining,
                    first: true,
                },
            ),
            Step::Rows {
                next,
                remaining,
                first,
            } => {
                let want = remaining.min(u64::from(PAGE));
                let page = match next {
                    Next::Read(page) => Ok(page),
                    Next::Ahead(ahead) => ahead.page().await,
                };
                match page {
                    Err(e) => (Err(e), Step::Done),
                    Ok(page) => {
                        let left = remaining.saturating_sub(page.len() as u64);
                        let ahead = match page.last() {
                            Some(last) if page.len() as u64 >= want && left > 0 => {
                                let read = fetch(
                                    Some((encoding.cursor)(last)),
                                    left.min(u64::from(PAGE)) as u32,
                                );
                                Some(ReadAhead(tokio::spawn(read)))
                            }
                            _ => None,
                        };
                        match ((encoding.rows)(&page, first), ahead) {
                            (Err(e), _) => (Err(e), Step::Done),
                            (Ok(bytes), Some(ahead)) => (
                                Ok(bytes),
                                Step::Rows {
                                    next: Next::Ahead(ahead),
                                    remaining: left,
                                    first: false,
                                },
                            ),
                            (Ok(mut bytes), None) => {
                                bytes.extend_from_slice(&encoding.tail);
                                (Ok(bytes), Step::Done)
                            }
                        }
                    }
                }
            }
            Step::Done => return None,
        };
        let chunk = chunk.map(Bytes::from).map_err(|e| {
            tracing::warn!(error = %e, "an export ended early");
            std::io::Error::other(e.to_string())
        });
        Some((chunk, (next, encoding, fetch)))
    });
    // Layers above (compression) may poll again after the end.
    Body::from_stream(chunks.fuse())
}

/// Rows as the elements of one JSON array.
pub fn json_rows<T: serde::Serialize>(rows: &[T], first: bool) -> Result<Vec<u8>, AppError> {
    let mut out = Vec::new();
    for (i, row) in rows.iter().enumerate() {
        if i > 0 || !first {
            out.push(b',');
        }
        serde_json::to_writer(&mut out, row).map_err(anyhow::Error::from)?;
    }
    Ok(out)
}
