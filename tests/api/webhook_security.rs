//! Webhook secrets of the Standard Webhooks form, verified by the official
//! libraries; secrets encrypted at rest; alerts only to public addresses; and a
//! dead receiver that delays only its own site's alerts (API.md, "Webhook secrets
//! and where webhooks may go").

use std::path::PathBuf;
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use base64::Engine;
use base64::engine::general_purpose::STANDARD;
use caisson_watch::domain::reading::NewReading;
use caisson_watch::domain::webhook::{CreatedWebhook, Delivery, Webhook};
use reqwest::StatusCode;
use serde_json::json;
use std::io::Write;

use crate::helpers::python::python_with;
use crate::helpers::receiver::{Receiver, Reply};
use crate::helpers::{
    ADMIN, SITE, TestApp, all_chambers, eventually, hours_ago, reading, site_config,
};

const WAIT: Duration = Duration::from_secs(20);
const OTHER_SITE: &str = "other-site";

/// A reading taken now whose level difference raises `tilt` (0.2° across 52.4 m is
/// 0.18 m) or clears it.
fn survey(tilted: bool) -> NewReading {
    NewReading {
        tilt_ns_deg: if tilted { 0.2 } else { 0.01 },
        tilt_ew_deg: 0.0,
        chambers: all_chambers(0.0),
        ..reading(hours_ago(0.0), 5.0)
    }
}

async fn register(app: &TestApp, site: &str, body: serde_json::Value) -> CreatedWebhook {
    app.post(ADMIN, &format!("/api/v1/sites/{site}/webhooks"), &body)
        .await
        .expect(StatusCode::CREATED)
}

async fn post_reading(app: &TestApp, site: &str, reading: &NewReading) {
    let reply = app
        .post(ADMIN, &format!("/api/v1/sites/{site}/readings"), reading)
        .await;
    assert_eq!(reply.status, StatusCode::CREATED, "{}", reply.body);
}

async fn deliveries(app: &TestApp) -> Vec<Delivery> {
    app.get(ADMIN, &format!("/api/v1/sites/{SITE}/deliveries"))
        .await
        .expect(StatusCode::OK)
}

/// A Python with the official `standardwebhooks` package from PyPI.
fn python_with_standardwebhooks() -> PathBuf {
    python_with("standardwebhooks", "standardwebhooks")
}

/// Whether the official Python library verifies what `receiver` got, with `secret`.
fn python_verifies(secret: &str, got: &crate::helpers::receiver::Received) -> String {
    let script = r#"
import json, sys
from standardwebhooks.webhooks import Webhook
d = json.load(sys.stdin)
headers = {"webhook-id": d["id"], "webhook-timestamp": d["timestamp"],
           "webhook-signature": d["signature"]}
Webhook(d["secret"]).verify(d["body"], headers)
print("verified")
"#;
    let mut child = Command::new(python_with_standardwebhooks())
        .args(["-c", script])
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let input = json!({
        "secret": secret,
        "id": got.webhook_id,
        "timestamp": got.timestamp.to_string(),
        "signature": got.signature,
        "body": got.raw_body,
    });
    child
        .stdin
        .take()
        .unwrap()
        .write_all(input.to_string().as_bytes())
        .unwrap();
    let out = child.wait_with_output().unwrap();
    format!(
        "{}{}",
        String::from_utf8_lossy(&out.stdout).trim(),
        String::from_utf8_lossy(&out.stderr).trim()
    )
}

#[tokio::test]
async fn a_webhook_without_a_secret_gets_one_that_the_official_libraries_verify() {
    let app = TestApp::start().await;
    app.create_site().await;
    // The receiver's port first, so the webhook can be made without a secret.
    let port = std::net::TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap();
    let created = register(&app, SITE, json!({"url": format!("http://{port}/hook")})).await;
    let secret = created.secret.clone();
    let key = STANDARD
        .decode(secret.strip_prefix("whsec_").unwrap())
        .unwrap();
    assert_eq!(key.len(), 32);
    // Shown once: the list has no secret.
    let listed = app
        .get(ADMIN, &format!("/api/v1/sites/{SITE}/webhooks"))
        .await;
    assert!(!listed.body.contains(&secret[6..]), "{}", listed.body);
    let _: Vec<Webhook> = listed.expect(StatusCode::OK);

    // The Rust crate verifies it in the receiver, Python's here.
    let receiver = Receiver::start_on(port, &secret).await;
    post_reading(&app, SITE, &survey(true)).await;
    receiver.accepted_at_least(1, WAIT).await;
    let got = receiver.received().remove(0);
    assert_eq!(python_verifies(&secret, &got), "verified");
    let forged = format!("whsec_{}", STANDARD.encode([9u8; 32]));
    assert!(python_verifies(&forged, &got).contains("WebhookVerificationError"));
}

