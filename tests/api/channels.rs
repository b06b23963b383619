//! Channels (issue 31): the DingTalk, Feishu and WeCom robots and an SMS gateway as
//! receivers of the outbox, each a loopback server that checks the robot's
//! documented signature and message shape, and answers as the robot does.

use std::collections::HashMap;
use std::net::SocketAddr;
use std::sync::{Arc, Mutex};
use std::time::Duration;

use axum::Router;
use axum::body::Bytes;
use axum::extract::{Query, State};
use axum::routing::post;
use base64::Engine;
use base64::engine::general_purpose::STANDARD;
use hmac::{Hmac, Mac};
use reqwest::StatusCode;
use serde_json::{Value, json};
use sha2::Sha256;

use crate::helpers::python::python_with;
use crate::helpers::*;
use caisson_watch::domain::channel::Channel;
use caisson_watch::domain::reading::NewReading;
use caisson_watch::domain::webhook::{Delivery, DeliveryStatus};

const WAIT: Duration = Duration::from_secs(20);
const PUBLIC_URL: &str = "https://watch.example.com";

#[derive(Clone, Copy, PartialEq)]
enum Robot {
    Dingtalk,
    Feishu,
    Wecom,
    Sms,
}

/// What a loopback robot got: the query, the body, and whether the signature held.
#[derive(Debug, Clone)]
struct Got {
    query: HashMap<String, String>,
    body: Value,
    signed_right: bool,
}

#[derive(Clone)]
struct Robots {
    robot: Robot,
    /// The secret the robot was set up with (`None`: it does not check one).
    secret: Option<String>,
    got: Arc<Mutex<Vec<Got>>>,
}

fn hmac_base64(key: &[u8], message: &[u8]) -> String {
    let mut mac = Hmac::<Sha256>::new_from_slice(key).unwrap();
    mac.update(message);
    STANDARD.encode(mac.finalize().into_bytes())
}

fn within_an_hour(t_s: i64) -> bool {
    (chrono::Utc::now().timestamp() - t_s).abs() < 3600
}

/// Checks what came as the robot's documentation says, and answers as it does:
/// 200 with an error code when the signature is wrong.
async fn answer(
    State(robots): State<Robots>,
    Query(query): Query<HashMap<String, String>>,
    body: Bytes,
) -> axum::Json<Value> {
    let body: Value = serde_json::from_slice(&body).unwrap_or(Value::Null);
    let signed_right = match (&robots.secret, robots.robot) {
        (None, _) => true,
        // DingTalk: `timestamp` (ms) and `sign` in the URL: base64(HMAC-SHA256,
        // key the secret, over "timestamp\nsecret"), URL-encoded.
        (Some(secret), Robot::Dingtalk) => match (query.get("timestamp"), query.get("sign")) {
            (Some(ts), Some(sign)) => {
                let ms: i64 = ts.parse().unwrap_or(0);
                within_an_hour(ms / 1000)
                    && *sign == hmac_base64(secret.as_bytes(), format!("{ts}\n{secret}").as_bytes())
            }
            _ => false,
        },
        // Feishu: `timestamp` (s, a string) and `sign` in the body: base64(HMAC-SHA256,
        // key "timestamp\nsecret", over nothing).
        (Some(secret), Robot::Feishu) => {
            match (body["timestamp"].as_str(), body["sign"].as_str()) {
                (Some(ts), Some(sign)) => {
                    within_an_hour(ts.parse().unwrap_or(0))
                        && sign == hmac_base64(format!("{ts}\n{secret}").as_bytes(), b"")
                }
                _ => false,
            }
        }
        (Some(_), _) => false,
    };
    robots.got.lock().unwrap().push(Got {
        query,
        body,
        signed_right,
    });
    axum::Json(match (robots.robot, signed_right) {
        (Robot::Feishu, true) => json!({"code": 0, "msg": "success", "data": {}}),
        (Robot::Feishu, false) => json!({"code": 19021, "msg": "sign match fail"}),
        (_, true) => json!({"errcode": 0, "errmsg": "ok"}),
        (_, false) => json!({"errcode": 310000, "errmsg": "sign not match"}),
    })
}

