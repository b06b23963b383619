//! Times as the service stores and serves them.

use chrono::{DateTime, FixedOffset, SecondsFormat, Utc};

/// Now, as stored and served: RFC 3339 with an explicit `+00:00` offset.
pub fn now() -> DateTime<FixedOffset> {
    Utc::now().fixed_offset()
}

/// As stored and served: every digit of the fraction that is not zero, so the text
/// reads back as the same instant.
pub fn time_text(t: &DateTime<FixedOffset>) -> String {
    t.to_rfc3339_opts(SecondsFormat::AutoSi, false)
}

pub fn hours_since(t: DateTime<FixedOffset>, now: DateTime<FixedOffset>) -> f64 {
    (now - t).as_seconds_f64() / 3600.0
}

/// A stored instant (UTC µs) as served; a value past chrono's range (never stored)
/// is the latest instant it has.
pub fn from_micros(us: i64) -> DateTime<FixedOffset> {
    DateTime::from_timestamp_micros(us)
        .unwrap_or(DateTime::<Utc>::MAX_UTC)
        .fixed_offset()
}
