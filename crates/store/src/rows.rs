//! Rows as both backends read them, and the domain values they make: the same
//! columns, the same decoding (each backend's types decode into these).

mod alarms;

use chrono::{DateTime, FixedOffset};

use super::{StoreResult, parse_text, parse_time};
use caisson_domain::access::{StoredToken, TokenInfo};
use caisson_domain::people::UserRef;
use caisson_domain::reading::{
    ChamberVolume, NewReading, Position, Reading, ReadingRef, ReadingsPage, Void,
};
use caisson_domain::site::{CalibrationResult, Site};
use caisson_domain::webhook::Webhook;
use caisson_model::band::FitUncertainty;

pub(super) use alarms::{
    AlertRow, DeliveryRow, PendingRow, SilenceRow, delivered, select_alerts, select_silences,
};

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
