//! The HTTP service: state, router, server, and the `serve` command that ties them.

use std::future::Future;
use std::path::PathBuf;
use std::sync::Arc;
use std::time::Duration;

use axum::body::Bytes;
use axum::extract::DefaultBodyLimit;
use axum::http::StatusCode;
use axum::routing::get;
use axum::{Json, Router, middleware};
use sqlx::SqlitePool;
use tokio::net::TcpListener;
use tokio::sync::Notify;
use tokio::task::JoinSet;
use tokio_util::sync::CancellationToken;
use tower_http::timeout::TimeoutLayer;
use tower_http::trace::{DefaultMakeSpan, DefaultOnResponse, TraceLayer};
use tracing::Level;
use utoipa::openapi::response::{Response, ResponseBuilder};
use utoipa::openapi::security::{HttpAuthScheme, HttpBuilder, SecurityScheme};
use utoipa::openapi::{Content, Ref, RefOr};
use utoipa::{Modify, OpenApi};
use utoipa_axum::router::OpenApiRouter;

use crate::alerts::{self, stale};
use crate::auth::{self, TokenHash};
use crate::config::{AlertSettings, Config};
use crate::error::{AppError, json_error_bodies};
use crate::routes::{calibrate, charts, health, prediction, readings, simulate, sites, tokens};
use crate::webhooks::{self, worker::Worker};
use crate::{cache, db, seed, web};

#[derive(Clone)]
pub struct AppState {
    pub db: SqlitePool,
    /// Of `CAISSON_WATCH_ADMIN_TOKEN`, which is never stored.
    pub admin_token_hash: Option<TokenHash>,
    pub body_limit_bytes: usize,
    pub request_timeout: Duration,
    pub static_dir: PathBuf,
    /// Wakes the webhook worker after a commit that queued alert events.
    pub outbox: Arc<Notify>,
    /// Stored predictions as polled; a writer calls `changed` after its commit.
    pub predictions: Arc<cache::Predictions>,
    /// Roles of stored tokens; cleared when one is revoked.
    pub tokens: Arc<cache::Tokens>,
}

impl AppState {
    pub fn new(db: SqlitePool, config: &Config) -> Self {
        Self {
            db,
            // An empty value (an unset variable in a compose file) grants nothing.
            admin_token_hash: config
                .admin_token
                .as_deref()
                .filter(|t| !t.is_empty())
                .map(auth::hash),
            body_limit_bytes: config.body_limit_bytes,
            request_timeout: config.request_timeout(),
            static_dir: config.static_dir.clone(),
            outbox: Arc::new(Notify::new()),
            predictions: Arc::default(),
            tokens: Arc::default(),
        }
    }
}

impl AppState {
    /// Runs a change of a site's stored state to its end, even when the request is
    /// dropped (a tablet's link failing, the request timeout): a dropped handler
    /// could leave a transaction committed behind it, and its poll cache stale.
    /// After the write, the site's cached prediction becomes the JSON the write
    /// stored, or is dropped when it gives none or fails (a commit that reported an
    /// error may still have landed).
    pub async fn write_site<T, W, F>(&self, site_id: &str, write: W) -> Result<T, AppError>
    where
        T: Send + 'static,
        W: FnOnce(AppState) -> F,
        F: Future<Output = Result<Written<T>, AppError>> + Send + 'static,
    {
        let (predictions, site_id) = (self.predictions.clone(), site_id.to_string());
        let write = write(self.clone());
        tokio::spawn(async move {
            match write.await {
                Ok((answer, Some(json))) => {
                    predictions.replaced(site_id, Bytes::from(json));
                    Ok(answer)
                }
                outcome => {
                    predictions.changed(&site_id);
                    outcome.map(|(answer, _)| answer)
                }
            }
        })
        .await?
    }
}

/// What a write of a site answers, and the prediction JSON it stored, if it knows it.
pub type Written<T> = (T, Option<String>);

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
                .merge(alerts::routes::router())
                .merge(webhooks::routes::router()),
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
        .merge(web::router(&state.static_dir))
        .route(
            "/api/v1/openapi.json",
            get(move || {
                let doc = doc.clone();
                async move { Json(doc) }
            }),
        )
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

/// Opens the database, seeding it on first start; answers the state and, after a
/// seed, the new admin token.
pub async fn prepare(config: &Config) -> anyhow::Result<(AppState, Option<String>)> {
    let db = db::connect(&config.db).await?;
    let token = seed::first_start(&db).await?;
    Ok((AppState::new(db, config), token))
}

/// The tasks beside the server, until `cancel`: the webhook delivery worker and
/// the timer that raises `stale`.
pub fn start_background(
    state: &AppState,
    settings: &AlertSettings,
    cancel: &CancellationToken,
) -> anyhow::Result<JoinSet<()>> {
    let mut tasks = JoinSet::new();
    let worker = Worker::new(state.db.clone(), settings)?;
    tasks.spawn(worker.run(state.outbox.clone(), cancel.clone()));
    tasks.spawn(stale::watch(
        state.db.clone(),
        settings.stale_check(),
        state.outbox.clone(),
        cancel.clone(),
    ));
    Ok(tasks)
}

/// `caisson-watch serve`: runs until SIGTERM or Ctrl-C.
pub async fn run(config: Config) -> anyhow::Result<()> {
    let (state, token) = prepare(&config).await?;
    let db = state.db.clone();
    let listener = TcpListener::bind(&config.addr).await?;
    let addr = listener.local_addr()?;
    tracing::info!(%addr, db = %config.db, "listening");
    if let Some(token) = token {
        // The one time this token is shown: stdout, not the logs.
        println!("caisson-watch: demo site seeded; log in at http://{addr}/#token={token}");
    }
    let cancel = CancellationToken::new();
    let background = start_background(&state, &config.alerts, &cancel)?;
    serve(listener, build_app(state), shutdown_signal()).await?;
    cancel.cancel();
    background.join_all().await;
    // Closing checkpoints the WAL into the database file.
    db.close().await;
    tracing::info!("stopped");
    Ok(())
}

async fn shutdown_signal() {
    let ctrl_c = async {
        if let Err(e) = tokio::signal::ctrl_c().await {
            tracing::error!(error = %e, "cannot listen for Ctrl-C");
            std::future::pending::<()>().await;
        }
    };
    #[cfg(unix)]
    let terminate = async {
        use tokio::signal::unix::{SignalKind, signal};
        match signal(SignalKind::terminate()) {
            Ok(mut s) => {
                s.recv().await;
            }
            Err(e) => {
                tracing::error!(error = %e, "cannot listen for SIGTERM");
                std::future::pending::<()>().await;
            }
        }
    };
    #[cfg(not(unix))]
    let terminate = std::future::pending::<()>();
    tokio::select! {
        () = ctrl_c => {},
        () = terminate => {},
    }
    tracing::info!("shutting down");
}
