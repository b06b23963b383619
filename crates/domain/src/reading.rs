//! Survey readings: what a tablet posts, what is stored, and the rules they keep.
//!
//! Only the chambers a reading was posted with are stored. Since a chamber's volume
//! never falls with `taken_at` (a rule checked on the way in), its value at any
//! reading is the largest posted up to that reading, which is how a chamber left
//! out "keeps its previous value", also when an earlier reading arrives late: the
//! `VolumeLedger` is that rule, and the only place it is written.

use std::collections::{BTreeMap, HashMap};

use chrono::{DateTime, FixedOffset, TimeDelta};
use serde::{Deserialize, Serialize};
use utoipa::ToSchema;

use super::actor::Actor;
use super::people::UserRef;
use super::prediction::Prediction;
use super::text::check_plain;
use super::time::time_text;
use caisson_model::validate::validate_state;
use caisson_model::{SiteConfig, State, ValidationError};

/// How far ahead of the server's clock a `taken_at` may be (a tablet's clock drifts).
pub const MAX_AHEAD: TimeDelta = TimeDelta::minutes(10);
/// No reading is older than this: anything before is a typing error, and years
/// before 0 are stored in a form RFC 3339 cannot read back.
pub const EARLIEST: &str = "2000-01-01T00:00:00Z";
const MAX_CLIENT_ID_CHARS: usize = 128;
const MAX_NOTE_CHARS: usize = 4000;
const MAX_REASON_CHARS: usize = 500;

/// A reading as a tablet posts it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct NewReading {
    /// When it was measured, RFC 3339 with offset; at most 10 minutes ahead of the server.
    pub taken_at: DateTime<FixedOffset>,
    /// Blade-tip depth at the plan centre, 0 m to the site's design depth plus the
    /// caisson's height.
    pub depth_m: f64,
    /// Positive when the north side is deeper, within ±10°.
    pub tilt_ns_deg: f64,
    /// Positive when the east side is deeper, within ±10°.
    pub tilt_ew_deg: f64,
    /// Cumulative volume per chamber; a chamber left out keeps its previous value.
    #[serde(default)]
    pub chambers: Vec<ChamberVolume>,
    /// Chosen by the client (a UUID); posting it again stores nothing new.
    #[serde(default)]
    pub client_id: Option<String>,
    #[serde(default)]
    pub note: Option<String>,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct ChamberVolume {
    pub id: String,
    /// Cumulative volume removed since the start of sinking (m³); never below
    /// the chamber's value at an earlier `taken_at`, never above its plan area
    /// times the design depth plus the caisson's height.
    pub excavated_m3: f64,
}

/// A stored reading: every field it was posted with, plus `id`, `received_at` and
/// the site config revision it was checked against.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct Reading {
    /// Integer, increasing in order of arrival (not of `taken_at`).
    pub id: i64,
    pub taken_at: DateTime<FixedOffset>,
    pub depth_m: f64,
    pub tilt_ns_deg: f64,
    pub tilt_ew_deg: f64,
    pub chambers: Vec<ChamberVolume>,
    pub client_id: Option<String>,
    pub note: Option<String>,
    pub received_at: DateTime<FixedOffset>,
    pub site_revision: i64,
    /// The id of the token that posted it, or `"admin-env"`.
    pub recorded_by: String,
    /// Set when it was voided: it is kept and listed, but counts for nothing.
    pub void: Option<Void>,
}

/// Who voided a reading, when and why.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct Void {
    pub at: DateTime<FixedOffset>,
    pub by: String,
    pub reason: String,
    /// The person who voided it (directly or through a token they own); `null`
    /// for a feed or a token of no one.
    pub user: Option<UserRef>,
}

/// What voids a reading.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct VoidRequest {
    /// Why, 1 to 500 characters ("typed 10 m too deep").
    pub reason: String,
}

