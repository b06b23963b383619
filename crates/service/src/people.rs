//! Users, their sign-in and their sessions (API.md, "People").

use std::sync::Arc;

use chrono::{DateTime, FixedOffset};

use super::{Service, ServiceError, ServiceResult};
use caisson_domain::access::{Caller, hash};
use caisson_domain::actor::Actor;
use caisson_domain::audit::{Action, AuditEntry};
use caisson_domain::people::{
    EVERY_SITE, NewSession, NewUser, OidcLink, Passwords, Roles, SESSION_IDLE, SESSION_MAX,
    SESSION_TOUCH, SessionInfo, SignIn, User, UserPatch, check_email, check_password, check_roles,
    check_subject, checked_name,
};
use caisson_domain::site::SiteId;
use caisson_model::ValidationError;
use caisson_store::Writes;

/// A caller signed in with a session, and the CSRF token its writes must carry.
pub struct SessionCaller {
    pub caller: Caller,
    pub user: User,
    pub csrf: String,
}

/// Argon2 takes tens of milliseconds of a core: off the request threads.
async fn blocking<T: Send + 'static>(
    work: impl FnOnce() -> T + Send + 'static,
) -> ServiceResult<T> {
    tokio::task::spawn_blocking(work)
        .await
        .map_err(|_| ServiceError::internal("a password hash failed"))
}

/// Whether every site `roles` names exists.
pub(super) async fn check_sites(tx: &mut dyn Writes, roles: &Roles) -> ServiceResult<()> {
    for site in roles.keys().filter(|k| *k != EVERY_SITE) {
        if !tx.site_exists(&SiteId::from(site.clone())).await? {
            return Err(ValidationError::new("roles", format!("no site {site:?}")).into());
        }
    }
    Ok(())
}

/// Whether another user than `user` signs on as its subject.
async fn check_link_free(tx: &mut dyn Writes, user: &User) -> ServiceResult<()> {
    let Some(link) = &user.oidc else {
        return Ok(());
    };
    match tx.user_by_subject(link).await? {
        Some(other) if other.id != user.id => Err(ServiceError::Conflict(format!(
            "{} signs on as {:?} already",
            other.name, link.subject
        ))),
        _ => Ok(()),
    }
}

/// Stores a new user (the caller checked the fields).
pub(super) async fn insert_user(
    tx: &mut dyn Writes,
    user: &User,
    password_hash: Option<&str>,
) -> ServiceResult<()> {
    if tx.user_by_name(&user.name).await?.is_some() {
        return Err(ServiceError::Conflict(format!(
            "a user is named {:?} already",
            user.name
        )));
    }
    check_link_free(tx, user).await?;
    tx.insert_user(user, password_hash).await?;
    Ok(())
}

impl Service {
    fn passwords(&self) -> Arc<Passwords> {
        self.passwords.clone()
    }

    /// The sign-on link of `oidc_subject` at the configured provider.
    fn oidc_link(&self, subject: Option<String>) -> ServiceResult<Option<OidcLink>> {
        let Some(subject) = subject else {
            return Ok(None);
        };
        check_subject(&subject)?;
        let oidc = self.oidc.as_ref().ok_or_else(|| {
            ValidationError::new("oidc_subject", "single sign-on is not configured here")
        })?;
        Ok(Some(OidcLink {
            issuer: oidc.issuer().to_string(),
            subject,
        }))
    }

    pub(super) async fn hash_password(&self, password: String) -> ServiceResult<String> {
        let passwords = self.passwords();
        blocking(move || passwords.hash(&password))
            .await?
            .map_err(|e| ServiceError::Internal(anyhow::anyhow!("a password hash failed: {e}")))
    }

