//! The real `caisson-watch` binary of this build as processes: its path, `serve`
//! started for a load (the crash and the multi-process tests), and what is asked
//! of it over plain HTTP.

use std::path::Path;

use reqwest::StatusCode;
use serde::de::DeserializeOwned;
use serde_json::{Value, json};

use super::binary::Server;
use super::{all_chambers, hours_ago, site_config};

/// The binary this crate builds.
pub const BIN: &str = env!("CARGO_BIN_EXE_caisson-watch");

/// `serve --no-demo` as a variable: for a process whose test makes its own sites.
pub const NO_DEMO: (&str, &str) = ("CAISSON_WATCH_NO_DEMO", "true");

/// `serve` on `db` with `admin` as its admin token, retrying a failed webhook every
/// half second, forty times: quick to deliver after a restart, and a delivery
/// refused all through a load has tries left at a kill. `env` besides.
pub fn serve_retrying_fast(db: &Path, admin: &str, env: &[(&str, &str)]) -> Server {
    let retries = vec!["0.5"; 40].join(",");
    let retry = ("CAISSON_WATCH_WEBHOOK_RETRY_S", retries.as_str());
    let env: Vec<(&str, &str)> = [retry].into_iter().chain(env.iter().copied()).collect();
    Server::start_with(Path::new(BIN), db, "127.0.0.1:0", admin, &env)
}

/// The `k`-th reading of a site under load: readings a minute apart, volumes
/// growing, and every other run of four tilted 0.2° (0.18 m across the diameter,
/// past the 0.10 m limit), so that `tilt` is raised and cleared all through the load.
pub fn load_reading(k: u64, site: &str) -> Value {
    let taken_at = hours_ago(20.0) + chrono::TimeDelta::minutes(k as i64);
    let tilted = (k / 4) % 2 == 1;
    json!({
        "taken_at": taken_at.to_rfc3339(),
        "depth_m": 3.0 + 1e-3 * k as f64,
        "tilt_ns_deg": if tilted { 0.2 } else { 0.0 },
        "tilt_ew_deg": 0.0,
        "chambers": all_chambers(k as f64),
        "client_id": format!("{site}-{k}"),
    })
}

/// The body of `res`, after checking that it is `status`.
pub async fn json_of(res: reqwest::Response, status: StatusCode) -> Value {
    let answered = res.status();
    let text = res.text().await.unwrap();
    assert_eq!(answered, status, "{text}");
    serde_json::from_str(&text).unwrap()
}

/// `url` read with `token`, answered 200.
pub async fn get<T: DeserializeOwned>(client: &reqwest::Client, url: String, token: &str) -> T {
    let res = client.get(url).bearer_auth(token).send().await.unwrap();
    serde_json::from_value(json_of(res, StatusCode::OK).await).unwrap()
}

/// A new engineer token, made through the server at `base` by `admin`.
pub async fn engineer_token(client: &reqwest::Client, base: &str, admin: &str) -> String {
    let created = client
        .post(format!("{base}/api/v1/tokens"))
        .bearer_auth(admin)
        .json(&json!({"name": "tablets", "role": "engineer"}))
        .send()
        .await
        .unwrap();
    json_of(created, StatusCode::CREATED).await["token"]
        .as_str()
        .unwrap()
        .to_string()
}

/// The SB case's site as `site`, with a webhook of every kind to `url`.
pub async fn site_with_webhook(
    client: &reqwest::Client,
    base: &str,
    admin: &str,
    site: &str,
    url: &str,
    secret: &str,
) {
    let created = client
        .post(format!("{base}/api/v1/sites?id={site}"))
        .bearer_auth(admin)
        .json(&site_config())
        .send()
        .await
        .unwrap();
    json_of(created, StatusCode::CREATED).await;
    // No `kinds`: every kind is sent.
    let webhook = client
        .post(format!("{base}/api/v1/sites/{site}/webhooks"))
        .bearer_auth(admin)
        .json(&json!({"url": url, "secret": secret}))
        .send()
        .await
        .unwrap();
    json_of(webhook, StatusCode::CREATED).await;
}
