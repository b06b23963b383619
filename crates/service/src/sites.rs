//! Sites and their config revisions.

use chrono::{DateTime, FixedOffset};

use super::prediction::{RunInputs, store};
use super::{Service, ServiceError, ServiceResult, load};
use caisson_domain::access::Caller;
use caisson_domain::actor::Actor;
use caisson_domain::audit::{Action, AuditEntry};
use caisson_domain::site::{Revision, Site, SiteId, check_id, check_texts, slug};
use caisson_model::SiteConfig;
use caisson_model::validate::validate_site;
use caisson_store::{Reads, Writes};

/// Stores a new site (revision 1) under `id`, or under an id made from its name,
/// created by `by`.
pub(super) async fn insert(
    tx: &mut dyn Writes,
    id: Option<&str>,
    config: SiteConfig,
    now: DateTime<FixedOffset>,
    by: &Actor,
) -> ServiceResult<Site> {
    validate_site(&config)?;
    check_texts(&config)?;
    let id = match id {
        Some(id) => {
            check_id(id)?;
            let id = SiteId::from(id);
            if tx.site_exists(&id).await? {
                return Err(ServiceError::Conflict(format!(
                    "site {id:?} already exists"
                )));
            }
            id
        }
        None => free_id(tx, &slug(&config.name)).await?,
    };
    let site = Site::new(id, config, now);
    tx.insert_site(&site).await?;
    let entry = AuditEntry::new(now, by, Action::SiteCreated, &site.id, &site.config.name);
    tx.record_audit(Some(&site.id), &entry).await?;
    Ok(site)
}

/// `base`, or `base-2`, `base-3` … whichever is free.
async fn free_id(conn: &mut dyn Reads, base: &str) -> ServiceResult<SiteId> {
    let mut candidate = SiteId::from(base);
    let mut n = 1;
    while conn.site_exists(&candidate).await? {
        n += 1;
        candidate = format!("{base}-{n}").into();
    }
    Ok(candidate)
}

impl Service {
    pub async fn create_site(
        &self,
        id: Option<&str>,
        config: SiteConfig,
        by: &Actor,
    ) -> ServiceResult<Site> {
        // Two creations of one id take turns, so the second finds the first (on a
        // backend whose writers run at once): 409, not a failed insert.
        let wanted: SiteId = id.map_or_else(|| slug(&config.name), str::to_string).into();
        let mut tx = self
            .store
            .begin_new_site(&wanted, self.after_commit.clone())
            .await?;
        let site = insert(&mut *tx, id, config, self.clock.now(), by).await?;
        tx.commit().await?;
        tracing::info!(site = %site.id, "site created");
        Ok(site)
    }

    /// The sites `caller` reaches.
    pub async fn sites(&self, caller: &Caller) -> ServiceResult<Vec<Site>> {
        let mut sites = self.store.read().await?.sites().await?;
        sites.retain(|s| caller.reaches(&s.id));
        Ok(sites)
    }

    pub async fn site(&self, id: &SiteId) -> ServiceResult<Site> {
        load(&mut *self.store.read().await?, id).await
    }

    /// Every config the site had, oldest first.
    pub async fn revisions(&self, id: &SiteId) -> ServiceResult<Vec<Revision>> {
        let mut conn = self.store.read().await?;
        load(&mut *conn, id).await?;
        Ok(conn.revisions(id).await?)
    }

    /// Replaces the config with a new revision and recomputes the stored prediction
    /// with it (from the latest reading, with the default plan; chambers the new
    /// config lacks are left out of the state). With `expected_revision` (a
    /// client's `If-Match`), only over that revision: another answers `Stale`, so
    /// that of two editors of one revision the second learns of the first.
    pub async fn update_site(
        &self,
        id: &SiteId,
        config: SiteConfig,
        by: &Actor,
        expected_revision: Option<i64>,
    ) -> ServiceResult<Site> {
        validate_site(&config)?;
        check_texts(&config)?;
        let (service, id, by) = (self.clone(), id.clone(), by.clone());
        let updated = self
            .detached(async move {
                let (site, mut write) = service.begin(&id).await?;
                if let Some(expected) = expected_revision
                    && expected != site.revision
                {
                    return Err(ServiceError::Stale(format!(
                        "the site is at revision {}, not {expected}; read it again",
                        site.revision
                    )));
                }
                let revised = site.revised(config, service.clock.now());
                let predicted = service
                    .predict(write.reads(), &revised, RunInputs::default())
                    .await?;
                let mut tx = write.transaction().await?;
                tx.revise_site(&revised).await?;
                store(&mut *tx, predicted).await?;
                let entry = AuditEntry::new(
                    revised.updated_at,
                    &by,
                    Action::SiteRevised,
                    revised.revision,
                    format!("revision {}", revised.revision),
                );
                tx.record_audit(Some(&revised.id), &entry).await?;
                tx.commit().await?;
                Ok(revised)
            })
            .await?;
        tracing::info!(site = %updated.id, revision = updated.revision, "site config changed");
        Ok(updated)
    }
}