impl VoidRequest {
    /// The reason as it is kept: trimmed, 1 to 500 characters.
    pub fn checked_reason(&self) -> Result<&str, ValidationError> {
        checked_text("reason", &self.reason)
    }
}

/// A reason or comment people type, as it is kept: trimmed, 1 to 500 characters.
pub fn checked_text<'a>(field: &str, text: &'a str) -> Result<&'a str, ValidationError> {
    let text = text.trim();
    check_plain(field, text)?;
    if text.is_empty() || text.chars().count() > MAX_REASON_CHARS {
        return Err(ValidationError::new(
            field,
            format!("must be 1 to {MAX_REASON_CHARS} characters"),
        ));
    }
    Ok(text)
}

/// The answer to a void: the reading with its `void`, and the site's prediction
/// after it (none when no reading that counts is left).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct Voided {
    pub reading: Reading,
    pub prediction: Option<Prediction>,
}

/// The answer to a posted reading.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct Recorded {
    pub reading: Reading,
    /// The site's prediction after it (for a retried post: the one stored now).
    pub prediction: Prediction,
}

/// A row of an imported CSV file: the reading it holds, void (with its reason) or
/// not, and the chamber columns it was read from, to name a cell at fault.
#[derive(Debug, Clone, PartialEq)]
pub struct ImportRow {
    /// As a spreadsheet numbers it: the header is row 1.
    pub row: usize,
    pub reading: NewReading,
    pub void_reason: Option<String>,
}

impl ImportRow {
    /// `NewReading::check_texts`, and the void reason's, the field named by row.
    pub fn check_texts(&self) -> Result<(), ValidationError> {
        let reason = self.void_reason.as_deref().unwrap_or("");
        self.reading
            .check_texts()
            .and_then(|()| check_plain("void_reason", reason))
            .map_err(|e| ValidationError::new(format!("row {}: {}", self.row, e.field), e.message))
    }
}

impl ImportRow {
    /// The cell a reading's JSON field came from (`chambers[2].excavated_m3` is the
    /// column of the reading's third chamber), with the row: `row 17: depth_m`.
    pub fn cell(&self, field: &str) -> String {
        let column = field
            .strip_prefix("chambers[")
            .and_then(|rest| rest.split_once(']'))
            .and_then(|(i, _)| i.parse::<usize>().ok())
            .and_then(|i| self.reading.chambers.get(i))
            .map_or_else(
                // A void request's `reason` is the file's `void_reason`.
                || match field {
                    "reason" => "void_reason".to_string(),
                    _ => field.to_string(),
                },
                |c| format!("{}_excavated_m3", c.id),
            );
        format!("row {}: {column}", self.row)
    }
}

/// The answer to an imported file.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct Imported {
    pub imported: usize,
    /// Rows whose `client_id` was stored already.
    pub skipped: usize,
    /// The site's prediction after it (none while no reading counts).
    pub prediction: Option<Prediction>,
}

/// Which readings of a site to list, in `taken_at` order; all by default.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct ReadingsPage {
    /// Only those after this reading.
    pub after: Option<i64>,
    /// The first this many.
    pub limit: Option<u32>,
    /// The latest this many (still oldest first); not with `limit`.
    pub last: Option<u32>,
}

