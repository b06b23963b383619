//! `caisson-watch serve`: the store opened from `--db`, the service on it, the
//! tasks beside it, and the HTTP server, until a signal stops them.

use std::sync::Arc;

use tokio::net::TcpListener;
use tokio::sync::Notify;
use tokio::task::JoinSet;
use tokio_util::sync::CancellationToken;

use crate::config::{AlertSettings, Config};
use crate::domain::time::SharedClock;
use crate::http::{self, AppState};
use crate::service::{MqttFeed, Oidc, Seeded, Service, Settings, SystemClock};
use crate::store::{self, Store, StoreError};
use crate::worker::{self, delivery, stale, timers};

/// How often the email channels' daily reports are looked at: the first look is
/// at the start, so one due while the service was down goes out then.
const DAILY_REPORT_CHECK: std::time::Duration = std::time::Duration::from_secs(30);

/// A service ready to serve: its store, its state for the handlers, and the
/// wake-up its writes give the webhook worker.
pub struct App {
    pub store: Store,
    pub state: AppState,
    outbox: Arc<Notify>,
    /// `--drop-dir`, watched beside the server.
    drop_dir: Option<std::path::PathBuf>,
    /// `--mqtt-url`, followed beside the server.
    mqtt: Option<MqttFeed>,
    /// After a first start on an empty database: the new admin token and user.
    pub seeded: Option<Seeded>,
    /// `--oidc-issuer`, discovered beside the server.
    oidc: Option<Arc<Oidc>>,
}

/// Opens the database, seeding it on first start (without the demo site under
/// `--no-demo`).
pub async fn prepare(config: &Config) -> anyhow::Result<App> {
    prepare_on(config, SystemClock::shared()).await
}

/// As `prepare`, every time of the service and its tasks read on `clock`: for
/// the tests, which turn a clock of their own.
pub async fn prepare_on(config: &Config, clock: SharedClock) -> anyhow::Result<App> {
    let policy = config.alerts.webhook_policy()?;
    let mqtt = config.mqtt.feed(config.import_limit_bytes)?;
    let store = store::open(&config.db, config.db_timeout()).await?;
    let outbox = Arc::new(Notify::new());
    let settings = Settings {
        admin_token: config.admin_token.as_deref(),
        webhook_policy: policy,
        model_runs: config.model_runs(),
        write_timeout: config.write_timeout(),
        password_cost: config.password_cost(),
    };
    let mut service = Service::new(store.clone(), clock.clone(), outbox.clone(), settings);
    let oidc = config
        .oidc
        .settings(config.alerts.public_url.as_deref())?
        .map(|settings| Oidc::new(settings, clock.clone()))
        .transpose()?
        .map(Arc::new);
    if let Some(oidc) = &oidc {
        service = service.with_oidc(oidc.clone());
    }
    // A start on a full disk says so; it serves what can be read meanwhile.
    if let Err(e @ StoreError::Full(_)) = store.probe_write().await {
        tracing::error!(error = %e, "the disk under the database is full: writes are answered \
            503 storage_full until there is room");
    }
    let seeded = service.seed_if_empty(!config.no_demo).await?;
    let state = AppState {
        service,
        body_limit_bytes: config.body_limit_bytes,
        import_limit_bytes: config.import_limit_bytes,
        request_timeout: config.request_timeout(),
        static_dir: config.static_dir.clone(),
        metrics: Arc::new(http::HttpMetrics::new(clock.clone())),
        failed_auth: Arc::new(http::FailedAuth::new(
            config.trusted_proxies.clone(),
            clock.clone(),
        )),
        redact: http::Redact::new(secrets_of(config)),
        secure_cookies: config.tls_cert.is_some(),
    };
    Ok(App {
        store,
        state,
        outbox,
        drop_dir: config.drop_dir.clone(),
        mqtt,
        seeded,
        oidc,
    })
}

/// What is configured that a client might send and the log must not show: the
/// admin token, the key of webhook secrets and the sign-on client's secret.
fn secrets_of(config: &Config) -> impl Iterator<Item = String> {
    [
        config.admin_token.clone(),
        config.alerts.secret_key.clone(),
        config.oidc.client_secret(),
    ]
    .into_iter()
    .flatten()
}

