//! Survey readings: recorded, listed, read.

use std::collections::HashSet;

use chrono::{DateTime, FixedOffset};

use super::alerts::silenced_for;
use super::prediction::{RunInputs, model_input, stored};
use super::{Service, ServiceError, ServiceResult, load};
use caisson_domain::access::Caller;
use caisson_domain::actor::Actor;
use caisson_domain::alert::{Change, Transition};
use caisson_domain::audit::{Action, AuditEntry};
use caisson_domain::people::UserRef;
use caisson_domain::reading::{
    ImportRow, Imported, NewReading, Position, Reading, ReadingRef, ReadingsPage, Recorded, Void,
    VoidRequest, Voided, VolumeOrder, check_volume_order,
};
use caisson_domain::site::{Site, SiteId};
use caisson_domain::time;
use caisson_model::calibrate::MIN_READINGS;
use caisson_store::{Reads, SiteWrite, Writes};

/// Every rule of a reading, those against the stored readings included.
pub(super) async fn check(
    conn: &mut dyn Reads,
    site: &Site,
    r: &NewReading,
    now: DateTime<FixedOffset>,
) -> ServiceResult<()> {
    r.validate(&site.config, now)?;
    let neighbours = conn.volume_neighbours(&site.id, r).await?;
    Ok(check_volume_order(r, &neighbours)?)
}

/// How a post of a reading begins: as a retry of one stored already, which is
/// answered as stored, or as a new one.
enum Begin {
    Replay(Recorded),
    Proceed(Site, SiteWrite),
}

impl Service {
    /// Records a reading with the prediction it leads to: a 201 (`true`) means the
    /// reading, its prediction and the alert events they raise are on disk; a
    /// `client_id` seen before answers what is stored (`false`) and stores nothing.
    pub async fn record_reading(
        &self,
        site_id: &SiteId,
        input: NewReading,
        by: &Actor,
    ) -> ServiceResult<(Recorded, bool)> {
        input.check_texts()?;
        let (service, site_id, by) = (self.clone(), site_id.clone(), by.clone());
        self.detached(async move {
            let (site, mut write) = match service.begin_reading(&site_id, &input).await? {
                Begin::Replay(recorded) => return Ok((recorded, false)),
                Begin::Proceed(site, write) => (site, write),
            };
            let now = service.clock.now();
            check(write.reads(), &site, &input, now).await?;
            // The model runs on the site as read, with the reading counted in: the
            // site's lock keeps both as they are until the commit.
            let with = RunInputs {
                pending: &[&input],
                ..RunInputs::default()
            };
            let predicted = service
                .predict(write.reads(), &site, with)
                .await?
                .ok_or_else(|| ServiceError::internal("no prediction with a reading"))?;
            let refit_due = refit_due(write.reads(), &site).await?;
            let mut tx = write.transaction().await?;
            // What the charts draw of it: the prediction has it when the reading is
            // the latest; one taken earlier changes what the readings after it
            // hold, and those are derived again in the background.
            let derived = |id| predicted.derived(id);
            let reading = tx.insert_reading(&site, &input, now, &by, &derived).await?;
            if derived(reading.id).is_none() {
                tx.underive_after(&site.id, &reading.entry().position())
                    .await?
            }
            if refit_due {
                tx.request_refit(&site.id, now.timestamp_micros(), &by)
                    .await?;
            }
            let prediction = predicted.store(&mut *tx, Some(reading.id)).await?;
            tx.record_audit(Some(&site.id), &recorded(&reading, &by))
                .await?;
            tx.commit().await?;
            tracing::info!(site = %site.id, reading = reading.id, ks = prediction.current.ks,
                "reading stored");
            Ok((
                Recorded {
                    reading,
                    prediction,
                },
                true,
            ))
        })
        .await
    }

