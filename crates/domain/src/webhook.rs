//! Alert webhooks (API.md, "Alert webhooks"): the endpoints an admin registers per
//! site, and the deliveries of alert events to them.

use std::net::IpAddr;

use chrono::{DateTime, FixedOffset};
use serde::{Deserialize, Serialize};
use utoipa::ToSchema;

use super::alert::{AlertKind, Change};
use super::channel::ChannelSettings;
use super::secret::{KEY_BYTES, SealKey, SigningSecret, StoredSecret};
use super::text::check_plain;
use caisson_model::ValidationError;

const MAX_URL_CHARS: usize = 2048;

#[derive(Debug, Clone, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct NewWebhook {
    /// `http` or `https`, without credentials in it.
    pub url: String,
    /// `whsec_` and the base64 of 24 to 64 key bytes (the Standard Webhooks form);
    /// the service makes one when it is left out. Shown only in the 201.
    #[serde(default)]
    #[schema(value_type = Option<String>)]
    pub secret: Option<SigningSecret>,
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

/// A webhook just registered, with its secret: the only answer that shows it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct CreatedWebhook {
    #[serde(flatten)]
    pub webhook: Webhook,
    /// Keys the `webhook-signature`; verify with any Standard Webhooks library.
    pub secret: String,
}

/// The operator's rules for webhooks: where alerts may go, and the key their
/// secrets are stored under.
#[derive(Debug, Clone, Default)]
pub struct WebhookPolicy {
    /// `--webhook-allow-private`: receivers on private, loopback and other
    /// non-public addresses too.
    pub allow_private: bool,
    /// `CAISSON_WATCH_SECRET_KEY`: secrets are stored sealed under it.
    pub seal_key: Option<SealKey>,
}

/// Why an address is not one alert webhooks may go to, if it is not.
pub fn blocked_address(ip: IpAddr) -> Option<&'static str> {
    let ip = match ip {
        IpAddr::V6(v6) => v6.to_ipv4_mapped().map_or(IpAddr::V6(v6), IpAddr::V4),
        v4 => v4,
    };
    match ip {
        IpAddr::V4(v4) => {
            let [a, b, ..] = v4.octets();
            if v4.is_loopback() {
                Some("loopback")
            } else if v4.is_private() {
                Some("private (RFC 1918)")
            } else if v4.is_link_local() {
                Some("link-local")
            } else if a == 100 && (64..128).contains(&b) {
                Some("shared (CGNAT, 100.64.0.0/10)")
            } else if v4.is_unspecified() {
                Some("unspecified")
            } else if v4.is_multicast() || v4.is_broadcast() {
                Some("multicast")
            } else {
                None
            }
        }
        IpAddr::V6(v6) => {
            let first = v6.segments()[0];
            if v6.is_loopback() {
                Some("loopback")
            } else if v6.is_unspecified() {
                Some("unspecified")
            } else if v6.is_multicast() {
                Some("multicast")
            } else if first & 0xfe00 == 0xfc00 {
                Some("unique-local")
            } else if first & 0xffc0 == 0xfe80 {
                Some("link-local")
            } else {
                None
            }
        }
    }
}

/// A name that always means this machine (RFC 6761's `localhost` and names under
/// it, and the usual hosts-file aliases), which can never be a public receiver.
/// Other names are checked where they resolve to, at every delivery.
fn is_loopback_name(name: &str) -> bool {
    let name = name.trim_end_matches('.').to_ascii_lowercase();
    name == "localhost"
        || name.ends_with(".localhost")
        || matches!(
            name.as_str(),
            "localhost.localdomain" | "ip6-localhost" | "ip6-loopback"
        )
}