impl App {
    /// The tasks beside the server, until `cancel`: the webhook delivery worker, the
    /// timer that raises `stale`, the reminders' and silences' timers, and the
    /// jobs of long histories.
    pub fn start_background(
        &self,
        settings: &AlertSettings,
        cancel: &CancellationToken,
    ) -> anyhow::Result<JoinSet<()>> {
        let mut tasks = JoinSet::new();
        let clock = self.state.service.clock();
        let worker = delivery::Worker::new(
            self.store.clone(),
            clock.clone(),
            &delivery::Settings {
                retry_s: settings.webhook_retry_s.clone(),
                timeout: settings.webhook_timeout(),
                policy: settings.webhook_policy()?,
                public_url: settings.public_url.clone(),
                smtp: settings.smtp_url.clone().zip(settings.smtp_from.clone()),
            },
        )?;
        tasks.spawn(worker.run(self.outbox.clone(), cancel.clone()));
        // Their writes tell the service's caches and the outbox, as its own do.
        let (store, observer) = (self.store.clone(), self.state.service.observer());
        let checked = clock.clone();
        tasks.spawn(worker::every(
            "stale check",
            settings.stale_check(),
            clock.clone(),
            cancel.clone(),
            move || stale::check(store.clone(), observer.clone(), checked.clone()),
        ));
        let (store, observer) = (self.store.clone(), self.state.service.observer());
        let fired = clock.clone();
        tasks.spawn(worker::every(
            "reminders and silences",
            timers::POLL,
            clock.clone(),
            cancel.clone(),
            move || timers::fire(store.clone(), observer.clone(), fired.clone()),
        ));
        // Each email channel's daily report, once its hour has come.
        let service = self.state.service.clone();
        tasks.spawn(worker::every(
            "daily reports",
            DAILY_REPORT_CHECK,
            clock.clone(),
            cancel.clone(),
            move || {
                let service = service.clone();
                async move { service.queue_daily_reports().await }
            },
        ));
        // What the charts draw of readings not derived yet, and automatic re-fits.
        let claimant = uuid::Uuid::new_v4().to_string();
        tasks.spawn(
            self.state
                .service
                .clone()
                .run_jobs(claimant, cancel.clone()),
        );
        if let Some(dir) = &self.drop_dir {
            tasks.spawn(
                self.state
                    .service
                    .clone()
                    .watch_drop_dir(dir.clone(), cancel.clone()),
            );
        }
        if let Some(oidc) = &self.oidc {
            tasks.spawn(oidc.clone().discover_in_background(cancel.clone()));
        }
        if let Some(feed) = &self.mqtt {
            tasks.spawn(
                self.state
                    .service
                    .clone()
                    .follow_mqtt(feed.clone(), cancel.clone()),
            );
        }
        Ok(tasks)
    }
}

/// `caisson-watch backup DEST`: a consistent copy of `db`, which may be serving.
pub async fn backup(db: &str, dest: &std::path::Path) -> anyhow::Result<String> {
    store::backup(db, dest).await?;
    Ok(format!("{db} backed up to {}", dest.display()))
}

/// `caisson-watch copy`: every row of `from` into `to` (created and migrated when
/// absent), which must hold no site and no token. The rows are read in one
/// transaction, so a source that is serving gives the state of one moment.
pub async fn copy(from: &str, to: &str) -> anyhow::Result<String> {
    let timeout = std::time::Duration::from_secs_f64(crate::config::DEFAULT_DB_TIMEOUT_S);
    let source = store::open(from, timeout).await?;
    let dest = store::open(to, timeout).await?;
    let mut conn = dest.read().await?;
    if !conn.sites().await?.is_empty() || conn.has_tokens().await? {
        anyhow::bail!("{to} is not empty (it has sites or tokens); a copy goes into an empty one");
    }
    drop(conn);
    let tables = source.export().await?;
    dest.import(&tables).await?;
    let rows: usize = tables.iter().map(|t| t.rows.len()).sum();
    source.close().await;
    dest.close().await;
    Ok(format!(
        "copied {rows} rows of {} tables from {from} to {to}",
        tables.len()
    ))
}

/// `caisson-watch serve`: runs until SIGTERM or Ctrl-C.
pub async fn run(config: Config) -> anyhow::Result<()> {
    // A bad certificate stops the start before anything else is done.
    let tls = config.tls()?;
    let scheme = if tls.is_some() { "https" } else { "http" };
    let app = prepare(&config).await?;
    let listener = TcpListener::bind(&config.addr).await?;
    let addr = listener.local_addr()?;
    tracing::info!(%addr, %scheme, db = %store::shown(&config.db), "listening");
    if let Some(Seeded {
        token,
        user,
        password,
    }) = &app.seeded
    {
        // The one time this token is shown: stdout, not the logs.
        let seeded = if config.no_demo {
            "first start"
        } else {
            "demo site seeded"
        };
        println!("caisson-watch: {seeded}; log in at {scheme}://{addr}/#token={token}");
        println!("caisson-watch: admin user {user:?}, password {password} (shown only now)");
    }
    let cancel = CancellationToken::new();
    let background = app.start_background(&config.alerts, &cancel)?;
    let store = app.store.clone();
    let app_router = http::build_app(app.state);
    http::serve(
        listener,
        app_router,
        config.limits(),
        tls,
        shutdown_signal(),
    )
    .await?;
    cancel.cancel();
    background.join_all().await;
    store.close().await;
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