    pub async fn create_user(&self, new: NewUser, by: &Caller) -> ServiceResult<User> {
        let name = checked_name(&new.name)?.to_string();
        if let Some(email) = &new.email {
            check_email(email)?;
        }
        if let Some(password) = &new.password {
            check_password(password)?;
        }
        check_roles(&new.roles)?;
        let oidc = self.oidc_link(new.oidc_subject)?;
        let password_hash = match new.password {
            Some(password) => Some(self.hash_password(password).await?),
            None => None,
        };
        let user = User {
            id: uuid::Uuid::new_v4().simple().to_string(),
            name,
            email: new.email,
            roles: new.roles,
            created_at: self.clock.now(),
            oidc,
        };
        let (service, by, created) = (self.clone(), by.clone(), user.clone());
        self.detached(async move {
            let mut tx = service.store.write().await?;
            check_sites(&mut *tx, &created.roles).await?;
            insert_user(&mut *tx, &created, password_hash.as_deref()).await?;
            let roles = serde_json::to_string(&created.roles).map_err(anyhow::Error::from)?;
            let detail = format!("{} {roles}", created.name);
            let entry = AuditEntry::new(
                created.created_at,
                &by.by,
                Action::UserCreated,
                &created.id,
                detail,
            );
            tx.record_audit(None, &entry).await?;
            tx.commit().await?;
            Ok(())
        })
        .await?;
        tracing::info!(user = %user.id, "user created");
        Ok(user)
    }

    pub async fn users(&self) -> ServiceResult<Vec<User>> {
        Ok(self.store.read().await?.users().await?)
    }

    pub async fn user(&self, id: &str) -> ServiceResult<User> {
        self.store
            .read()
            .await?
            .user(id)
            .await?
            .ok_or_else(|| ServiceError::not_found(format!("user {id:?}")))
    }

    pub async fn update_user(
        &self,
        id: &str,
        patch: UserPatch,
        by: &Caller,
    ) -> ServiceResult<User> {
        if let Some(email) = &patch.email {
            check_email(email)?;
        }
        if let Some(password) = &patch.password {
            check_password(password)?;
        }
        if let Some(roles) = &patch.roles {
            check_roles(roles)?;
        }
        let oidc = self.oidc_link(patch.oidc_subject)?;
        let password_hash = match patch.password {
            Some(password) => Some(self.hash_password(password).await?),
            None => None,
        };
        let (service, id, by) = (self.clone(), id.to_string(), by.clone());
        self.detached(async move {
            let mut tx = service.store.write().await?;
            let mut user = tx
                .user(&id)
                .await?
                .ok_or_else(|| ServiceError::not_found(format!("user {id:?}")))?;
            let mut changed = Vec::new();
            if let Some(email) = patch.email {
                user.email = Some(email);
                changed.push("email");
            }
            if let Some(roles) = patch.roles {
                check_sites(&mut *tx, &roles).await?;
                user.roles = roles;
                changed.push("roles");
            }
            if password_hash.is_some() {
                changed.push("password");
            }
            if oidc.is_some() {
                user.oidc = oidc;
                check_link_free(&mut *tx, &user).await?;
                changed.push("oidc_subject");
            }
            tx.update_user(&user, password_hash.as_deref()).await?;
            let entry = AuditEntry::new(
                service.clock.now(),
                &by.by,
                Action::UserChanged,
                &user.id,
                changed.join(" "),
            );
            tx.record_audit(None, &entry).await?;
            tx.commit().await?;
            // Their roles cap their tokens': none read before the change is kept.
            service.tokens.clear();
            Ok(user)
        })
        .await
    }

    /// Removes the user: their sessions end and their tokens die.
    pub async fn delete_user(&self, id: &str, by: &Caller) -> ServiceResult<()> {
        let (service, user_id, by) = (self.clone(), id.to_string(), by.clone());
        let removed = self
            .detached(async move {
                let mut tx = service.store.write().await?;
                let now = service.clock.now();
                let removed = tx.delete_user(&user_id, now).await?;
                let entry = AuditEntry::new(now, &by.by, Action::UserRemoved, &user_id, "");
                tx.record_audit(None, &entry).await?;
                tx.commit().await?;
                Ok(removed)
            })
            .await;
        // Whatever the outcome: a role of their tokens read before is never kept.
        self.tokens.clear();
        if !removed? {
            return Err(ServiceError::not_found(format!("user {id:?}")));
        }
        tracing::info!(user = %id, "user removed");
        Ok(())
    }

