//! Who may do what: the role of a presented token, and the tokens themselves.

use chrono::{DateTime, FixedOffset};

use super::cache::Lookup;
use super::{Service, ServiceError, ServiceResult};
use crate::domain::access::{
    ADMIN_ENV, Caller, CreatedToken, Issued, NewToken, Role, TokenInfo, hash, hash_matches,
    token_id,
};
use crate::domain::audit::{Action, AuditEntry};
use crate::domain::time;
use crate::model::ValidationError;
use crate::store::Writes;

/// Stores a new token; its secret is in the answer only.
pub(super) async fn issue(
    tx: &mut dyn Writes,
    name: &str,
    role: Role,
    sites: Option<Vec<String>>,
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
            return Ok(Some(Caller {
                id: ADMIN_ENV.into(),
                role: Role::Admin,
                sites: None,
            }));
        }
        let seen = match self.tokens.get(&presented) {
            Lookup::Hit(caller) => return Ok(Some(caller)),
            Lookup::Miss(seen) => seen,
        };
        let Some(id) = token_id(token) else {
            return Ok(None);
        };
        let row = self.store.read().await?.token(id).await?;
        let caller = row
            .filter(|stored| hash_matches(&stored.hash, &presented))
            .map(|stored| Caller {
                id: id.to_string(),
                role: stored.role,
                sites: stored.sites,
            });
        if let Some(caller) = &caller {
            self.tokens.fill(presented, caller.clone(), seen);
        }
        Ok(caller)
    }

    pub async fn create_token(&self, new: NewToken, by: &str) -> ServiceResult<CreatedToken> {
        let name = new.checked_name()?.to_string();
        let sites = new.checked_sites()?;
        let (service, by) = (self.clone(), by.to_string());
        self.detached(async move {
            let mut tx = service.store.write().await?;
            for site in sites.iter().flatten() {
                if !tx.site_exists(site).await? {
                    return Err(ValidationError::new("sites", format!("no site {site:?}")).into());
                }
            }
            let now = time::now();
            let issued = issue(&mut *tx, &name, new.role, sites.clone(), now).await?;
            let scope = match &sites {
                Some(sites) => format!(", sites {}", sites.join(" ")),
                None => String::new(),
            };
            let entry = AuditEntry::new(
                now,
                &by,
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
    pub async fn revoke_token(&self, id: &str, by: &str) -> ServiceResult<()> {
        let (service, token_id, by) = (self.clone(), id.to_string(), by.to_string());
        let revoked = self
            .detached(async move {
                let mut tx = service.store.write().await?;
                let now = time::now();
                let revoked = tx.revoke_token(&token_id, now).await?;
                let entry = AuditEntry::new(now, &by, Action::TokenRevoked, &token_id, "");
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
