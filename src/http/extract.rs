//! The extractors: the JSON body and the caller's role, whose rejections are
//! `AppError`s.

use std::marker::PhantomData;
use std::net::SocketAddr;

use axum::body::{Body, Bytes};
use axum::extract::rejection::BytesRejection;
use axum::extract::{ConnectInfo, FromRequest, FromRequestParts, RawPathParams, Request};
use axum::http::StatusCode;
use axum::http::header::{AUTHORIZATION, CONTENT_TYPE};
use axum::http::request::Parts;
use axum::middleware::Next;
use axum::response::{IntoResponse, Response};
use serde::de::DeserializeOwned;

use super::AppState;
use super::error::AppError;
use super::throttle::Key;
use crate::domain::access::{Caller, Role, token_id};
use crate::domain::json;
use crate::domain::text::path_has_control;

/// A JSON request body decoded by `json::parse`: 400 for broken JSON, 422 naming
/// the field for JSON of the wrong shape. The content type is not checked, so a
/// tablet that forgets the header is still understood.
pub struct JsonBody<T>(pub T);

impl<T: DeserializeOwned, S: Send + Sync> FromRequest<S> for JsonBody<T> {
    type Rejection = AppError;

    async fn from_request(req: Request, state: &S) -> Result<Self, AppError> {
        let bytes = Bytes::from_request(req, state).await?;
        Ok(Self(json::parse(&bytes)?))
    }
}

/// A body that is a CSV file (`Content-Type: text/csv`), left unread to be read
/// as it arrives under the import's own limit, or else JSON, read as `JsonBody`
/// reads it.
pub enum JsonOrCsv<T> {
    Json(T),
    Csv(Body),
}

impl<T: DeserializeOwned, S: Send + Sync> FromRequest<S> for JsonOrCsv<T> {
    type Rejection = AppError;

    async fn from_request(req: Request, state: &S) -> Result<Self, AppError> {
        let is_csv = req
            .headers()
            .get(CONTENT_TYPE)
            .and_then(|v| v.to_str().ok())
            .is_some_and(|v| v.trim_start().starts_with("text/csv"));
        if is_csv {
            return Ok(Self::Csv(req.into_body()));
        }
        let bytes = Bytes::from_request(req, state).await?;
        Ok(Self::Json(json::parse(&bytes)?))
    }
}

impl From<BytesRejection> for AppError {
    fn from(e: BytesRejection) -> Self {
        // The body limit answers 413 here.
        AppError::Http {
            status: e.status(),
            message: e.body_text(),
        }
    }
}

/// Refuses (400) a path whose escapes decode to a control character before any
/// handler looks its ids up: no id holds one, and PostgreSQL cannot even compare
/// a NUL.
pub async fn refuse_control_in_path(request: Request, next: Next) -> Response {
    if path_has_control(request.uri().path()) {
        return AppError::Http {
            status: StatusCode::BAD_REQUEST,
            message: "the path holds a control character".into(),
        }
        .into_response();
    }
    next.run(request).await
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
pub struct Authorized<R: Needs> {
    caller: Caller,
    _needs: PhantomData<R>,
}

impl<R: Needs> Authorized<R> {
    /// Who it is, as `recorded_by` and the audit trail name them.
    pub fn by(&self) -> &str {
        &self.caller.id
    }

    pub fn caller(&self) -> &Caller {
        &self.caller
    }
}

/// A token limited to sites reaches only the paths of its sites, and of no one
/// site only what is not the admin's: tokens and new sites are of every site, so a
/// site's admin could otherwise widen its own reach.
async fn check_scope(
    parts: &mut Parts,
    state: &AppState,
    caller: &Caller,
    needs: Role,
) -> Result<(), AppError> {
    let params = RawPathParams::from_request_parts(parts, state)
        .await
        .map_err(|e| AppError::Http {
            status: e.status(),
            message: e.body_text(),
        })?;
    match params.iter().find(|(name, _)| *name == "site") {
        Some((_, site)) if !caller.reaches(site) => Err(AppError::OutOfScope(format!(
            "this token is limited to other sites than {site:?}"
        ))),
        None if needs == Role::Admin => Err(AppError::OutOfScope(
            "this token is limited to sites; this needs an admin token of every site".into(),
        )),
        _ => Ok(()),
    }
}

/// A request without a token that grants anything: 429 while its address (or the
/// token id it names) is locked out, else counted and 401.
fn failed_authentication(parts: &Parts, state: &AppState, token: Option<&str>) -> AppError {
    let mut keys = Vec::with_capacity(2);
    if let Some(peer) = parts.extensions.get::<ConnectInfo<SocketAddr>>() {
        let forwarded = parts
            .headers
            .get("x-forwarded-for")
            .and_then(|v| v.to_str().ok());
        keys.push(Key::Address(
            state.failed_auth.client(peer.0.ip(), forwarded),
        ));
    }
    if let Some(id) = token.and_then(token_id) {
        keys.push(Key::TokenId(id.to_string()));
    }
    if let Some(wait) = state.failed_auth.blocked(&keys) {
        return AppError::Throttled(wait);
    }
    // No token at all is not a guess.
    if token.is_some() {
        state.failed_auth.failed(&keys);
    }
    AppError::Unauthorized
}

impl<R: Needs> FromRequestParts<AppState> for Authorized<R> {
    type Rejection = AppError;

    async fn from_request_parts(parts: &mut Parts, state: &AppState) -> Result<Self, AppError> {
        let token = parts
            .headers
            .get(AUTHORIZATION)
            .and_then(|v| v.to_str().ok())
            .and_then(|v| v.strip_prefix("Bearer "))
            .map(str::trim)
            .filter(|t| !t.is_empty());
        let caller = match token {
            Some(token) => state.service.caller(token).await?,
            None => None,
        };
        // The token first: a good one is never refused for others' failures.
        let Some(caller) = caller else {
            return Err(failed_authentication(parts, state, token));
        };
        if caller.role < R::ROLE {
            return Err(AppError::Forbidden(R::ROLE));
        }
        if caller.sites.is_some() {
            check_scope(parts, state, &caller, R::ROLE).await?;
        }
        Ok(Self {
            caller,
            _needs: PhantomData,
        })
    }
}