#[tokio::test]
async fn a_given_secret_must_be_whsec_and_the_base64_of_24_to_64_bytes() {
    let app = TestApp::start().await;
    app.create_site().await;
    let secret = |n: usize| format!("whsec_{}", STANDARD.encode(vec![3u8; n]));
    for bad in [
        "s".to_string(),
        STANDARD.encode([3u8; 32]),
        secret(23),
        secret(65),
        "whsec_not base64".into(),
    ] {
        let body = json!({"url": "https://example.com/hook", "secret": bad});
        let error = app
            .post(ADMIN, &format!("/api/v1/sites/{SITE}/webhooks"), &body)
            .await
            .error(StatusCode::UNPROCESSABLE_ENTITY);
        assert_eq!(error.field.as_deref(), Some("secret"), "{bad}");
    }
    for good in [secret(24), secret(64)] {
        let body = json!({"url": "https://example.com/hook", "secret": good});
        assert_eq!(register(&app, SITE, body).await.secret, good);
    }
}

#[tokio::test]
async fn secrets_are_stored_encrypted_when_a_secret_key_is_set() {
    let key = STANDARD.encode([5u8; 32]);
    // Read from the SQLite file: the store writes what it is given on both backends.
    let app = TestApp::start_sqlite_with(|c| c.alerts.secret_key = Some(key)).await;
    app.create_site().await;
    let given = format!("whsec_{}", STANDARD.encode([6u8; 32]));
    let receiver = Receiver::start(&given).await;
    register(&app, SITE, json!({"url": receiver.url(), "secret": given})).await;
    let db = sqlx::SqlitePool::connect(&app.config.db).await.unwrap();
    let stored: String = sqlx::query_scalar("SELECT secret FROM webhooks")
        .fetch_one(&db)
        .await
        .unwrap();
    db.close().await;
    assert!(stored.starts_with("enc:v1:"), "{stored}");
    assert!(!stored.contains(&given[6..]));
    // And the worker opens it to sign.
    post_reading(&app, SITE, &survey(true)).await;
    assert_eq!(receiver.accepted_at_least(1, WAIT).await.len(), 1);
}

#[tokio::test]
async fn a_wrong_secret_key_is_refused_at_start() {
    let dir = tempfile::tempdir().unwrap();
    let mut config =
        caisson_watch::config::Config::with_db(dir.path().join("k.db").to_str().unwrap());
    config.alerts.secret_key = Some("too short".into());
    let refused = caisson_watch::startup::prepare(&config).await.err();
    let message = refused.map(|e| e.to_string()).unwrap_or_default();
    assert!(message.contains("base64 of 32 bytes"), "{message}");
}

/// This machine's host name, when it is not `localhost` and resolves to loopback
/// addresses only.
fn loopback_hostname() -> Option<String> {
    use std::net::ToSocketAddrs;
    let name = std::fs::read_to_string("/proc/sys/kernel/hostname").ok()?;
    let name = name.trim().to_string();
    let addrs: Vec<_> = (name.as_str(), 9).to_socket_addrs().ok()?.collect();
    let loopback = !addrs.is_empty() && addrs.iter().all(|a| a.ip().is_loopback());
    (loopback && !name.contains("localhost")).then_some(name)
}

#[tokio::test]
async fn webhooks_to_private_addresses_and_loopback_names_are_refused_where_not_allowed() {
    let app = TestApp::start_with(|c| c.alerts.webhook_allow_private = false).await;
    app.create_site().await;
    let secret = format!("whsec_{}", STANDARD.encode([8u8; 32]));
    for url in [
        "http://127.0.0.1:9/hook",
        "http://[::1]:9/hook",
        "http://10.0.0.5/hook",
        "http://169.254.169.254/latest",
        "http://100.64.1.1/hook",
        // Names that can only mean this machine are refused as its address is.
        "http://localhost:9/hook",
        "http://LOCALHOST.:9/hook",
        "http://tablet.localhost/hook",
    ] {
        let body = json!({"url": url, "secret": secret});
        let error = app
            .post(ADMIN, &format!("/api/v1/sites/{SITE}/webhooks"), &body)
            .await
            .error(StatusCode::UNPROCESSABLE_ENTITY);
        assert_eq!(error.field.as_deref(), Some("url"), "{url}");
    }
}

