//! Files of readings as feeds and spreadsheets write them, read into import rows:
//! the CSV of the export (API.md, "Readings that can be corrected") and Campbell
//! Scientific's TOA5 (API.md, "Feeds"). A cell that cannot be read is refused
//! naming its row and column, as a spreadsheet numbers them.

use std::collections::BTreeMap;
use std::io::Read;

use chrono::{DateTime, FixedOffset, NaiveDateTime};

use super::reading::{ChamberVolume, ImportRow, NewReading};
use caisson_model::ValidationError;
use caisson_model::config::Toa5Mapping;

pub const CHAMBER_SUFFIX: &str = "_excavated_m3";
/// Written by the export and read by no one: a new site numbers and stamps its own.
const EXPORT_ONLY: [&str; 4] = ["id", "received_at", "site_revision", "recorded_by"];

/// A spreadsheet runs a cell that begins with these as a formula (CSV injection):
/// such a text cell is written with a leading `'`, which spreadsheets hide.
pub const FORMULA_STARTS: [char; 6] = ['=', '+', '-', '@', '\t', '\r'];

/// A cell as it was typed, without the `'` the export put before a formula's start.
pub fn unescaped(cell: &str) -> &str {
    match cell.strip_prefix('\'') {
        Some(rest) if rest.starts_with(FORMULA_STARTS) => rest,
        _ => cell,
    }
}

/// Where each column of the export's header is.
struct Columns {
    by_name: BTreeMap<String, usize>,
    /// Chamber id and column, in the header's order.
    chambers: Vec<(String, usize)>,
}

