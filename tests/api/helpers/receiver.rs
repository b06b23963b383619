//! A webhook receiver: an axum server on its own port that verifies each
//! Standard Webhooks signature with the secret it was given, answers as told, and
//! keeps what it got.

use std::collections::VecDeque;
use std::net::SocketAddr;
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use axum::Router;
use axum::body::Bytes;
use axum::extract::State;
use axum::http::{HeaderMap, HeaderValue, StatusCode, header};
use axum::response::{IntoResponse, Response};
use axum::routing::post;
use serde_json::Value;
use standardwebhooks::Webhook;
use tokio_util::sync::CancellationToken;

use super::eventually;

/// How to answer one request; once the script is used up, as `otherwise` says (204
/// unless told).
#[derive(Debug, Clone, Copy)]
pub enum Reply {
    Status(u16),
    /// This status with `Retry-After: <seconds>`.
    RetryAfter(u16, u64),
    /// 204, but only after this long.
    Slow(Duration),
}

#[derive(Debug, Clone)]
pub struct Received {
    pub webhook_id: String,
    pub timestamp: i64,
    pub signature: String,
    /// The bytes as they came, which the signature covers.
    pub raw_body: String,
    pub body: Value,
    /// When it arrived.
    pub at: Instant,
    /// What this receiver answered.
    pub answered: u16,
}

#[derive(Default)]
struct Inner {
    script: VecDeque<Reply>,
    otherwise: Option<Reply>,
    received: Vec<Received>,
    /// Requests held unanswered under `Reply::Slow`.
    holding: usize,
    badly_signed: usize,
}

pub struct Receiver {
    pub addr: SocketAddr,
    inner: Arc<Mutex<Inner>>,
    stop: CancellationToken,
}

impl Receiver {
    pub async fn start(secret: &str) -> Self {
        Self::start_on("127.0.0.1:0".parse().unwrap(), secret).await
    }

    pub async fn start_on(addr: SocketAddr, secret: &str) -> Self {
        let inner = Arc::new(Mutex::new(Inner::default()));
        // The official crate reads the secret as the specification writes it.
        let verifier = Arc::new(Webhook::new(secret).unwrap());
        let app = Router::new()
            .route("/hook", post(receive))
            .with_state((inner.clone(), verifier));
        let listener = tokio::net::TcpListener::bind(addr).await.unwrap();
        let addr = listener.local_addr().unwrap();
        let stop = CancellationToken::new();
        let stopped = stop.clone();
        tokio::spawn(async move {
            axum::serve(listener, app)
                .with_graceful_shutdown(async move { stopped.cancelled().await })
                .await
                .unwrap();
        });
        Self { addr, inner, stop }
    }

    pub fn url(&self) -> String {
        format!("http://{}/hook", self.addr)
    }

    /// Answers the next requests so, in order.
    pub fn script(&self, replies: impl IntoIterator<Item = Reply>) {
        self.inner.lock().unwrap().script.extend(replies);
    }

    /// Answers so, from now on, every request the script does not cover: say a
    /// receiver that is down for a while (a 500), then back (a 204).
    pub fn otherwise(&self, reply: Reply) {
        self.inner.lock().unwrap().otherwise = Some(reply);
    }

    /// Everything it got, verified, in order of arrival.
    pub fn received(&self) -> Vec<Received> {
        let inner = self.inner.lock().unwrap();
        assert_eq!(inner.badly_signed, 0, "a request with a bad signature came");
        inner.received.clone()
    }

    /// The bodies it accepted (answered 2xx), in order of arrival.
    pub fn accepted(&self) -> Vec<Value> {
        self.received()
            .into_iter()
            .filter(|r| (200..300).contains(&r.answered))
            .map(|r| r.body)
            .collect()
    }

    /// How many requests it holds unanswered now, under `Reply::Slow`.
    pub fn holding(&self) -> usize {
        self.inner.lock().unwrap().holding
    }

    /// Waits until it has accepted `n` events and answers them.
    pub async fn accepted_at_least(&self, n: usize, within: Duration) -> Vec<Value> {
        eventually(within, &format!("{n} webhooks accepted"), || async {
            let accepted = self.accepted();
            (accepted.len() >= n).then_some(accepted)
        })
        .await
    }
}

impl Drop for Receiver {
    fn drop(&mut self) {
        self.stop.cancel();
    }
}

async fn receive(
    State((inner, verifier)): State<(Arc<Mutex<Inner>>, Arc<Webhook>)>,
    headers: HeaderMap,
    body: Bytes,
) -> Response {
    let arrived = Instant::now();
    let reply = {
        let mut inner = inner.lock().unwrap();
        // The crate's check: signature, and a timestamp within five minutes of now.
        if verifier.verify(&body, &headers).is_err() {
            inner.badly_signed += 1;
            return StatusCode::UNAUTHORIZED.into_response();
        }
        let otherwise = inner.otherwise.unwrap_or(Reply::Status(204));
        let reply = inner.script.pop_front().unwrap_or(otherwise);
        if let Reply::Slow(_) = reply {
            inner.holding += 1;
        }
        reply
    };
    let (status, retry_after) = match reply {
        Reply::Status(code) => (code, None),
        Reply::RetryAfter(code, seconds) => (code, Some(seconds)),
        Reply::Slow(wait) => {
            let _held = Held(inner.clone());
            tokio::time::sleep(wait).await;
            (204, None)
        }
    };
    let text = |name: &str| headers[name].to_str().unwrap().to_string();
    inner.lock().unwrap().received.push(Received {
        webhook_id: text("webhook-id"),
        timestamp: text("webhook-timestamp").parse().unwrap(),
        signature: text("webhook-signature"),
        raw_body: String::from_utf8(body.to_vec()).unwrap(),
        body: serde_json::from_slice(&body).unwrap(),
        at: arrived,
        answered: status,
    });
    let mut response = StatusCode::from_u16(status).unwrap().into_response();
    if let Some(seconds) = retry_after {
        response
            .headers_mut()
            .insert(header::RETRY_AFTER, HeaderValue::from(seconds));
    }
    response
}

/// Counts a request held under `Reply::Slow` until it is answered, or dropped when
/// its client hangs up.
struct Held(Arc<Mutex<Inner>>);

impl Drop for Held {
    fn drop(&mut self) {
        if let Ok(mut inner) = self.0.lock() {
            inner.holding -= 1;
        }
    }
}
