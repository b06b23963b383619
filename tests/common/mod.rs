//! The service on port 0 with its own SQLite file, and a client for it.

#![allow(dead_code)] // Each test crate uses its own part of this.

pub mod receiver;

use std::net::SocketAddr;
use std::path::PathBuf;
use std::time::{Duration, Instant};

use caisson_watch::app;
use caisson_watch::config::Config;
use reqwest::{Method, StatusCode};
use serde_json::Value;
use tempfile::TempDir;
use tokio_util::sync::CancellationToken;

pub const ADMIN_TOKEN: &str = "test-admin-token";

/// The SB pump station case's site config.
pub fn sb_site() -> Value {
    let case: Value =
        serde_json::from_str(include_str!("../../cases/sb-pump-station.json")).unwrap();
    case["site"].clone()
}

pub struct TestApp {
    pub addr: SocketAddr,
    pub db_path: PathBuf,
    pub client: reqwest::Client,
    cancel: CancellationToken,
    _dir: TempDir,
}

impl TestApp {
    pub async fn start() -> Self {
        Self::start_with(|_| {}).await
    }

    /// Starts with the defaults changed by `configure`: the router, the webhook
    /// worker and the stale timer, as `serve` runs them.
    pub async fn start_with(configure: impl FnOnce(&mut Config)) -> Self {
        let dir = tempfile::tempdir().unwrap();
        let db_path = dir.path().join("test.db");
        let mut config = Config::with_db(db_path.to_str().unwrap());
        config.admin_token = Some(ADMIN_TOKEN.into());
        configure(&mut config);
        let (state, _) = app::prepare(&config).await.unwrap();
        let cancel = CancellationToken::new();
        let background = app::start_background(&state, &config.alerts, &cancel).unwrap();
        let listener = tokio::net::TcpListener::bind("127.0.0.1:0").await.unwrap();
        let addr = listener.local_addr().unwrap();
        let stop = cancel.clone();
        tokio::spawn(async move {
            app::serve(listener, app::build_app(state), async move {
                stop.cancelled().await
            })
            .await
            .unwrap();
            background.join_all().await;
        });
        Self {
            addr,
            db_path,
            client: reqwest::Client::new(),
            cancel,
            _dir: dir,
        }
    }

    pub fn url(&self, path: &str) -> String {
        format!("http://{}/api/v1{path}", self.addr)
    }

    /// `method path` as admin, with `body` as JSON when given: the status and the
    /// JSON answer (`Null` when there is none).
    pub async fn call(&self, method: Method, path: &str, body: Option<&Value>) -> (StatusCode, Value) {
        self.call_as(ADMIN_TOKEN, method, path, body).await
    }

    pub async fn call_as(
        &self,
        token: &str,
        method: Method,
        path: &str,
        body: Option<&Value>,
    ) -> (StatusCode, Value) {
        let mut request = self.client.request(method, self.url(path)).bearer_auth(token);
        if let Some(body) = body {
            request = request.json(body);
        }
        let response = request.send().await.unwrap();
        let status = response.status();
        let bytes = response.bytes().await.unwrap();
        let value = if bytes.is_empty() {
            Value::Null
        } else {
            serde_json::from_slice(&bytes).unwrap()
        };
        (status, value)
    }

    pub async fn get(&self, path: &str) -> Value {
        let (status, body) = self.call(Method::GET, path, None).await;
        assert_eq!(status, StatusCode::OK, "GET {path}: {body}");
        body
    }

    /// POSTs and expects `expect`.
    pub async fn post(&self, path: &str, body: &Value, expect: StatusCode) -> Value {
        let (status, answer) = self.call(Method::POST, path, Some(body)).await;
        assert_eq!(status, expect, "POST {path}: {answer}");
        answer
    }

    /// Creates a site from `config` under `id`.
    pub async fn create_site(&self, id: &str, config: &Value) {
        self.post(&format!("/sites?id={id}"), config, StatusCode::CREATED)
            .await;
    }

    /// An engineer's token.
    pub async fn engineer_token(&self) -> String {
        let body = serde_json::json!({"name": "engineer", "role": "engineer"});
        let issued = self.post("/tokens", &body, StatusCode::CREATED).await;
        issued["token"].as_str().unwrap().to_string()
    }
}

impl Drop for TestApp {
    fn drop(&mut self) {
        self.cancel.cancel();
    }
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
