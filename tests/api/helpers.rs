//! `TestApp`: the real service on port 0, on a fresh database (a SQLite file in a
//! temp dir, by URL), with typed request helpers, and the webhook worker and stale
//! timer running as under `serve`. No mocks. It starts as under `serve --no-demo`
//! unless a test asks for the demo site (`TestApp::start_with_demo`).

pub mod binary;
pub mod broker;
pub mod browser;
pub mod clock;
pub mod db_proxy;
pub mod demo;
pub mod histories;
pub mod oidc;
pub mod pg_cluster;
pub mod processes;
pub mod python;
pub mod receiver;
pub mod small_disk;

pub use binary::fresh_pg_database;

use std::net::SocketAddr;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::{Duration, Instant};

use caisson_watch::config::Config;
use caisson_watch::domain::access::CreatedToken;
use caisson_watch::domain::access::Role;
use caisson_watch::domain::prediction::Prediction;
use caisson_watch::domain::reading::{ChamberVolume, NewReading, Reading, Recorded};
use caisson_watch::domain::site::Site;
use caisson_watch::http::{ErrorBody, ErrorDetail};
use caisson_watch::model::validate::volumes_in_order;
use caisson_watch::model::{Model, Pose, SiteConfig, State};
use caisson_watch::service::Service;
use caisson_watch::store::{SiteLock, Store};
use caisson_watch::{http, startup};
use chrono::{DateTime, FixedOffset, TimeDelta, Timelike, Utc};
use clock::TurnedClock;
use reqwest::{Method, StatusCode};
use serde::Serialize;
use serde::de::DeserializeOwned;
use tempfile::TempDir;
use tokio::task::{JoinHandle, JoinSet};
use tokio_util::sync::CancellationToken;

/// Accepted as admin through `CAISSON_WATCH_ADMIN_TOKEN`'s setting.
pub const ADMIN: &str = "test-admin-token";
pub const SITE: &str = "test-site";

pub struct TestApp {
    pub addr: SocketAddr,
    /// Holds the SQLite file of `start_with`.
    dir: Option<TempDir>,
    pub config: Config,
    client: reqwest::Client,
    stop: CancellationToken,
    server: JoinHandle<std::io::Result<()>>,
    background: JoinSet<()>,
    store: Store,
    /// What the service and its tasks read the time on, which the test turns.
    pub clock: Arc<TurnedClock>,
    service: Service,
}

/// An answer, kept whole so a failed assertion can show it.
pub struct Reply {
    pub status: StatusCode,
    pub headers: reqwest::header::HeaderMap,
    pub body: String,
}

impl Reply {
    /// The body as `T`, after checking the status.
    #[track_caller]
    pub fn expect<T: DeserializeOwned>(&self, status: StatusCode) -> T {
        assert_eq!(self.status, status, "body: {}", self.body);
        serde_json::from_str(&self.body).unwrap_or_else(|e| panic!("{e} in body {}", self.body))
    }

    /// The error of the API.md shape, after checking the status.
    #[track_caller]
    pub fn error(&self, status: StatusCode) -> ErrorDetail {
        assert_eq!(
            self.headers["content-type"], "application/json",
            "body: {}",
            self.body
        );
        self.expect::<ErrorBody>(status).error
    }
}

impl TestApp {
    pub async fn start() -> Self {
        Self::start_with(|_| {}).await
    }

    /// As `start`, with the demo site of a first start (`sb-pump-station`, its
    /// history, prediction and band).
    pub async fn start_with_demo() -> Self {
        Self::start_with(|c| c.no_demo = false).await
    }

    /// Starts with the defaults changed by `configure` (say, a fast retry schedule),
    /// on a fresh database of its own: a new database of the PostgreSQL cluster
    /// `CAISSON_WATCH_TEST_PG` names when it is set, else a SQLite file.
    pub async fn start_with(configure: impl FnOnce(&mut Config)) -> Self {
        match test_pg() {
            Some(cluster) => Self::start_on(&fresh_pg_database(&cluster).await, configure).await,
            None => Self::start_sqlite_with(configure).await,
        }
    }

