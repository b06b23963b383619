//! Single sign-on (API.md, "People"): `/login/oidc` sends the browser to the
//! provider, `/login/oidc/callback` takes it back and signs the person in with the
//! same session cookie as a password. A refusal is a page saying why.

use axum::Json;
use axum::extract::{Query, State};
use axum::http::header::{CONTENT_TYPE, HOST, LOCATION, SET_COOKIE};
use axum::http::{HeaderMap, HeaderValue, StatusCode, Uri};
use axum::response::{IntoResponse, Response};
use openidconnect::RedirectUrl;
use serde::{Deserialize, Serialize};
use utoipa::{IntoParams, ToSchema};
use utoipa_axum::router::OpenApiRouter;
use utoipa_axum::routes;

use super::session::cookie;
use crate::AppState;
use crate::error::{AppError, ErrorBody};
use crate::extract::cookie_value;
use caisson_domain::daily_sheet::escape;
use caisson_domain::people::SESSION_MAX;
use caisson_service::{ServiceError, SignOnError};

/// Where the provider sends the browser back, under `--public-url`.
pub const OIDC_CALLBACK: &str = "/login/oidc/callback";
const OIDC_START: &str = "/login/oidc";
/// Binds a sign-on begun to the browser that began it: a state sent from
/// another browser (a link to sign a victim in as the attacker) is refused.
const STATE_COOKIE: &str = "cw_oidc";
/// How long the state cookie lives, as the service keeps a sign-on begun.
const STATE_MAX_AGE_S: u32 = 600;

/// The page's sign-in: whether there is a sign-on button, and its name.
pub fn api_router() -> OpenApiRouter<AppState> {
    OpenApiRouter::new().routes(routes!(sign_on_options))
}

pub fn router() -> OpenApiRouter<AppState> {
    OpenApiRouter::new()
        .routes(routes!(begin))
        .routes(routes!(callback))
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct SignOnOptions {
    /// The provider the page offers a "Sign in with …" button for; `null`
    /// without single sign-on.
    pub oidc: Option<SignOnProvider>,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct SignOnProvider {
    pub name: String,
    /// Where the button goes (`/login/oidc`).
    pub url: String,
}

/// The ways to sign in besides a name and a password.
#[utoipa::path(get, path = "/session/sign-on", tag = "session", security(()),
    responses((status = 200, body = SignOnOptions)))]
async fn sign_on_options(State(app): State<AppState>) -> Json<SignOnOptions> {
    Json(SignOnOptions {
        oidc: app.service.oidc().ok().map(|oidc| SignOnProvider {
            name: oidc.provider_name().to_string(),
            url: OIDC_START.into(),
        }),
    })
}

/// A page saying why no one was signed in, with the way back.
fn refusal(status: StatusCode, why: &str) -> Response {
    let page = format!(
        "<!doctype html><html lang=\"en\"><head><meta charset=\"utf-8\">\
         <meta name=\"viewport\" content=\"width=device-width, initial-scale=1\">\
         <title>Sign-on failed</title><link rel=\"stylesheet\" href=\"/static/style.css\">\
         </head><body><main><h1>Sign-on failed</h1><p class=\"sign-on-error\">{}</p>\
         <p><a href=\"/\">Back to the sign-in</a></p></main></body></html>",
        escape(why)
    );
    (
        status,
        [(
            CONTENT_TYPE,
            HeaderValue::from_static("text/html; charset=utf-8"),
        )],
        page,
    )
        .into_response()
}

/// A sign-on refused, answered as a page saying why.
struct Refusal(SignOnError);

impl Refusal {
    fn bad(why: String) -> Self {
        Self(SignOnError::Bad(why))
    }
}

impl<E: Into<SignOnError>> From<E> for Refusal {
    fn from(e: E) -> Self {
        Self(e.into())
    }
}

/// The status of the page saying why; `None` for the database's own answer
/// (503 `database_unavailable`, …).
fn page_status(e: &SignOnError) -> Option<StatusCode> {
    Some(match e {
        SignOnError::NotConfigured => StatusCode::NOT_FOUND,
        SignOnError::Unreachable(_) => StatusCode::SERVICE_UNAVAILABLE,
        SignOnError::Bad(_) => StatusCode::BAD_REQUEST,
        // The provider's roles name a site that does not exist.
        SignOnError::Refused(_) | SignOnError::Service(ServiceError::Invalid { .. }) => {
            StatusCode::FORBIDDEN
        }
        // A newcomer named as a user is already: the admin links them.
        SignOnError::Service(ServiceError::Conflict(_)) => StatusCode::CONFLICT,
        SignOnError::Service(_) => return None,
    })
}

impl IntoResponse for Refusal {
    fn into_response(self) -> Response {
        match (page_status(&self.0), self.0) {
            (None, SignOnError::Service(e)) => AppError::from(e).into_response(),
            (status, refused) => {
                tracing::info!(error = %refused, "sign-on refused");
                let status = status.unwrap_or(StatusCode::INTERNAL_SERVER_ERROR);
                refusal(status, &refused.to_string())
            }
        }
    }
}