    /// Begins the write of `input`, unless its `client_id` is stored already: a
    /// retry of a post whose answer was lost.
    async fn begin_reading(&self, site_id: &SiteId, input: &NewReading) -> ServiceResult<Begin> {
        let (site, mut write) = self.begin_post(site_id, input).await?;
        let Some(client_id) = input.client_id.as_deref() else {
            return Ok(Begin::Proceed(site, write));
        };
        let Some(reading) = write
            .reads()
            .reading_by_client_id(&site.id, client_id)
            .await?
        else {
            return Ok(Begin::Proceed(site, write));
        };
        if !input.is_stored_as(&reading) {
            return Err(ServiceError::ClientIdReused(client_id.to_string()));
        }
        let prediction = stored(write.reads(), &site.id)
            .await?
            .ok_or_else(|| ServiceError::internal("a reading without a prediction"))?;
        Ok(Begin::Replay(Recorded {
            reading,
            prediction,
        }))
    }

    /// Begins the write of a post of `input` as [`Service::begin`] does, with what
    /// it reads next read ahead (where reads are gathered): with the site, as
    /// the site was last seen, and again once it is loaded if it has changed.
    async fn begin_post(
        &self,
        site_id: &SiteId,
        input: &NewReading,
    ) -> ServiceResult<(Site, SiteWrite)> {
        let mut unloaded = self
            .store
            .lock_for_write(site_id, self.after_commit.clone())
            .await?;
        let seen = self
            .sites_seen
            .lock()
            .ok()
            .and_then(|s| s.get(site_id).cloned());
        if let Some(seen) = &seen {
            read_ahead(unloaded.reads(), seen, input, true, self.clock.now()).await?;
        }
        let (site, mut write) = unloaded
            .site()
            .await?
            .ok_or_else(|| ServiceError::not_found(format!("site {site_id:?}")))?;
        if seen.as_ref() != Some(&site) {
            read_ahead(write.reads(), &site, input, false, self.clock.now()).await?;
            if let Ok(mut seen) = self.sites_seen.lock() {
                seen.insert(site_id.clone(), site.clone());
            }
        }
        Ok((site, write))
    }

    /// Voids a reading: it stays listed with who, when and why, and the site's
    /// prediction and alerts are those of the latest reading that is not void, stored
    /// in the same transaction.
    pub async fn void_reading(
        &self,
        site_id: &SiteId,
        id: i64,
        input: VoidRequest,
        by: &Caller,
    ) -> ServiceResult<Voided> {
        let void = Void {
            at: self.clock.now(),
            by: by.by.to_string(),
            reason: input.checked_reason()?.to_string(),
            user: by.user.clone(),
        };
        let (service, site_id, by) = (self.clone(), site_id.clone(), by.by.clone());
        self.detached(async move {
            let (site, mut write) = service.begin(&site_id).await?;
            let mut reading = write
                .reads()
                .reading(&site.id, id)
                .await?
                .ok_or_else(|| ServiceError::not_found(format!("reading {id}")))?;
            if let Some(earlier) = &reading.void {
                return Err(ServiceError::Conflict(format!(
                    "reading {id} was voided at {} by {}",
                    time::time_text(&earlier.at),
                    earlier.by
                )));
            }
            // The model must not see the void reading, and must not run in a write
            // transaction, which every site's writes wait for: its input is read
            // in a rehearsal of the void, and the void made again with the
            // prediction after the model has run.
            let input = {
                let mut rehearsal = write.rehearsal().await?;
                void_in(&mut *rehearsal, &site.id, id, &void).await?;
                let input = model_input(&mut *rehearsal, &site, RunInputs::default()).await?;
                rehearsal.end().await?;
                input
            };
            let predicted = match input {
                Some(input) => Some(input.run(&service.model_runs, &*service.clock).await?),
                None => None,
            };
            let mut tx = write.transaction().await?;
            void_in(&mut *tx, &site.id, id, &void).await?;
            tx.underive_after(&site.id, &reading.entry().position())
                .await?;
            let prediction = match predicted {
                Some(predicted) => Some(predicted.store(&mut *tx, None).await?),
                None => {
                    nothing_counts(&mut *tx, &site.id, void.at).await?;
                    None
                }
            };
            tx.record_audit(Some(&site.id), &voided(id, &void, &by))
                .await?;
            tx.commit().await?;
            tracing::info!(site = %site.id, reading = id, reason = %void.reason, "reading voided");
            reading.void = Some(void);
            Ok(Voided {
                reading,
                prediction,
            })
        })
        .await
    }

