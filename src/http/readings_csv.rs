//! Readings as CSV, both ways (API.md, "Readings that can be corrected"): the
//! export a spreadsheet opens safely, and the import of the same format.

use std::collections::BTreeMap;
use std::io::Read;

use axum::body::{Body, Bytes};
use axum::http::StatusCode;
use chrono::DateTime;
use futures_util::StreamExt;
use tokio::sync::mpsc;

use super::error::AppError;
use crate::domain::reading::{ChamberVolume, ImportRow, NewReading, Reading};
use crate::domain::time::time_text;

const CHAMBER_SUFFIX: &str = "_excavated_m3";
/// Written by the export and read by no one: a new site numbers and stamps its own.
const EXPORT_ONLY: [&str; 4] = ["id", "received_at", "site_revision", "recorded_by"];

/// A spreadsheet runs a cell that begins with these as a formula (CSV injection):
/// such a text cell is written with a leading `'`, which spreadsheets hide.
const FORMULA_STARTS: [char; 6] = ['=', '+', '-', '@', '\t', '\r'];

fn escaped(text: &str) -> String {
    if text.starts_with(FORMULA_STARTS) {
        format!("'{text}")
    } else {
        text.to_string()
    }
}

fn unescaped(cell: &str) -> &str {
    match cell.strip_prefix('\'') {
        Some(rest) if rest.starts_with(FORMULA_STARTS) => rest,
        _ => cell,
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

/// Where each column of the export's header is.
struct Columns {
    by_name: BTreeMap<String, usize>,
    /// Chamber id and column, in the header's order.
    chambers: Vec<(String, usize)>,
}

impl Columns {
    fn of(header: &csv::StringRecord) -> Result<Self, AppError> {
        let known = [
            "taken_at",
            "depth_m",
            "tilt_ns_deg",
            "tilt_ew_deg",
            "client_id",
            "note",
            "void_reason",
        ];
        let mut by_name = BTreeMap::new();
        let mut chambers = Vec::new();
        for (i, name) in header.iter().enumerate() {
            let name = name.trim();
            if let Some(chamber) = name.strip_suffix(CHAMBER_SUFFIX) {
                chambers.push((chamber.to_string(), i));
            } else if !known.contains(&name) && !EXPORT_ONLY.contains(&name) {
                return Err(AppError::invalid(
                    "row 1",
                    format!("unknown column {name:?}; the export's header is expected"),
                ));
            }
            if by_name.insert(name.to_string(), i).is_some() {
                return Err(AppError::invalid(
                    "row 1",
                    format!("column {name:?} is given twice"),
                ));
            }
        }
        for needed in ["taken_at", "depth_m", "tilt_ns_deg", "tilt_ew_deg"] {
            if !by_name.contains_key(needed) {
                return Err(AppError::invalid(
                    "row 1",
                    format!("column {needed:?} is missing"),
                ));
            }
        }
        Ok(Self { by_name, chambers })
    }
}

/// One row's cells, by column name; names the cell at fault.
struct Cells<'a> {
    row: usize,
    record: &'a csv::StringRecord,
    columns: &'a Columns,
}

impl Cells<'_> {
    fn text(&self, column: &str) -> Option<&str> {
        let i = *self.columns.by_name.get(column)?;
        Some(unescaped(self.record.get(i)?)).filter(|t| !t.is_empty())
    }

    fn invalid(&self, column: &str, message: impl Into<String>) -> AppError {
        AppError::invalid(format!("row {}: {column}", self.row), message)
    }

    fn number_in(&self, column: &str, cell: &str) -> Result<f64, AppError> {
        cell.trim()
            .parse()
            .map_err(|_| self.invalid(column, format!("{cell:?} is not a number")))
    }

    fn number(&self, column: &str) -> Result<f64, AppError> {
        let cell = self
            .text(column)
            .ok_or_else(|| self.invalid(column, "a number is needed"))?;
        self.number_in(column, cell)
    }

    fn reading(&self) -> Result<ImportRow, AppError> {
        let taken_at = self
            .text("taken_at")
            .ok_or_else(|| self.invalid("taken_at", "a time is needed"))?;
        let taken_at = DateTime::parse_from_rfc3339(taken_at.trim()).map_err(|e| {
            self.invalid(
                "taken_at",
                format!("{taken_at:?} is not an RFC 3339 time: {e}"),
            )
        })?;
        let mut chambers = Vec::new();
        for (id, i) in &self.columns.chambers {
            let cell = self.record.get(*i).unwrap_or_default().trim();
            if !cell.is_empty() {
                let column = format!("{id}{CHAMBER_SUFFIX}");
                chambers.push(ChamberVolume {
                    id: id.clone(),
                    excavated_m3: self.number_in(&column, cell)?,
                });
            }
        }
        Ok(ImportRow {
            row: self.row,
            reading: NewReading {
                taken_at,
                depth_m: self.number("depth_m")?,
                tilt_ns_deg: self.number("tilt_ns_deg")?,
                tilt_ew_deg: self.number("tilt_ew_deg")?,
                chambers,
                client_id: self.text("client_id").map(String::from),
                note: self.text("note").map(String::from),
            },
            void_reason: self.text("void_reason").map(String::from),
        })
    }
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
        None => parsed,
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

/// The rows of a file in the export's format; a cell that cannot be read is a 422
/// naming it (`row 17: depth_m`), rows numbered as a spreadsheet does (header 1).
pub fn from_csv(body: impl Read) -> Result<Vec<ImportRow>, AppError> {
    let mut reader = csv::ReaderBuilder::new().flexible(false).from_reader(body);
    let header = reader
        .headers()
        .map_err(|e| AppError::invalid("row 1", format!("cannot be read: {e}")))?
        .clone();
    let columns = Columns::of(&header)?;
    let mut rows = Vec::new();
    for (i, record) in reader.records().enumerate() {
        let row = i + 2;
        let record = record
            .map_err(|e| AppError::invalid(format!("row {row}"), format!("cannot be read: {e}")))?;
        let cells = Cells {
            row,
            record: &record,
            columns: &columns,
        };
        rows.push(cells.reading()?);
    }
    Ok(rows)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_formula_cell_is_escaped_and_reads_back_as_it_was() {
        for text in ["=HYPERLINK(\"x\")", "+1", "-2", "@SUM(A1)", "\tx", "\rx"] {
            assert_eq!(escaped(text), format!("'{text}"));
            assert_eq!(unescaped(&escaped(text)), text);
        }
        assert_eq!(escaped("C3 pump down"), "C3 pump down");
        // A leading quote before anything else is the user's own.
        assert_eq!(unescaped("'quoted"), "'quoted");
    }
}
