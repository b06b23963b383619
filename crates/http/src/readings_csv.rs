//! Readings as CSV, both ways (API.md, "Readings that can be corrected"): the
//! export a spreadsheet opens safely, and the import of the same format.

use std::io::Read;

use axum::body::{Body, Bytes};
use axum::http::StatusCode;
use futures_util::StreamExt;
use tokio::sync::mpsc;

use super::error::AppError;
use caisson_domain::import::{CHAMBER_SUFFIX, FORMULA_STARTS, from_csv};
use caisson_domain::reading::{ImportRow, Reading};
use caisson_domain::time::time_text;

fn escaped(text: &str) -> String {
    if text.starts_with(FORMULA_STARTS) {
        format!("'{text}")
    } else {
        text.to_string()
    }
}

/// The export's header: one `<chamber>_excavated_m3` column per chamber of
/// `chambers` (those of every revision of the site, the current config's first).
pub fn csv_header(chambers: &[String]) -> Result<Vec<u8>, AppError> {
    let mut header: Vec<String> = ["id", "taken_at", "depth_m", "tilt_ns_deg", "tilt_ew_deg"]
        .map(String::from)
        .to_vec();
    header.extend(chambers.iter().map(|c| format!("{c}{CHAMBER_SUFFIX}")));
    header.extend(
        [
            "client_id",
            "note",
            "received_at",
            "site_revision",
            "recorded_by",
            "void_reason",
        ]
        .map(String::from),
    );
    records([header])
}

/// Readings as rows under [`csv_header`], void ones with their reason (a
/// chamber's cell empty where the reading left it out).
pub fn csv_rows(chambers: &[String], readings: &[Reading]) -> Result<Vec<u8>, AppError> {
    records(readings.iter().map(|r| {
        let mut row = vec![
            r.id.to_string(),
            time_text(&r.taken_at),
            r.depth_m.to_string(),
            r.tilt_ns_deg.to_string(),
            r.tilt_ew_deg.to_string(),
        ];
        row.extend(chambers.iter().map(|id| {
            r.chambers
                .iter()
                .find(|c| c.id == *id)
                .map(|c| c.excavated_m3.to_string())
                .unwrap_or_default()
        }));
        let text = |t: Option<&str>| escaped(t.unwrap_or_default());
        row.extend([
            text(r.client_id.as_deref()),
            text(r.note.as_deref()),
            time_text(&r.received_at),
            r.site_revision.to_string(),
            text(Some(&r.recorded_by)),
            text(r.void.as_ref().map(|v| v.reason.as_str())),
        ]);
        row
    }))
}

fn records(rows: impl IntoIterator<Item = Vec<String>>) -> Result<Vec<u8>, AppError> {
    let mut w = csv::Writer::from_writer(Vec::new());
    for row in rows {
        w.write_record(&row).map_err(anyhow::Error::from)?;
    }
    w.into_inner()
        .map_err(|e| AppError::Internal(anyhow::anyhow!("{e}")))
}

/// Chunks of a body on their way to the parser.
const CHUNKS_IN_FLIGHT: usize = 16;

/// The rows of a CSV body of at most `limit` bytes, parsed as it arrives (on a
/// blocking thread fed chunk by chunk), so that a large import holds its rows
/// and not its text as well; a body over the limit is a 413.
pub async fn import_rows(body: Body, limit: usize) -> Result<Vec<ImportRow>, AppError> {
    let (chunks, arriving) = mpsc::channel::<Bytes>(CHUNKS_IN_FLIGHT);
    let parser = tokio::task::spawn_blocking(move || from_csv(Arriving::new(arriving)));
    let mut stream = body.into_data_stream();
    let mut read = 0;
    let mut refused = None;
    while let Some(chunk) = stream.next().await {
        let chunk = match chunk {
            Ok(chunk) => chunk,
            Err(e) => {
                refused = Some(AppError::Http {
                    status: StatusCode::BAD_REQUEST,
                    message: format!("the body could not be read: {e}"),
                });
                break;
            }
        };
        read += chunk.len();
        if read > limit {
            refused = Some(AppError::Http {
                status: StatusCode::PAYLOAD_TOO_LARGE,
                message: format!("a CSV import is at most {limit} bytes (--import-limit-bytes)"),
            });
            break;
        }
        // A parser gone has refused a row: its error is the answer.
        if chunks.send(chunk).await.is_err() {
            break;
        }
    }
    // The parser sees the end of the body, or of what was read of it.
    drop(chunks);
    let parsed = parser.await.map_err(anyhow::Error::from)?;
    match refused {
        Some(refused) => Err(refused),
        None => Ok(parsed?),
    }
}

/// The chunks of a body as a `Read`, blocking until each arrives.
struct Arriving {
    chunks: mpsc::Receiver<Bytes>,
    current: Bytes,
}

impl Arriving {
    fn new(chunks: mpsc::Receiver<Bytes>) -> Self {
        Self {
            chunks,
            current: Bytes::new(),
        }
    }
}

impl Read for Arriving {
    fn read(&mut self, buf: &mut [u8]) -> std::io::Result<usize> {
        while self.current.is_empty() {
            match self.chunks.blocking_recv() {
                Some(chunk) => self.current = chunk,
                None => return Ok(0),
            }
        }
        let n = buf.len().min(self.current.len());
        buf[..n].copy_from_slice(&self.current.split_to(n));
        Ok(n)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_formula_cell_is_escaped_and_reads_back_as_it_was() {
        for text in ["=HYPERLINK(\"x\")", "+1", "-2", "@SUM(A1)", "\tx", "\rx"] {
            assert_eq!(escaped(text), format!("'{text}"));
            assert_eq!(caisson_domain::import::unescaped(&escaped(text)), text);
        }
        assert_eq!(escaped("C3 pump down"), "C3 pump down");
        // A leading quote before anything else is the user's own.
        assert_eq!(caisson_domain::import::unescaped("'quoted"), "'quoted");
    }
}
