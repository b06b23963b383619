//! The extractors: the JSON body and the caller's role, whose rejections are
//! `AppError`s.

use std::marker::PhantomData;
use std::net::SocketAddr;

use axum::body::{Body, Bytes};
use axum::extract::rejection::BytesRejection;
use axum::extract::{ConnectInfo, FromRequest, FromRequestParts, RawPathParams, Request};
use axum::http::header::{AUTHORIZATION, CONTENT_TYPE, COOKIE};
use axum::http::request::Parts;
use axum::http::{HeaderMap, HeaderValue, Method, StatusCode};
use axum::middleware::Next;
use axum::response::{IntoResponse, Response};
use serde::de::DeserializeOwned;
use subtle::ConstantTimeEq;

use super::AppState;
use super::error::AppError;
use super::throttle::Key;
use caisson_domain::access::{Caller, Role, token_id};
use caisson_domain::actor::Actor;
use caisson_domain::json;
use caisson_domain::text::path_has_control;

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
pub struct Surveyor;
pub struct Engineer;
pub struct Admin;
impl Needs for Viewer {
    const ROLE: Role = Role::Viewer;
}
impl Needs for Surveyor {
    const ROLE: Role = Role::Surveyor;
}
impl Needs for Engineer {
    const ROLE: Role = Role::Engineer;
}
impl Needs for Admin {
    const ROLE: Role = Role::Admin;
}

/// A caller holding at least role `R` (on the path's site, if it has one);
/// extracted before the body, so a caller who may not gets 401/403 whatever they
/// sent.
pub struct Authorized<R: Needs> {
    caller: Caller,
    _needs: PhantomData<R>,
}

impl<R: Needs> Authorized<R> {
    /// Who acts in the request's writes.
    pub fn by(&self) -> &Actor {
        &self.caller.by
    }

    pub fn caller(&self) -> &Caller {
        &self.caller
    }
}

/// The cookie of a session (API.md, "People").
pub const SESSION_COOKIE: &str = "cw_session";
/// The header a cookie-authenticated write carries its CSRF token in.
pub const CSRF_HEADER: &str = "x-csrf-token";

/// The secret of the request's session cookie, if it has one.
pub fn session_secret(headers: &HeaderMap) -> Option<&str> {
    cookie_value(headers, SESSION_COOKIE)
}

/// The value of the request's cookie `name`, if it has a non-empty one.
pub fn cookie_value<'h>(headers: &'h HeaderMap, name: &str) -> Option<&'h str> {
    headers
        .get_all(COOKIE)
        .iter()
        .filter_map(|v| v.to_str().ok())
        .flat_map(|v| v.split(';'))
        .filter_map(|pair| pair.trim().split_once('='))
        .find(|(n, _)| *n == name)
        .map(|(_, value)| value)
        .filter(|v| !v.is_empty())
}

/// Whether a request changes something, and so needs the CSRF token when its
/// cookie is what authenticates it.
fn is_write(method: &Method) -> bool {
    !matches!(*method, Method::GET | Method::HEAD | Method::OPTIONS)
}

/// A cookie-authenticated write carries the session's CSRF token: another site's
/// page can make the browser send the cookie, never read the token.
fn check_csrf(parts: &Parts, csrf: &str) -> Result<(), AppError> {
    if !is_write(&parts.method) {
        return Ok(());
    }
    check_csrf_header(&parts.headers, csrf)
}

/// The request's `X-CSRF-Token` is the session's, compared in constant time.
pub fn check_csrf_header(headers: &HeaderMap, csrf: &str) -> Result<(), AppError> {
    let sent = headers.get(CSRF_HEADER).map(HeaderValue::as_bytes);
    if sent.is_some_and(|sent| bool::from(sent.ct_eq(csrf.as_bytes()))) {
        return Ok(());
    }
    Err(AppError::OutOfScope(
        "a write signed in with the session cookie needs its X-CSRF-Token header".into(),
    ))
}

/// Whether `caller` may use a route needing `needs`: on a site's paths, their
/// role there; on the paths of no one site, for the admin role their role on
/// every site (tokens, users and new sites are of every site, so a site's admin
/// could otherwise widen their own reach), else their best role anywhere.
async fn check_role(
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
    let site = params
        .iter()
        .find(|(name, _)| *name == "site")
        .map(|(_, site)| site);
    let role = match site {
        Some(site) => match caller.role_on(site) {
            Some(role) => role,
            None => {
                return Err(AppError::OutOfScope(format!(
                    "this token is limited to other sites than {site:?}"
                )));
            }
        },
        None if needs == Role::Admin => match caller.everywhere() {
            Some(role) => role,
            None if caller.best() == Some(Role::Admin) => {
                return Err(AppError::OutOfScope(
                    "this token is limited to sites; this needs an admin token of every site"
                        .into(),
                ));
            }
            None => return Err(AppError::Forbidden(needs)),
        },
        None => caller.best().ok_or(AppError::Forbidden(needs))?,
    };
    if role < needs {
        return Err(AppError::Forbidden(needs));
    }
    Ok(())
}

/// The client's address as the failure limits count it (`X-Forwarded-For` from a
/// trusted proxy).
fn address_key(parts: &Parts, state: &AppState) -> Option<Key> {
    let peer = parts.extensions.get::<ConnectInfo<SocketAddr>>()?;
    let forwarded = parts
        .headers
        .get("x-forwarded-for")
        .and_then(|v| v.to_str().ok());
    Some(Key::Address(
        state.failed_auth.client(peer.0.ip(), forwarded),
    ))
}

/// The request's address key, for a handler that counts failures itself.
pub struct ClientAddress(pub Option<Key>);

impl FromRequestParts<AppState> for ClientAddress {
    type Rejection = AppError;

    async fn from_request_parts(parts: &mut Parts, state: &AppState) -> Result<Self, AppError> {
        Ok(Self(address_key(parts, state)))
    }
}

/// A request without a token that grants anything: 429 while its address (or the
/// token id it names) is locked out, else counted and 401.
fn failed_authentication(parts: &Parts, state: &AppState, token: Option<&str>) -> AppError {
    let mut keys = Vec::with_capacity(2);
    keys.extend(address_key(parts, state));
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
        let caller = match (token, session_secret(&parts.headers)) {
            (Some(token), _) => state.service.caller(token).await?,
            (None, Some(secret)) => match state.service.session_caller(secret).await? {
                Some(session) => {
                    check_csrf(parts, &session.csrf)?;
                    Some(session.caller)
                }
                None => None,
            },
            (None, None) => None,
        };
        // The token first: a good one is never refused for others' failures.
        let Some(caller) = caller else {
            return Err(failed_authentication(parts, state, token));
        };
        check_role(parts, state, &caller, R::ROLE).await?;
        Ok(Self {
            caller,
            _needs: PhantomData,
        })
    }
}