impl Robots {
    async fn start(robot: Robot, secret: Option<&str>) -> (Self, SocketAddr) {
        let robots = Robots {
            robot,
            secret: secret.map(String::from),
            got: Arc::default(),
        };
        let app = Router::new()
            .route("/{*path}", post(answer))
            .with_state(robots.clone());
        let listener = tokio::net::TcpListener::bind("127.0.0.1:0").await.unwrap();
        let addr = listener.local_addr().unwrap();
        tokio::spawn(async move { axum::serve(listener, app).await });
        (robots, addr)
    }

    async fn at_least(&self, n: usize) -> Vec<Got> {
        eventually(WAIT, "the robot's messages", || async {
            let got = self.got.lock().unwrap().clone();
            (got.len() >= n).then_some(got)
        })
        .await
    }
}

fn channels_path() -> String {
    format!("/api/v1/sites/{SITE}/channels")
}

async fn register(app: &TestApp, body: Value) -> Channel {
    let reply = app.post(ADMIN, &channels_path(), &body).await;
    assert_eq!(reply.status, StatusCode::CREATED, "{}", reply.body);
    reply.expect(StatusCode::CREATED)
}

/// A reading now at 5 m whose level difference is 0.12 m: a red tilt.
fn tilted() -> NewReading {
    let diameter = site_config().caisson.outer_diameter_m;
    NewReading {
        tilt_ns_deg: (0.12 / diameter).asin().to_degrees(),
        tilt_ew_deg: 0.0,
        chambers: all_chambers(0.0),
        ..reading(hours_ago(0.0), 5.0)
    }
}

async fn deliveries(app: &TestApp) -> Vec<Delivery> {
    app.get(ADMIN, &format!("/api/v1/sites/{SITE}/deliveries"))
        .await
        .expect(StatusCode::OK)
}

