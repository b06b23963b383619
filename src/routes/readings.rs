//! Survey readings: validated, stored in `taken_at` order, idempotent by `client_id`.
//!
//! Only the chambers a reading was posted with are stored. Since a chamber's volume
//! never falls with `taken_at` (a rule checked on the way in), its value at any
//! reading is the largest posted up to that reading, which is how a chamber left
//! out "keeps its previous value", also when an earlier reading arrives late.

use std::collections::{BTreeMap, HashSet};

use axum::Json;
use axum::extract::{Path, Query, State};
use axum::http::{HeaderMap, StatusCode, header};
use axum::response::{IntoResponse, Response};
use chrono::{DateTime, FixedOffset, TimeDelta};
use serde::{Deserialize, Serialize};
use sqlx::SqliteConnection;
use utoipa::{IntoParams, ToSchema};
use utoipa_axum::router::OpenApiRouter;
use utoipa_axum::routes;

use crate::app::{AppState, Written};
use crate::auth::{Authorized, Engineer, Viewer};
use crate::db;
use crate::error::{AppError, ErrorBody};
use crate::extract::JsonBody;
use crate::model::validate::validate_state;
use crate::model::{SiteConfig, ValidationError};
use crate::predict::{self, Prediction};
use crate::routes::calibrate;
use crate::routes::sites::{self, Site};

/// How far ahead of the server's clock a `taken_at` may be (a tablet's clock drifts).
pub const MAX_AHEAD: TimeDelta = TimeDelta::minutes(10);
const MAX_CLIENT_ID_CHARS: usize = 128;
const MAX_NOTE_CHARS: usize = 4000;

pub fn router() -> OpenApiRouter<AppState> {
    OpenApiRouter::new()
        .routes(routes!(post_reading, list_readings))
        .routes(routes!(get_reading))
}

/// A reading as a tablet posts it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct NewReading {
    /// When it was measured, RFC 3339 with offset; at most 10 minutes ahead of the server.
    pub taken_at: DateTime<FixedOffset>,
    /// Blade-tip depth at the plan centre, 0 to 200 m.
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
    /// the chamber's value at an earlier `taken_at`.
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
}

/// The answer to a posted reading.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct Recorded {
    pub reading: Reading,
    /// The site's prediction after it (for a retried post: the one stored now).
    pub prediction: Prediction,
}

#[derive(Debug, Deserialize, IntoParams)]
#[into_params(parameter_in = Query)]
pub struct Page {
    /// At most this many readings (all when absent).
    pub limit: Option<u32>,
    /// Only readings after the one with this id, in `taken_at` order.
    pub after: Option<i64>,
}

