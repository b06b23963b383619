//! When a failed delivery is tried again.

use std::time::Duration;

use chrono::{DateTime, Utc};

/// The waits before each retry (s): about 2 s, 10 s, 1 min, 5 min, 30 min, 2 h,
/// then every 6 h for a day; the try after the last wait is the last.
pub const DEFAULT_RETRY_S: [f64; 10] = [
    2.0, 10.0, 60.0, 300.0, 1800.0, 7200.0, 21600.0, 21600.0, 21600.0, 21600.0,
];
/// Each wait is stretched or shrunk by up to this fraction, so that receivers
/// that failed together are not all retried in the same instant.
const JITTER: f64 = 0.2;
/// A receiver may ask for a longer wait with `Retry-After`, but not beyond this.
const MAX_RETRY_AFTER: Duration = Duration::from_secs(24 * 3600);

#[derive(Debug, Clone, PartialEq)]
pub struct Schedule {
    waits: Vec<Duration>,
}

impl Schedule {
    /// `waits_s` are positive and finite (as the config's parser makes sure).
    pub fn new(waits_s: &[f64]) -> Self {
        Self {
            waits: waits_s
                .iter()
                .map(|s| Duration::from_secs_f64(*s))
                .collect(),
        }
    }

    /// The wait before the next try after `tried` failed ones, at least what the
    /// receiver asked for; `None` when that was the last try.
    pub fn next(&self, tried: usize, retry_after: Option<Duration>) -> Option<Duration> {
        let wait = self
            .waits
            .get(tried.checked_sub(1)?)?
            .mul_f64(rand::random_range(1.0 - JITTER..=1.0 + JITTER));
        Some(retry_after.map_or(wait, |asked| wait.max(asked.min(MAX_RETRY_AFTER))))
    }
}

/// `Retry-After` as seconds or as an HTTP date (RFC 9110, 10.2.3).
pub fn parse_retry_after(value: &str, now: DateTime<Utc>) -> Option<Duration> {
    let value = value.trim();
    if let Ok(seconds) = value.parse::<u64>() {
        return Some(Duration::from_secs(seconds));
    }
    let at = DateTime::parse_from_rfc2822(value).ok()?;
    Some((at.to_utc() - now).to_std().unwrap_or(Duration::ZERO))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_default_schedule_tries_eleven_times_over_about_a_day_and_a_half() {
        let schedule = Schedule::new(&DEFAULT_RETRY_S);
        assert_eq!(schedule.next(0, None), None);
        let last = schedule
            .next(10, None)
            .expect("a wait before the eleventh try");
        assert!(
            (4.8 * 3600.0..=7.2 * 3600.0).contains(&last.as_secs_f64()),
            "6 h ± a fifth: {last:?}"
        );
        assert_eq!(schedule.next(11, None), None);
        let total: f64 = DEFAULT_RETRY_S.iter().sum();
        assert!((total / 3600.0 - 26.6).abs() < 0.1, "{total}");
    }

    #[test]
    fn each_wait_is_jittered_by_at_most_a_fifth() {
        let schedule = Schedule::new(&DEFAULT_RETRY_S);
        let waits: Vec<f64> = (0..200)
            .map(|_| schedule.next(1, None).unwrap().as_secs_f64())
            .collect();
        assert!(waits.iter().all(|w| (1.6..=2.4).contains(w)), "{waits:?}");
        assert!(waits.iter().any(|w| *w != waits[0]), "no jitter at all");
    }

    #[test]
    fn a_longer_retry_after_is_honoured_and_a_huge_one_is_capped() {
        let schedule = Schedule::new(&[1.0]);
        let asked = schedule.next(1, Some(Duration::from_secs(30)));
        assert_eq!(asked, Some(Duration::from_secs(30)));
        let shorter = schedule.next(1, Some(Duration::ZERO)).unwrap();
        assert!(shorter >= Duration::from_millis(800));
        let huge = schedule.next(1, Some(Duration::from_secs(10 * 24 * 3600)));
        assert_eq!(huge, Some(MAX_RETRY_AFTER));
    }

    #[test]
    fn retry_after_is_read_as_seconds_or_as_an_http_date() {
        let now = DateTime::parse_from_rfc3339("2026-12-01T08:00:00Z")
            .unwrap()
            .to_utc();
        assert_eq!(
            parse_retry_after(" 120 ", now),
            Some(Duration::from_secs(120))
        );
        assert_eq!(
            parse_retry_after("Tue, 01 Dec 2026 08:01:30 GMT", now),
            Some(Duration::from_secs(90))
        );
        assert_eq!(
            parse_retry_after("Tue, 01 Dec 2026 07:00:00 GMT", now),
            Some(Duration::ZERO)
        );
        assert_eq!(parse_retry_after("soon", now), None);
    }
}