impl NewReading {
    /// Checks what needs no stored reading: ranges, known chambers, the clock.
    pub fn validate(
        &self,
        site: &SiteConfig,
        now: DateTime<FixedOffset>,
    ) -> Result<(), ValidationError> {
        let earliest = DateTime::parse_from_rfc3339(EARLIEST).expect("a valid time");
        if self.taken_at < earliest {
            return Err(ValidationError::new(
                "taken_at",
                format!("is before {EARLIEST}"),
            ));
        }
        if self.taken_at > now + MAX_AHEAD {
            return Err(ValidationError::new(
                "taken_at",
                format!(
                    "is more than 10 minutes ahead of the server's clock ({})",
                    time_text(&now)
                ),
            ));
        }
        // Depth and tilts carry the same names and limits as a simulation state.
        validate_state(
            site,
            &State {
                depth_m: self.depth_m,
                tilt_ns_deg: self.tilt_ns_deg,
                tilt_ew_deg: self.tilt_ew_deg,
                excavated_m3: BTreeMap::new(),
            },
        )?;
        // The deepest the blade can be: the caisson sunk its own height below its
        // design depth. Deeper is a typing error the model would run to no end.
        let reach_m = site.caisson.design_depth_m + site.caisson.height_m;
        if self.depth_m > reach_m {
            return Err(ValidationError::new(
                "depth_m",
                format!("must be at most {reach_m} m (the design depth plus the caisson's height)"),
            ));
        }
        for (i, c) in self.chambers.iter().enumerate() {
            let Some(config) = site.chambers.iter().find(|known| known.id == c.id) else {
                let known: Vec<&str> = site.chambers.iter().map(|k| k.id.as_str()).collect();
                return Err(ValidationError::new(
                    format!("chambers[{i}].id"),
                    format!(
                        "unknown chamber {:?}; this site has {}",
                        c.id,
                        known.join(", ")
                    ),
                ));
            };
            // A few chambers a reading: no set made for each of an import's rows.
            if self.chambers[..i].iter().any(|earlier| earlier.id == c.id) {
                return Err(ValidationError::new(
                    format!("chambers[{i}].id"),
                    format!("chamber {:?} is given twice", c.id),
                ));
            }
            let field = || format!("chambers[{i}].excavated_m3");
            if !c.excavated_m3.is_finite() {
                return Err(ValidationError::new(field(), "must be a finite number"));
            }
            if c.excavated_m3 < 0.0 {
                return Err(ValidationError::new(
                    field(),
                    format!("must be ≥ 0 (got {})", c.excavated_m3),
                ));
            }
            // The chamber emptied down to the deepest the blade can be.
            let capacity = config.plan_area_m2 * reach_m;
            if c.excavated_m3 > capacity {
                return Err(ValidationError::new(
                    field(),
                    format!(
                        "{} m³ is more than chamber {} holds down to {reach_m} m ({capacity} m³)",
                        c.excavated_m3, c.id
                    ),
                ));
            }
        }
        self.check_texts()?;
        if let Some(id) = &self.client_id
            && (id.trim().is_empty() || id.chars().count() > MAX_CLIENT_ID_CHARS)
        {
            return Err(ValidationError::new(
                "client_id",
                format!("must be 1 to {MAX_CLIENT_ID_CHARS} characters"),
            ));
        }
        if self
            .note
            .as_ref()
            .is_some_and(|n| n.chars().count() > MAX_NOTE_CHARS)
        {
            return Err(ValidationError::new(
                "note",
                format!("must be at most {MAX_NOTE_CHARS} characters"),
            ));
        }
        Ok(())
    }

    /// Its typed texts against the text rule (`text::check_plain`): checked
    /// before anything looks one up, as a backend may be unable to read it.
    pub fn check_texts(&self) -> Result<(), ValidationError> {
        if let Some(id) = &self.client_id {
            check_plain("client_id", id)?;
        }
        if let Some(note) = &self.note {
            check_plain("note", note)?;
        }
        Ok(())
    }

    /// Whether `stored` is this reading as posted before: the same instant, depth,
    /// tilts, chamber volumes (in any order) and note. A `client_id` that comes
    /// back with anything else is a client reusing it, not a retry.
    pub fn is_stored_as(&self, stored: &Reading) -> bool {
        fn volumes(chambers: &[ChamberVolume]) -> Vec<(&str, f64)> {
            let mut v: Vec<(&str, f64)> = chambers
                .iter()
                .map(|c| (c.id.as_str(), c.excavated_m3))
                .collect();
            v.sort_by(|a, b| a.0.cmp(b.0));
            v
        }
        self.taken_at == stored.taken_at
            && self.depth_m == stored.depth_m
            && self.tilt_ns_deg == stored.tilt_ns_deg
            && self.tilt_ew_deg == stored.tilt_ew_deg
            && volumes(&self.chambers) == volumes(&stored.chambers)
            && self.note == stored.note
    }