/// Checks what needs no database: ranges, known chambers, the clock.
fn validate(
    site: &SiteConfig,
    r: &NewReading,
    now: DateTime<FixedOffset>,
) -> Result<(), ValidationError> {
    if r.taken_at > now + MAX_AHEAD {
        return Err(ValidationError::new(
            "taken_at",
            format!(
                "is more than 10 minutes ahead of the server's clock ({})",
                db::time_text(&now)
            ),
        ));
    }
    // Depth and tilts carry the same names and limits as a simulation state.
    validate_state(
        site,
        &crate::model::State {
            depth_m: r.depth_m,
            tilt_ns_deg: r.tilt_ns_deg,
            tilt_ew_deg: r.tilt_ew_deg,
            excavated_m3: BTreeMap::new(),
        },
    )?;
    let mut seen = HashSet::new();
    for (i, c) in r.chambers.iter().enumerate() {
        if !site.chambers.iter().any(|known| known.id == c.id) {
            let known: Vec<&str> = site.chambers.iter().map(|k| k.id.as_str()).collect();
            return Err(ValidationError::new(
                format!("chambers[{i}].id"),
                format!(
                    "unknown chamber {:?}; this site has {}",
                    c.id,
                    known.join(", ")
                ),
            ));
        }
        if !seen.insert(c.id.as_str()) {
            return Err(ValidationError::new(
                format!("chambers[{i}].id"),
                format!("chamber {:?} is given twice", c.id),
            ));
        }
        let field = format!("chambers[{i}].excavated_m3");
        if !c.excavated_m3.is_finite() {
            return Err(ValidationError::new(field, "must be a finite number"));
        }
        if c.excavated_m3 < 0.0 {
            return Err(ValidationError::new(
                field,
                format!("must be ≥ 0 (got {})", c.excavated_m3),
            ));
        }
    }
    if let Some(id) = &r.client_id
        && (id.trim().is_empty() || id.chars().count() > MAX_CLIENT_ID_CHARS)
    {
        return Err(ValidationError::new(
            "client_id",
            format!("must be 1 to {MAX_CLIENT_ID_CHARS} characters"),
        ));
    }
    if r.note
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

/// Volumes never fall with `taken_at`: a late reading must fit between its
/// neighbours, chamber by chamber. Since the rule has always held, a chamber's
/// largest volume up to a time is the one of its latest reading then, and its
/// smallest after is the one of its next: one index step each.
async fn check_volume_order(
    conn: &mut SqliteConnection,
    site_id: &str,
    r: &NewReading,
) -> Result<(), AppError> {
    if r.chambers.is_empty() {
        return Ok(());
    }
    let ids: Vec<&str> = r.chambers.iter().map(|c| c.id.as_str()).collect();
    // Per chamber: its index, then the volume and reading before and after.
    type Neighbours = (i64, Option<f64>, Option<i64>, Option<f64>, Option<i64>);
    let neighbours: Vec<Neighbours> = sqlx::query_as(
        "SELECT c.key,
                (SELECT v.excavated_m3 FROM reading_volumes v
                 WHERE v.site_id = ?1 AND v.chamber_id = c.value AND v.taken_at_us <= ?2
                 ORDER BY v.taken_at_us DESC, v.reading_id DESC LIMIT 1),
                (SELECT v.reading_id FROM reading_volumes v
                 WHERE v.site_id = ?1 AND v.chamber_id = c.value AND v.taken_at_us <= ?2
                 ORDER BY v.taken_at_us DESC, v.reading_id DESC LIMIT 1),
                (SELECT v.excavated_m3 FROM reading_volumes v
                 WHERE v.site_id = ?1 AND v.chamber_id = c.value AND v.taken_at_us > ?2
                 ORDER BY v.taken_at_us, v.reading_id LIMIT 1),
                (SELECT v.reading_id FROM reading_volumes v
                 WHERE v.site_id = ?1 AND v.chamber_id = c.value AND v.taken_at_us > ?2
                 ORDER BY v.taken_at_us, v.reading_id LIMIT 1)
             FROM json_each(?3) c ORDER BY c.key",
    )
    .bind(site_id)
    .bind(r.taken_at.timestamp_micros())
    .bind(serde_json::to_string(&ids)?)
    .fetch_all(&mut *conn)
    .await?;
    for (i, before, before_id, after, after_id) in neighbours {
        let c = &r.chambers[i as usize];
        let field = format!("chambers[{i}].excavated_m3");
        if let (Some(v), Some(id)) = (before, before_id)
            && c.excavated_m3 < v
        {
            let at = taken_at_text(conn, id).await?;
            return Err(AppError::invalid(
                field,
                format!(
                    "{} m³ is below {}'s {v} m³ at {at}: volumes never fall, a correction is a new reading",
                    c.excavated_m3, c.id
                ),
            ));
        }
        if let (Some(v), Some(id)) = (after, after_id)
            && c.excavated_m3 > v
        {
            let at = taken_at_text(conn, id).await?;
            return Err(AppError::invalid(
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

async fn taken_at_text(conn: &mut SqliteConnection, reading_id: i64) -> Result<String, AppError> {
    Ok(
        sqlx::query_scalar("SELECT taken_at FROM readings WHERE id = ?")
            .bind(reading_id)
            .fetch_one(conn)
            .await?,
    )
}

/// Rows of `reading_volumes` per INSERT, well within SQLite's 32766 parameters.
const VOLUMES_PER_INSERT: usize = 500;

/// Validates and stores a reading inside the caller's transaction, which may add
/// its own rows (prediction, alerts) before committing.
pub async fn record(
    conn: &mut SqliteConnection,
    site: &Site,
    r: &NewReading,
) -> Result<Reading, AppError> {
    let now = db::now();
    check(conn, site, r, now).await?;
    insert(conn, site, r, now).await
}

/// The rules of a reading, those of the database included.
async fn check(
    conn: &mut SqliteConnection,
    site: &Site,
    r: &NewReading,
    now: DateTime<FixedOffset>,
) -> Result<(), AppError> {
    validate(&site.config, r, now)?;
    check_volume_order(conn, &site.id, r).await
}

/// Stores a reading already checked, received at `now`.
async fn insert(
    conn: &mut SqliteConnection,
    site: &Site,
    r: &NewReading,
    now: DateTime<FixedOffset>,
) -> Result<Reading, AppError> {
    let id: i64 = sqlx::query_scalar(
        "INSERT INTO readings (site_id, site_revision, client_id, taken_at, taken_at_us,
                               received_at, depth_m, tilt_ns_deg, tilt_ew_deg, note)
         VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?, ?) RETURNING id",
    )
    .bind(&site.id)
    .bind(site.revision)
    .bind(&r.client_id)
    .bind(db::time_text(&r.taken_at))
    .bind(r.taken_at.timestamp_micros())
    .bind(db::time_text(&now))
    .bind(r.depth_m)
    .bind(r.tilt_ns_deg)
    .bind(r.tilt_ew_deg)
    .bind(&r.note)
    .fetch_one(&mut *conn)
    .await?;
    for (chunk_index, chunk) in r.chambers.chunks(VOLUMES_PER_INSERT).enumerate() {
        let mut insert = sqlx::QueryBuilder::<sqlx::Sqlite>::new(
            "INSERT INTO reading_volumes
                 (reading_id, position, chamber_id, excavated_m3, site_id, taken_at_us) ",
        );
        insert.push_values(chunk.iter().enumerate(), |mut row, (i, c)| {
            row.push_bind(id)
                .push_bind((chunk_index * VOLUMES_PER_INSERT + i) as i64)
                .push_bind(&c.id)
                .push_bind(c.excavated_m3)
                .push_bind(&site.id)
                .push_bind(r.taken_at.timestamp_micros());
        });
        insert.build().execute(&mut *conn).await?;
    }
    // As `fetch` would read it back: times are stored exactly, volumes in order.
    Ok(Reading {
        id,
        ..pending(site, r, now)
    })
}

/// Which of a site's readings to fetch; all of them, in `taken_at` order, by default.
#[derive(Default)]
struct Filter<'a> {
    id: Option<i64>,
    client_id: Option<&'a str>,
    after: Option<i64>,
    /// Taken at or after this time (µs since the epoch).
    since_us: Option<i64>,
    limit: Option<u32>,
    /// Newest first, so a `limit` keeps the latest.
    newest_first: bool,
}

impl Filter<'_> {
    fn id(id: i64) -> Self {
        Self {
            id: Some(id),
            ..Self::default()
        }
    }
}

#[derive(sqlx::FromRow)]
struct ReadingRow {
    id: i64,
    site_revision: i64,
    client_id: Option<String>,
    taken_at: String,
    received_at: String,
    depth_m: f64,
    tilt_ns_deg: f64,
    tilt_ew_deg: f64,
    note: Option<String>,
    chamber_id: Option<String>,
    excavated_m3: Option<f64>,
}

async fn fetch(
    conn: &mut SqliteConnection,
    site_id: &str,
    filter: Filter<'_>,
) -> Result<Vec<Reading>, AppError> {
    // Only the conditions this filter has, so SQLite plans an index lookup for an
    // id or a client_id: a `?2 IS NULL OR id = ?2` cannot use an index, and read
    // every reading of the site for each one fetched.
    let mut sql = String::from(
        "SELECT r.id, r.site_revision, r.client_id, r.taken_at, r.received_at, r.depth_m,
                r.tilt_ns_deg, r.tilt_ew_deg, r.note, v.chamber_id, v.excavated_m3
         FROM (SELECT * FROM readings WHERE site_id = ?1",
    );
    if filter.id.is_some() {
        sql.push_str(" AND id = ?2");
    }
    if filter.client_id.is_some() {
        sql.push_str(" AND client_id = ?3");
    }
    if filter.after.is_some() {
        sql.push_str(
            " AND (taken_at_us, id) > (SELECT taken_at_us, id FROM readings WHERE id = ?4)",
        );
    }
    if filter.since_us.is_some() {
        sql.push_str(" AND taken_at_us >= ?6");
    }
    sql.push_str(if filter.newest_first {
        " ORDER BY taken_at_us DESC, id DESC"
    } else {
        " ORDER BY taken_at_us, id"
    });
    sql.push_str(
        " LIMIT ?5) r
         LEFT JOIN reading_volumes v ON v.reading_id = r.id
         ORDER BY r.taken_at_us, r.id, v.position",
    );
    // Made of the literals above only.
    let rows: Vec<ReadingRow> = sqlx::query_as(sqlx::AssertSqlSafe(sql))
        .bind(site_id)
        .bind(filter.id)
        .bind(filter.client_id)
        .bind(filter.after)
        // SQLite reads a negative LIMIT as none.
        .bind(filter.limit.map_or(-1, i64::from))
        .bind(filter.since_us)
        .fetch_all(conn)
        .await?;
    let mut out: Vec<Reading> = Vec::new();
    for row in rows {
        if out.last().is_none_or(|r| r.id != row.id) {
            out.push(Reading {
                id: row.id,
                taken_at: db::parse_time(&row.taken_at)?,
                depth_m: row.depth_m,
                tilt_ns_deg: row.tilt_ns_deg,
                tilt_ew_deg: row.tilt_ew_deg,
                chambers: Vec::new(),
                client_id: row.client_id,
                note: row.note,
                received_at: db::parse_time(&row.received_at)?,
                site_revision: row.site_revision,
            });
        }
        if let (Some(id), Some(excavated_m3), Some(reading)) =
            (row.chamber_id, row.excavated_m3, out.last_mut())
        {
            reading.chambers.push(ChamberVolume { id, excavated_m3 });
        }
    }
    Ok(out)
}

async fn one(
    conn: &mut SqliteConnection,
    site_id: &str,
    filter: Filter<'_>,
) -> Result<Reading, AppError> {
    fetch(conn, site_id, filter)
        .await?
        .pop()
        .ok_or_else(|| AppError::not_found("reading"))
}

/// Every reading of the site, oldest first by `taken_at`.
pub async fn all(conn: &mut SqliteConnection, site_id: &str) -> Result<Vec<Reading>, AppError> {
    fetch(conn, site_id, Filter::default()).await
}

/// The latest reading by `taken_at` (the last to arrive among equal ones).
pub async fn latest(
    conn: &mut SqliteConnection,
    site_id: &str,
) -> Result<Option<Reading>, AppError> {
    let filter = Filter {
        limit: Some(1),
        newest_first: true,
        ..Filter::default()
    };
    Ok(fetch(conn, site_id, filter).await?.pop())
}

/// The first reading taken at or after `since`.
pub async fn first_since(
    conn: &mut SqliteConnection,
    site_id: &str,
    since: DateTime<FixedOffset>,
) -> Result<Option<Reading>, AppError> {
    let filter = Filter {
        since_us: Some(since.timestamp_micros()),
        limit: Some(1),
        ..Filter::default()
    };
    Ok(fetch(conn, site_id, filter).await?.pop())
}

/// The id a reading checked but not stored yet goes by: it will be stored after
/// every stored one, so it comes last among readings of the same `taken_at`.
pub const PENDING_ID: i64 = i64::MAX;

/// A reading checked but not stored yet, as it will be once stored (but its id).
pub fn pending(site: &Site, r: &NewReading, now: DateTime<FixedOffset>) -> Reading {
    Reading {
        id: PENDING_ID,
        taken_at: r.taken_at,
        depth_m: r.depth_m,
        tilt_ns_deg: r.tilt_ns_deg,
        tilt_ew_deg: r.tilt_ew_deg,
        chambers: r.chambers.clone(),
        client_id: r.client_id.clone(),
        note: r.note.clone(),
        received_at: now,
        site_revision: site.revision,
    }
}

/// Readings in the order of the site's history: `taken_at`, then arrival.
pub fn order_key(r: &Reading) -> (i64, i64) {
    (r.taken_at.timestamp_micros(), r.id)
}

/// The caisson's state at each of `at`: its depth and tilts, and every chamber of
/// the current config at its latest volume up to then (0 when never posted),
/// counting the `pending` reading as stored; in one query.
pub async fn states_at<const N: usize>(
    conn: &mut SqliteConnection,
    site: &Site,
    at: [&Reading; N],
    pending: Option<&Reading>,
) -> Result<[crate::model::State; N], AppError> {
    let chambers: Vec<&str> = site.config.chambers.iter().map(|c| c.id.as_str()).collect();
    let keys: Vec<(i64, i64)> = at.iter().map(|r| order_key(r)).collect();
    // The latest volume up to a reading is the largest (volumes never fall).
    let rows: Vec<(i64, String, Option<f64>)> = sqlx::query_as(
        "SELECT k.key, c.value,
            (SELECT v.excavated_m3 FROM reading_volumes v
             WHERE v.site_id = ?1 AND v.chamber_id = c.value
               AND (v.taken_at_us, v.reading_id) <= (k.value ->> 0, k.value ->> 1)
             ORDER BY v.taken_at_us DESC, v.reading_id DESC LIMIT 1)
         FROM json_each(?2) k, json_each(?3) c",
    )
    .bind(&site.id)
    .bind(serde_json::to_string(&keys)?)
    .bind(serde_json::to_string(&chambers)?)
    .fetch_all(conn)
    .await?;
    let mut posted: [BTreeMap<String, f64>; N] = std::array::from_fn(|_| BTreeMap::new());
    for (i, chamber, volume) in rows {
        if let (Some(posted), Some(v)) = (posted.get_mut(i as usize), volume) {
            posted.insert(chamber, v);
        }
    }
    Ok(std::array::from_fn(|i| {
        let (reading, posted) = (at[i], &mut posted[i]);
        if let Some(p) = pending.filter(|p| order_key(p) <= order_key(reading)) {
            for c in &p.chambers {
                let v = posted.entry(c.id.clone()).or_insert(c.excavated_m3);
                *v = v.max(c.excavated_m3);
            }
        }
        state_of(site, reading, posted)
    }))
}

/// The state at `reading`, with each chamber of the current config at its latest
/// volume in `posted` (0 when never posted).
fn state_of(site: &Site, reading: &Reading, posted: &BTreeMap<String, f64>) -> crate::model::State {
    crate::model::State {
        depth_m: reading.depth_m,
        tilt_ns_deg: reading.tilt_ns_deg,
        tilt_ew_deg: reading.tilt_ew_deg,
        excavated_m3: site
            .config
            .chambers
            .iter()
            .map(|c| (c.id.clone(), posted.get(&c.id).copied().unwrap_or(0.0)))
            .collect(),
    }
}

/// Every reading in `taken_at` order with the caisson's state at it (each chamber at
/// its latest posted volume up to then), in one query.
pub async fn history(
    conn: &mut SqliteConnection,
    site: &Site,
) -> Result<Vec<(Reading, crate::model::State)>, AppError> {
    let mut latest: BTreeMap<String, f64> = BTreeMap::new();
    Ok(fetch(conn, &site.id, Filter::default())
        .await?
        .into_iter()
        .map(|reading| {
            for c in &reading.chambers {
                let v = latest.entry(c.id.clone()).or_insert(0.0);
                *v = v.max(c.excavated_m3);
            }
            let state = state_of(site, &reading, &latest);
            (reading, state)
        })
        .collect())
}

/// Stores the reading and the prediction it leads to, in one transaction: a 201
/// means both are on disk; a retried `client_id` answers 200 with what is stored.
#[utoipa::path(post, path = "/sites/{site}/readings", tag = "readings",
    params(("site" = String, Path, description = "Site id")),
    request_body = NewReading,
    responses(
        (status = 201, description = "Stored, with the new prediction", body = Recorded),
        (status = 200, description = "This client_id was stored before: nothing new is stored", body = Recorded),
        (status = 400, description = "Malformed JSON", body = ErrorBody),
        (status = 404, body = ErrorBody),
        (status = 422, description = "A rule is broken; `field` names it", body = ErrorBody),
    ))]
async fn post_reading(
    State(app): State<AppState>,
    _: Authorized<Engineer>,
    Path(site): Path<String>,
    JsonBody(input): JsonBody<NewReading>,
) -> Result<(StatusCode, Json<Recorded>), AppError> {
    let id = site.clone();
    let (status, recorded) = app
        .write_site(&site, move |app| store_reading(app, id, input))
        .await?;
    Ok((status, Json(recorded)))
}

/// What `post_reading` does, as one future that owns all it needs.
async fn store_reading(
    app: AppState,
    site: String,
    input: NewReading,
) -> Result<Written<(StatusCode, Recorded)>, AppError> {
    let _turn = db::site_turn(&app.db, &site).await;
    let mut conn = app.db.acquire().await?;
    let site = sites::load(&mut conn, &site).await?;
    if let Some(client_id) = input.client_id.as_deref() {
        let filter = Filter {
            client_id: Some(client_id),
            ..Filter::default()
        };
        if let Some(reading) = fetch(&mut conn, &site.id, filter).await?.pop() {
            let prediction = predict::stored(&mut conn, &site.id).await?.ok_or_else(|| {
                AppError::Internal(anyhow::anyhow!("a reading without a prediction"))
            })?;
            let answer = Recorded {
                reading,
                prediction,
            };
            return Ok(((StatusCode::OK, answer), None));
        }
    }
    let now = db::now();
    check(&mut conn, &site, &input, now).await?;
    // What was stored with the reading (`None` from a re-fit, which does not say).
    let (reading, prediction, stored) = if site.config.recalibrate_every_readings.is_some() {
        // A re-fit reads every reading: all of it in the write transaction.
        drop(conn);
        let mut tx = db::begin_write(&app.db).await?;
        let reading = insert(&mut tx, &site, &input, now).await?;
        let fitted = calibrate::when_due(&mut tx, site.clone()).await?;
        let prediction = predict::refresh(&mut tx, &fitted, None)
            .await?
            .ok_or_else(|| AppError::Internal(anyhow::anyhow!("no prediction after a reading")))?;
        tx.commit().await?;
        (reading, prediction, None)
    } else {
        // The model runs on the site as read, with the reading counted in; the
        // site's turn keeps both as they are until the commit.
        let pending = pending(&site, &input, now);
        let inputs = predict::inputs(&mut conn, &site, None, Some(&pending))
            .await?
            .ok_or_else(|| AppError::Internal(anyhow::anyhow!("no inputs with a reading")))?;
        drop(conn);
        let taken_at = inputs.taken_at;
        let mut prediction = predict::compute(&site, inputs).await?;
        let mut tx = db::begin_write(&app.db).await?;
        let reading = insert(&mut tx, &site, &input, now).await?;
        if prediction.reading_id == PENDING_ID {
            prediction.reading_id = reading.id;
        }
        let stored = predict::store(&mut tx, &site, &prediction, taken_at).await?;
        tx.commit().await?;
        (reading, prediction, Some(stored))
    };
    // The webhook worker looks for deliveries only when some may have been queued.
    if stored.as_ref().is_none_or(|s| s.queued > 0) {
        app.outbox.notify_one();
    }
    tracing::info!(site = %site.id, reading = reading.id, ks = prediction.current.ks, "reading stored");
    let answer = Recorded {
        reading,
        prediction,
    };
    Ok(((StatusCode::CREATED, answer), stored.map(|s| s.json)))
}

/// All readings, oldest first by `taken_at`, as JSON or, for `Accept: text/csv`,
/// as CSV with one `<chamber>_excavated_m3` column per chamber (empty where a
/// reading left the chamber out).
#[utoipa::path(get, path = "/sites/{site}/readings", tag = "readings",
    params(("site" = String, Path, description = "Site id"), Page),
    responses(
        (status = 200, content(
            (Vec<Reading> = "application/json"),
            (String = "text/csv"))),
        (status = 404, body = ErrorBody),
        (status = 422, description = "`after` names no reading of this site", body = ErrorBody),
    ))]