    /// Imports the rows of a spreadsheet, all or nothing: each is checked as a posted
    /// reading is, against the stored readings and the rows before it, and a
    /// refusal names its row; a row whose `client_id` is stored already is skipped,
    /// one with a void reason is stored void, by `by` and the person behind it
    /// (`user`, `None` for a feed). The rows are checked in memory
    /// against the stored volumes around them, read once, and stored with
    /// multi-row statements; the prediction is run once, for the latest of them,
    /// and stored in the same transaction.
    pub async fn import_readings(
        &self,
        site_id: &SiteId,
        rows: Vec<ImportRow>,
        by: &Actor,
        user: Option<&UserRef>,
    ) -> ServiceResult<Imported> {
        for row in &rows {
            row.check_texts()?;
        }
        let (service, site_id, by) = (self.clone(), site_id.clone(), by.clone());
        let user = user.cloned();
        self.detached(async move {
            let (site, mut write) = service.begin(&site_id).await?;
            let now = service.clock.now();
            let batch = checked_rows(write.reads(), &site, &rows, now, (&by, &user)).await?;
            // The model must not run in a write transaction (see `void_reading`): it
            // runs first, with the rows that will count as pending readings.
            let counted: Vec<&NewReading> = batch
                .iter()
                .filter(|(_, void)| void.is_none())
                .map(|(row, _)| &row.reading)
                .collect();
            let predicted = match batch.is_empty() {
                false => {
                    let with = RunInputs {
                        pending: &counted,
                        ..RunInputs::default()
                    };
                    service.predict(write.reads(), &site, with).await?
                }
                true => None,
            };
            let mut tx = write.transaction().await?;
            let rows_in: Vec<(&NewReading, Option<&Void>)> = batch
                .iter()
                .map(|(row, void)| (&row.reading, void.as_ref()))
                .collect();
            let ids = tx.insert_readings(&site, &rows_in, now, &by).await?;
            let by = &by;
            let audit: Vec<AuditEntry> = batch
                .iter()
                .zip(&ids)
                .flat_map(|((row, void), &id)| {
                    let reading = Reading::stored(id, &row.reading, now, site.revision, by);
                    std::iter::once(recorded(&reading, by))
                        .chain(void.iter().map(move |v| voided(id, v, by)))
                })
                .collect();
            tx.record_audits(Some(&site.id), &audit).await?;
            let (imported, skipped) = (ids.len(), rows.len() - ids.len());
            // The rows are derived in the background, and so are the readings
            // after the earliest of them.
            if let Some(first) = rows.iter().map(|r| r.reading.taken_at).min() {
                let at = Position {
                    taken_at_us: first.timestamp_micros(),
                    reading: ReadingRef::Stored(0),
                };
                tx.underive_after(&site.id, &at).await?;
            }
            let prediction = match predicted {
                Some(predicted) => {
                    let latest = latest_counted(&batch, &ids);
                    Some(predicted.store(&mut *tx, latest).await?)
                }
                None => stored(&mut *tx, &site.id).await?,
            };
            tx.commit().await?;
            tracing::info!(site = %site.id, imported, skipped, "readings imported");
            Ok(Imported {
                imported,
                skipped,
                prediction,
            })
        })
        .await
    }

    pub async fn reading(&self, site_id: &SiteId, id: i64) -> ServiceResult<Reading> {
        let mut conn = self.store.read().await?;
        let site = load(&mut *conn, site_id).await?;
        conn.reading(&site.id, id)
            .await?
            .ok_or_else(|| ServiceError::not_found("reading"))
    }

