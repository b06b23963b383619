//! The HTTP API and the page: axum handlers over the service, the error shape, the
//! extractors and the OpenAPI document. Names the service, the domain and the
//! model, never the store.

mod error;
mod extract;
mod readings_csv;
mod routes;
mod web;

use std::future::Future;
use std::path::PathBuf;
use std::sync::Arc;
use std::time::Duration;

use axum::extract::DefaultBodyLimit;
use axum::http::{HeaderValue, StatusCode, header};
use axum::routing::get;
use axum::{Json, Router, middleware};
use tokio::net::TcpListener;
use tower_http::set_header::SetResponseHeaderLayer;
use tower_http::timeout::TimeoutLayer;
use tower_http::trace::{DefaultMakeSpan, DefaultOnResponse, TraceLayer};
use tracing::Level;
use utoipa::openapi::response::{Response, ResponseBuilder};
use utoipa::openapi::security::{HttpAuthScheme, HttpBuilder, SecurityScheme};
use utoipa::openapi::{Content, Ref, RefOr};
use utoipa::{Modify, OpenApi};
use utoipa_axum::router::OpenApiRouter;

use error::json_error_bodies;
pub use error::{ErrorBody, ErrorDetail};
use routes::{
    alerts, audit, calibrate, charts, health, prediction, readings, simulate, sites, tokens,
    webhooks,
};

use crate::service::Service;

/// What every handler gets: the service, and the settings of the HTTP layer.
#[derive(Clone)]
pub struct AppState {
    pub service: Service,
    pub body_limit_bytes: usize,
    pub request_timeout: Duration,
    pub static_dir: PathBuf,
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
                .merge(calibrate::router())
                .merge(alerts::router())
                .merge(webhooks::router())
                .merge(audit::router()),
        )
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
        .layer(SetResponseHeaderLayer::overriding(
            header::X_CONTENT_TYPE_OPTIONS,
            HeaderValue::from_static("nosniff"),
        ))
        .layer(DefaultBodyLimit::max(state.body_limit_bytes))
        // Outermost last: traced, then given the JSON error shape, then timed.
        .layer(TimeoutLayer::with_status_code(
            StatusCode::SERVICE_UNAVAILABLE,
            state.request_timeout,
        ))
        .layer(middleware::map_response(json_error_bodies))
        // A line per request is debug: at thousands of polls a second it would bury
        // the log (and cost more CPU than a reading). Failures are still errors.
        .layer(
            TraceLayer::new_for_http()
                .make_span_with(DefaultMakeSpan::new().level(Level::DEBUG))
                .on_response(DefaultOnResponse::new().level(Level::DEBUG)),
        )
        .with_state(state)
}

/// Serves `app` on `listener` until `shutdown` completes, then finishes the
/// requests in flight.
pub async fn serve(
    listener: TcpListener,
    app: Router,
    shutdown: impl Future<Output = ()> + Send + 'static,
) -> std::io::Result<()> {
    axum::serve(listener, app)
        .with_graceful_shutdown(shutdown)
        .await
}
