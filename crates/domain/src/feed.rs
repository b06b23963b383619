//! What an automated feed could not store for good (API.md, "Feeds"): the
//! message or file kept as rejected, with the answer a POST would have had.

use chrono::{DateTime, FixedOffset};
use serde::{Deserialize, Serialize};
use utoipa::ToSchema;

/// How much of a rejected message or file is kept.
pub const PAYLOAD_KEPT: usize = 4096;

/// The feed a rejected message or file came by.
#[derive(
    Debug,
    Clone,
    Copy,
    PartialEq,
    Eq,
    Serialize,
    Deserialize,
    ToSchema,
    strum::EnumString,
    strum::AsRefStr,
    strum::IntoStaticStr,
)]
#[serde(rename_all = "lowercase")]
#[strum(serialize_all = "lowercase")]
pub enum FeedSource {
    Mqtt,
    File,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct Rejected {
    pub at: DateTime<FixedOffset>,
    pub source: FeedSource,
    /// The message's topic, or the file's name.
    pub origin: String,
    /// The error a POST would have had: `{"code", "message", "field"?}`.
    #[schema(value_type = Object)]
    pub error: serde_json::Value,
    /// Its first 4 KB as text (bytes that are not UTF-8, and NUL, as U+FFFD).
    pub payload: String,
}

impl Rejected {
    pub fn new(
        at: DateTime<FixedOffset>,
        source: FeedSource,
        origin: &str,
        error: serde_json::Value,
        payload: &[u8],
    ) -> Self {
        let head = &payload[..payload.len().min(PAYLOAD_KEPT)];
        // A character cut at the end is dropped, not replaced.
        let text = match std::str::from_utf8(head) {
            Ok(text) => text.to_string(),
            Err(e) if e.error_len().is_none() => {
                String::from_utf8_lossy(&head[..e.valid_up_to()]).into_owned()
            }
            Err(_) => String::from_utf8_lossy(head).into_owned(),
        };
        Self {
            at,
            source,
            origin: origin.to_string(),
            error,
            // PostgreSQL's text holds no NUL.
            payload: text.replace('\0', "\u{fffd}"),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn kept(payload: &[u8]) -> String {
        let at = DateTime::parse_from_rfc3339("2026-12-23T10:00:00+08:00").unwrap();
        Rejected::new(at, FeedSource::Mqtt, "t", serde_json::json!({}), payload).payload
    }

    #[test]
    fn a_payload_is_kept_to_its_first_4_kb_as_text_without_nul() {
        assert_eq!(kept(b"{\"a\":\0}"), "{\"a\":\u{fffd}}");
        assert_eq!(kept(&[b'x'; 5000]).len(), PAYLOAD_KEPT);
        // A two-byte character across the cut is left out whole.
        let mut cut = vec![b'x'; PAYLOAD_KEPT - 1];
        cut.extend("é".as_bytes());
        assert_eq!(kept(&cut).len(), PAYLOAD_KEPT - 1);
        assert_eq!(kept(&[0xff, b'a']), "\u{fffd}a");
    }
}
