//! What a read session and a write transaction offer: every table's reads, and its
//! writes with what they changed.

use super::*;
use async_trait::async_trait;
use bytes::Bytes;
use caisson_domain::site::SiteId;

/// Everything a session can read.
pub trait Reads:
    ReadAhead
    + SiteReads
    + ReadingReads
    + PredictionReads
    + CalibrationReads
    + AlertReads
    + SilenceReads
    + WebhookReads
    + OutboxReads
    + TokenReads
    + UserReads
    + AuditReads
    + HistoryReads
    + ForecastReads
    + RejectedReads
{
}

impl<T> Reads for T where
    T: ReadAhead
        + SiteReads
        + ReadingReads
        + HistoryReads
        + CalibrationReads
        + PredictionReads
        + AlertReads
        + SilenceReads
        + WebhookReads
        + OutboxReads
        + TokenReads
        + UserReads
        + AuditReads
        + ForecastReads
        + RejectedReads
{
}

/// A write transaction: it reads what it has written, and commits all or nothing.
#[async_trait]
pub trait Writes:
    Reads
    + SiteWrites
    + ReadingWrites
    + PredictionWrites
    + CalibrationWrites
    + AlertWrites
    + SilenceWrites
    + WebhookWrites
    + OutboxWrites
    + TokenWrites
    + UserWrites
    + AuditWrites
    + HistoryWrites
    + ForecastWrites
    + RejectedWrites
{
    /// Commits, and answers what the transaction changed besides its rows.
    async fn commit(self: Box<Self>) -> StoreResult<Effects>;

    /// Rolls back now. A transaction dropped uncommitted is rolled back too, but
    /// only when its connection is next used: until then it holds its row locks.
    async fn rollback(self: Box<Self>) -> StoreResult<()>;
}

/// What a write transaction changed that is kept or waited on beside the
/// database: recorded by the statements that change it, as they run, and answered
/// by the commit, so no caller has to say what it did.
#[derive(Debug, Default, Clone, PartialEq)]
pub struct Effects {
    /// The prediction each site now serves, as stored: its JSON, or `None` where
    /// it was deleted.
    pub predictions: Vec<(SiteId, Option<Bytes>)>,
    /// Alert events queued for the webhooks.
    pub queued: usize,
    /// Work left for the background jobs: readings to derive, a re-fit requested.
    pub jobs: bool,
}

impl Effects {
    pub(crate) fn prediction(&mut self, site_id: &SiteId, json: Option<&str>) {
        self.predictions.retain(|(id, _)| id != site_id);
        self.predictions.push((
            site_id.clone(),
            json.map(|j| Bytes::copy_from_slice(j.as_bytes())),
        ));
    }
}