async fn list_readings(
    State(app): State<AppState>,
    _: Authorized<Viewer>,
    Path(site): Path<String>,
    Query(page): Query<Page>,
    headers: HeaderMap,
) -> Result<Response, AppError> {
    let mut conn = app.db.acquire().await?;
    let site = sites::load(&mut conn, &site).await?;
    if let Some(after) = page.after
        && fetch(&mut conn, &site.id, Filter::id(after))
            .await?
            .is_empty()
    {
        return Err(AppError::invalid(
            "after",
            format!("no reading {after} on this site"),
        ));
    }
    let filter = Filter {
        after: page.after,
        limit: page.limit,
        ..Filter::default()
    };
    let readings = fetch(&mut conn, &site.id, filter).await?;
    let wants_csv = headers
        .get(header::ACCEPT)
        .and_then(|v| v.to_str().ok())
        .is_some_and(|v| v.contains("text/csv"));
    if wants_csv {
        let body = to_csv(&site.config, &readings)?;
        Ok(([(header::CONTENT_TYPE, "text/csv; charset=utf-8")], body).into_response())
    } else {
        Ok(Json(readings).into_response())
    }
}

fn to_csv(site: &SiteConfig, readings: &[Reading]) -> Result<Vec<u8>, AppError> {
    // The config's chambers in its order, then any that only older revisions had.
    let mut chambers: Vec<&str> = site.chambers.iter().map(|c| c.id.as_str()).collect();
    let mut older: Vec<&str> = readings
        .iter()
        .flat_map(|r| r.chambers.iter().map(|c| c.id.as_str()))
        .filter(|id| !chambers.contains(id))
        .collect();
    older.sort_unstable();
    older.dedup();
    chambers.extend(older);

    let mut w = csv::Writer::from_writer(Vec::new());
    let mut header: Vec<String> = ["id", "taken_at", "depth_m", "tilt_ns_deg", "tilt_ew_deg"]
        .map(String::from)
        .to_vec();
    header.extend(chambers.iter().map(|c| format!("{c}_excavated_m3")));
    header.extend(["client_id", "note", "received_at", "site_revision"].map(String::from));
    w.write_record(&header).map_err(anyhow::Error::from)?;
    for r in readings {
        let mut row = vec![
            r.id.to_string(),
            db::time_text(&r.taken_at),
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
        row.extend([
            r.client_id.clone().unwrap_or_default(),
            r.note.clone().unwrap_or_default(),
            db::time_text(&r.received_at),
            r.site_revision.to_string(),
        ]);
        w.write_record(&row).map_err(anyhow::Error::from)?;
    }
    w.into_inner()
        .map_err(|e| AppError::Internal(anyhow::anyhow!("{e}")))
}

#[utoipa::path(get, path = "/sites/{site}/readings/{id}", tag = "readings",
    params(("site" = String, Path, description = "Site id"),
           ("id" = i64, Path, description = "Reading id")),
    responses((status = 200, body = Reading), (status = 404, body = ErrorBody)))]
async fn get_reading(
    State(app): State<AppState>,
    _: Authorized<Viewer>,
    Path((site, id)): Path<(String, i64)>,
) -> Result<Json<Reading>, AppError> {
    let mut conn = app.db.acquire().await?;
    let site = sites::load(&mut conn, &site).await?;
    Ok(Json(one(&mut conn, &site.id, Filter::id(id)).await?))
}
