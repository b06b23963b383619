//! The HTTP API and the page: axum handlers over the service, the error shape, the
//! extractors and the OpenAPI document. Names the service, the domain and the
//! model, never the store.

mod chart;
mod error;
mod export;
mod extract;
pub mod i18n;
mod metrics;
mod readings_csv;
mod redact;
mod routes;
mod throttle;
pub mod tls;
mod web;

use std::future::Future;
use std::path::PathBuf;
use std::sync::Arc;
use std::time::Duration;

use axum::extract::{ConnectInfo, DefaultBodyLimit, Request};
use axum::http::{HeaderValue, StatusCode, header};
use axum::routing::get;
use axum::{Json, Router, middleware};
use hyper::body::Incoming;
use hyper_util::rt::{TokioExecutor, TokioIo, TokioTimer};
use hyper_util::server::graceful::GracefulShutdown;
use tokio::net::TcpListener;
use tokio::sync::Semaphore;
use tokio_rustls::TlsAcceptor;
use tower::ServiceExt;
use tower_http::compression::CompressionLayer;
use tower_http::set_header::SetResponseHeaderLayer;
use tower_http::timeout::TimeoutLayer;
use tower_http::trace::{DefaultOnResponse, TraceLayer};
use tracing::Level;
use utoipa::openapi::response::{Response, ResponseBuilder};
use utoipa::openapi::security::{HttpAuthScheme, HttpBuilder, SecurityScheme};
use utoipa::openapi::{Content, Ref, RefOr};
use utoipa::{Modify, OpenApi};
use utoipa_axum::router::OpenApiRouter;

use error::json_error_bodies;
pub use error::{ErrorBody, ErrorDetail};
pub use metrics::HttpMetrics;
pub use redact::Redact;
pub use routes::login::OIDC_CALLBACK;
use routes::{
    alerts, audit, calibrate, channels, charts, health, login, prediction, readings, rejected,
    report, session, silences, simulate, sites, tokens, users, webhooks,
};
pub use throttle::FailedAuth;

use caisson_service::Service;

/// What every handler gets: the service, and the settings of the HTTP layer.
#[derive(Clone)]
pub struct AppState {
    pub service: Service,
    pub body_limit_bytes: usize,
    /// Of a CSV import, read as it arrives.
    pub import_limit_bytes: usize,
    pub request_timeout: Duration,
    pub static_dir: PathBuf,
    /// The requests answered, for `/metrics`.
    pub metrics: Arc<HttpMetrics>,
    /// Failed authentications by address.
    pub failed_auth: Arc<FailedAuth>,
    /// What the request log masks.
    pub redact: Redact,
    /// Session cookies are `Secure` (served over TLS).
    pub secure_cookies: bool,
}

#[derive(OpenApi)]
#[openapi(
    info(title = "caisson-watch", description = "Site monitoring for the sinking of large open concrete caissons. \
        Every route needs `Authorization: Bearer <token>` except health and this document."),
    modifiers(&BearerAuth),
    security(("bearer" = []))
)]
struct ApiDoc;

struct BearerAuth;

impl Modify for BearerAuth {
    fn modify(&self, openapi: &mut utoipa::openapi::OpenApi) {
        openapi
            .components
            .get_or_insert_default()
            .add_security_scheme(
                "bearer",
                SecurityScheme::Http(HttpBuilder::new().scheme(HttpAuthScheme::Bearer).build()),
            );
    }
}

/// Every resource's routes under `/api/v1`, with the OpenAPI document they make.
fn api() -> (Router<AppState>, utoipa::openapi::OpenApi) {
    let (router, mut doc) = OpenApiRouter::with_openapi(ApiDoc::openapi())
        .nest(
            "/api/v1",
            OpenApiRouter::new()
                .merge(health::router())
                .merge(sites::router())
                .merge(readings::router())
                .merge(prediction::router())
                .merge(charts::router())
                .merge(simulate::router())
                .merge(tokens::router())
                .merge(users::router())
                .merge(session::router())
                .merge(login::api_router())
                .merge(calibrate::router())
                .merge(alerts::router())
                .merge(silences::router())
                .merge(webhooks::router())
                .merge(channels::router())
                .merge(report::router())
                .merge(audit::router())
                .merge(rejected::router()),
        )
        .merge(metrics::router())
        .merge(login::router())
        .split_for_parts();
    document_refusals(&mut doc);
    (router, doc)
}

/// Adds to each operation the refusals every route may answer besides its own, so
/// the document names every status the service answers: 400 when a path or query
/// parameter or the body cannot be read, 401 and 403 where a token is needed, 413
/// past the body limit.
fn document_refusals(doc: &mut utoipa::openapi::OpenApi) {
    let refusal = |description: &str| -> RefOr<Response> {
        ResponseBuilder::new()
            .description(description)
            .content(
                "application/json",
                Content::new(Some(Ref::from_schema_name("ErrorBody"))),
            )
            .build()
            .into()
    };
    for item in doc.paths.paths.values_mut() {
        let operations = [
            &mut item.get,
            &mut item.put,
            &mut item.post,
            &mut item.delete,
            &mut item.patch,
        ];
        for op in operations.into_iter().flatten() {
            // `security(())`: a route open to all (health).
            let open = op.security.as_ref().is_some_and(|requirements| {
                requirements
                    .iter()
                    .all(|r| serde_json::to_value(r).is_ok_and(|v| v == serde_json::json!({})))
            });
            let takes_input =
                op.request_body.is_some() || op.parameters.as_ref().is_some_and(|p| !p.is_empty());
            let has_body = op.request_body.is_some();
            let responses = &mut op.responses.responses;
            if takes_input {
                responses.entry("400".into()).or_insert_with(|| {
                    refusal("A path or query parameter, or the body, cannot be read")
                });
            }
            if !open {
                responses
                    .entry("401".into())
                    .or_insert_with(|| refusal("No valid bearer token"));
                responses
                    .entry("403".into())
                    .or_insert_with(|| refusal("The token's role may not do this"));
                responses.entry("429".into()).or_insert_with(|| {
                    refusal("Too many failed authentications from this address (Retry-After)")
                });
            }
            if has_body {
                responses
                    .entry("413".into())
                    .or_insert_with(|| refusal("The body is over the limit"));
            }
        }
    }
}

