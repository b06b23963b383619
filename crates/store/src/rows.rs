//! Rows as both backends read them, and the domain values they make: the same
//! columns, the same decoding (each backend's types decode into these).

use chrono::{DateTime, FixedOffset};

use super::{StoreResult, parse_text, parse_time};
use caisson_domain::access::{StoredToken, TokenInfo};
use caisson_domain::alert::{Acknowledgement, Alert};
use caisson_domain::people::UserRef;
use caisson_domain::reading::{
    ChamberVolume, NewReading, Position, Reading, ReadingRef, ReadingsPage, Void,
};
use caisson_domain::secret::StoredSecret;
use caisson_domain::silence::Silence;
use caisson_domain::site::{CalibrationResult, Site};
use caisson_domain::webhook::{Attempt, Delivery, DeliveryStatus, DueDelivery, Webhook};
use caisson_model::band::FitUncertainty;

/// Readings to insert as one batch (`ReadingWrites::insert_readings`), as each
/// backend's insert takes them: each with its void, if void.
pub(super) struct NewRows<'a> {
    pub site: &'a Site,
    pub rows: &'a [(&'a NewReading, Option<&'a Void>)],
    /// As stored: its time text.
    pub received_at: String,
    /// As stored: the actor's text.
    pub recorded_by: &'a str,
}

#[derive(sqlx::FromRow, serde::Deserialize)]
pub(super) struct ReadingRow {
    id: i64,
    site_revision: i64,
    client_id: Option<String>,
    taken_at: String,
    received_at: String,
    depth_m: f64,
    tilt_ns_deg: f64,
    tilt_ew_deg: f64,
    note: Option<String>,
    recorded_by: String,
    void_at: Option<String>,
    void_by: Option<String>,
    void_reason: Option<String>,
    void_user_id: Option<String>,
    void_user_name: Option<String>,
    /// NULL where the reading posted no volume (on PostgreSQL).
    volumes: Option<String>,
}

impl ReadingRow {
    pub(super) fn reading(self) -> StoreResult<Reading> {
        let (positions, ids, excavated): (Vec<i64>, Vec<String>, Vec<f64>) = match &self.volumes {
            Some(json) => serde_json::from_str(json)?,
            None => Default::default(),
        };
        let mut volumes: Vec<_> = positions.into_iter().zip(ids).zip(excavated).collect();
        volumes.sort_unstable_by_key(|((position, _), _)| *position);
        Ok(Reading {
            id: self.id,
            taken_at: parse_time(&self.taken_at)?,
            depth_m: self.depth_m,
            tilt_ns_deg: self.tilt_ns_deg,
            tilt_ew_deg: self.tilt_ew_deg,
            chambers: volumes
                .into_iter()
                .map(|((_, id), excavated_m3)| ChamberVolume { id, excavated_m3 })
                .collect(),
            client_id: self.client_id,
            note: self.note,
            received_at: parse_time(&self.received_at)?,
            site_revision: self.site_revision,
            recorded_by: self.recorded_by,
            void: match (self.void_at, self.void_by, self.void_reason) {
                (Some(at), Some(by), Some(reason)) => Some(Void {
                    at: parse_time(&at)?,
                    by,
                    reason,
                    user: owner_of(self.void_user_id, self.void_user_name),
                }),
                _ => None,
            },
        })
    }
}

/// Readings as their rows come.
pub(super) fn readings_of(rows: Vec<ReadingRow>) -> StoreResult<Vec<Reading>> {
    rows.into_iter().map(ReadingRow::reading).collect()
}

/// Which of a site's readings to fetch; all of them, in `taken_at` order, by default.
#[derive(Default)]
pub(super) struct Filter<'a> {
    pub id: Option<i64>,
    pub client_id: Option<&'a str>,
    pub after: Option<i64>,
    /// Taken at or after this time (µs since the epoch).
    pub since_us: Option<i64>,
    pub limit: Option<u32>,
    /// Newest first, so a `limit` keeps the latest.
    pub newest_first: bool,
    /// Only those not void.
    pub counted: bool,
}

