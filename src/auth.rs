//! Bearer tokens and roles (API.md, "Access").
//!
//! A stored token is `cw_<id>_<secret>`: the id finds its row, and only the SHA-256
//! of the whole token is kept, compared in constant time. The secret is 256 random
//! bits, so a fast hash is enough (nothing to brute-force, unlike a password).

use std::marker::PhantomData;

use axum::extract::FromRequestParts;
use axum::http::header::AUTHORIZATION;
use axum::http::request::Parts;
use base64::Engine;
use base64::engine::general_purpose::URL_SAFE_NO_PAD;
use serde::{Deserialize, Serialize};
use sha2::{Digest, Sha256};
use sqlx::SqliteConnection;
use subtle::ConstantTimeEq;
use utoipa::ToSchema;

use crate::app::AppState;
use crate::cache::Lookup;
use crate::db;
use crate::error::AppError;

/// Ordered: each role may do everything the ones before it may.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Serialize, Deserialize, ToSchema)]
#[serde(rename_all = "snake_case")]
pub enum Role {
    Viewer,
    Engineer,
    Admin,
}

impl Role {
    pub fn as_str(self) -> &'static str {
        match self {
            Role::Viewer => "viewer",
            Role::Engineer => "engineer",
            Role::Admin => "admin",
        }
    }
}

impl std::str::FromStr for Role {
    type Err = anyhow::Error;

    fn from_str(s: &str) -> anyhow::Result<Self> {
        [Role::Viewer, Role::Engineer, Role::Admin]
            .into_iter()
            .find(|r| r.as_str() == s)
            .ok_or_else(|| anyhow::anyhow!("unknown role {s:?}"))
    }
}

impl std::fmt::Display for Role {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.as_str())
    }
}

pub type TokenHash = [u8; 32];

pub fn hash(token: &str) -> TokenHash {
    Sha256::digest(token.as_bytes()).into()
}

/// A new token; `token` is shown once and then only its hash exists.
pub struct Issued {
    pub id: String,
    pub token: String,
    pub created_at: chrono::DateTime<chrono::FixedOffset>,
}

pub async fn issue(conn: &mut SqliteConnection, name: &str, role: Role) -> sqlx::Result<Issued> {
    let id = uuid::Uuid::new_v4().simple().to_string();
    let secret: [u8; 32] = rand::random();
    let token = format!("cw_{id}_{}", URL_SAFE_NO_PAD.encode(secret));
    let created_at = db::now();
    sqlx::query("INSERT INTO tokens (id, name, role, hash, created_at) VALUES (?, ?, ?, ?, ?)")
        .bind(&id)
        .bind(name)
        .bind(role.as_str())
        .bind(hash(&token).as_slice())
        .bind(db::time_text(&created_at))
        .execute(conn)
        .await?;
    Ok(Issued {
        id,
        token,
        created_at,
    })
}

/// The role a presented token grants, if any.
async fn role_of(state: &AppState, token: &str) -> Result<Option<Role>, AppError> {
    let presented = hash(token);
    if let Some(admin) = &state.admin_token_hash
        && bool::from(admin.ct_eq(&presented))
    {
        return Ok(Some(Role::Admin));
    }
    let seen = match state.tokens.get(&presented) {
        Lookup::Hit(role) => return Ok(Some(role)),
        Lookup::Miss(seen) => seen,
    };
    let Some((id, _)) = token.strip_prefix("cw_").and_then(|t| t.split_once('_')) else {
        return Ok(None);
    };
    let row: Option<(String, Vec<u8>)> =
        sqlx::query_as("SELECT role, hash FROM tokens WHERE id = ? AND revoked_at IS NULL")
            .bind(id)
            .fetch_optional(&state.db)
            .await?;
    let role = row.and_then(|(role, stored)| {
        if bool::from(stored.ct_eq(presented.as_slice())) {
            role.parse().ok()
        } else {
            None
        }
    });
    if let Some(role) = role {
        state.tokens.fill(presented, role, seen);
    }
    Ok(role)
}

/// The least role a route needs, as a type: `Authorized<Engineer>`.
pub trait Needs {
    const ROLE: Role;
}
pub struct Viewer;
pub struct Engineer;
pub struct Admin;
impl Needs for Viewer {
    const ROLE: Role = Role::Viewer;
}
impl Needs for Engineer {
    const ROLE: Role = Role::Engineer;
}
impl Needs for Admin {
    const ROLE: Role = Role::Admin;
}

/// A caller holding at least role `R`; extracted before the body, so a caller who
/// may not gets 401/403 whatever they sent.
pub struct Authorized<R: Needs>(PhantomData<R>);

impl<R: Needs> FromRequestParts<AppState> for Authorized<R> {
    type Rejection = AppError;

    async fn from_request_parts(parts: &mut Parts, state: &AppState) -> Result<Self, AppError> {
        let token = parts
            .headers
            .get(AUTHORIZATION)
            .and_then(|v| v.to_str().ok())
            .and_then(|v| v.strip_prefix("Bearer "))
            .map(str::trim)
            .filter(|t| !t.is_empty())
            .ok_or(AppError::Unauthorized)?;
        let role = role_of(state, token).await?.ok_or(AppError::Unauthorized)?;
        if role < R::ROLE {
            return Err(AppError::Forbidden(R::ROLE));
        }
        Ok(Self(PhantomData))
    }
}