    /// This reading as it will be in the history once stored.
    pub fn pending(&self) -> Entry<'_> {
        Entry {
            reading: ReadingRef::Pending,
            taken_at: self.taken_at,
            depth_m: self.depth_m,
            tilt_ns_deg: self.tilt_ns_deg,
            tilt_ew_deg: self.tilt_ew_deg,
            chambers: &self.chambers,
        }
    }
}

impl Reading {
    /// `posted` as stored under `id`, received at `received_at` from `recorded_by`.
    pub fn stored(
        id: i64,
        posted: &NewReading,
        received_at: DateTime<FixedOffset>,
        site_revision: i64,
        recorded_by: &Actor,
    ) -> Self {
        Self {
            id,
            taken_at: posted.taken_at,
            depth_m: posted.depth_m,
            tilt_ns_deg: posted.tilt_ns_deg,
            tilt_ew_deg: posted.tilt_ew_deg,
            chambers: posted.chambers.clone(),
            client_id: posted.client_id.clone(),
            note: posted.note.clone(),
            received_at,
            site_revision,
            recorded_by: recorded_by.to_string(),
            void: None,
        }
    }

    pub fn entry(&self) -> Entry<'_> {
        Entry {
            reading: ReadingRef::Stored(self.id),
            taken_at: self.taken_at,
            depth_m: self.depth_m,
            tilt_ns_deg: self.tilt_ns_deg,
            tilt_ew_deg: self.tilt_ew_deg,
            chambers: &self.chambers,
        }
    }
}

/// A reading of the history: stored under its id, or the one being recorded, which
/// will be stored after every stored one.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord)]
pub enum ReadingRef {
    Stored(i64),
    Pending,
}

impl ReadingRef {
    /// The id, once the pending reading is stored under `pending_id`.
    pub fn id(self, pending_id: i64) -> i64 {
        match self {
            ReadingRef::Stored(id) => id,
            ReadingRef::Pending => pending_id,
        }
    }
}

/// Where a reading stands in its site's history: by `taken_at`, then by arrival.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord)]
pub struct Position {
    /// `taken_at` in UTC microseconds.
    pub taken_at_us: i64,
    pub reading: ReadingRef,
}

/// A reading as the history sees it, stored or pending.
#[derive(Debug, Clone, Copy)]
pub struct Entry<'a> {
    pub reading: ReadingRef,
    pub taken_at: DateTime<FixedOffset>,
    pub depth_m: f64,
    pub tilt_ns_deg: f64,
    pub tilt_ew_deg: f64,
    pub chambers: &'a [ChamberVolume],
}

impl Entry<'_> {
    pub fn position(&self) -> Position {
        Position {
            taken_at_us: self.taken_at.timestamp_micros(),
            reading: self.reading,
        }
    }
}

/// Each chamber's volume at a point of the history: the largest posted up to it.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct VolumeLedger {
    latest: BTreeMap<String, f64>,
}

impl VolumeLedger {
    /// The ledger at a point where each chamber's latest posted volume was `posted`.
    pub fn new(posted: BTreeMap<String, f64>) -> Self {
        Self { latest: posted }
    }

    /// Counts in a reading's posted volumes.
    pub fn post(&mut self, chambers: &[ChamberVolume]) {
        for c in chambers {
            let v = self.latest.entry(c.id.clone()).or_insert(c.excavated_m3);
            *v = v.max(c.excavated_m3);
        }
    }

