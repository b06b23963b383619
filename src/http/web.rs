//! The web page (API.md, "The web page"): plain files from `static/`, no build step.
//! `/` is the site list and `/sites/{site}` the same site page for every site (its
//! script reads the id from the path); the scripts and styles live under `/static/`.

use std::path::Path;

use axum::Router;
use axum::http::{HeaderValue, header};
use tower_http::services::{ServeDir, ServeFile};
use tower_http::set_header::SetResponseHeaderLayer;

use super::AppState;

pub fn router(static_dir: &Path) -> Router<AppState> {
    Router::new()
        .route_service("/", ServeFile::new(static_dir.join("index.html")))
        .route_service(
            "/sites/{site}",
            ServeFile::new(static_dir.join("site.html")),
        )
        .nest_service("/static", ServeDir::new(static_dir))
        // A tablet must pick up a new version of the page at its next load, not
        // whenever its heuristic cache expires; revalidating costs a 304.
        .layer(SetResponseHeaderLayer::overriding(
            header::CACHE_CONTROL,
            HeaderValue::from_static("no-cache"),
        ))
        // The page holds the token: only its own scripts run, and no other site
        // may frame it. Inline styles stay allowed for the charts' SVG.
        .layer(SetResponseHeaderLayer::overriding(
            header::CONTENT_SECURITY_POLICY,
            HeaderValue::from_static(CSP),
        ))
}

const CSP: &str = "default-src 'self'; script-src 'self'; style-src 'self' 'unsafe-inline'; \
    img-src 'self' data:; object-src 'none'; base-uri 'none'; form-action 'self'; \
    frame-ancestors 'none'";
