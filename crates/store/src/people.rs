//! The reads and writes of people: tokens, users and their sessions, and the audit trail.

use super::*;
use async_trait::async_trait;
use caisson_domain::access::{StoredToken, TokenInfo};
use caisson_domain::audit::AuditEntry;
use caisson_domain::people::{OidcLink, StoredSession, User};
use caisson_domain::site::SiteId;
use chrono::{DateTime, FixedOffset};

/// `tokens`.
#[async_trait]
pub trait TokenReads: Send {
    /// A token not revoked.
    async fn token(&mut self, id: &str) -> StoreResult<Option<StoredToken>>;
    /// Every token, oldest first.
    async fn tokens(&mut self) -> StoreResult<Vec<TokenInfo>>;
    async fn has_tokens(&mut self) -> StoreResult<bool>;
}

#[async_trait]
pub trait TokenWrites: Send {
    async fn insert_token(&mut self, token: &TokenInfo, hash: &[u8]) -> StoreResult<()>;
    /// Notes the token's latest use.
    async fn touch_token(&mut self, id: &str, at: DateTime<FixedOffset>) -> StoreResult<()>;
    /// `false` when there is no such token not revoked.
    async fn revoke_token(&mut self, id: &str, at: DateTime<FixedOffset>) -> StoreResult<bool>;
}

/// `users` and `sessions`.
#[async_trait]
pub trait UserReads: Send {
    /// Every user, by name.
    async fn users(&mut self) -> StoreResult<Vec<User>>;
    async fn user(&mut self, id: &str) -> StoreResult<Option<User>>;
    /// A user by the name they sign in with, and their password's hash.
    async fn user_by_name(&mut self, name: &str) -> StoreResult<Option<(User, Option<String>)>>;
    /// The user who signs on as this subject of this issuer.
    async fn user_by_subject(&mut self, link: &OidcLink) -> StoreResult<Option<User>>;
    /// The session whose secret has this hash, with its user.
    async fn session(&mut self, hash: &[u8]) -> StoreResult<Option<StoredSession>>;
}

#[async_trait]
pub trait UserWrites: Send {
    async fn insert_user(&mut self, user: &User, password_hash: Option<&str>) -> StoreResult<()>;
    /// Email and roles as `user` has them; the password only when one is given.
    async fn update_user(&mut self, user: &User, password_hash: Option<&str>) -> StoreResult<()>;
    /// Removes the user, their sessions, and revokes their tokens; `false` when
    /// there is no such user.
    async fn delete_user(&mut self, id: &str, at: DateTime<FixedOffset>) -> StoreResult<bool>;
    async fn insert_session(
        &mut self,
        hash: &[u8],
        user_id: &str,
        csrf: &str,
        at: DateTime<FixedOffset>,
    ) -> StoreResult<()>;
    /// Notes the session's latest use.
    async fn touch_session(&mut self, hash: &[u8], at: DateTime<FixedOffset>) -> StoreResult<()>;
    async fn delete_session(&mut self, hash: &[u8]) -> StoreResult<()>;
    /// Drops the sessions idle since `seen_before` or begun before `created_before`.
    async fn purge_sessions(
        &mut self,
        seen_before: DateTime<FixedOffset>,
        created_before: DateTime<FixedOffset>,
    ) -> StoreResult<()>;
    /// Signs the user out everywhere; how many sessions ended.
    async fn delete_sessions_of(&mut self, user_id: &str) -> StoreResult<u64>;
}

/// `audit`.
#[async_trait]
pub trait AuditReads: Send {
    /// The site's latest `limit` entries before the entry `before` (all when
    /// `None`), and those of no one site, newest first, each with its id.
    async fn audit(
        &mut self,
        site_id: &SiteId,
        before: Option<i64>,
        limit: u32,
    ) -> StoreResult<Vec<(i64, AuditEntry)>>;
}

#[async_trait]
pub trait AuditWrites: Send {
    /// `site_id`: `None` for what is not of one site (tokens).
    async fn record_audit(
        &mut self,
        site_id: Option<&SiteId>,
        entry: &AuditEntry,
    ) -> StoreResult<()>;
    /// Entries of one site (or of none) in their order, a statement per thousand.
    async fn record_audits(
        &mut self,
        site_id: Option<&SiteId>,
        entries: &[AuditEntry],
    ) -> StoreResult<()>;
}
