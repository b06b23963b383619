//! The request line as the debug log shows it: a credential that a client put in
//! the query string (`?token=…`, which the API never reads there, but a script
//! may send) is masked, so the log does not become a list of tokens.

use axum::extract::Request;
use axum::http::Uri;
use tracing::Span;

/// Query parameters whose values are masked.
const SECRET_PARAMS: [&str; 5] = ["token", "access_token", "api_key", "key", "secret"];

/// The span of a request, at debug, with its URI masked.
pub fn request_span<B>(request: &Request<B>) -> Span {
    tracing::debug_span!(
        "request",
        method = %request.method(),
        uri = %masked(request.uri()),
        version = ?request.version(),
    )
}

/// `uri` with the values of `SECRET_PARAMS` (and of any parameter that looks
/// like a token, `cw_…`) replaced by `***`.
fn masked(uri: &Uri) -> String {
    let Some(query) = uri.query() else {
        return uri.to_string();
    };
    let masked: Vec<String> = query
        .split('&')
        .map(|pair| {
            let (name, value) = pair.split_once('=').unwrap_or((pair, ""));
            let secret = SECRET_PARAMS.iter().any(|s| name.eq_ignore_ascii_case(s))
                || value.starts_with("cw_");
            if secret {
                format!("{name}=***")
            } else {
                pair.to_string()
            }
        })
        .collect();
    format!("{}?{}", uri.path(), masked.join("&"))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_token_in_the_query_is_masked_and_the_rest_kept() {
        let uri: Uri = "/api/v1/sites?token=cw_a_b&limit=5&x=cw_c_d"
            .parse()
            .unwrap();
        assert_eq!(masked(&uri), "/api/v1/sites?token=***&limit=5&x=***");
        let plain: Uri = "/api/v1/sites?limit=5".parse().unwrap();
        assert_eq!(masked(&plain), "/api/v1/sites?limit=5");
    }
}