/// `{scheme}://{host}/login/oidc/callback` of the request, for a service with
/// no `--public-url`: the provider checks it against the ones registered.
fn request_redirect(
    app: &AppState,
    uri: &Uri,
    headers: &HeaderMap,
) -> Result<RedirectUrl, SignOnError> {
    // HTTP/2 names it in the URI (`:authority`), HTTP/1.1 in `Host`.
    let host = uri
        .authority()
        .map(|a| a.as_str())
        .or_else(|| headers.get(HOST).and_then(|h| h.to_str().ok()))
        .filter(|h| !h.is_empty())
        .ok_or_else(|| SignOnError::Bad("the request names no host".into()))?;
    let scheme = if app.secure_cookies { "https" } else { "http" };
    RedirectUrl::new(format!("{scheme}://{host}{OIDC_CALLBACK}"))
        .map_err(|e| SignOnError::Bad(format!("the request's host {host:?}: {e}")))
}

fn state_cookie(app: &AppState, value: &str, max_age_s: u32) -> HeaderValue {
    let secure = if app.secure_cookies { "; Secure" } else { "" };
    HeaderValue::from_str(&format!(
        "{STATE_COOKIE}={value}; Path={OIDC_START}; HttpOnly; SameSite=Lax; \
         Max-Age={max_age_s}{secure}"
    ))
    .unwrap_or_else(|_| HeaderValue::from_static(""))
}

/// 302 to the provider's sign-in, with PKCE (S256), a state and a nonce.
#[utoipa::path(get, path = "/login/oidc", tag = "session", security(()),
    responses((status = 302, description = "To the provider: `Location` and the state's cookie"),
              (status = 404, description = "Single sign-on is not configured", content_type = "text/html", body = String),
              (status = 503, description = "The provider cannot be reached", content_type = "text/html", body = String)))]
async fn begin(
    State(app): State<AppState>,
    uri: Uri,
    headers: HeaderMap,
) -> Result<Response, Refusal> {
    let oidc = app.service.oidc()?;
    let (url, state) = oidc.begin(request_redirect(&app, &uri, &headers)?).await?;
    let location = HeaderValue::from_str(url.as_str())
        .map_err(|e| SignOnError::Unreachable(format!("the provider's address: {e}")))?;
    Ok((
        StatusCode::FOUND,
        [
            (LOCATION, location),
            (SET_COOKIE, state_cookie(&app, &state, STATE_MAX_AGE_S)),
        ],
    )
        .into_response())
}

/// What the provider sends the browser back with (RFC 6749, 4.1.2).
#[derive(Debug, Deserialize, IntoParams)]
#[into_params(parameter_in = Query)]
struct Callback {
    code: Option<String>,
    state: Option<String>,
    /// The provider's refusal (`access_denied`, …).
    error: Option<String>,
    error_description: Option<String>,
}

/// The state cookie of the request.
fn sent_state(headers: &HeaderMap) -> Option<&str> {
    cookie_value(headers, STATE_COOKIE)
}

/// Takes the provider's code: 303 to the page with the session's cookie, or a
/// page saying why not.
#[utoipa::path(get, path = "/login/oidc/callback", tag = "session", security(()),
    params(Callback),
    responses((status = 303, description = "Signed in: `Set-Cookie` holds the session; `Location` is the page"),
              (status = 400, description = "Not a sign-on begun here (unknown, used or expired state), or the provider said no: a page; a query that cannot be read: JSON",
                content((String = "text/html"), (ErrorBody = "application/json"))),
              (status = 403, description = "The ID token or its roles claim is refused, or no user signs on as its subject", content_type = "text/html", body = String),
              (status = 409, description = "A newcomer's name (their address) is another user's", content_type = "text/html", body = String),
              (status = 404, description = "Single sign-on is not configured", content_type = "text/html", body = String),
              (status = 503, description = "The provider cannot be reached", content_type = "text/html", body = String)))]
async fn callback(
    State(app): State<AppState>,
    headers: HeaderMap,
    Query(back): Query<Callback>,
) -> Result<Response, Refusal> {
    let oidc = app.service.oidc()?;
    if let Some(error) = back.error {
        let detail = back.error_description.unwrap_or_default();
        return Err(Refusal::bad(format!(
            "the sign-on provider said no: {error} {detail}"
        )));
    }
    let (Some(code), Some(state)) = (back.code, back.state) else {
        return Err(Refusal::bad(
            "the provider's answer has no code and state".into(),
        ));
    };
    if sent_state(&headers) != Some(state.as_str()) {
        return Err(Refusal::bad(
            "this sign-on was begun in another browser (or its cookie has expired): \
             sign on again"
                .into(),
        ));
    }
    let signed_on = oidc.finish(&state, &code).await?;
    let (session, _) = app.service.sign_on(signed_on).await?;
    let set = cookie(&app, &session.secret, SESSION_MAX.num_seconds())?;
    let mut response = (
        StatusCode::SEE_OTHER,
        [(LOCATION, HeaderValue::from_static("/#signed-on"))],
    )
        .into_response();
    let headers = response.headers_mut();
    headers.append(SET_COOKIE, set);
    headers.append(SET_COOKIE, state_cookie(&app, "", 0));
    Ok(response)
}

/// The session cookie could not be made (never, for a random base64 secret).
impl From<AppError> for SignOnError {
    fn from(e: AppError) -> Self {
        Self::Service(caisson_service::ServiceError::Internal(anyhow::anyhow!(
            "{e}"
        )))
    }
}