/// A receiver's URL as webhooks and channels take it: `http(s)`, a host, no
/// credentials, and (without `allow_private`) no literal address or name of the
/// kinds alerts are not sent to.
pub fn check_url(raw: &str, allow_private: bool) -> Result<(), ValidationError> {
    check_plain("url", raw)?;
    if raw.chars().count() > MAX_URL_CHARS {
        return Err(ValidationError::new(
            "url",
            format!("must be at most {MAX_URL_CHARS} characters"),
        ));
    }
    let url = url::Url::parse(raw)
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
    if !allow_private {
        let literal = match url.host() {
            Some(url::Host::Ipv4(v4)) => Some(IpAddr::V4(v4)),
            Some(url::Host::Ipv6(v6)) => Some(IpAddr::V6(v6)),
            _ => None,
        };
        if let Some(url::Host::Domain(name)) = url.host()
            && is_loopback_name(name)
        {
            return Err(ValidationError::new(
                "url",
                format!(
                    "{name} names this machine (loopback), where alerts are not sent \
                     (--webhook-allow-private allows it)"
                ),
            ));
        }
        if let Some((ip, why)) = literal.and_then(|ip| Some((ip, blocked_address(ip)?))) {
            return Err(ValidationError::new(
                "url",
                format!(
                    "{ip} is a {why} address, where alerts are not sent \
                     (--webhook-allow-private allows it)"
                ),
            ));
        }
    }
    Ok(())
}

impl NewWebhook {
    /// `allow_private`: `--webhook-allow-private`, for receivers on the site's own
    /// network (and tests).
    pub fn validate(&self, allow_private: bool) -> Result<(), ValidationError> {
        check_url(&self.url, allow_private)?;
        if let Some(secret) = &self.secret
            && !secret.is_standard()
        {
            return Err(ValidationError::new(
                "secret",
                format!(
                    "must be whsec_ and the base64 of {} to {} bytes (leave it out and \
                     the service makes one)",
                    KEY_BYTES.start(),
                    KEY_BYTES.end()
                ),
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

/// Whether a receiver that answered `status_code` (`None`: no answer) took the event.
pub fn accepted(status_code: Option<u16>) -> bool {
    status_code.is_some_and(|c| (200..300).contains(&c))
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
    /// Stored while a silence held its kind back: never sent.
    Silenced,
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
    /// When it was delivered, failed for good, cancelled or silenced.
    pub finished_at: Option<DateTime<FixedOffset>>,
    /// The one number an SMS channel's delivery is for (absent: the webhook's, or
    /// the channel's whole list).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub recipient: Option<String>,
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
    pub webhook_id: String,
    pub attempts: i64,
    /// UTC microseconds.
    pub next_attempt_us: i64,
    pub event_id: String,
    /// `alert.raised`, …, or `report.daily`.
    pub event_type: String,
    /// The exact bytes that are signed and sent.
    pub body: String,
    pub url: String,
    /// As stored: sealed when the service has a secret key.
    pub secret: StoredSecret,
    /// A channel's settings (`None`: a webhook), or why they do not read.
    pub channel: Option<Result<ChannelSettings, String>>,
    /// The one number it is for (see [`Delivery::recipient`]).
    pub recipient: Option<String>,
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
    fn alerts_go_only_to_public_addresses() {
        for (ip, blocked) in [
            ("127.0.0.1", true),
            ("10.1.2.3", true),
            ("172.16.0.1", true),
            ("192.168.1.10", true),
            ("169.254.169.254", true),
            ("100.64.0.1", true),
            ("100.127.255.255", true),
            ("0.0.0.0", true),
            ("224.0.0.1", true),
            ("::1", true),
            ("::", true),
            ("fd00::1", true),
            ("fe80::1", true),
            ("ff02::1", true),
            ("::ffff:127.0.0.1", true),
            ("100.128.0.1", false),
            ("93.184.216.34", false),
            ("2606:2800:220:1::1", false),
        ] {
            let ip: IpAddr = ip.parse().unwrap();
            assert_eq!(blocked_address(ip).is_some(), blocked, "{ip}");
        }
    }

    #[test]
    fn a_status_is_stored_as_it_is_served() {
        use DeliveryStatus::*;
        for status in [Pending, Delivered, Failed, Cancelled, Silenced] {
            assert_eq!(
                serde_json::json!(status.as_ref()),
                serde_json::json!(status)
            );
            assert_eq!(status.as_ref().parse::<DeliveryStatus>(), Ok(status));
        }
    }
}
