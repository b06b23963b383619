//! Silences (API.md, "Alarm levels, acknowledgement, reminders, silences"): planned
//! work during which a site's alerts of some kinds still open, clear and show, but
//! send nothing; what is still open at the end is sent once.

use chrono::{DateTime, FixedOffset, TimeDelta};
use serde::{Deserialize, Serialize};
use utoipa::ToSchema;

use super::access::Caller;
use super::alert::{Alert, AlertKind};
use super::people::UserRef;
use super::reading::checked_text;
use caisson_model::ValidationError;

/// How far ahead a silence may end: a longer one would be forgotten.
pub const MAX_SILENCE: TimeDelta = TimeDelta::days(7);

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct NewSilence {
    /// When it ends: after now, at most 7 days ahead.
    pub until: DateTime<FixedOffset>,
    /// The kinds it holds back; all of them when absent.
    #[serde(default)]
    pub kinds: Option<Vec<AlertKind>>,
    /// Why (the planned work), 1 to 500 characters.
    pub reason: String,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct Silence {
    pub id: String,
    pub until: DateTime<FixedOffset>,
    /// `null`: every kind.
    pub kinds: Option<Vec<AlertKind>>,
    pub reason: String,
    /// Who set it.
    pub by: String,
    /// The person who set it (directly or through a token they own); `null` for
    /// a token of no one.
    pub user: Option<UserRef>,
    /// When it was set.
    pub at: DateTime<FixedOffset>,
    /// When it was ended early (`DELETE`), and by whom; `null` otherwise.
    pub ended_at: Option<DateTime<FixedOffset>>,
    pub ended_by: Option<String>,
}

impl NewSilence {
    /// The silence this sets on `site` now, by `by`, with a new id; refused with the
    /// field named when it would not end within a week, or names no kind.
    pub fn set(&self, by: &Caller, now: DateTime<FixedOffset>) -> Result<Silence, ValidationError> {
        if self.until <= now || self.until - now > MAX_SILENCE {
            return Err(ValidationError::new(
                "until",
                "must be after now and at most 7 days ahead",
            ));
        }
        let reason = checked_text("reason", &self.reason)?;
        let mut kinds = self.kinds.clone();
        if let Some(kinds) = &mut kinds {
            if kinds.is_empty() {
                return Err(ValidationError::new(
                    "kinds",
                    "would hold back nothing; leave it out to silence every kind",
                ));
            }
            kinds.sort_unstable();
            kinds.dedup();
        }
        Ok(Silence {
            id: format!("sil_{}", uuid::Uuid::new_v4().simple()),
            until: self.until,
            kinds,
            reason: reason.to_string(),
            by: by.by.to_string(),
            user: by.user.clone(),
            at: now,
            ended_at: None,
            ended_by: None,
        })
    }
}

impl Silence {
    /// Whether it holds `kind` back.
    pub fn covers(&self, kind: AlertKind) -> bool {
        self.kinds.as_ref().is_none_or(|k| k.contains(&kind))
    }

    /// When it stops holding: its `until`, or when it was ended early.
    pub fn ends(&self) -> DateTime<FixedOffset> {
        self.ended_at.map_or(self.until, |e| e.min(self.until))
    }

    /// Which of the site's open alerts are reminded when it ends: those of the
    /// kinds it held back, each once.
    pub fn reminded_at_end(&self, open: &[Alert]) -> Vec<i64> {
        open.iter()
            .filter(|a| self.covers(a.kind))
            .map(|a| a.id)
            .collect()
    }
}

/// What the silences in force hold back: an alert event of one of these kinds
/// is listed, but never sent. What the store is told when it queues events.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct SilencedKinds {
    /// A silence of every kind is in force.
    every: bool,
    kinds: Vec<AlertKind>,
}

impl SilencedKinds {
    /// Of `in_force`, the site's silences that hold at the events' time.
    pub fn of(in_force: &[Silence]) -> Self {
        let mut silenced = Self::default();
        for silence in in_force {
            match &silence.kinds {
                None => silenced.every = true,
                Some(kinds) => silenced.kinds.extend(kinds),
            }
        }
        silenced
    }

    /// Whether an event of `kind` is held back.
    pub fn holds(&self, kind: AlertKind) -> bool {
        self.every || self.kinds.contains(&kind)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::access::Role;
    use crate::actor::Actor;

    fn engineer() -> Caller {
        Caller::of_token(Actor::token("tok_1"), None, Role::Engineer, None)
    }

    fn asked(until: DateTime<FixedOffset>) -> NewSilence {
        NewSilence {
            until,
            kinds: Some(vec![AlertKind::Tilt, AlertKind::Tilt]),
            reason: "  jacking the north side ".into(),
        }
    }

    #[test]
    fn a_silence_ends_within_a_week_and_names_what_it_holds_back() {
        let now = chrono::Utc::now().fixed_offset();
        let set = asked(now + TimeDelta::hours(2))
            .set(&engineer(), now)
            .unwrap();
        assert_eq!(set.kinds, Some(vec![AlertKind::Tilt]));
        assert_eq!(set.reason, "jacking the north side");
        assert!(set.covers(AlertKind::Tilt) && !set.covers(AlertKind::KsHigh));
        for until in [now, now + TimeDelta::days(7) + TimeDelta::seconds(1)] {
            assert_eq!(
                asked(until).set(&engineer(), now).unwrap_err().field,
                "until"
            );
        }
        let none = NewSilence {
            kinds: Some(vec![]),
            ..asked(now + TimeDelta::hours(1))
        };
        assert_eq!(none.set(&engineer(), now).unwrap_err().field, "kinds");
    }

    #[test]
    fn the_silences_in_force_hold_back_their_kinds_and_one_without_kinds_every_kind() {
        let now = chrono::Utc::now().fixed_offset();
        let tilt = asked(now + TimeDelta::hours(2))
            .set(&engineer(), now)
            .unwrap();
        let silenced = SilencedKinds::of(std::slice::from_ref(&tilt));
        assert!(silenced.holds(AlertKind::Tilt) && !silenced.holds(AlertKind::KsHigh));
        let every = Silence {
            kinds: None,
            ..tilt.clone()
        };
        assert!(SilencedKinds::of(&[tilt, every]).holds(AlertKind::KsHigh));
        assert!(!SilencedKinds::of(&[]).holds(AlertKind::Tilt));
    }
}