    /// An admin's sign-out of the user everywhere.
    pub async fn end_sessions(&self, id: &str, by: &Caller) -> ServiceResult<()> {
        let (service, user_id, by) = (self.clone(), id.to_string(), by.clone());
        self.detached(async move {
            let mut tx = service.store.write().await?;
            if tx.user(&user_id).await?.is_none() {
                return Err(ServiceError::not_found(format!("user {user_id:?}")));
            }
            let ended = tx.delete_sessions_of(&user_id).await?;
            let entry = AuditEntry::new(
                service.clock.now(),
                &by.by,
                Action::SessionsEnded,
                &user_id,
                format!("{ended} sessions"),
            );
            tx.record_audit(None, &entry).await?;
            tx.commit().await?;
            Ok(())
        })
        .await
    }

    /// A new session for `name` if `password` is theirs; `None` otherwise (as for
    /// no such user, in the same time).
    pub async fn sign_in(&self, sign_in: SignIn) -> ServiceResult<Option<(NewSession, User)>> {
        let found = self
            .store
            .read()
            .await?
            .user_by_name(sign_in.name.trim())
            .await?;
        let (user, stored) = match found {
            Some((user, stored)) => (Some(user), stored),
            None => (None, None),
        };
        let passwords = self.passwords();
        let password = sign_in.password;
        let matches = blocking(move || passwords.verify(stored.as_deref(), &password)).await?;
        let Some(user) = user.filter(|_| matches) else {
            return Ok(None);
        };
        let session = self.open_session(&user.id).await?;
        tracing::info!(user = %user.id, "signed in");
        Ok(Some((session, user)))
    }

    /// A new session of the user, whose secret goes in the cookie (a new one at
    /// each sign-in).
    pub(super) async fn open_session(&self, user_id: &str) -> ServiceResult<NewSession> {
        let session = NewSession::new();
        let (service, user_id, secret_hash, csrf) = (
            self.clone(),
            user_id.to_string(),
            hash(&session.secret),
            session.csrf.clone(),
        );
        self.detached(async move {
            let mut tx = service.store.write().await?;
            let now = service.clock.now();
            tx.purge_sessions(now - SESSION_IDLE, now - SESSION_MAX)
                .await?;
            tx.insert_session(&secret_hash, &user_id, &csrf, now)
                .await?;
            tx.commit().await?;
            Ok(())
        })
        .await?;
        Ok(session)
    }

    /// Who holds the session of this cookie secret, while it lives.
    pub async fn session_caller(&self, secret: &str) -> ServiceResult<Option<SessionCaller>> {
        let secret_hash = hash(secret);
        let Some(session) = self.store.read().await?.session(&secret_hash).await? else {
            return Ok(None);
        };
        let now = self.clock.now();
        if !session.live_at(now) {
            return Ok(None);
        }
        if now - session.last_seen_at >= SESSION_TOUCH {
            self.touch_session(secret_hash, now).await;
        }
        let user = session.user;
        Ok(Some(SessionCaller {
            caller: Caller {
                by: Actor::session(&user),
                user: Some(user.as_ref()),
                roles: user.roles.clone(),
            },
            user,
            csrf: session.csrf,
        }))
    }

    /// Notes a session's use; a failure only makes it end sooner.
    async fn touch_session(&self, secret_hash: [u8; 32], now: DateTime<FixedOffset>) {
        let touched = async {
            let mut tx = self.store.write().await?;
            tx.touch_session(&secret_hash, now).await?;
            tx.commit().await?;
            Ok::<_, caisson_store::StoreError>(())
        };
        if let Err(e) = touched.await {
            tracing::warn!(error = %e, "a session's use is not noted");
        }
    }

    pub async fn session_info(&self, secret: &str) -> ServiceResult<Option<SessionInfo>> {
        Ok(self.session_caller(secret).await?.map(|s| SessionInfo {
            user: s.user,
            csrf_token: s.csrf,
        }))
    }

    pub async fn sign_out(&self, secret: &str) -> ServiceResult<()> {
        let (service, secret_hash) = (self.clone(), hash(secret));
        self.detached(async move {
            let mut tx = service.store.write().await?;
            tx.delete_session(&secret_hash).await?;
            tx.commit().await?;
            Ok(())
        })
        .await
    }
}
