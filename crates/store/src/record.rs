//! The reads and writes of a site's record: the site, its readings, predictions,
//! back-analyses, forecasts, the values derived for its charts, and what its feeds
//! could not store.

use super::*;
use async_trait::async_trait;
use caisson_domain::actor::Actor;
use caisson_domain::duty::Duty;
use caisson_domain::feed::Rejected;
use caisson_domain::forecast::{Issued, Observed, ScoredShift};
use caisson_domain::history::{Derived, Span};
use caisson_domain::prediction::Prediction;
use caisson_domain::reading::{
    NewReading, Position, Reading, ReadingsPage, StoredVolume, Void, VolumeNeighbours,
};
use caisson_domain::site::{CalibrationResult, Revision, Site, SiteId};
use chrono::{DateTime, FixedOffset};
use std::collections::BTreeMap;

/// `sites`, `site_revisions` and `duties`.
#[async_trait]
pub trait SiteReads: Send {
    /// Who is on duty at the site, if it says.
    async fn duty(&mut self, site_id: &SiteId) -> StoreResult<Option<Duty>>;
    /// The site with its current config.
    async fn site(&mut self, id: &SiteId) -> StoreResult<Option<Site>>;
    /// Every site, oldest first.
    async fn sites(&mut self) -> StoreResult<Vec<Site>>;
    async fn site_exists(&mut self, id: &SiteId) -> StoreResult<bool>;
    /// Every config the site had, oldest first.
    async fn revisions(&mut self, site_id: &SiteId) -> StoreResult<Vec<Revision>>;
}

#[async_trait]
pub trait SiteWrites: Send {
    /// A new site at its first revision.
    async fn insert_site(&mut self, site: &Site) -> StoreResult<()>;
    /// `site.revision` with `site.config` becomes the site's current revision.
    async fn revise_site(&mut self, site: &Site) -> StoreResult<()>;
    /// Replaces who is on duty at the site.
    async fn put_duty(
        &mut self,
        site_id: &SiteId,
        duty: &Duty,
        at: DateTime<FixedOffset>,
    ) -> StoreResult<()>;
}

/// `readings` and `reading_volumes`. A void reading is found by its id or
/// `client_id` and listed, but every other query passes over it: it counts for
/// nothing.
#[async_trait]
pub trait ReadingReads: Send {
    async fn reading(&mut self, site_id: &SiteId, id: i64) -> StoreResult<Option<Reading>>;
    async fn reading_by_client_id(
        &mut self,
        site_id: &SiteId,
        client_id: &str,
    ) -> StoreResult<Option<Reading>>;
    /// Which of `client_ids` the site's readings hold already, in one read.
    async fn stored_client_ids(
        &mut self,
        site_id: &SiteId,
        client_ids: &[&str],
    ) -> StoreResult<Vec<String>>;
    /// In `taken_at` order, then arrival; void ones too.
    async fn readings(&mut self, site_id: &SiteId, page: ReadingsPage)
    -> StoreResult<Vec<Reading>>;
    /// Asks, among the reads gathered ahead ([`ReadAhead`]), for the id of the
    /// next reading inserted (PostgreSQL's sequence), so that its insert waits
    /// for no answer; nothing elsewhere.
    async fn reserve_reading_id(&mut self) -> StoreResult<()>;
    /// The latest by `taken_at` (the last to arrive among equal ones).
    async fn latest_reading(&mut self, site_id: &SiteId) -> StoreResult<Option<Reading>>;
    /// The latest reading's id and `taken_at`, without its volumes.
    async fn latest_taken_at(
        &mut self,
        site_id: &SiteId,
    ) -> StoreResult<Option<(i64, DateTime<FixedOffset>)>>;
    /// The first taken at or after `since`.
    async fn first_reading_since(
        &mut self,
        site_id: &SiteId,
        since: DateTime<FixedOffset>,
    ) -> StoreResult<Option<Reading>>;
    /// The site's counted (not void) readings: one row, kept as they are stored.
    async fn reading_count(&mut self, site_id: &SiteId) -> StoreResult<i64>;
    /// For each chamber `r` posts, the stored volumes just before and after it.
    async fn volume_neighbours(
        &mut self,
        site_id: &SiteId,
        r: &NewReading,
    ) -> StoreResult<Vec<VolumeNeighbours>>;
    /// The counted volumes of `chambers` that a batch of readings taken from
    /// `from_us` to `to_us` (UTC µs) is checked against: those taken within the
    /// span, and each chamber's latest at or before it and first after it, in one
    /// read (`domain::reading::VolumeOrder`).
    async fn volumes_around(
        &mut self,
        site_id: &SiteId,
        chambers: &[&str],
        from_us: i64,
        to_us: i64,
    ) -> StoreResult<Vec<StoredVolume>>;
    /// At each position, each of `chambers`' latest stored volume up to there
    /// (absent when it was never posted); in one query.
    async fn posted_volumes(
        &mut self,
        site_id: &SiteId,
        chambers: &[&str],
        at: &[Position],
    ) -> StoreResult<Vec<BTreeMap<String, f64>>>;
}