    /// The caisson's state at `entry`: its depth and tilts, and every chamber of
    /// `site` at its volume in the ledger (0 when never posted).
    pub fn state_at(&self, site: &SiteConfig, entry: &Entry) -> State {
        State {
            depth_m: entry.depth_m,
            tilt_ns_deg: entry.tilt_ns_deg,
            tilt_ew_deg: entry.tilt_ew_deg,
            excavated_m3: site
                .chambers
                .iter()
                .map(|c| {
                    let v = self.latest.get(&c.id).copied().unwrap_or(0.0);
                    (c.id.clone(), v)
                })
                .collect(),
        }
    }
}

/// The stored neighbours of a new reading's chamber volume in `taken_at` order,
/// each as its volume and the stored `taken_at` text of its reading.
#[derive(Debug, Clone, PartialEq)]
pub struct VolumeNeighbours {
    /// The chamber's index in the new reading.
    pub index: usize,
    /// The latest taken at or before the new reading.
    pub before: Option<(f64, String)>,
    /// The first taken after it.
    pub after: Option<(f64, String)>,
}

/// Volumes never fall with `taken_at`: a late reading must fit between its
/// neighbours, chamber by chamber. Since the rule has always held, a chamber's
/// largest volume up to a time is the one of its latest reading then, and its
/// smallest after is the one of its next.
pub fn check_volume_order(
    r: &NewReading,
    neighbours: &[VolumeNeighbours],
) -> Result<(), ValidationError> {
    for n in neighbours {
        let c = &r.chambers[n.index];
        let field = format!("chambers[{}].excavated_m3", n.index);
        if let Some((v, at)) = &n.before
            && c.excavated_m3 < *v
        {
            return Err(ValidationError::new(
                field,
                format!(
                    "{} m³ is below {}'s {v} m³ at {at}: volumes never fall, a correction is a new reading",
                    c.excavated_m3, c.id
                ),
            ));
        }
        if let Some((v, at)) = &n.after
            && c.excavated_m3 > *v
        {
            return Err(ValidationError::new(
                field,
                format!(
                    "{} m³ is above {}'s {v} m³ at the later reading of {at}",
                    c.excavated_m3, c.id
                ),
            ));
        }
    }
    Ok(())
}

/// A chamber's stored volume, as the volume-order check of a batch reads it.
#[derive(Debug, Clone, PartialEq)]
pub struct StoredVolume {
    pub chamber_id: String,
    pub taken_at_us: i64,
    /// Its reading's id: of two readings of one instant, the later arrival counts.
    pub reading_id: i64,
    pub excavated_m3: f64,
    /// Its reading's `taken_at` as stored.
    pub taken_at: String,
}

/// Where a volume stands among a chamber's: by `taken_at`, then stored ones (by
/// id) before a batch's rows (in their order), which are stored after them all.
type VolumeKey = (i64, bool, i64);

/// The time of the reading a volume is of, as a refusal names it: a stored
/// reading's `taken_at` as stored, a row's as it was read.
#[derive(Debug)]
enum Taken {
    Stored(String),
    Added(DateTime<FixedOffset>),
}

/// A chamber's volume where it stands, and its reading (in `VolumeOrder::taken`).
#[derive(Debug, Clone, Copy)]
struct Placed {
    key: VolumeKey,
    excavated_m3: f64,
    reading: usize,
}

/// The volume-order check of a batch of readings (an import, a feed's message) in
/// memory: against the stored volumes around the batch's span, read once, and the
/// rows checked before, as `check_volume_order` does for one reading against its
/// stored neighbours. Each chamber's volumes are a vector in order, so a batch
/// in time order (most are) is checked and added at a constant cost a volume,
/// and a neighbour's text is made only for a refusal.
#[derive(Debug, Default)]
pub struct VolumeOrder {
    /// Each chamber's volumes in key order; a site has a few chambers, found by
    /// their id among them.
    chambers: Vec<(String, Vec<Placed>)>,
    /// One time a reading, stored or added.
    taken: Vec<Taken>,
}