#[tokio::test]
async fn a_red_tilt_reaches_each_robot_signed_as_its_documentation_says_and_the_gateway() {
    let app = TestApp::start_with(|c| c.alerts.public_url = Some(PUBLIC_URL.into())).await;
    app.create_site().await;
    let (ding, ding_at) = Robots::start(Robot::Dingtalk, Some("SEC0123456789abcdef")).await;
    let (feishu, feishu_at) = Robots::start(Robot::Feishu, Some("feishu-secret")).await;
    let (wecom, wecom_at) = Robots::start(Robot::Wecom, None).await;
    let (sms, sms_at) = Robots::start(Robot::Sms, None).await;
    let ding_channel = register(
        &app,
        json!({"kind": "dingtalk", "name": "site group", "secret": "SEC0123456789abcdef",
               "url": format!("http://{ding_at}/robot/send?access_token=abc")}),
    )
    .await;
    register(
        &app,
        json!({"kind": "feishu", "name": "飞书群", "secret": "feishu-secret",
               "url": format!("http://{feishu_at}/open-apis/bot/v2/hook/xyz")}),
    )
    .await;
    register(
        &app,
        json!({"kind": "wecom", "name": "企业微信群", "kinds": ["tilt"],
               "url": format!("http://{wecom_at}/cgi-bin/webhook/send?key=k")}),
    )
    .await;
    register(
        &app,
        json!({"kind": "sms", "name": "gateway", "to": ["+8613800000001", "13900000002"],
               "template": r#"{"PhoneNumbers": "{to}", "Text": "{text}"}"#,
               "url": format!("http://{sms_at}/sms")}),
    )
    .await;
    // No secret is ever answered.
    let listed = app.get(ADMIN, &channels_path()).await;
    assert_eq!(listed.status, StatusCode::OK);
    assert!(!listed.body.contains("SEC0123") && !listed.body.contains("feishu-secret"));
    let listed: Vec<Channel> = listed.expect(StatusCode::OK);
    assert_eq!(listed.len(), 4);
    assert!(listed[0].settings.signed && !listed[2].settings.signed);
    assert_eq!(listed[0].id, ding_channel.id);

    app.record(&tilted()).await;

    let [got] = &ding.at_least(1).await[..] else {
        panic!()
    };
    assert!(got.signed_right, "{got:?}");
    assert_eq!(got.query["access_token"], "abc");
    assert_eq!(got.body["msgtype"], "markdown");
    let title = got.body["markdown"]["title"].as_str().unwrap();
    assert_eq!(title, format!("[RED] {SITE} Tilt · raised"));
    let text = got.body["markdown"]["text"].as_str().unwrap();
    for part in [
        "K_s",
        "forecast",
        "0.120",
        &format!("{PUBLIC_URL}/sites/{SITE}"),
    ] {
        assert!(text.contains(part), "no {part:?} in {text}");
    }

    let [got] = &feishu.at_least(1).await[..] else {
        panic!()
    };
    assert!(got.signed_right, "{got:?}");
    assert_eq!(got.body["msg_type"], "interactive");
    assert_eq!(got.body["card"]["header"]["template"], "red");
    assert_eq!(got.body["card"]["elements"][0]["tag"], "markdown");

    let [got] = &wecom.at_least(1).await[..] else {
        panic!()
    };
    assert_eq!(got.body["msgtype"], "markdown");
    assert!(
        got.body["markdown"]["content"]
            .as_str()
            .unwrap()
            .contains("K_s")
    );

    // One request for each number.
    let got = sms.at_least(2).await;
    let mut numbers: Vec<&str> = got
        .iter()
        .map(|g| g.body["PhoneNumbers"].as_str().unwrap())
        .collect();
    numbers.sort_unstable();
    assert_eq!(numbers, ["+8613800000001", "13900000002"]);
    let text = got[0].body["Text"].as_str().unwrap();
    let said =
        format!("[RED] {SITE} Tilt · raised: Tilt: level difference across the diameter 0.120 m");
    assert!(text.starts_with(&said), "{text}");

    // Three robots' and the gateway's list, made into one of each number.
    eventually(WAIT, "six deliveries delivered", || async {
        let all = deliveries(&app).await;
        (all.len() == 6 && all.iter().all(|d| d.status == DeliveryStatus::Delivered)).then_some(())
    })
    .await;
}

#[tokio::test]
async fn a_robot_that_refuses_the_signature_is_retried_and_then_a_dead_letter() {
    let app = TestApp::start_with(|c| c.alerts.webhook_retry_s = vec![0.05, 0.05]).await;
    app.create_site().await;
    let (ding, at) = Robots::start(Robot::Dingtalk, Some("SECthe-robots-own")).await;
    register(
        &app,
        json!({"kind": "dingtalk", "name": "mistyped", "secret": "SECmistyped",
               "url": format!("http://{at}/robot/send?access_token=abc")}),
    )
    .await;
    app.record(&tilted()).await;
    let failed = eventually(WAIT, "the delivery failed for good", || async {
        deliveries(&app)
            .await
            .into_iter()
            .find(|d| d.status == DeliveryStatus::Failed)
    })
    .await;
    assert_eq!(failed.attempts.len(), 3);
    let error = failed.attempts[0].error.as_deref().unwrap_or_default();
    assert!(error.contains("310000"), "{error}");
    assert_eq!(ding.at_least(3).await.len(), 3);
}