#[async_trait]
pub trait ReadingWrites: Send {
    /// Stores `r` (already checked) with the site's current revision, as posted by
    /// `recorded_by`, with what the charts draw of it when `derived` of its id
    /// says (else it is derived later).
    async fn insert_reading(
        &mut self,
        site: &Site,
        r: &NewReading,
        received_at: DateTime<FixedOffset>,
        recorded_by: &Actor,
        derived: &(dyn Fn(i64) -> Option<Derived> + Sync),
    ) -> StoreResult<Reading>;
    /// Stores a batch of readings (already checked), each void when it has a
    /// `Void`, in a statement per thousand rows; answers their ids in order.
    async fn insert_readings(
        &mut self,
        site: &Site,
        rows: &[(&NewReading, Option<&Void>)],
        received_at: DateTime<FixedOffset>,
        recorded_by: &Actor,
    ) -> StoreResult<Vec<i64>>;
    /// Voids a reading not void yet; `false` when there is none such.
    async fn void_reading(&mut self, site_id: &SiteId, id: i64, void: &Void) -> StoreResult<bool>;
}

/// `predictions`: one per site.
#[async_trait]
pub trait PredictionReads: Send {
    /// The stored prediction as the JSON text it was stored as.
    async fn prediction_json(&mut self, site_id: &SiteId) -> StoreResult<Option<String>>;
}

#[async_trait]
pub trait PredictionWrites: Send {
    /// Replaces the site's prediction; `json` is `prediction` as served.
    async fn put_prediction(
        &mut self,
        site_id: &SiteId,
        prediction: &Prediction,
        json: &str,
    ) -> StoreResult<()>;
    /// The site has no prediction any more (no reading counts).
    async fn delete_prediction(&mut self, site_id: &SiteId) -> StoreResult<()>;
}

/// `calibrations`: every back-analysis of a site.
#[async_trait]
pub trait CalibrationReads: Send {
    /// The site's latest back-analysis.
    async fn latest_calibration(
        &mut self,
        site_id: &SiteId,
    ) -> StoreResult<Option<CalibrationResult>>;
}

#[async_trait]
pub trait CalibrationWrites: Send {
    /// Records a back-analysis, whose factors `result.site_revision` carries.
    async fn insert_calibration(
        &mut self,
        site_id: &SiteId,
        result: &CalibrationResult,
        at: DateTime<FixedOffset>,
    ) -> StoreResult<()>;
}

/// `rejected`: what a feed could not store for good.
#[async_trait]
pub trait RejectedReads: Send {
    /// The site's latest `limit`, newest first.
    async fn rejected(&mut self, site_id: &SiteId, limit: u32) -> StoreResult<Vec<Rejected>>;
}

#[async_trait]
pub trait RejectedWrites: Send {
    async fn record_rejected(&mut self, site_id: &SiteId, rejected: &Rejected) -> StoreResult<()>;
}