impl VolumeOrder {
    /// `stored`: every counted volume taken within the batch's span, and each
    /// chamber's latest before it and first after it.
    pub fn new(stored: Vec<StoredVolume>) -> Self {
        let mut order = Self::default();
        let mut readings: HashMap<i64, usize> = HashMap::new();
        for v in stored {
            let reading = *readings.entry(v.reading_id).or_insert_with(|| {
                order.taken.push(Taken::Stored(v.taken_at));
                order.taken.len() - 1
            });
            let placed = Placed {
                key: (v.taken_at_us, false, v.reading_id),
                excavated_m3: v.excavated_m3,
                reading,
            };
            order.volumes_of(&v.chamber_id).push(placed);
        }
        // Read in no order: sorted once, rather than each put in its place.
        for (_, volumes) in &mut order.chambers {
            volumes.sort_by_key(|v| v.key);
        }
        order
    }

    fn volumes_of(&mut self, chamber_id: &str) -> &mut Vec<Placed> {
        let i = match self.chambers.iter().position(|(c, _)| c == chamber_id) {
            Some(i) => i,
            None => {
                self.chambers.push((chamber_id.to_string(), Vec::new()));
                self.chambers.len() - 1
            }
        };
        &mut self.chambers[i].1
    }

    /// The refusal's view of a neighbour: its volume and its reading's time.
    fn near(&self, placed: Option<&Placed>) -> Option<(f64, String)> {
        placed.map(|p| {
            let at = match &self.taken[p.reading] {
                Taken::Stored(text) => text.clone(),
                Taken::Added(at) => time_text(at),
            };
            (p.excavated_m3, at)
        })
    }