#[tokio::test]
async fn a_channel_at_other_levels_is_passed_over_and_a_deleted_one_gets_nothing() {
    let app = TestApp::start().await;
    app.create_site().await;
    let (wecom, at) = Robots::start(Robot::Wecom, None).await;
    let url = format!("http://{at}/cgi-bin/webhook/send?key=k");
    register(
        &app,
        json!({"kind": "wecom", "name": "amber only", "levels": ["amber"], "url": url}),
    )
    .await;
    let gone = register(&app, json!({"kind": "wecom", "name": "gone", "url": url})).await;
    let path = format!("{}/{}", channels_path(), gone.id);
    assert_eq!(
        app.delete(ADMIN, &path).await.status,
        StatusCode::NO_CONTENT
    );
    assert_eq!(app.delete(ADMIN, &path).await.status, StatusCode::NOT_FOUND);
    // A channel is not a webhook.
    let as_webhook = format!("/api/v1/sites/{SITE}/webhooks/{}", gone.id);
    assert_eq!(
        app.delete(ADMIN, &as_webhook).await.status,
        StatusCode::NOT_FOUND
    );

    app.record(&tilted()).await;
    let done = eventually(WAIT, "the red event finished", || async {
        let all = deliveries(&app).await;
        all.into_iter()
            .find(|d| d.status == DeliveryStatus::Delivered)
    })
    .await;
    assert_eq!(done.attempts[0].status_code, None);
    assert!(wecom.got.lock().unwrap().is_empty());
}

#[tokio::test]
async fn a_channel_that_makes_no_sense_is_refused_naming_its_field() {
    let app = TestApp::start().await;
    app.create_site().await;
    let url = "https://oapi.dingtalk.com/robot/send?access_token=abc";
    for (body, field) in [
        (
            json!({"kind": "wecom", "name": "x", "url": url, "secret": "s"}),
            "secret",
        ),
        (
            json!({"kind": "sms", "name": "x", "url": url, "to": ["+861"]}),
            "template",
        ),
        (
            json!({"kind": "sms", "name": "x", "url": url, "to": ["+861"], "template": "{to} {text}"}),
            "template",
        ),
        (
            json!({"kind": "sms", "name": "x", "url": url, "to": ["12a"], "template": "{\"t\": \"{to}\"}"}),
            "to[0]",
        ),
        (json!({"kind": "dingtalk", "name": "", "url": url}), "name"),
        (
            json!({"kind": "dingtalk", "name": "x", "url": "ftp://x"}),
            "url",
        ),
    ] {
        let reply = app.post(ADMIN, &channels_path(), &body).await;
        let error = reply.error(StatusCode::UNPROCESSABLE_ENTITY);
        assert_eq!(error.field.as_deref(), Some(field), "{body}: {error:?}");
    }
    let engineer = app
        .token(caisson_watch::domain::access::Role::Engineer)
        .await;
    let body = json!({"kind": "wecom", "name": "x", "url": url});
    assert_eq!(
        app.post(&engineer, &channels_path(), &body).await.status,
        StatusCode::FORBIDDEN
    );
    let listed: Vec<Channel> = app
        .get(ADMIN, &channels_path())
        .await
        .expect(StatusCode::OK);
    assert!(listed.is_empty());
}

/// A real SMTP server on loopback (PyPI's `aiosmtpd`), keeping what it gets in a
/// maildir; stopped when dropped.
struct SmtpServer {
    child: std::process::Child,
    port: u16,
    maildir: tempfile::TempDir,
}

impl Drop for SmtpServer {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

impl SmtpServer {
    async fn start() -> Self {
        let python = python_with("aiosmtpd", "aiosmtpd");
        let port = std::net::TcpListener::bind("127.0.0.1:0")
            .unwrap()
            .local_addr()
            .unwrap()
            .port();
        let maildir = tempfile::tempdir().unwrap();
        let child = std::process::Command::new(python)
            .args(["-m", "aiosmtpd", "-n", "-l", &format!("127.0.0.1:{port}")])
            .args(["-c", "aiosmtpd.handlers.Mailbox"])
            .arg(maildir.path().join("mail"))
            .spawn()
            .expect("aiosmtpd starts");
        eventually(WAIT, "aiosmtpd listening", || async {
            tokio::net::TcpStream::connect(("127.0.0.1", port))
                .await
                .ok()
        })
        .await;
        Self {
            child,
            port,
            maildir,
        }
    }

    /// The service sending email through it, its links to `PUBLIC_URL`.
    async fn app(&self) -> TestApp {
        let url = format!("smtp://127.0.0.1:{}", self.port);
        TestApp::start_with(|c| {
            c.alerts.smtp_url = Some(url);
            c.alerts.smtp_from = Some("Caisson Watch <watch@example.com>".into());
            c.alerts.public_url = Some(PUBLIC_URL.into());
        })
        .await
    }