/// The filter of each `ReadingReads` query that fetches whole readings.
impl<'a> Filter<'a> {
    pub fn id(id: i64) -> Self {
        Self {
            id: Some(id),
            ..Self::default()
        }
    }

    pub fn client_id(client_id: &'a str) -> Self {
        Self {
            client_id: Some(client_id),
            ..Self::default()
        }
    }

    pub fn page(page: ReadingsPage) -> Self {
        Self {
            after: page.after,
            limit: page.last.or(page.limit),
            newest_first: page.last.is_some(),
            ..Self::default()
        }
    }

    pub fn latest() -> Self {
        Self {
            limit: Some(1),
            newest_first: true,
            counted: true,
            ..Self::default()
        }
    }

    pub fn first_since(since: DateTime<FixedOffset>) -> Self {
        Self {
            since_us: Some(since.timestamp_micros()),
            limit: Some(1),
            counted: true,
            ..Self::default()
        }
    }
}

/// A position as the columns order readings: the one being recorded will get an
/// id above every stored one.
pub(super) fn order_key(at: &Position) -> (i64, i64) {
    let id = match at.reading {
        ReadingRef::Stored(id) => id,
        ReadingRef::Pending => i64::MAX,
    };
    (at.taken_at_us, id)
}

pub(super) type SiteRow = (String, i64, String, String, String);

pub(super) fn site_from_row(
    (id, revision, created_at, updated_at, config): SiteRow,
) -> StoreResult<Site> {
    Ok(Site {
        id: id.into(),
        revision,
        created_at: parse_time(&created_at)?,
        updated_at: parse_time(&updated_at)?,
        config: serde_json::from_str(&config)?,
    })
}

/// Sites with their current config, then `$tail`.
macro_rules! select_sites {
    ($tail:literal) => {
        concat!(
            "SELECT s.id, s.revision, s.created_at, s.updated_at, r.config
             FROM sites s JOIN site_revisions r ON r.site_id = s.id AND r.revision = s.revision ",
            $tail
        )
    };
}
pub(super) use select_sites;

pub(super) type CalibrationRow = (i64, f64, f64, f64, f64, i64, String, f64, f64, f64, f64);

pub(super) fn calibration_from_row(
    (revision, blade, friction, before, after, used, outliers, bb, bf, ff, s): CalibrationRow,
) -> StoreResult<CalibrationResult> {
    Ok(CalibrationResult {
        blade_factor: blade,
        friction_factor: friction,
        rms_before_m: before,
        rms_after_m: after,
        readings_used: used as usize,
        outliers: serde_json::from_str(&outliers)?,
        site_revision: revision,
        uncertainty: FitUncertainty {
            log_factor_covariance: [[bb, bf], [bf, ff]],
            scatter_m: s,
        },
    })
}

#[derive(sqlx::FromRow, serde::Deserialize)]
pub(super) struct DeliveryRow {
    id: i64,
    event_id: String,
    webhook_id: String,
    change: String,
    kind: String,
    alert_id: i64,
    status: String,
    created_at: String,
    next_attempt_us: i64,
    finished_at: Option<String>,
    recipient: String,
    attempt: Option<i64>,
    started_at: Option<String>,
    duration_ms: Option<i64>,
    status_code: Option<i64>,
    error: Option<String>,
}

#[derive(sqlx::FromRow, serde::Deserialize)]
pub(super) struct PendingRow {
    id: i64,
    webhook_id: String,
    attempts: i64,
    next_attempt_us: i64,
    event_id: String,
    event_type: String,
    body: String,
    url: String,
    secret: String,
    channel_settings: Option<String>,
    recipient: String,
}

