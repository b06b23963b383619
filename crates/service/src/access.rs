//! Who may do what: the role of a presented token, and the tokens themselves.

use chrono::{DateTime, FixedOffset};

use super::cache::Lookup;
use super::{Service, ServiceError, ServiceResult};
use caisson_domain::access::{
    Caller, CreatedToken, Issued, NewToken, Role, TokenInfo, hash, hash_matches, token_id,
};
use caisson_domain::actor::Actor;
use caisson_domain::audit::{Action, AuditEntry};
use caisson_domain::people::{SESSION_TOUCH, UserRef};
use caisson_domain::site::SiteId;
use caisson_model::ValidationError;
use caisson_store::Writes;

/// Stores a new token; its secret is in the answer only.
pub(super) async fn issue(
    tx: &mut dyn Writes,
    name: &str,
    role: Role,
    sites: Option<Vec<String>>,
    owner: Option<UserRef>,
    now: DateTime<FixedOffset>,
) -> ServiceResult<Issued> {
    let issued = Issued::new(now);
    let info = TokenInfo {
        id: issued.id.clone(),
        name: name.to_string(),
        role,
        sites,
        created_at: issued.created_at,
        revoked_at: None,
        owner,
        last_used_at: None,
    };
    tx.insert_token(&info, &hash(&issued.token)).await?;
    Ok(issued)
}

impl Service {
    /// Who presents this token, with the role it grants; `None` for no valid token.
    pub async fn caller(&self, token: &str) -> ServiceResult<Option<Caller>> {
        let presented = hash(token);
        if let Some(admin) = &self.admin_token_hash
            && hash_matches(admin, &presented)
        {
            return Ok(Some(Caller::of_token(
                Actor::ADMIN_ENV,
                None,
                Role::Admin,
                None,
            )));
        }
        let seen = match self.tokens.get(&presented) {
            Lookup::Hit(caller) => {
                // A token's holder acts by the token's id.
                self.note_token_use(caller.by.as_str());
                return Ok(Some(caller));
            }
            Lookup::Miss(seen) => seen,
        };
        let Some(id) = token_id(token) else {
            return Ok(None);
        };
        let row = self.store.read().await?.token(id).await?;
        let caller = row
            .filter(|stored| hash_matches(&stored.hash, &presented))
            .map(|stored| {
                let caller =
                    Caller::of_token(Actor::token(id), stored.owner, stored.role, stored.sites);
                match &stored.owner_roles {
                    Some(roles) => caller.capped_by(roles),
                    None => caller,
                }
            });
        if let Some(caller) = &caller {
            self.tokens.fill(presented, caller.clone(), seen);
            self.note_token_use(id);
        }
        Ok(caller)
    }

    /// Writes a token's last use, at most once a `SESSION_TOUCH` per token and in
    /// the background: a request never waits for it, nor fails with it.
    fn note_token_use(&self, id: &str) {
        let now = self.clock.now();
        {
            let mut uses = self.token_uses.lock().unwrap_or_else(|p| p.into_inner());
            if uses.get(id).is_some_and(|at| now - *at < SESSION_TOUCH) {
                return;
            }
            // Bounded: the tokens in use, forgotten when the map grows past them.
            if uses.len() > 10_000 {
                uses.clear();
            }
            uses.insert(id.to_string(), now);
        }
        let (store, id) = (self.store.clone(), id.to_string());
        tokio::spawn(async move {
            let touched = async {
                let mut tx = store.write().await?;
                tx.touch_token(&id, now).await?;
                tx.commit().await?;
                Ok::<_, caisson_store::StoreError>(())
            };
            if let Err(e) = touched.await {
                tracing::warn!(token = %id, error = %e, "a token's last use is not noted");
            }
        });
    }

    pub async fn create_token(&self, new: NewToken, by: &Caller) -> ServiceResult<CreatedToken> {
        let name = new.checked_name()?.to_string();
        let sites = new.checked_sites()?;
        let (service, by) = (self.clone(), by.clone());
        self.detached(async move {
            let mut tx = service.store.write().await?;
            for site in sites.iter().flatten() {
                if !tx.site_exists(&SiteId::from(site.clone())).await? {
                    return Err(ValidationError::new("sites", format!("no site {site:?}")).into());
                }
            }
            // By default whoever makes it; never stronger than them.
            let owner = match new.owner.as_ref().or(by.user.as_ref().map(|u| &u.id)) {
                Some(id) => {
                    let owner = tx
                        .user(id)
                        .await?
                        .ok_or_else(|| ValidationError::new("owner", format!("no user {id:?}")))?;
                    new.check_within(&sites, &owner)?;
                    Some(owner.as_ref())
                }
                None => None,
            };
            let now = service.clock.now();
            let issued =
                issue(&mut *tx, &name, new.role, sites.clone(), owner.clone(), now).await?;
            let scope = match &sites {
                Some(sites) => format!(", sites {}", sites.join(" ")),
                None => String::new(),
            };
            let entry = AuditEntry::new(
                now,
                &by.by,
                Action::TokenCreated,
                &issued.id,
                format!("{name} ({}{scope})", new.role),
            );
            tx.record_audit(None, &entry).await?;
            tx.commit().await?;
            tracing::info!(token = %issued.id, role = %new.role, "token created");
            Ok(CreatedToken {
                id: issued.id,
                name,
                role: new.role,
                sites,
                created_at: issued.created_at,
                owner,
                token: issued.token,
            })
        })
        .await
    }

    /// Every token, without its secret.
    pub async fn tokens(&self) -> ServiceResult<Vec<TokenInfo>> {
        Ok(self.store.read().await?.tokens().await?)
    }

    /// A revoked token is refused from then on.
    pub async fn revoke_token(&self, id: &str, by: &Caller) -> ServiceResult<()> {
        let (service, token_id, by) = (self.clone(), id.to_string(), by.clone());
        let revoked = self
            .detached(async move {
                let mut tx = service.store.write().await?;
                let now = service.clock.now();
                let revoked = tx.revoke_token(&token_id, now).await?;
                let entry = AuditEntry::new(now, &by.by, Action::TokenRevoked, &token_id, "");
                tx.record_audit(None, &entry).await?;
                tx.commit().await?;
                Ok(revoked)
            })
            .await;
        // Whatever the outcome: a role read before the revocation is never kept.
        self.tokens.clear();
        if !revoked? {
            return Err(ServiceError::not_found(format!("token {id:?}")));
        }
        tracing::info!(token = %id, "token revoked");
        Ok(())
    }
}