impl Columns {
    fn of(header: &csv::StringRecord) -> Result<Self, ValidationError> {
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
                return Err(ValidationError::new(
                    "row 1",
                    format!("unknown column {name:?}; the export's header is expected"),
                ));
            }
            if by_name.insert(name.to_string(), i).is_some() {
                return Err(ValidationError::new(
                    "row 1",
                    format!("column {name:?} is given twice"),
                ));
            }
        }
        for needed in ["taken_at", "depth_m", "tilt_ns_deg", "tilt_ew_deg"] {
            if !by_name.contains_key(needed) {
                return Err(ValidationError::new(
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

    fn invalid(&self, column: &str, message: impl Into<String>) -> ValidationError {
        ValidationError::new(format!("row {}: {column}", self.row), message)
    }

    fn number_in(&self, column: &str, cell: &str) -> Result<f64, ValidationError> {
        cell.trim()
            .parse()
            .map_err(|_| self.invalid(column, format!("{cell:?} is not a number")))
    }

    fn number(&self, column: &str) -> Result<f64, ValidationError> {
        let cell = self
            .text(column)
            .ok_or_else(|| self.invalid(column, "a number is needed"))?;
        self.number_in(column, cell)
    }

    fn reading(&self) -> Result<ImportRow, ValidationError> {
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
                // The column's name is made only for a refusal.
                let excavated_m3 = cell
                    .parse()
                    .or_else(|_| self.number_in(&format!("{id}{CHAMBER_SUFFIX}"), cell))?;
                chambers.push(ChamberVolume {
                    id: id.clone(),
                    excavated_m3,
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

/// The rows of a file in the export's format; a cell that cannot be read is a 422
/// naming it (`row 17: depth_m`), rows numbered as a spreadsheet does (header 1).
pub fn from_csv(body: impl Read) -> Result<Vec<ImportRow>, ValidationError> {
    let mut reader = csv::ReaderBuilder::new().flexible(false).from_reader(body);
    let header = reader
        .headers()
        .map_err(|e| ValidationError::new("row 1", format!("cannot be read: {e}")))?
        .clone();
    let columns = Columns::of(&header)?;
    let mut rows = Vec::new();
    for (i, record) in reader.records().enumerate() {
        let row = i + 2;
        let record = record.map_err(|e| {
            ValidationError::new(format!("row {row}"), format!("cannot be read: {e}"))
        })?;
        let cells = Cells {
            row,
            record: &record,
            columns: &columns,
        };
        rows.push(cells.reading()?);
    }
    Ok(rows)
}

/// What a TOA5 logger writes in a cell it has no value for.
const TOA5_NAN: &str = "NAN";
/// The lines before a TOA5 file's data: the file's environment, the field names,
/// their units, their processing.
const TOA5_HEADER_LINES: usize = 4;

/// The rows of a Campbell Scientific TOA5 file (as a CR1000X writes one), its
/// columns as `mapping` names them. A `"NAN"` chamber cell leaves the chamber out
/// (it keeps its previous volume); a row whose time, depth or a mapped tilt is
/// `"NAN"` measured nothing and is left out. Rows are numbered as lines (the
/// field names are line 2, the first data line 5).
pub fn from_toa5(
    body: impl Read,
    mapping: &Toa5Mapping,
) -> Result<Vec<ImportRow>, ValidationError> {
    let offset = match &mapping.utc_offset {
        Some(text) => text.parse::<FixedOffset>().map_err(|_| {
            ValidationError::new(
                "feeds.toa5.utc_offset",
                format!("{text:?} is not an offset such as +08:00"),
            )
        })?,
        None => FixedOffset::east_opt(0).expect("UTC is an offset"),
    };
    let mut reader = csv::ReaderBuilder::new()
        .has_headers(false)
        .flexible(true)
        .from_reader(body);
    let mut records = reader.records();
    let mut header = Vec::new();
    for line in 1..=TOA5_HEADER_LINES {
        let record = records
            .next()
            .transpose()
            .map_err(|e| {
                ValidationError::new(format!("row {line}"), format!("cannot be read: {e}"))
            })?
            .ok_or_else(|| {
                ValidationError::new(format!("row {line}"), "a TOA5 file has 4 header lines")
            })?;
        if line == 1 && record.get(0) != Some("TOA5") {
            return Err(ValidationError::new(
                "row 1",
                "a TOA5 file begins with \"TOA5\"",
            ));
        }
        header.push(record);
    }
    let names = &header[1];
    let column = |name: &str| {
        names.iter().position(|n| n == name).ok_or_else(|| {
            ValidationError::new("row 2", format!("no column {name:?} (feeds.toa5 names it)"))
        })
    };
    let optional = |name: &Option<String>| name.as_deref().map(column).transpose();
    let (taken_at, depth) = (column(&mapping.taken_at)?, column(&mapping.depth_m)?);
    let (tilt_ns, tilt_ew) = (
        optional(&mapping.tilt_ns_deg)?,
        optional(&mapping.tilt_ew_deg)?,
    );
    let chambers: Vec<(&String, usize)> = mapping
        .chambers
        .iter()
        .map(|(id, name)| Ok((id, column(name)?)))
        .collect::<Result<_, ValidationError>>()?;
    let mut rows = Vec::new();
    for (i, record) in records.enumerate() {
        let row = i + TOA5_HEADER_LINES + 1;
        let record = record.map_err(|e| {
            ValidationError::new(format!("row {row}"), format!("cannot be read: {e}"))
        })?;
        let cell = |i: usize| {
            let text = record.get(i).unwrap_or_default().trim();
            (text != TOA5_NAN && !text.is_empty()).then_some(text)
        };
        let invalid = |i: usize, message: String| {
            ValidationError::new(
                format!("row {row}: {}", names.get(i).unwrap_or_default()),
                message,
            )
        };
        let number = |i: usize| -> Result<Option<f64>, ValidationError> {
            cell(i)
                .map(|t| {
                    t.parse()
                        .map_err(|_| invalid(i, format!("{t:?} is not a number")))
                })
                .transpose()
        };
        let tilt = |i: Option<usize>| i.map_or(Ok(Some(0.0)), number);
        let (Some(time), Some(depth_m), Some(tilt_ns_deg), Some(tilt_ew_deg)) = (
            cell(taken_at),
            number(depth)?,
            tilt(tilt_ns)?,
            tilt(tilt_ew)?,
        ) else {
            continue;
        };
        let naive = NaiveDateTime::parse_from_str(time, "%Y-%m-%d %H:%M:%S%.f").map_err(|e| {
            invalid(
                taken_at,
                format!("{time:?} is not a logger time (YYYY-MM-DD hh:mm:ss): {e}"),
            )
        })?;
        let taken_at = naive
            .and_local_timezone(offset)
            .single()
            .ok_or_else(|| invalid(taken_at, format!("{time:?} is not a time at {offset}")))?;
        let mut volumes = Vec::new();
        for &(id, i) in &chambers {
            if let Some(excavated_m3) = number(i)? {
                volumes.push(ChamberVolume {
                    id: id.clone(),
                    excavated_m3,
                });
            }
        }
        rows.push(ImportRow {
            row,
            reading: NewReading {
                taken_at,
                depth_m,
                tilt_ns_deg,
                tilt_ew_deg,
                chambers: volumes,
                client_id: None,
                note: None,
            },
            void_reason: None,
        });
    }
    Ok(rows)
}

#[cfg(test)]
mod tests {
    use super::*;

    const CR1000X: &str = "\"TOA5\",\"SB\",\"CR1000X\",\"4711\",\"CR1000X.Std.07.02\",\"CPU:caisson.CR1X\",\"1234\",\"Survey\"\r
\"TIMESTAMP\",\"RECORD\",\"Depth\",\"TiltN\",\"C1\",\"C2\"\r
\"TS\",\"RN\",\"m\",\"deg\",\"m3\",\"m3\"\r
\"\",\"\",\"Smp\",\"Smp\",\"Smp\",\"Smp\"\r
\"2026-12-23 08:00:00\",17,5.25,0.01,120.5,\"NAN\"\r
\"2026-12-23 08:10:00\",18,\"NAN\",0.01,121,80\r
";

    fn mapping() -> Toa5Mapping {
        serde_json::from_value(serde_json::json!({
            "taken_at": "TIMESTAMP", "depth_m": "Depth", "tilt_ns_deg": "TiltN",
            "chambers": {"C1": "C1", "C2": "C2"}, "utc_offset": "+08:00"
        }))
        .unwrap()
    }

    #[test]
    fn a_toa5_row_is_a_reading_at_the_logger_offset_and_nan_leaves_a_value_out() {
        let rows = from_toa5(CR1000X.as_bytes(), &mapping()).unwrap();
        assert_eq!(rows.len(), 1, "the row without a depth measured nothing");
        let r = &rows[0].reading;
        assert_eq!(r.taken_at.to_rfc3339(), "2026-12-23T08:00:00+08:00");
        assert_eq!((r.depth_m, r.tilt_ns_deg, r.tilt_ew_deg), (5.25, 0.01, 0.0));
        assert_eq!(r.chambers.len(), 1, "C2 is NAN: {:?}", r.chambers);
        assert_eq!(rows[0].row, 5);
    }

    #[test]
    fn a_toa5_file_without_a_mapped_column_is_refused_naming_it() {
        let mut mapping = mapping();
        mapping.depth_m = "Depth_m".into();
        let e = from_toa5(CR1000X.as_bytes(), &mapping).unwrap_err();
        assert_eq!(e.field, "row 2");
        assert!(e.message.contains("Depth_m"), "{}", e.message);
    }
}