/// What the charts and the back-analysis read of a long history without reading
/// it whole (`readings`' derived columns), and the automatic re-fits (`refits`).
#[async_trait]
pub trait HistoryReads: Send {
    /// The counted readings taken from `from_us` to `to_us` (UTC µs, both
    /// included), in spans of `span_us` from `from_us`, oldest first: each
    /// reading its own when `span_us` is 1.
    async fn spans(
        &mut self,
        site_id: &SiteId,
        from_us: i64,
        to_us: i64,
        span_us: i64,
    ) -> StoreResult<Vec<Span>>;
    /// How many counted readings were taken from `from_us` to `to_us`, and when
    /// the first of them was (UTC µs).
    async fn readings_between(
        &mut self,
        site_id: &SiteId,
        from_us: i64,
        to_us: i64,
    ) -> StoreResult<(i64, Option<i64>)>;
    /// How many counted readings the site has, counting no further than
    /// `at_most`, and when the first and the latest were taken (UTC µs): what a
    /// back-analysis needs to know of its history, at the cost of `at_most` rows.
    async fn extent(
        &mut self,
        site_id: &SiteId,
        at_most: i64,
    ) -> StoreResult<(i64, Option<(i64, i64)>)>;
    /// Every counted reading's position and survey (no volumes), oldest first.
    async fn surveys(&mut self, site_id: &SiteId) -> StoreResult<Vec<Survey>>;
    /// The surveys of the counted readings sampled `apart_us` apart, oldest first:
    /// the first, each next the first taken at least `apart_us` after the one
    /// before, and the latest; each with how many counted readings it stands for
    /// (itself and those after it up to the next).
    async fn surveys_apart(
        &mut self,
        site_id: &SiteId,
        apart_us: i64,
    ) -> StoreResult<Vec<(Survey, i64)>>;
    /// The counted readings taken from `from_us` until before `to_us`, oldest first.
    async fn counted_between(
        &mut self,
        site_id: &SiteId,
        from_us: i64,
        to_us: i64,
    ) -> StoreResult<Vec<Reading>>;
    /// The latest counted reading taken before `to_us`.
    async fn last_before(&mut self, site_id: &SiteId, to_us: i64) -> StoreResult<Option<Reading>>;
    /// Sites with counted readings whose derived values are not computed yet.
    async fn sites_to_derive(&mut self) -> StoreResult<Vec<SiteId>>;
    /// The earliest counted reading of the site not derived yet, and the counted
    /// readings after it: `limit` in all, oldest first.
    async fn to_derive(&mut self, site_id: &SiteId, limit: u32) -> StoreResult<Vec<Reading>>;
    /// How many counted readings of the site are not derived yet.
    async fn underived(&mut self, site_id: &SiteId) -> StoreResult<i64>;
}

/// What the forecasts read of the record: the recent readings, the forecast in
/// force at an instant, the readings around one, and the scored shifts.
#[async_trait]
pub trait ForecastReads: Send {
    /// The counted readings taken from `from_us` on, oldest first.
    async fn observed_since(
        &mut self,
        site_id: &SiteId,
        from_us: i64,
    ) -> StoreResult<Vec<Observed>>;
    /// The forecast of the latest counted reading at or before `at_us`: `None`
    /// where there is none, or its prediction was never stored (an imported row).
    async fn forecast_in_force(
        &mut self,
        site_id: &SiteId,
        at_us: i64,
    ) -> StoreResult<Option<Issued>>;
    /// The latest counted reading at or before `at_us` and the first at or after
    /// it: `(taken_at_us, depth_m)`.
    async fn depths_around(
        &mut self,
        site_id: &SiteId,
        at_us: i64,
    ) -> StoreResult<[Option<(i64, f64)>; 2]>;
    /// The latest `limit` scored shifts (every one for `None`), newest first.
    async fn scored_shifts(
        &mut self,
        site_id: &SiteId,
        limit: Option<u32>,
    ) -> StoreResult<Vec<ScoredShift>>;
}

#[async_trait]
pub trait ForecastWrites: Send {
    /// What the prediction from the reading forecast (replacing what an earlier
    /// prediction from it did).
    async fn put_forecast(&mut self, reading_id: i64, issued: &Issued) -> StoreResult<()>;
    /// A shift scored; once (a shift scored already stays as it was).
    async fn record_shift(&mut self, site_id: &SiteId, shift: &ScoredShift) -> StoreResult<()>;
}

/// A counted reading as a back-analysis first sees it: where it stands and what
/// was surveyed, without its volumes.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Survey {
    pub id: i64,
    pub taken_at_us: i64,
    pub depth_m: f64,
    pub tilt_ns_deg: f64,
    pub tilt_ew_deg: f64,
}

#[async_trait]
pub trait HistoryWrites: Send {
    async fn set_derived(&mut self, derived: &[Derived]) -> StoreResult<()>;
    /// The counted readings after `at` are to be derived again (a reading before
    /// them was stored late or voided, which changes the volumes they hold).
    async fn underive_after(&mut self, site_id: &SiteId, at: &Position) -> StoreResult<()>;
    /// The site's automatic re-fit is due (once, however often asked before it runs).
    async fn request_refit(&mut self, site_id: &SiteId, due_us: i64, by: &Actor)
    -> StoreResult<()>;
    /// Claims for `claimant` until `until_us` the re-fit due first that no live
    /// claim holds at `now_us`: its site and who asked for it.
    async fn claim_refit(
        &mut self,
        claimant: &str,
        now_us: i64,
        until_us: i64,
    ) -> StoreResult<Option<(SiteId, Actor)>>;
    /// The re-fit `claimant` holds is done (`done`) or given back to be tried again.
    async fn end_refit(&mut self, site_id: &SiteId, claimant: &str, done: bool) -> StoreResult<()>;
}