/// Deliveries joined with their tries (newest delivery first, tries in order),
/// one delivery each.
pub(super) fn delivered(rows: Vec<DeliveryRow>) -> StoreResult<Vec<Delivery>> {
    let mut out: Vec<Delivery> = Vec::new();
    for row in rows {
        if out.last().is_none_or(|d| d.id != row.id) {
            let status: DeliveryStatus = parse_text(&row.status)?;
            out.push(Delivery {
                id: row.id,
                event_id: row.event_id,
                webhook_id: row.webhook_id,
                change: parse_text(&row.change)?,
                kind: parse_text(&row.kind)?,
                alert_id: row.alert_id,
                status,
                created_at: parse_time(&row.created_at)?,
                next_attempt_at: (status == DeliveryStatus::Pending)
                    .then(|| DateTime::from_timestamp_micros(row.next_attempt_us))
                    .flatten()
                    .map(|t| t.fixed_offset()),
                finished_at: row.finished_at.as_deref().map(parse_time).transpose()?,
                recipient: Some(row.recipient).filter(|r| !r.is_empty()),
                attempts: Vec::new(),
            });
        }
        if let (Some(attempt), Some(started_at), Some(delivery)) =
            (row.attempt, row.started_at, out.last_mut())
        {
            delivery.attempts.push(Attempt {
                attempt,
                at: parse_time(&started_at)?,
                duration_ms: row.duration_ms.unwrap_or(0),
                status_code: row.status_code.and_then(|c| u16::try_from(c).ok()),
                error: row.error,
            });
        }
    }
    Ok(out)
}

impl From<PendingRow> for DueDelivery {
    fn from(r: PendingRow) -> Self {
        DueDelivery {
            id: r.id,
            webhook_id: r.webhook_id,
            attempts: r.attempts,
            next_attempt_us: r.next_attempt_us,
            event_id: r.event_id,
            event_type: r.event_type,
            body: r.body,
            url: r.url,
            secret: StoredSecret::new(r.secret),
            // A channel's settings that do not read back fail its tries, not the outbox.
            channel: r
                .channel_settings
                .map(|s| serde_json::from_str(&s).map_err(|e| e.to_string())),
            recipient: Some(r.recipient).filter(|r| !r.is_empty()),
        }
    }
}

pub(super) type TokenRow = (
    String,
    String,
    String,
    Option<String>,
    String,
    Option<String>,
    Option<String>,
    Option<String>,
    Option<String>,
);

/// A token's owner as joined: its id and, while the user exists, their name.
/// A user as a row names them, by their id and name (both, or none).
fn owner_of(id: Option<String>, name: Option<String>) -> Option<UserRef> {
    Some(UserRef {
        id: id?,
        name: name?,
    })
}

pub(super) fn token_from_row(
    (id, name, role, sites, created_at, revoked_at, owner, owner_name, last_used_at): TokenRow,
) -> StoreResult<TokenInfo> {
    Ok(TokenInfo {
        id,
        name,
        role: parse_text(&role)?,
        sites: parse_sites(sites)?,
        created_at: parse_time(&created_at)?,
        revoked_at: revoked_at.as_deref().map(parse_time).transpose()?,
        owner: owner_of(owner, owner_name),
        last_used_at: last_used_at.as_deref().map(parse_time).transpose()?,
    })
}

pub(super) type StoredTokenRow = (
    String,
    Option<String>,
    Vec<u8>,
    Option<String>,
    Option<String>,
    Option<String>,
);

pub(super) fn stored_token_from_row(
    (role, sites, hash, owner, owner_name, owner_roles): StoredTokenRow,
) -> StoreResult<StoredToken> {
    Ok(StoredToken {
        owner: owner_of(owner, owner_name),
        owner_roles: owner_roles
            .as_deref()
            .map(serde_json::from_str)
            .transpose()?,
        role: parse_text(&role)?,
        sites: parse_sites(sites)?,
        hash,
    })
}

/// `sites` is a JSON array of site ids, or NULL for every site.
fn parse_sites(sites: Option<String>) -> StoreResult<Option<Vec<String>>> {
    Ok(sites.as_deref().map(serde_json::from_str).transpose()?)
}

/// A token's `sites` as stored.
pub(super) fn sites_text(token: &TokenInfo) -> StoreResult<Option<String>> {
    Ok(token
        .sites
        .as_ref()
        .map(serde_json::to_string)
        .transpose()?)
}

pub(super) type WebhookRow = (String, String, String, Option<String>, String);

pub(super) fn webhook_from_row(
    (id, site, url, kinds, created_at): WebhookRow,
) -> StoreResult<Webhook> {
    Ok(Webhook {
        id,
        site,
        url,
        kinds: kinds.as_deref().map(serde_json::from_str).transpose()?,
        created_at: parse_time(&created_at)?,
    })
}