#[tokio::test]
#[ignore = "needs this machine's host name to resolve to loopback only: .ci/run makes it so and runs it"]
async fn alerts_to_a_name_that_resolves_to_loopback_are_refused_at_delivery_where_not_allowed() {
    let app = TestApp::start_with(|c| c.alerts.webhook_allow_private = false).await;
    app.create_site().await;
    let secret = format!("whsec_{}", STANDARD.encode([8u8; 32]));
    // Another name is checked where it resolves to, at every delivery: this
    // machine's own name, which resolves to loopback.
    let name = loopback_hostname()
        .expect("this machine's host name resolves to loopback addresses only (/etc/hosts)");
    let receiver = Receiver::start(&secret).await;
    let url = format!("http://{name}:{}/hook", receiver.addr.port());
    register(&app, SITE, json!({"url": url, "secret": secret})).await;
    post_reading(&app, SITE, &survey(true)).await;
    let error = eventually(WAIT, "a try refused for its address", || async {
        let tried = deliveries(&app).await;
        tried
            .first()
            .and_then(|d| d.attempts.first())
            .and_then(|a| a.error.clone())
    })
    .await;
    assert!(error.starts_with("blocked_address: "), "{error}");
    assert!(error.contains("loopback"), "{error}");
    assert!(receiver.received().is_empty());
}

#[tokio::test]
async fn a_receiver_that_never_answers_delays_only_its_own_sites_alerts() {
    let app = TestApp::start_with(|c| c.alerts.webhook_timeout_s = 60.0).await;
    app.create_site().await;
    app.post(
        ADMIN,
        &format!("/api/v1/sites?id={OTHER_SITE}"),
        &site_config(),
    )
    .await
    .expect::<serde_json::Value>(StatusCode::CREATED);
    let secret = format!("whsec_{}", STANDARD.encode([4u8; 32]));
    let dead = Receiver::start(&secret).await;
    dead.otherwise(Reply::Slow(Duration::from_secs(120)));
    let alive = Receiver::start(&secret).await;
    register(&app, SITE, json!({"url": dead.url(), "secret": secret})).await;
    register(
        &app,
        OTHER_SITE,
        json!({"url": alive.url(), "secret": secret}),
    )
    .await;
    // Twenty events for the dead receiver, more than all the tries in flight at once.
    for i in 0..20 {
        post_reading(&app, SITE, &survey(i % 2 == 0)).await;
    }
    eventually(WAIT, "the dead receiver holding tries", || async {
        (dead.holding() > 0).then_some(())
    })
    .await;
    let sent = Instant::now();
    post_reading(&app, OTHER_SITE, &survey(true)).await;
    alive.accepted_at_least(1, WAIT).await;
    let took = alive.received()[0].at - sent;
    assert!(
        took < Duration::from_secs(5),
        "the other site waited {took:?}"
    );
    assert!(dead.holding() <= 2, "{} tries held at once", dead.holding());
}

#[tokio::test]
async fn nine_webhooks_whose_receivers_never_answer_delay_another_sites_alert_by_under_a_second() {
    let app = TestApp::start_with(|c| c.alerts.webhook_timeout_s = 60.0).await;
    app.create_site().await;
    app.post(
        ADMIN,
        &format!("/api/v1/sites?id={OTHER_SITE}"),
        &site_config(),
    )
    .await
    .expect::<serde_json::Value>(StatusCode::CREATED);
    let secret = format!("whsec_{}", STANDARD.encode([5u8; 32]));
    let mut dead = Vec::new();
    for _ in 0..9 {
        let receiver = Receiver::start(&secret).await;
        receiver.otherwise(Reply::Slow(Duration::from_secs(120)));
        register(&app, SITE, json!({"url": receiver.url(), "secret": secret})).await;
        dead.push(receiver);
    }
    let alive = Receiver::start(&secret).await;
    register(
        &app,
        OTHER_SITE,
        json!({"url": alive.url(), "secret": secret}),
    )
    .await;
    // Raised and cleared: 18 tries to hang, more than the 16 slots of fresh tries.
    post_reading(&app, SITE, &survey(true)).await;
    post_reading(&app, SITE, &survey(false)).await;
    let held = || dead.iter().map(Receiver::holding).sum::<usize>();
    eventually(WAIT, "16 tries held by the dead receivers", || async {
        (held() >= 16).then_some(())
    })
    .await;
    let sent = Instant::now();
    post_reading(&app, OTHER_SITE, &survey(true)).await;
    alive.accepted_at_least(1, WAIT).await;
    let took = alive.received()[0].at - sent;
    eprintln!(
        "the other site's alert arrived {took:?} after its reading, {} tries held",
        held()
    );
    assert!(
        took < Duration::from_secs(1),
        "the other site waited {took:?}"
    );
}
