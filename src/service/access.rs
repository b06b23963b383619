//! Who may do what: the role of a presented token, and the tokens themselves.

use chrono::{DateTime, FixedOffset};

use super::cache::Lookup;
use super::{Service, ServiceError, ServiceResult};
use crate::domain::access::{
    CreatedToken, Issued, NewToken, Role, TokenInfo, hash, hash_matches, token_id,
};
use crate::domain::time;
use crate::store::Writes;

/// Stores a new token; its secret is in the answer only.
pub(super) async fn issue(
    tx: &mut dyn Writes,
    name: &str,
    role: Role,
    now: DateTime<FixedOffset>,
) -> ServiceResult<Issued> {
    let issued = Issued::new(now);
    let info = TokenInfo {
        id: issued.id.clone(),
        name: name.to_string(),
        role,
        created_at: issued.created_at,
        revoked_at: None,
    };
    tx.insert_token(&info, &hash(&issued.token)).await?;
    Ok(issued)
}

impl Service {
    /// The role a presented token grants, if any.
    pub async fn role_of(&self, token: &str) -> ServiceResult<Option<Role>> {
        let presented = hash(token);
        if let Some(admin) = &self.admin_token_hash
            && hash_matches(admin, &presented)
        {
            return Ok(Some(Role::Admin));
        }
        let seen = match self.tokens.get(&presented) {
            Lookup::Hit(role) => return Ok(Some(role)),
            Lookup::Miss(seen) => seen,
        };
        let Some(id) = token_id(token) else {
            return Ok(None);
        };
        let row = self.store.read().await?.token(id).await?;
        let role = row.and_then(|(role, stored)| hash_matches(&stored, &presented).then_some(role));
        if let Some(role) = role {
            self.tokens.fill(presented, role, seen);
        }
        Ok(role)
    }

    pub async fn create_token(&self, new: NewToken) -> ServiceResult<CreatedToken> {
        let name = new.checked_name()?;
        let mut tx = self.store.write().await?;
        let issued = issue(&mut *tx, name, new.role, time::now()).await?;
        tx.commit().await?;
        tracing::info!(token = %issued.id, role = %new.role, "token created");
        Ok(CreatedToken {
            id: issued.id,
            name: name.to_string(),
            role: new.role,
            created_at: issued.created_at,
            token: issued.token,
        })
    }

    /// Every token, without its secret.
    pub async fn tokens(&self) -> ServiceResult<Vec<TokenInfo>> {
        Ok(self.store.read().await?.tokens().await?)
    }

    /// A revoked token is refused from then on.
    pub async fn revoke_token(&self, id: &str) -> ServiceResult<()> {
        let revoked = async {
            let mut tx = self.store.write().await?;
            let revoked = tx.revoke_token(id, time::now()).await?;
            tx.commit().await?;
            ServiceResult::Ok(revoked)
        }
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