#[derive(sqlx::FromRow, serde::Deserialize)]
pub(super) struct AlertRow {
    id: i64,
    kind: String,
    level: String,
    alert_limit: f64,
    raised_at: String,
    raised_value: f64,
    raised_reading_id: Option<i64>,
    message: String,
    level_since: String,
    level_value: f64,
    level_reading_id: Option<i64>,
    acknowledged_at: Option<String>,
    acknowledged_by: Option<String>,
    acknowledged_comment: Option<String>,
    acknowledged_user_id: Option<String>,
    acknowledged_user_name: Option<String>,
    next_reminder_us: Option<i64>,
    cleared_at: Option<String>,
    cleared_value: Option<f64>,
    cleared_reading_id: Option<i64>,
}

/// A site's alerts (bound as `$1`, which SQLite reads too), then `$tail`.
macro_rules! select_alerts {
    ($tail:literal) => {
        concat!(
            "SELECT id, kind, level, alert_limit, raised_at, raised_value, raised_reading_id,
                    message, level_since, level_value, level_reading_id, acknowledged_at,
                    acknowledged_by, acknowledged_comment, acknowledged_user_id,
                    acknowledged_user_name, next_reminder_us,
                    cleared_at, cleared_value, cleared_reading_id
             FROM alerts WHERE site_id = $1 AND ",
            $tail
        )
    };
}
pub(super) use select_alerts;

impl AlertRow {
    pub(super) fn alert(self) -> StoreResult<Alert> {
        let acknowledged = match (self.acknowledged_at, self.acknowledged_by) {
            (Some(at), Some(by)) => Some(Acknowledgement {
                at: parse_time(&at)?,
                by,
                comment: self.acknowledged_comment.unwrap_or_default(),
                user: owner_of(self.acknowledged_user_id, self.acknowledged_user_name),
            }),
            _ => None,
        };
        Ok(Alert {
            id: self.id,
            kind: parse_text(&self.kind)?,
            open: self.cleared_at.is_none(),
            level: parse_text(&self.level)?,
            limit: self.alert_limit,
            raised_at: parse_time(&self.raised_at)?,
            raised_value: self.raised_value,
            raised_reading_id: self.raised_reading_id,
            message: self.message,
            level_since: parse_time(&self.level_since)?,
            level_value: self.level_value,
            level_reading_id: self.level_reading_id,
            acknowledged,
            next_reminder_at: self
                .next_reminder_us
                .and_then(DateTime::from_timestamp_micros)
                .map(|t| t.fixed_offset()),
            cleared_at: self.cleared_at.as_deref().map(parse_time).transpose()?,
            cleared_value: self.cleared_value,
            cleared_reading_id: self.cleared_reading_id,
        })
    }
}

#[derive(sqlx::FromRow, serde::Deserialize)]
pub(super) struct SilenceRow {
    id: String,
    kinds: Option<String>,
    reason: String,
    created_by: String,
    created_at: String,
    until: String,
    ended_at: Option<String>,
    ended_by: Option<String>,
    created_user_id: Option<String>,
    created_user_name: Option<String>,
}

/// A site's silences (bound as `$1`), then `$tail`.
macro_rules! select_silences {
    ($tail:literal) => {
        concat!(
            "SELECT id, kinds, reason, created_by, created_at, until, ended_at, ended_by,
                    created_user_id, created_user_name
             FROM silences WHERE site_id = $1 AND ",
            $tail
        )
    };
}
pub(super) use select_silences;

impl SilenceRow {
    pub(super) fn silence(self) -> StoreResult<Silence> {
        Ok(Silence {
            id: self.id,
            until: parse_time(&self.until)?,
            kinds: self
                .kinds
                .as_deref()
                .map(serde_json::from_str)
                .transpose()?,
            reason: self.reason,
            by: self.created_by,
            user: owner_of(self.created_user_id, self.created_user_name),
            at: parse_time(&self.created_at)?,
            ended_at: self.ended_at.as_deref().map(parse_time).transpose()?,
            ended_by: self.ended_by,
        })
    }
}