    /// As `start_with`, on a fresh SQLite file in a temp dir of its own whatever the
    /// backend of the run: for what is about SQLite itself (its file, its backup).
    pub async fn start_sqlite_with(configure: impl FnOnce(&mut Config)) -> Self {
        let dir = tempfile::tempdir().unwrap();
        let db = dir.path().join("caisson-watch.db");
        std::fs::write(&db, migrated_sqlite()).unwrap();
        let db_url = sqlite_url(&db);
        let mut app = Self::start_on(&db_url, configure).await;
        app.dir = Some(dir);
        app
    }

    /// Starts on the database at `db_url` (what `serve --db` takes: `sqlite://<path>`,
    /// `postgres://…`).
    pub async fn start_on(db_url: &str, configure: impl FnOnce(&mut Config)) -> Self {
        let mut config = Config::with_db(db_url);
        config.admin_token = Some(ADMIN.into());
        // Seeding the demo takes a model replay and a back-analysis; most tests
        // make their own sites.
        config.no_demo = true;
        // The test receivers are on loopback.
        config.alerts.webhook_allow_private = true;
        // Sign-ins by the hundred; the production cost is the binary's default.
        config.low_password_cost = true;
        config.addr = "127.0.0.1:0".into();
        configure(&mut config);
        Self::run(None, config, Arc::default()).await
    }

    async fn run(dir: Option<TempDir>, config: Config, clock: Arc<TurnedClock>) -> Self {
        let app = startup::prepare_on(&config, clock.clone()).await.unwrap();
        let store = app.store.clone();
        let service = app.state.service.clone();
        let stop = CancellationToken::new();
        let background = app.start_background(&config.alerts, &stop).unwrap();
        let listener = tokio::net::TcpListener::bind(&config.addr).await.unwrap();
        let addr = listener.local_addr().unwrap();
        let stopped = stop.clone();
        let server = tokio::spawn(http::serve(
            listener,
            http::build_app(app.state),
            config.limits(),
            config.tls().unwrap(),
            async move {
                stopped.cancelled().await;
            },
        ));
        Self {
            addr,
            dir,
            config,
            client: reqwest::Client::new(),
            stop,
            server,
            background,
            store,
            clock,
            service,
        }
    }

    /// Waits until the service has seen its database down: `/health` says so.
    pub async fn database_seen_down(&self) {
        self.health_answers(StatusCode::SERVICE_UNAVAILABLE).await;
    }

    /// Waits until the service has seen its database back (503 until then).
    pub async fn database_seen_back(&self) {
        self.health_answers(StatusCode::OK).await;
    }

    async fn health_answers(&self, status: StatusCode) {
        let what = format!("/health {status}");
        eventually(Duration::from_secs(10), &what, || async {
            let health = self
                .send(Method::GET, "/api/v1/health", None, None, None)
                .await;
            (health.status == status).then_some(())
        })
        .await;
    }

    /// Waits until every write the service began has ended, its request
    /// answered or not: none can be stored later.
    pub async fn writes_ended(&self, within: Duration) {
        eventually(within, "the writes ended", || async {
            (self.service.writes_running() == 0).then_some(())
        })
        .await;
    }

    /// Stops the server and its tasks gracefully and starts a new one on the same
    /// database file and address.
    pub async fn restart(self) -> Self {
        self.stop().await.start_again().await
    }

    /// Stops the server and its tasks gracefully; its database file and address
    /// are kept, as for a server that went down while a browser shows its page.
    pub async fn stop(self) -> Stopped {
        self.stop.cancel();
        self.server.await.unwrap().unwrap();
        self.background.join_all().await;
        self.store.close().await;
        let mut config = self.config;
        config.addr = self.addr.to_string();
        Stopped {
            dir: self.dir,
            config,
            clock: self.clock,
        }
    }

