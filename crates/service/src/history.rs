//! A site's history at a cost that does not grow with it: a chart's window read
//! as spans, exports read in pages, and the background jobs that keep it so (what
//! the charts draw of each reading, and the automatic re-fits).

use std::collections::BTreeMap;
use std::time::Duration;

use chrono::{DateTime, FixedOffset, TimeDelta};
use tokio_util::sync::CancellationToken;

use super::prediction::stored;
use super::{Service, ServiceError, ServiceResult, load};
use caisson_domain::audit::AuditEntry;
use caisson_domain::history::{Derived, Span, span_us};
use caisson_domain::prediction::Prediction;
use caisson_domain::reading::{Reading, ReadingsPage, VolumeLedger};
use caisson_domain::site::{Site, SiteId};
use caisson_model::SiteConfig;

/// Rows an export reads at a time: its memory, whatever the history.
pub const PAGE: u32 = 1_000;
/// Readings derived in one turn of the site's lock (a fraction of a millisecond
/// of model work each), so that the site's posts wait little behind a back-fill.
const DERIVE_BATCH: u32 = 500;
/// How long a claimed re-fit is held before another process may take it over.
const REFIT_CLAIM: TimeDelta = TimeDelta::minutes(5);
/// The jobs look for work this often even when nothing wakes them (work another
/// process queued, a re-fit given back).
const JOBS_POLL: Duration = Duration::from_secs(2);

/// What a chart of a site draws: its stored prediction, the time of the reading
/// it starts from, and the counted readings of the window as spans.
pub struct ChartData {
    pub site: Site,
    pub prediction: Prediction,
    pub start: DateTime<FixedOffset>,
    pub spans: Vec<Span>,
}

impl Service {
    /// The chart data of the `hours` up to the prediction's reading (every
    /// reading when `None`): one query of at most two spans a pixel column,
    /// whatever the history.
    pub async fn chart_data(
        &self,
        site_id: &SiteId,
        hours: Option<f64>,
    ) -> ServiceResult<ChartData> {
        let mut conn = self.store.read().await?;
        let site = load(&mut *conn, site_id).await?;
        let prediction = stored(&mut *conn, &site.id).await?.ok_or_else(|| {
            ServiceError::not_found(format!("chart for {:?} (no reading yet)", site.id))
        })?;
        let start = conn
            .reading(&site.id, prediction.reading_id)
            .await?
            .ok_or_else(|| ServiceError::internal("the prediction's reading is not stored"))?
            .taken_at;
        let to_us = start.timestamp_micros();
        let from_us = match hours {
            Some(h) => to_us.saturating_sub((h * 3.6e9).min(i64::MAX as f64) as i64),
            None => i64::MIN,
        };
        let (readings, first_us) = conn.readings_between(&site.id, from_us, to_us).await?;
        let from_us = from_us.max(first_us.unwrap_or(to_us));
        let spans = conn
            .spans(&site.id, from_us, to_us, span_us(to_us - from_us, readings))
            .await?;
        Ok(ChartData {
            site,
            prediction,
            start,
            spans,
        })
    }

    /// The readings after `after` in `taken_at` order, at most `limit`, void
    /// ones too: an export's next page.
    pub async fn readings_page(
        &self,
        site_id: &SiteId,
        after: Option<i64>,
        limit: u32,
    ) -> ServiceResult<Vec<Reading>> {
        let mut conn = self.store.read().await?;
        let page = ReadingsPage {
            after,
            limit: Some(limit),
            last: None,
        };
        Ok(conn.readings(site_id, page).await?)
    }

    /// The ids of every chamber any revision of the site had: the export's
    /// columns, known before its first row.
    pub async fn chambers_ever(&self, site: &Site) -> ServiceResult<Vec<String>> {
        let mut conn = self.store.read().await?;
        let mut chambers: Vec<String> = site.config.chambers.iter().map(|c| c.id.clone()).collect();
        let mut older: Vec<String> = conn
            .revisions(&site.id)
            .await?
            .into_iter()
            .flat_map(|r| r.config.chambers.into_iter().map(|c| c.id))
            .filter(|id| !chambers.contains(id))
            .collect();
        older.sort_unstable();
        older.dedup();
        chambers.extend(older);
        Ok(chambers)
    }

    /// The site's audit entries before the entry `before` (from the latest when
    /// `None`), newest first, at most `limit`, each with its id.
    pub async fn audit_page(
        &self,
        site_id: &SiteId,
        before: Option<i64>,
        limit: u32,
    ) -> ServiceResult<Vec<(i64, AuditEntry)>> {
        let mut conn = self.store.read().await?;
        let site = load(&mut *conn, site_id).await?;
        Ok(conn.audit(&site.id, before, limit).await?)
    }