pub fn build_app(state: AppState) -> Router {
    let (router, doc) = api();
    let doc = Arc::new(doc);
    let counted = state.metrics.clone();
    router
        .route(
            "/api/v1/openapi.json",
            get(move || {
                let doc = doc.clone();
                async move { Json(doc) }
            }),
        )
        // Answers (a new token's among them) are not kept by browsers or proxies;
        // a handler that wants revalidation says so itself.
        .layer(SetResponseHeaderLayer::if_not_present(
            header::CACHE_CONTROL,
            HeaderValue::from_static("no-store"),
        ))
        .merge(web::router(&state.static_dir))
        // Applied to each route, so it sees the route's pattern (`MatchedPath`).
        .layer(middleware::from_fn_with_state(
            counted,
            metrics::count_requests,
        ))
        .layer(SetResponseHeaderLayer::overriding(
            header::X_CONTENT_TYPE_OPTIONS,
            HeaderValue::from_static("nosniff"),
        ))
        .layer(DefaultBodyLimit::max(state.body_limit_bytes))
        .layer(middleware::from_fn(extract::refuse_control_in_path))
        // Outermost last: traced, then given the JSON error shape, then timed.
        .layer(TimeoutLayer::with_status_code(
            StatusCode::SERVICE_UNAVAILABLE,
            state.request_timeout,
        ))
        .layer(middleware::map_response(json_error_bodies))
        // Outside the error shape, so errors are compressed too; tiny bodies and
        // bitmaps are left as they are (tower-http's default predicate).
        .layer(CompressionLayer::new().gzip(true))
        // A line per request is debug: at thousands of polls a second it would bury
        // the log (and cost more CPU than a reading). Failures are still errors.
        .layer(
            TraceLayer::new_for_http()
                .make_span_with(state.redact.clone())
                .on_response(DefaultOnResponse::new().level(Level::DEBUG)),
        )
        .with_state(state)
}

/// How long a client may take to send a request's headers (API.md: 10 s), and how
/// many connections are served at once; past that, new ones wait to be accepted.
/// After the shutdown signal, requests in flight have `shutdown_timeout` to finish.
#[derive(Debug, Clone, Copy)]
pub struct Limits {
    pub header_timeout: Duration,
    pub max_connections: usize,
    pub shutdown_timeout: Duration,
}

/// Serves `app` on `listener` until `shutdown` completes, then finishes the
/// requests in flight, dropping the connections still open after
/// `limits.shutdown_timeout` (a client that stopped reading its answer would
/// otherwise keep the process alive, its listener closed). Unlike `axum::serve`, a client trickling its headers is
/// dropped after `limits.header_timeout`, and connections are bounded. With
/// `tls`, each connection is HTTPS (its handshake within the header timeout too).
pub async fn serve(
    listener: TcpListener,
    app: Router,
    limits: Limits,
    tls: Option<TlsAcceptor>,
    shutdown: impl Future<Output = ()> + Send + 'static,
) -> std::io::Result<()> {
    let mut server = hyper_util::server::conn::auto::Builder::new(TokioExecutor::new());
    server
        .http1()
        .timer(TokioTimer::new())
        .header_read_timeout(limits.header_timeout);
    let graceful = GracefulShutdown::new();
    let connections = Arc::new(Semaphore::new(limits.max_connections));
    let drop_open = tokio_util::sync::CancellationToken::new();
    tokio::pin!(shutdown);
    loop {
        let permit = tokio::select! {
            permit = connections.clone().acquire_owned() => permit.expect("never closed"),
            () = &mut shutdown => break,
        };
        let (stream, remote) = tokio::select! {
            accepted = listener.accept() => match accepted {
                Ok(accepted) => accepted,
                // Out of file descriptors, say: the listener is still good.
                Err(e) => {
                    tracing::warn!(error = %e, "cannot accept a connection");
                    tokio::time::sleep(Duration::from_millis(100)).await;
                    continue;
                }
            },
            () = &mut shutdown => break,
        };
        let app = app.clone();
        let service = hyper::service::service_fn(move |mut request: Request<Incoming>| {
            request.extensions_mut().insert(ConnectInfo(remote));
            app.clone().oneshot(request)
        });
        let (server, watcher, tls) = (server.clone(), graceful.watcher(), tls.clone());
        let dropped = drop_open.clone();
        tokio::spawn(async move {
            // The handshake is in the connection's task, so a slow one holds up no other.
            if let Some(stream) = tls::wrap(stream, tls.as_ref(), limits.header_timeout).await {
                let connection = server
                    .serve_connection_with_upgrades(TokioIo::new(stream), service)
                    .into_owned();
                // A client that hangs up or times out ends its connection; nothing to do.
                tokio::select! {
                    _ = watcher.watch(connection) => {}
                    () = dropped.cancelled() => {}
                }
            }
            drop(permit);
        });
    }
    if tokio::time::timeout(limits.shutdown_timeout, graceful.shutdown())
        .await
        .is_err()
    {
        tracing::warn!(
            timeout_s = limits.shutdown_timeout.as_secs_f64(),
            "connections still open at the shutdown deadline are dropped"
        );
        drop_open.cancel();
    }
    Ok(())
}
