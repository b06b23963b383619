//! Who is on duty (issue 31): a site's shifts by the clock of its `utc_offset`, the
//! people of each, and when a red alert left unacknowledged goes to the next
//! shift's people too.

use chrono::{DateTime, FixedOffset, NaiveTime, Timelike};
use serde::{Deserialize, Serialize};
use utoipa::ToSchema;

use super::i18n::Lang;
use super::reading::checked_text;
use caisson_model::ValidationError;

/// `PUT /sites/{site}/duty`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct Duty {
    /// Each begins at its `starts` every day and lasts until the next one begins.
    pub shifts: Vec<Shift>,
    /// The site's clock, `+08:00`.
    pub utc_offset: String,
    /// A red alert not acknowledged this long (min) after it turned red goes to the
    /// next shift's people as well (with its reminders).
    #[serde(default = "default_escalate")]
    pub escalate_after_min: f64,
    /// The language of the site's messages (email, the robots' cards, SMS): a
    /// catalog of the page's, `en` (the default) or `zh-CN`.
    #[serde(default)]
    #[schema(value_type = String, example = "zh-CN")]
    pub lang: Lang,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct Shift {
    pub name: String,
    /// `HH:MM` on the site's clock.
    pub starts: String,
    pub people: Vec<Person>,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct Person {
    pub name: String,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub email: Option<String>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub phone: Option<String>,
    /// Their id on the site's chat (DingTalk user id, WeCom userid, Feishu open_id),
    /// for the robots' @mentions.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub mention: Option<String>,
}

fn default_escalate() -> f64 {
    30.0
}

/// Most shifts a day, and people a shift.
const MAX_SHIFTS: usize = 24;
const MAX_PEOPLE: usize = 50;

impl Duty {
    /// Checks it, naming the field at fault.
    pub fn validate(&self) -> Result<(), ValidationError> {
        self.offset()?;
        if self.shifts.is_empty() || self.shifts.len() > MAX_SHIFTS {
            return Err(ValidationError::new("shifts", "1 to 24 shifts"));
        }
        if !(self.escalate_after_min.is_finite() && self.escalate_after_min > 0.0) {
            return Err(ValidationError::new("escalate_after_min", "must be > 0"));
        }
        let mut starts = Vec::new();
        for (i, shift) in self.shifts.iter().enumerate() {
            let at = |field: &str| format!("shifts[{i}].{field}");
            let name = checked_text(&at("name"), &shift.name)?;
            if name.trim().is_empty() || name.chars().count() > 100 {
                return Err(ValidationError::new(at("name"), "1 to 100 characters"));
            }
            let start = minutes_of(&shift.starts)
                .ok_or_else(|| ValidationError::new(at("starts"), "HH:MM, 00:00 to 23:59"))?;
            if starts.contains(&start) {
                return Err(ValidationError::new(at("starts"), "two shifts start then"));
            }
            starts.push(start);
            if shift.people.len() > MAX_PEOPLE {
                return Err(ValidationError::new(at("people"), "at most 50"));
            }
            for (k, p) in shift.people.iter().enumerate() {
                let field = |f: &str| format!("shifts[{i}].people[{k}].{f}");
                checked_text(&field("name"), &p.name)?;
                for (f, value) in [
                    ("email", &p.email),
                    ("phone", &p.phone),
                    ("mention", &p.mention),
                ] {
                    if let Some(v) = value {
                        let v = checked_text(&field(f), v)?;
                        if v.is_empty() || v.len() > 254 || v.chars().any(char::is_whitespace) {
                            return Err(ValidationError::new(
                                field(f),
                                "1 to 254 characters, no spaces",
                            ));
                        }
                    }
                }
            }
        }
        Ok(())
    }

    fn offset(&self) -> Result<FixedOffset, ValidationError> {
        self.utc_offset
            .parse()
            .map_err(|_| ValidationError::new("utc_offset", "like +08:00"))
    }

    /// The shifts by their start on the site's clock (minutes after midnight).
    fn by_start(&self) -> Vec<(u32, &Shift)> {
        let mut shifts: Vec<(u32, &Shift)> = self
            .shifts
            .iter()
            .filter_map(|s| Some((minutes_of(&s.starts)?, s)))
            .collect();
        shifts.sort_by_key(|(start, _)| *start);
        shifts
    }

    /// The shift in force at `at`, and the one after it.
    pub fn shifts_at(&self, at: DateTime<FixedOffset>) -> Option<(&Shift, &Shift)> {
        let local = at.with_timezone(&self.offset().ok()?);
        let minute = local.hour() * 60 + local.minute();
        let shifts = self.by_start();
        // Before the first start of the day, the last one of the day before holds.
        let i = shifts
            .iter()
            .rposition(|(start, _)| *start <= minute)
            .unwrap_or(shifts.len().checked_sub(1)?);
        Some((shifts[i].1, shifts[(i + 1) % shifts.len()].1))
    }

    /// Who an event at `at` goes to: the shift in force, and the next one's people
    /// too when it is `escalated`.
    pub fn people_at(&self, at: DateTime<FixedOffset>, escalated: bool) -> Vec<&Person> {
        let Some((now, next)) = self.shifts_at(at) else {
            return Vec::new();
        };
        let mut people: Vec<&Person> = now.people.iter().collect();
        if escalated && !std::ptr::eq(now, next) {
            people.extend(next.people.iter());
        }
        people
    }
}

/// Minutes after midnight of `HH:MM`.
pub fn minutes_of(text: &str) -> Option<u32> {
    let t = NaiveTime::parse_from_str(text, "%H:%M").ok()?;
    (text.len() == 5).then(|| t.hour() * 60 + t.minute())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn person(name: &str) -> Person {
        Person {
            name: name.into(),
            email: Some(format!("{name}@example.com")),
            phone: None,
            mention: None,
        }
    }

    fn duty() -> Duty {
        Duty {
            shifts: vec![
                Shift {
                    name: "night".into(),
                    starts: "20:00".into(),
                    people: vec![person("li")],
                },
                Shift {
                    name: "day".into(),
                    starts: "08:00".into(),
                    people: vec![person("wang")],
                },
            ],
            utc_offset: "+08:00".into(),
            escalate_after_min: 30.0,
            lang: Lang::default(),
        }
    }

    fn at(text: &str) -> DateTime<FixedOffset> {
        DateTime::parse_from_rfc3339(text).unwrap()
    }

    #[test]
    fn the_shift_in_force_is_by_the_sites_clock_and_wraps_past_midnight() {
        let d = duty();
        let names = |t| {
            let (now, next) = d.shifts_at(at(t)).unwrap();
            (now.name.clone(), next.name.clone())
        };
        // 09:00 in Shanghai.
        assert_eq!(
            names("2026-12-01T01:00:00Z"),
            ("day".into(), "night".into())
        );
        // 21:00 and 03:00.
        assert_eq!(
            names("2026-12-01T13:00:00Z"),
            ("night".into(), "day".into())
        );
        assert_eq!(
            names("2026-12-01T19:00:00Z"),
            ("night".into(), "day".into())
        );
        let people = d.people_at(at("2026-12-01T01:00:00Z"), true);
        assert_eq!(people.len(), 2);
        assert_eq!(people[1].name, "li");
    }

    #[test]
    fn bad_duty_names_its_field() {
        let mut d = duty();
        d.shifts[1].starts = "8:00".into();
        assert_eq!(d.validate().unwrap_err().field, "shifts[1].starts");
        let mut d = duty();
        d.utc_offset = "CST".into();
        assert_eq!(d.validate().unwrap_err().field, "utc_offset");
        assert!(duty().validate().is_ok());
    }
}