    pub fn url(&self, path: &str) -> String {
        format!("http://{}{path}", self.addr)
    }

    /// The SQLite file behind `config.db`, for tests that look at the bytes on disk.
    pub fn db_file(&self) -> PathBuf {
        let url = &self.config.db;
        let path = url
            .strip_prefix("sqlite://")
            .or_else(|| url.strip_prefix("sqlite:"));
        let path = path.unwrap_or_else(|| panic!("not a SQLite URL: {url}"));
        PathBuf::from(path.split('?').next().unwrap())
    }

    pub async fn send(
        &self,
        method: Method,
        path: &str,
        token: Option<&str>,
        body: Option<String>,
        accept: Option<&str>,
    ) -> Reply {
        let mut req = self.client.request(method, self.url(path));
        if let Some(token) = token {
            req = req.bearer_auth(token);
        }
        if let Some(body) = body {
            req = req.header("content-type", "application/json").body(body);
        }
        if let Some(accept) = accept {
            req = req.header("accept", accept);
        }
        let res = req.send().await.unwrap();
        Reply {
            status: res.status(),
            headers: res.headers().clone(),
            body: res.text().await.unwrap(),
        }
    }

    pub async fn get(&self, token: &str, path: &str) -> Reply {
        self.send(Method::GET, path, Some(token), None, None).await
    }

    pub async fn post(&self, token: &str, path: &str, body: &impl Serialize) -> Reply {
        let body = serde_json::to_string(body).unwrap();
        self.send(Method::POST, path, Some(token), Some(body), None)
            .await
    }

    pub async fn put(&self, token: &str, path: &str, body: &impl Serialize) -> Reply {
        let body = serde_json::to_string(body).unwrap();
        self.send(Method::PUT, path, Some(token), Some(body), None)
            .await
    }

    pub async fn delete(&self, token: &str, path: &str) -> Reply {
        self.send(Method::DELETE, path, Some(token), None, None)
            .await
    }

    /// A body sent as written, for malformed or hand-made JSON.
    pub async fn post_raw(&self, token: &str, path: &str, body: &str) -> Reply {
        self.send(Method::POST, path, Some(token), Some(body.into()), None)
            .await
    }

    /// A CSV file posted as `text/csv`.
    pub async fn post_csv(&self, token: &str, path: &str, csv: &str) -> Reply {
        let res = self
            .client
            .post(self.url(path))
            .bearer_auth(token)
            .header("content-type", "text/csv")
            .body(csv.to_string())
            .send()
            .await
            .unwrap();
        Reply {
            status: res.status(),
            headers: res.headers().clone(),
            body: res.text().await.unwrap(),
        }
    }

    /// A site's readings as CSV.
    pub async fn readings_csv(&self, site: &str) -> String {
        let path = format!("/api/v1/sites/{site}/readings");
        let reply = self
            .send(Method::GET, &path, Some(ADMIN), None, Some("text/csv"))
            .await;
        assert_eq!(reply.status, StatusCode::OK, "{}", reply.body);
        reply.body
    }

    pub async fn token(&self, role: Role) -> String {
        self.created_token(role).await.token
    }

    /// A new token of `role`, with its id (what `recorded_by` and `by` name).
    pub async fn created_token(&self, role: Role) -> CreatedToken {
        let body = serde_json::json!({"name": format!("a {role}"), "role": role});
        self.post(ADMIN, "/api/v1/tokens", &body)
            .await
            .expect(StatusCode::CREATED)
    }

    /// The SB case's site, as `SITE`.
    pub async fn create_site(&self) -> Site {
        self.create_site_with(&site_config()).await
    }

    /// `config` as `SITE`.
    pub async fn create_site_with(&self, config: &SiteConfig) -> Site {
        self.post(ADMIN, &format!("/api/v1/sites?id={SITE}"), config)
            .await
            .expect(StatusCode::CREATED)
    }

