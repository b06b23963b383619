//! The request line as the debug log shows it: a credential that a client put in
//! the query string (`?token=…`, `?bearer=…`, which the API never reads there, but
//! a script may send) is masked, so the log does not become a list of tokens.

use std::sync::Arc;

use axum::extract::Request;
use axum::http::Uri;
use tower_http::trace::MakeSpan;
use tracing::Span;

/// Query parameters whose values are masked, whatever they hold.
const SECRET_PARAMS: [&str; 11] = [
    "token",
    "access_token",
    "api_key",
    "key",
    "secret",
    "bearer",
    "auth",
    "authorization",
    "password",
    // A sign-on's return (`/login/oidc/callback`): its code is worth a session.
    "code",
    "state",
];

/// Makes the span of each request, at debug, with its URI masked: the values of
/// `SECRET_PARAMS`, any value that looks like a token (`cw_…`), and any value
/// equal to one of the configured secrets (the admin token may be anything).
#[derive(Debug, Clone, Default)]
pub struct Redact {
    secrets: Arc<[String]>,
}

impl Redact {
    /// Masks the values equal to `secrets` too; empty ones are no secrets.
    pub fn new(secrets: impl IntoIterator<Item = String>) -> Self {
        Self {
            secrets: secrets.into_iter().filter(|s| !s.is_empty()).collect(),
        }
    }

    fn masked(&self, uri: &Uri) -> String {
        let Some(query) = uri.query() else {
            return uri.to_string();
        };
        let masked: Vec<String> = query
            .split('&')
            .map(|pair| {
                // Compared as the server would read them, so `%62earer` or a
                // percent-encoded token is masked too.
                let (name, value) = url::form_urlencoded::parse(pair.as_bytes())
                    .next()
                    .unwrap_or_default();
                let secret = SECRET_PARAMS.iter().any(|s| name.eq_ignore_ascii_case(s))
                    || value.starts_with("cw_")
                    || self.secrets.iter().any(|s| *s == value);
                if secret {
                    let raw_name = pair.split_once('=').map_or(pair, |(name, _)| name);
                    format!("{raw_name}=***")
                } else {
                    pair.to_string()
                }
            })
            .collect();
        format!("{}?{}", uri.path(), masked.join("&"))
    }
}

impl<B> MakeSpan<B> for Redact {
    fn make_span(&mut self, request: &Request<B>) -> Span {
        tracing::debug_span!(
            "request",
            method = %request.method(),
            uri = %self.masked(request.uri()),
            version = ?request.version(),
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn masked(redact: &Redact, uri: &str) -> String {
        redact.masked(&uri.parse().unwrap())
    }

    #[test]
    fn a_token_in_the_query_is_masked_and_the_rest_kept() {
        let redact = Redact::default();
        assert_eq!(
            masked(&redact, "/api/v1/sites?token=cw_a_b&limit=5&x=cw_c_d"),
            "/api/v1/sites?token=***&limit=5&x=***"
        );
        assert_eq!(
            masked(&redact, "/api/v1/sites?limit=5"),
            "/api/v1/sites?limit=5"
        );
    }

    #[test]
    fn bearer_and_auth_are_masked_whatever_they_hold_and_however_they_are_encoded() {
        let redact = Redact::default();
        assert_eq!(
            masked(&redact, "/a?bearer=plain&AUTH=x%20y&%62earer=z&last=3"),
            "/a?bearer=***&AUTH=***&%62earer=***&last=3"
        );
    }

    #[test]
    fn a_value_equal_to_a_configured_secret_is_masked_under_any_name() {
        let redact = Redact::new(["admin-anything".to_string(), String::new()]);
        assert_eq!(
            masked(&redact, "/a?q=admin-anything&r=admin%2Danything&s=&t=admin"),
            "/a?q=***&r=***&s=&t=admin"
        );
    }
}
