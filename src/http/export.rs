//! Answers of any length (readings as JSON or CSV, the audit trail) streamed from
//! pages read one after another, so that the server holds one page, whatever the
//! history. A page that cannot be read ends the body early: the client sees a
//! broken answer, never a short one that looks whole.

use std::future::Future;

use axum::body::{Body, Bytes};
use futures_util::{StreamExt, stream};

use super::error::AppError;
use crate::service::{PAGE, ServiceResult};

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

enum Step {
    Head,
    Rows {
        cursor: Option<i64>,
        remaining: u64,
        first: bool,
    },
    Done,
}

/// The body of `first` (the first page, read by the handler so that its errors
/// are answers) and the pages `fetch` (from a cursor, at most so many rows)
/// reads after it, `limit` rows at most in all (every row when `None`).
pub fn paged<T, F, Fut>(first: Vec<T>, limit: Option<u32>, encoding: Encoding<T>, fetch: F) -> Body
where
    T: Send + 'static,
    F: Fn(Option<i64>, u32) -> Fut + Send + Sync + 'static,
    Fut: Future<Output = ServiceResult<Vec<T>>> + Send + 'static,
{
    let remaining = limit.map_or(u64::MAX, u64::from);
    let state = (Step::Head, Some(first), encoding, fetch);
    let chunks = stream::unfold(
        state,
        move |(step, mut pending, encoding, fetch)| async move {
            let (chunk, next) = match step {
                Step::Head => (
                    Ok(encoding.head.clone()),
                    Step::Rows {
                        cursor: None,
                        remaining,
                        first: true,
                    },
                ),
                Step::Rows {
                    cursor,
                    remaining,
                    first,
                } => {
                    let want = remaining.min(u64::from(PAGE)) as u32;
                    let page = match pending.take() {
                        Some(page) => Ok(page),
                        None if want == 0 => Ok(Vec::new()),
                        None => fetch(cursor, want).await.map_err(AppError::from),
                    };
                    match page.and_then(|page| Ok(((encoding.rows)(&page, first)?, page))) {
                        Err(e) => (Err(e), Step::Done),
                        Ok((mut bytes, page)) => {
                            let left = remaining.saturating_sub(page.len() as u64);
                            match page.last() {
                                Some(last) if page.len() as u32 >= want && left > 0 => (
                                    Ok(bytes),
                                    Step::Rows {
                                        cursor: Some((encoding.cursor)(last)),
                                        remaining: left,
                                        first: false,
                                    },
                                ),
                                _ => {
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
            Some((chunk, (next, pending, encoding, fetch)))
        },
    );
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