    pub async fn post_reading(&self, token: &str, reading: &NewReading) -> Reply {
        self.post(token, &format!("/api/v1/sites/{SITE}/readings"), reading)
            .await
    }

    /// Posts as admin and expects it stored.
    pub async fn record(&self, reading: &NewReading) -> Recorded {
        self.post_reading(ADMIN, reading)
            .await
            .expect(StatusCode::CREATED)
    }

    pub async fn readings(&self) -> Vec<Reading> {
        self.get(ADMIN, &format!("/api/v1/sites/{SITE}/readings"))
            .await
            .expect(StatusCode::OK)
    }

    /// `SITE`'s turn to change, as a writer of the server takes it: held, it keeps
    /// the server's writes to the site waiting.
    pub async fn hold_site_turn(&self) -> SiteLock {
        self.store.lock_site(&SITE.into()).await.unwrap()
    }

    pub async fn prediction(&self) -> Reply {
        self.get(ADMIN, &format!("/api/v1/sites/{SITE}/prediction"))
            .await
    }
}

pub struct Stopped {
    dir: Option<TempDir>,
    config: Config,
    /// Kept, so that the time the test turned stays turned across the restart.
    pub clock: Arc<TurnedClock>,
}

impl Stopped {
    pub async fn start_again(self) -> TestApp {
        TestApp::run(self.dir, self.config, self.clock).await
    }
}

/// The variable that gives the tests a PostgreSQL cluster: the URL of a user that
/// may create databases (`.ci/pg-cluster.sh start` prints it).
pub const TEST_PG: &str = "CAISSON_WATCH_TEST_PG";

/// The PostgreSQL cluster of this run, if it has one.
pub fn test_pg() -> Option<String> {
    std::env::var(TEST_PG).ok().filter(|url| !url.is_empty())
}

/// A server on a fresh database of the `CAISSON_WATCH_TEST_PG` cluster, behind
/// a proxy that counts its round trips, with the test site made.
pub async fn behind_a_db_proxy() -> (db_proxy::DbProxy, TestApp) {
    let cluster = test_pg().unwrap_or_else(|| panic!("{TEST_PG} names no PostgreSQL cluster"));
    let db = fresh_pg_database(&cluster).await;
    let proxy = db_proxy::DbProxy::start(&db).await;
    let app = TestApp::start_on(&proxy.url(&db), |_| {}).await;
    app.create_site().await;
    (proxy, app)
}

/// The `sqlite://` URL of the database file at `path`.
/// The bytes of a SQLite file with every migration applied and nothing else,
/// made once a run: each test's fresh file starts as it, not migrated anew (each
/// migration synced to the disk, about half a second of every start). Migrating
/// an empty file at a first start is the binary's own tests' (`serve_binary`).
fn migrated_sqlite() -> &'static [u8] {
    static MIGRATED: std::sync::OnceLock<Vec<u8>> = std::sync::OnceLock::new();
    MIGRATED.get_or_init(|| {
        let dir = tempfile::tempdir().unwrap();
        let db = dir.path().join("migrated.db");
        let url = sqlite_url(&db);
        // A runtime of its own: the asking test's may be busy blocking here.
        std::thread::spawn(move || {
            let runtime = tokio::runtime::Builder::new_current_thread()
                .enable_all()
                .build()
                .unwrap();
            runtime.block_on(async {
                let store = caisson_watch::store::open(&url, Duration::from_secs(10))
                    .await
                    .unwrap();
                store.close().await;
            });
        })
        .join()
        .unwrap();
        // Closed, the last connection has moved the WAL into the file.
        assert!(!dir.path().join("migrated.db-wal").exists());
        std::fs::read(&db).unwrap()
    })
}

pub fn sqlite_url(path: &Path) -> String {
    format!("sqlite://{}", path.to_str().unwrap())
}

