//! Signing in with a name and a password to a session cookie, and out.

use axum::Json;
use axum::extract::State;
use axum::http::header::SET_COOKIE;
use axum::http::{HeaderMap, HeaderValue, StatusCode};
use axum::response::{IntoResponse, Response};
use utoipa_axum::router::OpenApiRouter;
use utoipa_axum::routes;

use crate::AppState;
use crate::error::{AppError, ErrorBody};
use crate::extract::{ClientAddress, JsonBody, SESSION_COOKIE, check_csrf_header, session_secret};
use crate::throttle::Key;
use caisson_domain::people::{SESSION_MAX, SessionInfo, SignIn};

pub fn router() -> OpenApiRouter<AppState> {
    OpenApiRouter::new().routes(routes!(sign_in, session, sign_out))
}

/// The session's cookie (`value` empty and `max_age_s` 0: cleared).
pub(super) fn cookie(app: &AppState, value: &str, max_age_s: i64) -> Result<HeaderValue, AppError> {
    let secure = if app.secure_cookies { "; Secure" } else { "" };
    HeaderValue::from_str(&format!(
        "{SESSION_COOKIE}={value}; Path=/; HttpOnly; SameSite=Lax; Max-Age={max_age_s}{secure}"
    ))
    .map_err(|e| AppError::Internal(e.into()))
}

fn no_session() -> AppError {
    AppError::Http {
        status: StatusCode::UNAUTHORIZED,
        message: "not signed in (or the session has ended)".into(),
    }
}

/// 204 with the session's cookie. Attempts are limited per account and per
/// address (20 failures a minute): an account past it answers 429 whatever the
/// password, an address past it 429 to a wrong one but never to a right one.
#[utoipa::path(post, path = "/session", tag = "session", security(()),
    request_body = SignIn,
    responses((status = 204, description = "Signed in: `Set-Cookie` holds the session"),
              (status = 401, description = "The name or the password is wrong", body = ErrorBody),
              (status = 422, description = "The body is no sign-in (the field named)", body = ErrorBody),
              (status = 429, description = "Too many failed sign-ins (Retry-After)", body = ErrorBody)))]
async fn sign_in(
    State(app): State<AppState>,
    ClientAddress(address): ClientAddress,
    JsonBody(attempt): JsonBody<SignIn>,
) -> Result<Response, AppError> {
    let account = Key::Account(attempt.name.trim().to_string());
    if let Some(wait) = app.failed_auth.blocked(std::slice::from_ref(&account)) {
        return Err(AppError::Throttled(wait));
    }
    let mut keys = vec![account];
    keys.extend(address);
    let address_blocked = app.failed_auth.blocked(&keys[1..]);
    let Some((session, _)) = app.service.sign_in(attempt).await? else {
        app.failed_auth.failed(&keys);
        if let Some(wait) = address_blocked {
            return Err(AppError::Throttled(wait));
        }
        return Err(AppError::Http {
            status: StatusCode::UNAUTHORIZED,
            message: "the name or the password is wrong".into(),
        });
    };
    let set = cookie(&app, &session.secret, SESSION_MAX.num_seconds())?;
    Ok((StatusCode::NO_CONTENT, [(SET_COOKIE, set)]).into_response())
}

/// Who is signed in with the request's cookie, their roles, and the CSRF token
/// their writes carry.
#[utoipa::path(get, path = "/session", tag = "session",
    responses((status = 200, body = SessionInfo)))]
async fn session(
    State(app): State<AppState>,
    headers: HeaderMap,
) -> Result<Json<SessionInfo>, AppError> {
    let secret = session_secret(&headers).ok_or_else(no_session)?;
    let info = app
        .service
        .session_info(secret)
        .await?
        .ok_or_else(no_session)?;
    Ok(Json(info))
}

/// Signs out: the session ends and its cookie is cleared.
#[utoipa::path(delete, path = "/session", tag = "session",
    responses((status = 204, description = "Signed out")))]
async fn sign_out(State(app): State<AppState>, headers: HeaderMap) -> Result<Response, AppError> {
    let secret = session_secret(&headers).ok_or_else(no_session)?;
    let session = app
        .service
        .session_caller(secret)
        .await?
        .ok_or_else(no_session)?;
    check_csrf_header(&headers, &session.csrf)?;
    app.service.sign_out(secret).await?;
    let clear = cookie(&app, "", 0)?;
    Ok((StatusCode::NO_CONTENT, [(SET_COOKIE, clear)]).into_response())
}