    /// The site and its readings in `taken_at` order, a page of them when asked.
    pub async fn readings(
        &self,
        site_id: &SiteId,
        page: ReadingsPage,
    ) -> ServiceResult<(Site, Vec<Reading>)> {
        if page.limit.is_some() && page.last.is_some() {
            return Err(ServiceError::Invalid {
                field: Some("last".into()),
                message: "give limit (the first readings) or last (the latest), not both".into(),
            });
        }
        let mut conn = self.store.read().await?;
        let site = load(&mut *conn, site_id).await?;
        if let Some(after) = page.after
            && conn.reading(&site.id, after).await?.is_none()
        {
            return Err(ServiceError::Invalid {
                field: Some("after".into()),
                message: format!("no reading {after} on this site"),
            });
        }
        let readings = conn.readings(&site.id, page).await?;
        Ok((site, readings))
    }
}

/// Asks at once, where reads are gathered ([`caisson_store::ReadAhead`]: on
/// PostgreSQL, whose every statement is a round trip), what a post of `input`
/// to `site` reads next (the site itself too with `with_site`), as if it were
/// the site's latest reading (as most are): a reading stored with its
/// `client_id`, the volume-order check's neighbours, the model's input, the
/// re-fit's count and the id it will be stored under. Whatever the post asks
/// otherwise is asked when it does; nothing else changes.
async fn read_ahead(
    conn: &mut dyn Reads,
    site: &Site,
    input: &NewReading,
    with_site: bool,
    now: DateTime<FixedOffset>,
) -> ServiceResult<()> {
    // A value out of bounds is refused by the check as before: no statement with
    // it may fail the transaction first.
    if input.validate(&site.config, now).is_err() || !conn.gather() {
        return Ok(());
    }
    // Each answers nothing now: what it asked is noted.
    if with_site {
        conn.site(&site.id).await.ok();
    }
    if let Some(client_id) = &input.client_id {
        conn.reading_by_client_id(&site.id, client_id).await.ok();
    }
    conn.volume_neighbours(&site.id, input).await.ok();
    let with = RunInputs {
        pending: &[input],
        ..RunInputs::default()
    };
    model_input(conn, site, with).await.ok();
    conn.extent(&site.id, 1).await.ok();
    refit_due(conn, site).await.ok();
    conn.reserve_reading_id().await.ok();
    Ok(conn.send_gathered().await?)
}

/// Whether the site asks for a re-fit with the reading being recorded
/// (`recalibrate_every_readings`); it is run in the background, never in a post.
/// Only such a site counts its readings, which grows with the history.
async fn refit_due(conn: &mut dyn Reads, site: &Site) -> ServiceResult<bool> {
    let Some(every) = site.config.recalibrate_every_readings else {
        return Ok(false);
    };
    let count = conn.reading_count(&site.id).await? + 1;
    Ok(count >= MIN_READINGS as i64 && count % i64::from(every) == 0)
}

/// The audit entry of a reading just stored by `by`.
fn recorded(reading: &Reading, by: &Actor) -> AuditEntry {
    AuditEntry::new(
        reading.received_at,
        by,
        Action::ReadingRecorded,
        reading.id,
        format!(
            "taken at {}, depth {} m",
            time::time_text(&reading.taken_at),
            reading.depth_m
        ),
    )
}

fn voided(id: i64, void: &Void, by: &Actor) -> AuditEntry {
    AuditEntry::new(void.at, by, Action::ReadingVoided, id, &void.reason)
}

/// A refusal of an import row's reading, with the cell at fault named.
fn invalid(row: &ImportRow, e: ServiceError) -> ServiceError {
    match e {
        ServiceError::Invalid { field, message } => ServiceError::Invalid {
            field: Some(row.cell(field.as_deref().unwrap_or_default())),
            message,
        },
        other => other,
    }
}