pub fn sb_case() -> serde_json::Value {
    serde_json::from_str(include_str!("../../cases/sb-pump-station.json")).unwrap()
}

pub fn site_config() -> SiteConfig {
    serde_json::from_value(sb_case()["site"].clone()).unwrap()
}

/// `hours` before now, to the second, in the site's time zone (+08:00).
pub fn hours_ago(hours: f64) -> DateTime<FixedOffset> {
    let shanghai = FixedOffset::east_opt(8 * 3600).unwrap();
    let t = Utc::now().with_timezone(&shanghai) - TimeDelta::seconds((hours * 3600.0) as i64);
    t.with_nanosecond(0).unwrap()
}

/// A reading with no chambers; add them with `chambers: all_chambers(..)`.
pub fn reading(taken_at: DateTime<FixedOffset>, depth_m: f64) -> NewReading {
    NewReading {
        taken_at,
        depth_m,
        tilt_ns_deg: 0.01,
        tilt_ew_deg: -0.02,
        chambers: Vec::new(),
        client_id: None,
        note: None,
    }
}

pub fn chamber(id: &str, excavated_m3: f64) -> ChamberVolume {
    ChamberVolume {
        id: id.into(),
        excavated_m3,
    }
}

/// Every chamber of the SB case at `excavated_m3`.
pub fn all_chambers(excavated_m3: f64) -> Vec<ChamberVolume> {
    site_config()
        .chambers
        .iter()
        .map(|c| chamber(&c.id, excavated_m3))
        .collect()
}

/// Checks that `prediction` has a band, and that the band holds its predicted depth.
#[track_caller]
pub fn assert_banded(prediction: &Prediction) {
    let band = prediction
        .band
        .as_ref()
        .unwrap_or_else(|| panic!("no band: {prediction:?}"));
    let end = prediction.simulation.final_point.depth_m;
    assert!(
        band.p10_m <= end && end <= band.p90_m,
        "{band:?} does not hold the predicted {end} m"
    );
}

/// Polls `check` until it answers `Some`, failing the test after `within`.
pub async fn eventually<T, F, Fut>(within: Duration, what: &str, mut check: F) -> T
where
    F: FnMut() -> Fut,
    Fut: Future<Output = Option<T>>,
{
    let deadline = Instant::now() + within;
    loop {
        if let Some(value) = check().await {
            return value;
        }
        assert!(Instant::now() < deadline, "not within {within:?}: {what}");
        tokio::time::sleep(Duration::from_millis(50)).await;
    }
}

/// The SB caisson at depth `h` with a plug of `plug` m in every chamber.
pub fn plug_state(site: &SiteConfig, h: f64, plug: f64, tilt_ns_deg: f64) -> State {
    let e0 = site.soil.initial_inner_soil_depth_m;
    State {
        depth_m: h,
        tilt_ns_deg,
        tilt_ew_deg: 0.0,
        excavated_m3: site
            .chambers
            .iter()
            .map(|c| (c.id.clone(), ((h - plug - e0) * c.plan_area_m2).max(0.0)))
            .collect(),
    }
}

/// A state at depth `h` whose even plug gives `K_s = ks` (bisection: `K_s` falls
/// as the plug grows).
pub fn state_at_ks(site: &SiteConfig, h: f64, ks: f64, tilt_ns_deg: f64) -> State {
    let model = Model::new(site);
    let ks_of = |plug: f64| {
        let state = plug_state(site, h, plug, tilt_ns_deg);
        let e = model.soil_surfaces(&volumes_in_order(site, &state.excavated_m3));
        model.forces_at(&Pose::of(&state), &e).sinking_coefficient()
    };
    let (mut lo, mut hi) = (0.0, h - site.soil.initial_inner_soil_depth_m);
    for _ in 0..60 {
        let mid = 0.5 * (lo + hi);
        if ks_of(mid) > ks { lo = mid } else { hi = mid }
    }
    plug_state(site, h, hi, tilt_ns_deg)
}