    /// Every message it got, as Python's `email` package reads it: subject, to,
    /// and each part's type and text.
    async fn messages(&self, n: usize) -> Vec<Value> {
        let python = python_with("aiosmtpd", "aiosmtpd");
        let script = r#"
import json, mailbox, sys
import email, email.policy
out = []
for m in mailbox.Maildir(sys.argv[1], create=False):
    parts = [{"type": p.get_content_type(), "file": p.get_filename(),
              "text": p.get_payload(decode=True).decode()
                      if p.get_content_maintype() == "text" else None,
              "head": p.get_payload(decode=True)[:2].decode("latin-1")}
             for p in m.walk() if not p.is_multipart()]
    subject = email.message_from_bytes(m.as_bytes(), policy=email.policy.default)["subject"]
    out.append({"subject": str(subject), "to": str(m["to"]), "from": str(m["from"]),
                "type": m.get_content_type(), "parts": parts})
print(json.dumps(out))
"#;
        let dir = self.maildir.path().join("mail");
        eventually(WAIT, "the emails", || async {
            let read = std::process::Command::new(&python)
                .args(["-c", script])
                .arg(&dir)
                .output()
                .ok()?;
            let all: Vec<Value> = serde_json::from_slice(&read.stdout).ok()?;
            (all.len() >= n).then_some(all)
        })
        .await
    }
}

#[tokio::test]
async fn a_red_tilt_is_emailed_through_a_real_smtp_server_plain_and_html() {
    let smtp = SmtpServer::start().await;
    let app = smtp.app().await;
    app.create_site().await;
    register(
        &app,
        json!({"kind": "email", "name": "site engineers",
               "to": ["duty@example.com", "chief@example.com"]}),
    )
    .await;
    app.record(&tilted()).await;
    let [mail] = &smtp.messages(1).await[..] else {
        panic!()
    };
    let subject = mail["subject"].as_str().unwrap();
    assert_eq!(subject, format!("[RED] {SITE} Tilt · raised"));
    assert_eq!(mail["to"], "duty@example.com, chief@example.com");
    assert!(mail["from"].as_str().unwrap().contains("watch@example.com"));
    assert_eq!(mail["type"], "multipart/alternative");
    let parts = mail["parts"].as_array().unwrap();
    assert_eq!(parts[0]["type"], "text/plain");
    assert_eq!(parts[1]["type"], "text/html");
    assert!(parts[0]["text"].as_str().unwrap().contains("K_s"));
    let html = parts[1]["text"].as_str().unwrap();
    assert!(
        html.contains(&format!("href=\"{PUBLIC_URL}/sites/{SITE}\"")),
        "{html}"
    );
    eventually(WAIT, "the email delivered", || async {
        let all = deliveries(&app).await;
        (all.len() == 1 && all[0].status == DeliveryStatus::Delivered).then_some(())
    })
    .await;
}

#[tokio::test]
async fn email_without_an_smtp_server_is_a_failed_delivery_that_says_why() {
    let app = TestApp::start_with(|c| c.alerts.webhook_retry_s = vec![0.05]).await;
    app.create_site().await;
    register(
        &app,
        json!({"kind": "email", "name": "nobody", "to": ["duty@example.com"]}),
    )
    .await;
    app.record(&tilted()).await;
    let failed = eventually(WAIT, "the delivery failed", || async {
        deliveries(&app)
            .await
            .into_iter()
            .find(|d| d.status == DeliveryStatus::Failed)
    })
    .await;
    let error = failed.attempts[0].error.as_deref().unwrap_or_default();
    assert!(error.contains("--smtp-url"), "{error}");
}

/// `HH:MM` on the +08:00 clock, `hours` from now.
fn clock_in(hours: f64) -> String {
    hours_ago(-hours).format("%H:%M").to_string()
}

#[tokio::test]
async fn the_shift_on_duty_is_emailed_and_mentioned_and_an_unacknowledged_red_reaches_the_next() {
    let smtp = SmtpServer::start().await;
    let app = smtp.app().await;
    let mut site = site_config();
    // A reminder 3 s after the tilt turns red, and escalation by then.
    site.alerts.remind_after_min = 0.05;
    app.create_site_with(&site).await;
    let duty = json!({
        "utc_offset": "+08:00",
        "escalate_after_min": 0.04,
        "shifts": [
            {"name": "on now", "starts": clock_in(-1.0),
             "people": [{"name": "Wang", "email": "wang@example.com", "mention": "wang01"}]},
            {"name": "next", "starts": clock_in(6.0),
             "people": [{"name": "Li", "email": "li@example.com", "mention": "li02"}]},
        ],
    });
    let engineer = app
        .token(caisson_watch::domain::access::Role::Engineer)
        .await;
    let path = format!("/api/v1/sites/{SITE}/duty");
    let put = app.put(&engineer, &path, &duty).await;
    assert_eq!(put.status, StatusCode::OK, "{}", put.body);
    let stored: Value = app.get(ADMIN, &path).await.expect(StatusCode::OK);
    assert_eq!(stored["shifts"][1]["people"][0]["mention"], "li02");
    let mut bad = duty.clone();
    bad["shifts"][0]["starts"] = json!("25:00");
    let refused = app.put(&engineer, &path, &bad).await;
    assert_eq!(
        refused
            .error(StatusCode::UNPROCESSABLE_ENTITY)
            .field
            .as_deref(),
        Some("shifts[0].starts")
    );

    let (ding, at) = Robots::start(Robot::Dingtalk, None).await;
    register(
        &app,
        json!({"kind": "dingtalk", "name": "group", "url": format!("http://{at}/robot/send")}),
    )
    .await;
    register(&app, json!({"kind": "email", "name": "on duty"})).await;
    app.record(&tilted()).await;

    let got = ding.at_least(2).await;
    assert_eq!(got[0].body["at"]["atUserIds"], json!(["wang01"]));
    assert!(
        got[0].body["markdown"]["text"]
            .as_str()
            .unwrap()
            .contains("@wang01")
    );
    // The reminder, red and not acknowledged past `escalate_after_min`.
    assert_eq!(got[1].body["at"]["atUserIds"], json!(["wang01", "li02"]));
    let mails = smtp.messages(2).await;
    let to: Vec<&str> = mails.iter().map(|m| m["to"].as_str().unwrap()).collect();
    assert!(to.contains(&"wang@example.com"), "{to:?}");
    assert!(to.contains(&"wang@example.com, li@example.com"), "{to:?}");
}

#[tokio::test]
async fn a_chinese_site_s_email_and_dingtalk_card_arrive_in_chinese() {
    let smtp = SmtpServer::start().await;
    let app = smtp.app().await;
    app.create_site().await;
    let path = format!("/api/v1/sites/{SITE}/duty");
    let mut duty = json!({
        "utc_offset": "+08:00", "lang": "fr",
        "shifts": [{"name": "白班", "starts": "08:00", "people": []}],
    });
    let refused = app.put(ADMIN, &path, &duty).await;
    let error = refused.error(StatusCode::UNPROCESSABLE_ENTITY);
    assert_eq!(error.field.as_deref(), Some("lang"), "{error:?}");
    duty["lang"] = json!("zh-CN");
    let stored: Value = app.put(ADMIN, &path, &duty).await.expect(StatusCode::OK);
    assert_eq!(stored["lang"], "zh-CN");
    let (ding, at) = Robots::start(Robot::Dingtalk, None).await;
    register(
        &app,
        json!({"kind": "dingtalk", "name": "工地群", "url": format!("http://{at}/robot/send")}),
    )
    .await;
    register(
        &app,
        json!({"kind": "email", "name": "技术组", "to": ["duty@example.com"]}),
    )
    .await;
    app.record(&tilted()).await;

    let title = format!("【红色报警】{SITE} 倾斜 · 发出报警");
    let [got] = &ding.at_least(1).await[..] else {
        panic!()
    };
    assert_eq!(got.body["markdown"]["title"], title);
    let text = got.body["markdown"]["text"].as_str().unwrap();
    for part in [
        "倾斜：直径方向高差 0.120 m（限值",
        "下沉系数 K_s",
        "班末预测深度",
        "[打开工点页面](",
    ] {
        assert!(text.contains(part), "no {part:?} in {text}");
    }
    let [mail] = &smtp.messages(1).await[..] else {
        panic!()
    };
    assert_eq!(mail["subject"], title);
    let plain = mail["parts"][0]["text"].as_str().unwrap();
    assert!(plain.contains("直径方向高差 0.120 m"), "{plain}");
    let html = mail["parts"][1]["text"].as_str().unwrap();
    assert!(
        html.contains("lang=\"zh-CN\"") && html.contains(">打开工点页面</a>"),
        "{html}"
    );
}

/// An SMS gateway on loopback that takes one number a request, and refuses the
/// first request for `refuse_once` (503).
async fn gateway(refuse_once: &'static str) -> (Arc<Mutex<Vec<Value>>>, SocketAddr) {
    let got: Arc<Mutex<Vec<Value>>> = Arc::default();
    let handler = move |State(got): State<Arc<Mutex<Vec<Value>>>>, body: Bytes| async move {
        let body: Value = serde_json::from_slice(&body).unwrap_or(Value::Null);
        let mut got = got.lock().unwrap();
        let to = body["to"].as_str().unwrap_or_default().to_string();
        let seen = got.iter().any(|g| g["to"] == to.as_str());
        got.push(body);
        match (to == refuse_once && !seen, to.contains(',')) {
            (_, true) => StatusCode::BAD_REQUEST,
            (true, _) => StatusCode::SERVICE_UNAVAILABLE,
            _ => StatusCode::OK,
        }
    };
    let app = Router::new()
        .route("/sms", post(handler))
        .with_state(got.clone());
    let listener = tokio::net::TcpListener::bind("127.0.0.1:0").await.unwrap();
    let addr = listener.local_addr().unwrap();
    tokio::spawn(async move { axum::serve(listener, app).await });
    (got, addr)
}

#[tokio::test]
async fn each_number_on_the_list_and_on_duty_gets_its_own_sms_retried_apart() {
    let app = TestApp::start_with(|c| c.alerts.webhook_retry_s = vec![0.05, 0.05]).await;
    app.create_site().await;
    let duty = json!({
        "utc_offset": "+08:00", "lang": "zh-CN",
        "shifts": [{"name": "白班", "starts": "00:00",
                    "people": [{"name": "王工", "phone": "+8613900000003"},
                               {"name": "李工", "phone": "+8613800000001"},
                               {"name": "赵工"}]}],
    });
    let put = app
        .put(ADMIN, &format!("/api/v1/sites/{SITE}/duty"), &duty)
        .await;
    assert_eq!(put.status, StatusCode::OK, "{}", put.body);
    let (got, at) = gateway("+8613900000003").await;
    register(
        &app,
        json!({"kind": "sms", "name": "短信", "to": ["+8613800000001"],
               "template": r#"{"to": "{to}", "text": "{text}"}"#,
               "url": format!("http://{at}/sms")}),
    )
    .await;
    app.record(&tilted()).await;

    let all = eventually(WAIT, "each number's delivery delivered", || async {
        let all = deliveries(&app).await;
        (all.len() == 3 && all.iter().all(|d| d.status == DeliveryStatus::Delivered)).then_some(all)
    })
    .await;
    let of = |to: Option<&str>| {
        all.iter()
            .find(|d| d.recipient.as_deref() == to)
            .unwrap_or_else(|| panic!("no delivery for {to:?}: {all:?}"))
    };
    // The list's own delivery was made into one for each number (the list's and
    // the shift's, each once): its one try sent nothing.
    assert_eq!(of(None).attempts.len(), 1);
    assert_eq!(of(None).attempts[0].status_code, None);
    assert_eq!(of(Some("+8613800000001")).attempts.len(), 1);
    let refused_once = of(Some("+8613900000003"));
    let codes: Vec<Option<u16>> = refused_once
        .attempts
        .iter()
        .map(|a| a.status_code)
        .collect();
    assert_eq!(codes, [Some(503), Some(200)]);
    let got = got.lock().unwrap().clone();
    assert_eq!(got.len(), 3, "{got:?}");
    let text = got[0]["text"].as_str().unwrap();
    assert!(
        text.starts_with(&format!("【红色报警】{SITE} 倾斜")),
        "{text}"
    );
}

#[tokio::test]
async fn the_day_before_s_report_is_emailed_once_its_hour_has_come_and_not_again_after_a_restart() {
    let smtp = SmtpServer::start().await;
    let app = smtp.app().await;
    app.create_site().await;
    // Yesterday on any clock.
    app.record(&reading(hours_ago(24.0), 1.0)).await;
    let duty = json!({
        "utc_offset": "+08:00", "lang": "zh-CN",
        "shifts": [{"name": "白班", "starts": "08:00", "people": []}],
    });
    let put = app
        .put(ADMIN, &format!("/api/v1/sites/{SITE}/duty"), &duty)
        .await;
    assert_eq!(put.status, StatusCode::OK, "{}", put.body);
    let bad = json!({"kind": "email", "name": "日报", "daily_report_at": "7:00"});
    let refused = app.post(ADMIN, &channels_path(), &bad).await;
    let error = refused.error(StatusCode::UNPROCESSABLE_ENTITY);
    assert_eq!(error.field.as_deref(), Some("daily_report_at"));
    // 00:00 has come today: yesterday's report is due at once. No alert goes to it.
    let channel = register(
        &app,
        json!({"kind": "email", "name": "日报", "to": ["chief@example.com"], "kinds": [],
               "daily_report_at": "00:00"}),
    )
    .await;
    assert_eq!(channel.settings.daily_report_at.as_deref(), Some("00:00"));

    let yesterday = (chrono::Utc::now() + chrono::TimeDelta::hours(8))
        .date_naive()
        .pred_opt()
        .unwrap();
    let [mail] = &smtp.messages(1).await[..] else {
        panic!()
    };
    assert_eq!(
        mail["subject"],
        format!("{} 监测日报 {yesterday}", site_config().name)
    );
    assert_eq!(mail["to"], "chief@example.com");
    assert_eq!(mail["type"], "multipart/mixed");
    let parts = mail["parts"].as_array().unwrap();
    assert_eq!(parts[0]["type"], "text/html");
    let html = parts[0]["text"].as_str().unwrap();
    assert!(
        html.contains("lang=\"zh-CN\"") && html.contains(&yesterday.to_string()),
        "{html}"
    );
    assert_eq!(
        parts[1]["type"],
        "application/vnd.openxmlformats-officedocument.spreadsheetml.sheet"
    );
    assert_eq!(parts[1]["file"], format!("{SITE}-{yesterday}.xlsx"));
    // A workbook is a zip file.
    assert_eq!(parts[1]["head"], "PK");

    // After a restart (which looks at once), another channel's report is due: the
    // look that queues it finds the first channel's queued already.
    let app = app.restart().await;
    register(
        &app,
        json!({"kind": "email", "name": "监理", "to": ["supervisor@example.com"], "kinds": [],
               "daily_report_at": "00:00"}),
    )
    .await;
    let mails = smtp.messages(2).await;
    // A second on, the outbox looked at again: nothing is queued or sent twice.
    // (Not as far as the next look at the reports: the claims on the tries the
    // restart cut short would have run out, and those be sent again.)
    let queued = deliveries(&app).await.len();
    app.clock.turn(Duration::from_secs(1)).await;
    assert_eq!(deliveries(&app).await.len(), queued);
    let mails = smtp.messages(mails.len()).await;
    let mut to: Vec<&str> = mails.iter().map(|m| m["to"].as_str().unwrap()).collect();
    to.sort_unstable();
    assert_eq!(to, ["chief@example.com", "supervisor@example.com"]);
}