    /// Checks `r` against the volumes stored and added so far, then adds it.
    pub fn check_and_add(&mut self, r: &NewReading) -> Result<(), ValidationError> {
        let t = r.taken_at.timestamp_micros();
        for (index, c) in r.chambers.iter().enumerate() {
            let Some((_, volumes)) = self.chambers.iter().find(|(id, _)| *id == c.id) else {
                continue;
            };
            // The latest taken at or before `t` (rows of `t` added before it
            // too), and the first taken after.
            let (before, after) = match volumes.last() {
                Some(last) if last.key.0 <= t => (Some(last), None),
                _ => {
                    let i = volumes.partition_point(|v| v.key.0 <= t);
                    (i.checked_sub(1).map(|b| &volumes[b]), volumes.get(i))
                }
            };
            let falls = before.is_some_and(|b| c.excavated_m3 < b.excavated_m3);
            let rises = after.is_some_and(|a| c.excavated_m3 > a.excavated_m3);
            if falls || rises {
                let neighbours = VolumeNeighbours {
                    index,
                    before: self.near(before),
                    after: self.near(after),
                };
                check_volume_order(r, &[neighbours])?;
            }
        }
        let reading = self.taken.len();
        self.taken.push(Taken::Added(r.taken_at));
        for c in &r.chambers {
            let placed = Placed {
                key: (t, true, reading as i64),
                excavated_m3: c.excavated_m3,
                reading,
            };
            let volumes = self.volumes_of(&c.id);
            // At the end for a batch in time order; else where its time puts it.
            let i = match volumes.last() {
                Some(last) if last.key > placed.key => {
                    volumes.partition_point(|v| v.key < placed.key)
                }
                _ => volumes.len(),
            };
            volumes.insert(i, placed);
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn at(text: &str) -> DateTime<FixedOffset> {
        DateTime::parse_from_rfc3339(text).unwrap()
    }

    #[test]
    fn a_pending_reading_comes_after_every_stored_one_of_its_instant() {
        let t = at("2026-12-01T08:00:00+08:00");
        let stored = Position {
            taken_at_us: t.timestamp_micros(),
            reading: ReadingRef::Stored(i64::MAX - 1),
        };
        let pending = Position {
            taken_at_us: t.timestamp_micros(),
            reading: ReadingRef::Pending,
        };
        let later = Position {
            taken_at_us: t.timestamp_micros() + 1,
            reading: ReadingRef::Stored(1),
        };
        assert!(stored < pending && pending < later);
    }

    #[test]
    fn a_batch_out_of_time_order_is_checked_against_stored_volumes_and_its_own_rows() {
        let t0 = at("2026-12-01T08:00:00+08:00");
        let reading = |minutes: i64, excavated_m3: f64| NewReading {
            taken_at: t0 + TimeDelta::minutes(minutes),
            depth_m: 1.0,
            tilt_ns_deg: 0.0,
            tilt_ew_deg: 0.0,
            chambers: vec![ChamberVolume {
                id: "C1".into(),
                excavated_m3,
            }],
            client_id: None,
            note: None,
        };
        let stored = |id: i64, minutes: i64, excavated_m3: f64| {
            let taken_at = t0 + TimeDelta::minutes(minutes);
            StoredVolume {
                chamber_id: "C1".into(),
                taken_at_us: taken_at.timestamp_micros(),
                reading_id: id,
                excavated_m3,
                taken_at: time_text(&taken_at),
            }
        };
        // Read in no order, as the database answers.
        let mut order = VolumeOrder::new(vec![stored(2, 30, 9.0), stored(1, 10, 5.0)]);
        order.check_and_add(&reading(20, 7.0)).unwrap();
        order.check_and_add(&reading(40, 9.5)).unwrap();
        let refused = |order: &mut VolumeOrder, minutes, v| {
            order
                .check_and_add(&reading(minutes, v))
                .unwrap_err()
                .message
        };
        let below_a_row = refused(&mut order, 25, 6.0);
        assert!(
            below_a_row.contains(&format!(
                "7 m³ at {}",
                time_text(&(t0 + TimeDelta::minutes(20)))
            )),
            "{below_a_row}"
        );
        let above_stored = refused(&mut order, 5, 6.0);
        assert!(above_stored.contains("above C1's 5 m³"), "{above_stored}");
        let below_stored = refused(&mut order, 35, 8.0);
        assert!(below_stored.contains("below C1's 9 m³"), "{below_stored}");
        // Between its neighbours, a late row fits, and the next rows see it.
        order.check_and_add(&reading(25, 8.0)).unwrap();
        let below_late = refused(&mut order, 27, 7.5);
        assert!(below_late.contains("below C1's 8 m³"), "{below_late}");
    }

    #[test]
    fn a_chamber_keeps_its_largest_posted_volume_and_others_are_zero() {
        let site: SiteConfig = serde_json::from_value(
            serde_json::from_str::<serde_json::Value>(include_str!(
                "../../../cases/sb-pump-station.json"
            ))
            .unwrap()["site"]
                .clone(),
        )
        .unwrap();
        let volume = |id: &str, v| ChamberVolume {
            id: id.into(),
            excavated_m3: v,
        };
        let mut ledger = VolumeLedger::default();
        ledger.post(&[volume("C1", 10.0)]);
        ledger.post(&[volume("C1", 8.0), volume("C2", 3.0)]);
        let reading = NewReading {
            taken_at: at("2026-12-01T08:00:00+08:00"),
            depth_m: 5.0,
            tilt_ns_deg: 0.1,
            tilt_ew_deg: 0.0,
            chambers: Vec::new(),
            client_id: None,
            note: None,
        };
        let state = ledger.state_at(&site, &reading.pending());
        assert_eq!(state.depth_m, 5.0);
        assert_eq!(state.excavated_m3["C1"], 10.0);
        assert_eq!(state.excavated_m3["C2"], 3.0);
        assert_eq!(state.excavated_m3.len(), site.chambers.len());
        assert!(
            state
                .excavated_m3
                .iter()
                .filter(|(_, v)| **v == 0.0)
                .count()
                >= 1
        );
    }
}