    /// The background jobs of long histories, until `cancel`: what the charts
    /// draw of each reading not derived yet, then the re-fits due, after every
    /// write that leaves some and every [`JOBS_POLL`]. One job at a time, so at
    /// most one of the model's runs is theirs and the posts keep the others.
    pub async fn run_jobs(self, claimant: String, cancel: CancellationToken) {
        loop {
            if let Err(e) = self.derive_all().await {
                tracing::warn!(error = %e, "deriving readings failed; tried again");
            }
            loop {
                match self.refit_due(&claimant).await {
                    Ok(true) => continue,
                    Ok(false) => break,
                    Err(e) => {
                        tracing::warn!(error = %e, "an automatic re-fit failed; tried again");
                        break;
                    }
                }
            }
            tokio::select! {
                () = cancel.cancelled() => return,
                () = self.jobs.notified() => {}
                () = self.clock.sleep(JOBS_POLL) => {}
            }
        }
    }

    /// Derives every site's readings that are not, a batch at a time.
    async fn derive_all(&self) -> ServiceResult<()> {
        let sites = self.store.read().await?.sites_to_derive().await?;
        for site_id in sites {
            while self.derive_batch(&site_id).await? > 0 {}
        }
        Ok(())
    }

    /// Derives the site's earliest readings not derived yet, and the readings
    /// after them, [`DERIVE_BATCH`] in all, with the revision each was stored
    /// with; answers how many. Under the site's lock, so that no late reading or
    /// void changes them between their read and their write.
    pub async fn derive_batch(&self, site_id: &SiteId) -> ServiceResult<usize> {
        let (_, mut write) = self.begin(site_id).await?;
        let conn = write.reads();
        let batch = conn.to_derive(site_id, DERIVE_BATCH).await?;
        let Some(first) = batch.first() else {
            return Ok(0);
        };
        let configs: BTreeMap<i64, SiteConfig> = conn
            .revisions(site_id)
            .await?
            .into_iter()
            .map(|r| (r.revision, r.config))
            .collect();
        let mut chambers: Vec<&str> = configs
            .values()
            .flat_map(|c| c.chambers.iter().map(|c| c.id.as_str()))
            .collect();
        chambers.sort_unstable();
        chambers.dedup();
        let posted = conn
            .posted_volumes(site_id, &chambers, &[first.entry().position()])
            .await?
            .pop()
            .unwrap_or_default();
        let derived = self
            .model_runs
            .run(move |_| {
                let mut ledger = VolumeLedger::new(posted);
                batch
                    .iter()
                    .filter_map(|r| {
                        ledger.post(&r.chambers);
                        let config = configs.get(&r.site_revision)?;
                        Some(Derived::of(
                            r.id,
                            config,
                            &ledger.state_at(config, &r.entry()),
                        ))
                    })
                    .collect::<Vec<_>>()
            })
            .await?;
        if derived.is_empty() {
            return Err(ServiceError::internal("readings of a revision not stored"));
        }
        let mut tx = write.transaction().await?;
        tx.set_derived(&derived).await?;
        tx.commit().await?;
        Ok(derived.len())
    }

    /// Claims the re-fit due first, if any, and runs it (its store ends the
    /// claim); answers whether there was one.
    async fn refit_due(&self, claimant: &str) -> ServiceResult<bool> {
        let now = self.clock.now();
        let claimed = {
            let mut tx = self.store.write().await?;
            let until = now + REFIT_CLAIM;
            let claimed = tx
                .claim_refit(claimant, now.timestamp_micros(), until.timestamp_micros())
                .await?;
            tx.commit().await?;
            claimed
        };
        let Some((site_id, by)) = claimed else {
            return Ok(false);
        };
        let outcome = self
            .calibrate_for(
                &site_id,
                &by,
                "every N readings",
                Some(claimant.to_string()),
            )
            .await;
        // Stored, the claim ended with it; else it is given back to be tried
        // again (the site changed meanwhile), or dropped when no fit can be made.
        let done = match outcome {
            Ok(_) => return Ok(true),
            Err(ServiceError::Invalid { message, .. }) => {
                tracing::warn!(site = %site_id, %message, "automatic calibration skipped");
                true
            }
            Err(e) => {
                tracing::warn!(site = %site_id, error = %e, "automatic calibration to try again");
                false
            }
        };
        let mut tx = self.store.write().await?;
        tx.end_refit(&site_id, claimant, done).await?;
        tx.commit().await?;
        // One given back waits for the next round, so a failure does not spin.
        Ok(done)
    }
}
