//! Alert webhooks (API.md, "Alert webhooks"): the endpoints an admin registers per
//! site, and the deliveries of alert events to them.

use chrono::{DateTime, FixedOffset};
use serde::{Deserialize, Serialize};
use utoipa::ToSchema;

use super::alert::{AlertKind, Change};
use crate::model::ValidationError;

const MAX_URL_CHARS: usize = 2048;
const MAX_SECRET_CHARS: usize = 1024;

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct NewWebhook {
    /// `http` or `https`, without credentials in it.
    pub url: String,
    /// Keys the signature with its UTF-8 bytes, as given; never shown again.
    pub secret: String,
    /// Only these kinds are sent; all of them when absent.
    #[serde(default)]
    pub kinds: Option<Vec<AlertKind>>,
}

/// A registered webhook; its secret is not shown.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct Webhook {
    pub id: String,
    pub site: String,
    pub url: String,
    /// `null`: every kind.
    pub kinds: Option<Vec<AlertKind>>,
    pub created_at: DateTime<FixedOffset>,
}

impl Webhook {
    /// The host its URL names, all that the audit trail shows of it: viewers read
    /// the trail, and a URL may carry a receiver's key.
    pub fn host(&self) -> String {
        url::Url::parse(&self.url)
            .ok()
            .and_then(|u| u.host_str().map(String::from))
            .unwrap_or_default()
    }
}

impl NewWebhook {
    pub fn validate(&self) -> Result<(), ValidationError> {
        if self.url.chars().count() > MAX_URL_CHARS {
            return Err(ValidationError::new(
                "url",
                format!("must be at most {MAX_URL_CHARS} characters"),
            ));
        }
        let url = url::Url::parse(&self.url)
            .map_err(|e| ValidationError::new("url", format!("is not a URL: {e}")))?;
        if !matches!(url.scheme(), "http" | "https") {
            return Err(ValidationError::new(
                "url",
                format!("must be http or https, not {}", url.scheme()),
            ));
        }
        if url.host().is_none() {
            return Err(ValidationError::new("url", "must name a host"));
        }
        // Credentials in a URL end up in logs and proxies; the signature is the credential.
        if !url.username().is_empty() || url.password().is_some() {
            return Err(ValidationError::new(
                "url",
                "must not carry a user name or password",
            ));
        }
        if self.secret.is_empty() || self.secret.chars().count() > MAX_SECRET_CHARS {
            return Err(ValidationError::new(
                "secret",
                format!("must be 1 to {MAX_SECRET_CHARS} characters"),
            ));
        }
        if self.kinds.as_ref().is_some_and(Vec::is_empty) {
            return Err(ValidationError::new(
                "kinds",
                "would send nothing; leave it out to send every kind",
            ));
        }
        Ok(())
    }

    /// The webhook this registers for `site`, with a new id.
    pub fn register(&self, site: &str, now: DateTime<FixedOffset>) -> Webhook {
        let mut kinds = self.kinds.clone();
        if let Some(kinds) = &mut kinds {
            kinds.sort_unstable();
            kinds.dedup();
        }
        Webhook {
            id: format!("wh_{}", uuid::Uuid::new_v4().simple()),
            site: site.to_string(),
            url: self.url.clone(),
            kinds,
            created_at: now,
        }
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, ToSchema)]
#[serde(rename_all = "snake_case")]
#[derive(strum::EnumString, strum::AsRefStr)]
#[strum(serialize_all = "snake_case")]
pub enum DeliveryStatus {
    /// Not sent yet, or to be tried again at `next_attempt_at`.
    Pending,
    /// A try was answered with a 2xx.
    Delivered,
    /// The last try of the schedule failed too.
    Failed,
    /// Its webhook was deleted before it was delivered.
    Cancelled,
}

/// One event to one webhook, with every try.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct Delivery {
    pub id: i64,
    /// The payload's `id` and the `webhook-id` header.
    pub event_id: String,
    /// The webhook's id (its URL is for admins: `GET .../webhooks`).
    pub webhook_id: String,
    #[serde(rename = "type")]
    pub change: Change,
    pub kind: AlertKind,
    pub alert_id: i64,
    pub status: DeliveryStatus,
    pub created_at: DateTime<FixedOffset>,
    /// When pending: when it is tried next.
    pub next_attempt_at: Option<DateTime<FixedOffset>>,
    /// When it was delivered, failed for good, or cancelled.
    pub finished_at: Option<DateTime<FixedOffset>>,
    pub attempts: Vec<Attempt>,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct Attempt {
    /// 1 for the first try.
    pub attempt: i64,
    pub at: DateTime<FixedOffset>,
    pub duration_ms: i64,
    /// The receiver's status code, when it answered.
    pub status_code: Option<u16>,
    /// Why there was no answer (timeout, connection refused, …).
    pub error: Option<String>,
}

/// A pending delivery with what it takes to send it.
#[derive(Debug, Clone)]
pub struct DueDelivery {
    pub id: i64,
    pub attempts: i64,
    /// UTC microseconds.
    pub next_attempt_us: i64,
    pub event_id: String,
    /// The exact bytes that are signed and sent.
    pub body: String,
    pub url: String,
    pub secret: String,
}

/// A try of a delivery and what follows from it.
#[derive(Debug, Clone)]
pub struct Tried {
    pub delivery_id: i64,
    /// 1 for the first try.
    pub attempt: i64,
    pub started_at: DateTime<FixedOffset>,
    pub duration_ms: i64,
    pub status_code: Option<u16>,
    pub error: Option<String>,
    /// The delivery's status after it.
    pub status: DeliveryStatus,
    /// When it is tried next (UTC microseconds), if still pending.
    pub next_attempt_us: i64,
    pub finished_at: DateTime<FixedOffset>,
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_status_is_stored_as_it_is_served() {
        use DeliveryStatus::*;
        for status in [Pending, Delivered, Failed, Cancelled] {
            assert_eq!(
                serde_json::json!(status.as_ref()),
                serde_json::json!(status)
            );
            assert_eq!(status.as_ref().parse::<DeliveryStatus>(), Ok(status));
        }
    }
}
