//! The web page (API.md, "The web page"): plain files from `static/`, no build step.
//! `/` is the site list, `/sites/{site}` the same site page for every site (its
//! script reads the id from the path) and `/sites/{site}/report` its shift report;
//! the scripts and styles live under `/static/`, and the service worker that opens
//! them offline at `/sw.js`.

use std::path::{Path, PathBuf};

use axum::Router;
use axum::http::{HeaderValue, StatusCode, header};
use axum::response::IntoResponse;
use axum::routing::get;
use bytes::Bytes;
use sha2::{Digest, Sha256};
use tower_http::services::{ServeDir, ServeFile};
use tower_http::set_header::SetResponseHeaderLayer;

use super::AppState;

/// The worker's source in the static folder; served at `/sw.js` (its scope is the
/// folder it is served from, so the root), never under `/static/`'s cache.
const WORKER: &str = "sw.js";

pub fn router(static_dir: &Path) -> Router<AppState> {
    let worker = service_worker(static_dir);
    Router::new()
        .route_service("/", ServeFile::new(static_dir.join("index.html")))
        .route_service(
            "/sites/{site}",
            ServeFile::new(static_dir.join("site.html")),
        )
        .route_service(
            "/sites/{site}/report",
            ServeFile::new(static_dir.join("report.html")),
        )
        .route(
            "/sw.js",
            get(move || {
                let worker = worker.clone();
                async move {
                    match worker {
                        Some(body) => {
                            ([(header::CONTENT_TYPE, "text/javascript")], body).into_response()
                        }
                        None => StatusCode::NOT_FOUND.into_response(),
                    }
                }
            }),
        )
        .nest_service("/static", ServeDir::new(static_dir))
        // A tablet must pick up a new version of the page at its next load, not
        // whenever its heuristic cache expires; revalidating costs a 304. For the
        // worker, this is what makes the browser look for a new release.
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

/// The static files of this release: the URL of each, and a version that changes
/// when any of them does.
struct Release {
    version: String,
    files: Vec<String>,
}

impl Release {
    /// Every file under `static_dir` but the worker, hashed with its path, so a
    /// new release (or an edited copy under `--static-dir`) is a new version.
    fn of(static_dir: &Path) -> std::io::Result<Self> {
        let mut paths = Vec::new();
        walk(static_dir, &mut paths)?;
        paths.sort();
        let mut hash = Sha256::new();
        let mut files = Vec::new();
        for path in paths {
            let Ok(relative) = path.strip_prefix(static_dir) else {
                continue;
            };
            let relative = relative
                .components()
                .map(|c| c.as_os_str().to_string_lossy())
                .collect::<Vec<_>>()
                .join("/");
            if relative == WORKER {
                continue;
            }
            let contents = std::fs::read(&path)?;
            hash.update(relative.as_bytes());
            hash.update((contents.len() as u64).to_le_bytes());
            hash.update(&contents);
            files.push(format!("/static/{relative}"));
        }
        let digest = hash.finalize();
        let short: String = digest[..8].iter().map(|b| format!("{b:02x}")).collect();
        Ok(Self {
            version: format!("{}-{short}", env!("CARGO_PKG_VERSION")),
            files,
        })
    }
}

fn walk(dir: &Path, into: &mut Vec<PathBuf>) -> std::io::Result<()> {
    for entry in std::fs::read_dir(dir)? {
        let path = entry?.path();
        if path.is_dir() {
            walk(&path, into)?;
        } else {
            into.push(path);
        }
    }
    Ok(())
}

/// `sw.js` with this release's version and files filled in; `None` (so `/sw.js`
/// is a 404 and the pages work online only) when the folder cannot be read.
fn service_worker(static_dir: &Path) -> Option<Bytes> {
    let built = Release::of(static_dir).and_then(|release| {
        let source = std::fs::read_to_string(static_dir.join(WORKER))?;
        let files = serde_json::to_string(&release.files).map_err(std::io::Error::other)?;
        tracing::info!(version = %release.version, files = release.files.len(), "static files");
        Ok(source
            .replace("__CAISSON_WATCH_VERSION__", &release.version)
            .replace("__CAISSON_WATCH_FILES__", &files))
    });
    match built {
        Ok(worker) => Some(Bytes::from(worker)),
        Err(e) => {
            tracing::warn!(dir = %static_dir.display(), error = %e, "no service worker: the pages will not open offline");
            None
        }
    }
}
