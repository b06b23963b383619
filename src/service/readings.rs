//! Survey readings: recorded, listed, read.

use chrono::{DateTime, FixedOffset};

use super::calibration::refit_when_due;
use super::prediction::{predict, stored};
use super::{Service, ServiceError, ServiceResult, Written, sites};
use crate::domain::reading::{NewReading, Reading, ReadingsPage, Recorded, check_volume_order};
use crate::domain::site::Site;
use crate::domain::time;
use crate::store::Reads;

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

impl Service {
    /// Records a reading with the prediction it leads to: a 201 (`true`) means the
    /// reading, its prediction and the alert events they raise are on disk; a
    /// `client_id` seen before answers what is stored (`false`) and stores nothing.
    pub async fn record_reading(
        &self,
        site_id: &str,
        input: NewReading,
    ) -> ServiceResult<(Recorded, bool)> {
        self.write_site(site_id, move |service, site, mut conn| async move {
            // A retry of a post whose answer was lost.
            if let Some(client_id) = input.client_id.as_deref()
                && let Some(reading) = conn.reading_by_client_id(&site.id, client_id).await?
            {
                if !input.is_stored_as(&reading) {
                    return Err(ServiceError::ClientIdReused(client_id.to_string()));
                }
                let prediction = stored(&mut *conn, &site.id)
                    .await?
                    .ok_or_else(|| ServiceError::internal("a reading without a prediction"))?;
                let answer = Recorded {
                    reading,
                    prediction,
                };
                return Ok(Written::unchanged((answer, false)));
            }
            let now = time::now();
            check(&mut *conn, &site, &input, now).await?;
            // The model runs on the site as read, with the reading counted in: the
            // site's lock keeps both as they are until the commit.
            let fitted = refit_when_due(&mut *conn, &site, &input, now).await?;
            let predicted = predict(
                &mut *conn,
                fitted.as_ref().unwrap_or(&site),
                None,
                Some(&input),
            )
            .await?
            .ok_or_else(|| ServiceError::internal("no prediction with a reading"))?;
            drop(conn);
            let mut tx = service.store.write().await?;
            let reading = tx.insert_reading(&site, &input, now).await?;
            if let Some(fitted) = &fitted {
                tx.revise_site(fitted).await?;
            }
            let stored = predicted.store(&mut *tx, Some(&reading)).await?;
            tx.commit().await?;
            tracing::info!(site = %site.id, reading = reading.id,
                ks = stored.prediction.current.ks, "reading stored");
            let answer = Recorded {
                reading,
                prediction: stored.prediction.clone(),
            };
            Ok(Written::with((answer, true), Some(stored)))
        })
        .await
    }

    pub async fn reading(&self, site_id: &str, id: i64) -> ServiceResult<Reading> {
        let mut conn = self.store.read().await?;
        let site = sites::load(&mut *conn, site_id).await?;
        conn.reading(&site.id, id)
            .await?
            .ok_or_else(|| ServiceError::not_found("reading"))
    }

    /// The site and its readings in `taken_at` order, a page of them when asked.
    pub async fn readings(
        &self,
        site_id: &str,
        page: ReadingsPage,
    ) -> ServiceResult<(Site, Vec<Reading>)> {
        let mut conn = self.store.read().await?;
        let site = sites::load(&mut *conn, site_id).await?;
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