/// The rows of an import that will be stored, each with its void when it has a
/// void reason: not those whose `client_id` is stored already or comes earlier in
/// the file. Each is checked as a posted reading is: its own rules, then (when it
/// counts) its volumes' order against the stored readings and the rows before it,
/// in memory against the stored volumes around the rows, read once.
async fn checked_rows<'r>(
    conn: &mut dyn Reads,
    site: &Site,
    rows: &'r [ImportRow],
    now: DateTime<FixedOffset>,
    (by, user): (&Actor, &Option<UserRef>),
) -> ServiceResult<Vec<(&'r ImportRow, Option<Void>)>> {
    let client_ids: Vec<&str> = rows
        .iter()
        .filter_map(|r| r.reading.client_id.as_deref())
        .collect();
    let stored = conn.stored_client_ids(&site.id, &client_ids).await?;
    let mut seen: HashSet<&str> = stored.iter().map(String::as_str).collect();
    let mut batch = Vec::with_capacity(rows.len());
    for row in rows {
        let r = &row.reading;
        if r.client_id.as_deref().is_some_and(|id| !seen.insert(id)) {
            continue;
        }
        r.validate(&site.config, now)
            .map_err(|e| invalid(row, e.into()))?;
        let void = match &row.void_reason {
            Some(reason) => Some(Void {
                at: now,
                by: by.to_string(),
                reason: VoidRequest {
                    reason: reason.clone(),
                }
                .checked_reason()
                .map_err(|e| invalid(row, e.into()))?
                .to_string(),
                user: user.clone(),
            }),
            None => None,
        };
        batch.push((row, void));
    }
    // A void row counts for nothing, so no neighbour holds it to order.
    let counted = || {
        batch
            .iter()
            .filter(|(_, void)| void.is_none())
            .map(|(row, _)| row)
    };
    let span = counted().map(|row| row.reading.taken_at.timestamp_micros());
    let (Some(from_us), Some(to_us)) = (span.clone().min(), span.max()) else {
        return Ok(batch);
    };
    let chambers: Vec<&str> = site.config.chambers.iter().map(|c| c.id.as_str()).collect();
    let stored = conn
        .volumes_around(&site.id, &chambers, from_us, to_us)
        .await?;
    let mut order = VolumeOrder::new(stored);
    for row in counted() {
        order
            .check_and_add(&row.reading)
            .map_err(|e| invalid(row, e.into()))?;
    }
    Ok(batch)
}

/// The id of the row the prediction counted as the latest pending reading: the
/// last of the latest counted rows, as `model_input` picks it.
fn latest_counted(batch: &[(&ImportRow, Option<Void>)], ids: &[i64]) -> Option<i64> {
    batch
        .iter()
        .zip(ids)
        .filter(|((_, void), _)| void.is_none())
        .max_by_key(|((row, _), _)| row.reading.taken_at)
        .map(|(_, &id)| id)
}

/// Voids a reading found not void under the site's lock.
async fn void_in(tx: &mut dyn Writes, site_id: &SiteId, id: i64, void: &Void) -> ServiceResult<()> {
    if !tx.void_reading(site_id, id, void).await? {
        return Err(ServiceError::internal(
            "a reading found not void could not be voided",
        ));
    }
    Ok(())
}

/// With no reading that counts left, the site has no prediction, and no state to
/// hold an alert open: each open one clears (its value 0, as nothing is measured).
async fn nothing_counts(
    tx: &mut dyn Writes,
    site_id: &SiteId,
    at: DateTime<FixedOffset>,
) -> ServiceResult<()> {
    tx.delete_prediction(site_id).await?;
    let clears: Vec<Transition> = tx
        .open_alerts(site_id)
        .await?
        .into_iter()
        .map(|a| Transition {
            change: Change::Cleared,
            kind: a.kind,
            value: 0.0,
            level: a.level,
            limit: a.limit,
        })
        .collect();
    let silenced = silenced_for(tx, site_id, at, &clears).await?;
    tx.record_transitions(site_id, None, &clears, at, None, &silenced)
        .await?;
    Ok(())
}
