//! Alert states per site and kind (issues 4 and 13): what a reading and its
//! prediction, or the clock, say about each kind, the level (amber, red) that puts
//! each at, which alerts that raises, moves or clears, and the event each sends.

use chrono::{DateTime, FixedOffset, TimeDelta};
use serde::{Deserialize, Serialize};
use utoipa::ToSchema;

use crate::domain::time::hours_since;
use crate::model::config::AlertLimits;
use crate::model::request::{TrajectoryPoint, Warning, WarningKind};
use crate::model::{Assessment, SimulationResponse};

/// `ks_high`'s deadband unless the site gives one: `K_s` is a ratio near 1, so
/// survey noise moves it by about the same amount at either level.
pub const KS_DEADBAND: f64 = 0.02;
/// The other kinds' deadband unless the site gives one, as a fraction of each
/// level: a centimetre of GNSS scatter matters less against a larger level.
pub const DEADBAND_FRACTION: f64 = 0.10;

#[derive(
    Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize, Deserialize, ToSchema,
)]
#[serde(rename_all = "snake_case")]
#[derive(strum::EnumString, strum::AsRefStr, strum::Display)]
#[strum(serialize_all = "snake_case")]
pub enum AlertKind {
    /// `K_s` at the reading or anywhere in the predicted shift reaches `alerts.ks_high`.
    KsHigh,
    /// The predicted shift gains `alerts.sudden_sinking_m` within
    /// `alerts.sudden_sinking_window_min` (MODEL.md section 5).
    SuddenSinking,
    /// The level difference across the diameter reaches `alerts.max_level_diff_m`.
    Tilt,
    /// No reading taken for longer than `alerts.stale_after_h`.
    Stale,
}

impl AlertKind {
    pub const ALL: [AlertKind; 4] = [
        AlertKind::KsHigh,
        AlertKind::SuddenSinking,
        AlertKind::Tilt,
        AlertKind::Stale,
    ];

    fn unit(self) -> &'static str {
        match self {
            AlertKind::KsHigh => "",
            AlertKind::SuddenSinking | AlertKind::Tilt => " m",
            AlertKind::Stale => " h",
        }
    }

    /// `value` of this kind against the site's levels.
    pub fn measure(self, value: f64, limits: &AlertLimits) -> Measure {
        Measure {
            kind: self,
            value,
            levels: self.levels(limits),
        }
    }

    /// The site's levels of this kind.
    pub fn levels(self, limits: &AlertLimits) -> Levels {
        let (amber, red, band) = match self {
            AlertKind::KsHigh => (
                limits.amber.ks_high,
                limits.ks_high,
                limits.deadband.ks_high,
            ),
            AlertKind::Tilt => (
                limits.amber.tilt,
                limits.max_level_diff_m,
                limits.deadband.tilt,
            ),
            AlertKind::SuddenSinking => (
                limits.amber.sudden_sinking,
                limits.sudden_sinking_m,
                limits.deadband.sudden_sinking,
            ),
            // A reading resets the age to nothing: no noise to ride out.
            AlertKind::Stale => (None, limits.stale_after_h, Some(0.0)),
        };
        let deadband = match (band, self) {
            (Some(band), _) => Deadband::Absolute(band),
            (None, AlertKind::KsHigh) => Deadband::Absolute(KS_DEADBAND),
            (None, _) => Deadband::Fraction(DEADBAND_FRACTION),
        };
        Levels {
            amber,
            red,
            deadband,
        }
    }
}

/// An alert's level: amber, watch more often and prepare; red, stop and act.
#[derive(
    Debug,
    Clone,
    Copy,
    PartialEq,
    Eq,
    PartialOrd,
    Ord,
    Hash,
    Serialize,
    Deserialize,
    ToSchema,
    strum::EnumString,
    strum::AsRefStr,
    strum::IntoStaticStr,
    strum::Display,
)]
#[serde(rename_all = "snake_case")]
#[strum(serialize_all = "snake_case")]
pub enum Level {
    Amber,
    Red,
}

/// How far below a level a value must fall to leave it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Deadband {
    Absolute(f64),
    /// This fraction of each level.
    Fraction(f64),
}

impl Deadband {
    /// The value below which `level` is left.
    fn left_below(self, level: f64) -> f64 {
        match self {
            Deadband::Absolute(band) => level - band,
            Deadband::Fraction(f) => level * (1.0 - f),
        }
    }
}

/// One kind's levels: an optional amber one below the red limit, and the deadband
/// that keeps each once entered.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Levels {
    pub amber: Option<f64>,
    pub red: f64,
    pub deadband: Deadband,
}

impl Levels {
    /// The limit of `level` (red's for a kind with no amber level).
    pub fn limit(&self, level: Level) -> f64 {
        match level {
            Level::Red => self.red,
            Level::Amber => self.amber.unwrap_or(self.red),
        }
    }

    /// The level `value` puts an alert at that is at `previous` now: a level is
    /// entered when the value reaches it, and left only once the value is below it
    /// by the deadband (ISA-18.2's cure for chattering). A value that cannot be
    /// measured (NaN) keeps the alert where it is.
    pub fn level(&self, previous: Option<Level>, value: f64) -> Option<Level> {
        if value.is_nan() {
            return previous;
        }
        let holds = |level: f64, entered: bool| {
            value >= level || (entered && value >= self.deadband.left_below(level))
        };
        if holds(self.red, previous == Some(Level::Red)) {
            Some(Level::Red)
        } else if self
            .amber
            .is_some_and(|amber| holds(amber, previous.is_some()))
        {
            Some(Level::Amber)
        } else {
            None
        }
    }
}

/// One kind's value now, against its levels.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Measure {
    pub kind: AlertKind,
    pub value: f64,
    pub levels: Levels,
}

#[derive(
    Debug,
    Clone,
    Copy,
    PartialEq,
    Eq,
    PartialOrd,
    Ord,
    Serialize,
    Deserialize,
    ToSchema,
    strum::EnumString,
    strum::AsRefStr,
)]
pub enum Change {
    /// Opened, at its level.
    #[serde(rename = "alert.raised")]
    #[strum(serialize = "alert.raised")]
    Raised,
    /// Amber to red.
    #[serde(rename = "alert.escalated")]
    #[strum(serialize = "alert.escalated")]
    Escalated,
    /// Red to amber.
    #[serde(rename = "alert.deescalated")]
    #[strum(serialize = "alert.deescalated")]
    Deescalated,
    #[serde(rename = "alert.cleared")]
    #[strum(serialize = "alert.cleared")]
    Cleared,
    #[serde(rename = "alert.acknowledged")]
    #[strum(serialize = "alert.acknowledged")]
    Acknowledged,
    /// Still red and not acknowledged, or still open when a silence ended.
    #[serde(rename = "alert.reminder")]
    #[strum(serialize = "alert.reminder")]
    Reminder,
}

/// A change of an alert's level: raised at `level`, moved to it, or cleared from it.
#[derive(Debug, Clone, PartialEq)]
pub struct Transition {
    pub change: Change,
    pub kind: AlertKind,
    pub value: f64,
    pub level: Level,
    /// `level`'s limit.
    pub limit: f64,
}

impl Transition {
    pub fn message(&self) -> String {
        let Transition {
            change,
            kind,
            value,
            level,
            limit,
        } = *self;
        let unit = kind.unit();
        // An escalation says so; a raise reads as it did before there were levels.
        let now = match change {
            Change::Escalated => format!("now {level}: "),
            _ => String::new(),
        };
        match (change, kind) {
            (Change::Raised | Change::Escalated, AlertKind::KsHigh) => {
                format!("{now}K_s reaches {value:.3} (limit {limit:.2}): the caisson may drop")
            }
            (Change::Raised | Change::Escalated, AlertKind::SuddenSinking) => {
                format!("{now}a sudden sinking of {value:.2} m is predicted (limit {limit:.2} m)")
            }
            (Change::Raised | Change::Escalated, AlertKind::Tilt) => format!(
                "{now}level difference across the diameter {value:.3} m (limit {limit:.2} m)"
            ),
            (Change::Raised | Change::Escalated, AlertKind::Stale) => {
                format!("{now}no reading for {value:.1} h (limit {limit:.1} h)")
            }
            (Change::Deescalated, _) => {
                format!("{kind} back to amber at {value:.3}{unit} (amber limit {limit:.2}{unit})")
            }
            _ => format!("{kind} cleared at {value:.3}{unit} (limit {limit:.2}{unit})"),
        }
    }
}

/// The raises, escalations, de-escalations and clears that `measures` call for,
/// given the open alerts' kinds and levels. A kind not measured (absent from
/// `measures`) keeps its state.
pub fn transitions(open: &[(AlertKind, Level)], measures: &[Measure]) -> Vec<Transition> {
    measures
        .iter()
        .filter_map(|m| {
            let previous = open.iter().find(|(k, _)| *k == m.kind).map(|&(_, l)| l);
            let (change, level) = match (previous, m.levels.level(previous, m.value)) {
                (None, Some(now)) => (Change::Raised, now),
                (Some(Level::Amber), Some(Level::Red)) => (Change::Escalated, Level::Red),
                (Some(Level::Red), Some(Level::Amber)) => (Change::Deescalated, Level::Amber),
                (Some(was), None) => (Change::Cleared, was),
                _ => return None,
            };
            Some(Transition {
                change,
                kind: m.kind,
                value: m.value,
                level,
                limit: m.levels.limit(level),
            })
        })
        .collect()
}

/// How long after an alert turns red (or its latest reminder) the next reminder
/// is due; `None`: reminders are off.
pub fn remind_after(limits: &AlertLimits) -> Option<TimeDelta> {
    let us = limits.remind_after_min * 60e6;
    (us >= 1.0).then(|| TimeDelta::microseconds(us as i64))
}

/// What a reading and its prediction say about `ks_high`, `sudden_sinking` and
/// `tilt`.
pub fn prediction_measures(
    limits: &AlertLimits,
    current: &Assessment,
    trajectory: &[TrajectoryPoint],
    warnings: &[Warning],
) -> [Measure; 3] {
    let ks = trajectory.iter().map(|p| p.ks).fold(current.ks, f64::max);
    // The model finds sudden sinkings on its fine track; the samples only value a
    // shift that has none, so that a clear still says how close it came.
    let sudden = warnings
        .iter()
        .filter(|w| w.kind == WarningKind::SuddenSinking)
        .map(|w| w.value)
        .fold(
            largest_gain_within(trajectory, limits.sudden_sinking_window_min / 60.0),
            f64::max,
        );
    // The edges' heights make a plane, whose steepest diameter is the hypotenuse.
    let level_diff = current.level_diff_ns_m.hypot(current.level_diff_ew_m);
    [
        AlertKind::KsHigh.measure(ks, limits),
        AlertKind::SuddenSinking.measure(sudden, limits),
        AlertKind::Tilt.measure(level_diff, limits),
    ]
}

/// The largest depth gained between two samples at most `window_h` apart.
fn largest_gain_within(trajectory: &[TrajectoryPoint], window_h: f64) -> f64 {
    let mut best = 0.0_f64;
    for (i, a) in trajectory.iter().enumerate() {
        for b in trajectory[i + 1..]
            .iter()
            .take_while(|b| b.t_h - a.t_h <= window_h + 1e-9)
        {
            best = best.max(b.depth_m - a.depth_m);
        }
    }
    best
}

/// `stale` for a site whose latest reading was taken `age_h` hours ago.
pub fn stale_measure(limits: &AlertLimits, age_h: f64) -> Measure {
    AlertKind::Stale.measure(age_h, limits)
}

/// The raises and clears a new prediction calls for, every kind evaluated against
/// it and the age of the reading it starts from (taken at `taken_at`).
pub fn after_prediction(
    limits: &AlertLimits,
    open: &[(AlertKind, Level)],
    current: &Assessment,
    simulation: &SimulationResponse,
    taken_at: DateTime<FixedOffset>,
    now: DateTime<FixedOffset>,
) -> Vec<Transition> {
    let [ks, sudden, tilt] = prediction_measures(
        limits,
        current,
        &simulation.trajectory,
        &simulation.warnings,
    );
    let stale = stale_measure(limits, hours_since(taken_at, now));
    transitions(open, &[ks, sudden, tilt, stale])
}

/// One stay of a site in an alert state, from its raise to its clear, at one
/// level or another.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct Alert {
    pub id: i64,
    pub kind: AlertKind,
    pub open: bool,
    /// Where it is now (where it was when it cleared).
    pub level: Level,
    /// The limit of its level.
    pub limit: f64,
    pub raised_at: DateTime<FixedOffset>,
    /// `null` when not finite.
    pub raised_value: f64,
    pub raised_reading_id: Option<i64>,
    /// Of its raise.
    pub message: String,
    /// When it reached its level, with the value and the reading that took it there.
    pub level_since: DateTime<FixedOffset>,
    /// `null` when not finite.
    pub level_value: f64,
    pub level_reading_id: Option<i64>,
    /// Who saw it, when, and what they said; `null` until then, and again after
    /// an escalation.
    pub acknowledged: Option<Acknowledgement>,
    /// When `alert.reminder` is sent next: while red and not acknowledged.
    pub next_reminder_at: Option<DateTime<FixedOffset>>,
    pub cleared_at: Option<DateTime<FixedOffset>>,
    pub cleared_value: Option<f64>,
    pub cleared_reading_id: Option<i64>,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct Acknowledgement {
    pub at: DateTime<FixedOffset>,
    /// The token's id (`admin-env` for `CAISSON_WATCH_ADMIN_TOKEN`).
    pub by: String,
    pub comment: String,
}

/// What acknowledges an alert.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct AckRequest {
    /// What is being done about it, 1 to 500 characters.
    pub comment: String,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct Alerts {
    /// Every state the site is in now, oldest first.
    pub open: Vec<Alert>,
    /// The latest cleared ones, newest first.
    pub recent: Vec<Alert>,
}

/// The webhook payload (API.md, "Alert webhooks" and "Alarm levels"), with
/// `message` added after the fields the contract fixes.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct AlertEvent {
    /// Also the `webhook-id` header, the same on every retry.
    pub id: String,
    #[serde(rename = "type")]
    pub change: Change,
    pub site: String,
    pub kind: AlertKind,
    /// `K_s`, the gain (m), the level difference (m) or the hours since the latest
    /// reading; `null` when not finite. For an acknowledgement or a reminder, the
    /// value that took the alert to its level.
    pub value: f64,
    /// The limit of `level`.
    pub limit: f64,
    /// The latest reading when it happened.
    pub reading_id: Option<i64>,
    pub at: DateTime<FixedOffset>,
    pub alert_id: i64,
    /// The alert's level after it (for `alert.cleared`, the level it cleared from).
    pub level: Level,
    pub message: String,
    /// Of `alert.acknowledged`: who.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub by: Option<String>,
    /// Of `alert.acknowledged`: what they said.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub comment: Option<String>,
}

fn event_id() -> String {
    format!("evt_{}", uuid::Uuid::new_v4().simple())
}

impl AlertEvent {
    /// The event of `transition` of alert `alert_id`, with a new id.
    pub fn new(
        site: &str,
        alert_id: i64,
        reading_id: Option<i64>,
        transition: &Transition,
        at: DateTime<FixedOffset>,
    ) -> Self {
        Self {
            id: event_id(),
            change: transition.change,
            site: site.to_string(),
            kind: transition.kind,
            value: transition.value,
            limit: transition.limit,
            reading_id,
            at,
            alert_id,
            level: transition.level,
            message: transition.message(),
            by: None,
            comment: None,
        }
    }

    /// `alert.acknowledged` or `alert.reminder` of `alert` as it is now, with a new id.
    pub fn about(site: &str, alert: &Alert, change: Change, at: DateTime<FixedOffset>) -> Self {
        let ack = alert
            .acknowledged
            .as_ref()
            .filter(|_| change == Change::Acknowledged);
        let message = match ack {
            Some(ack) => format!(
                "{} {} acknowledged by {}: {}",
                alert.level, alert.kind, ack.by, ack.comment
            ),
            None => format!(
                "{} {} still open since {}, not acknowledged: {}",
                alert.level,
                alert.kind,
                super::time::time_text(&alert.level_since),
                alert.message
            ),
        };
        Self {
            id: event_id(),
            change,
            site: site.to_string(),
            kind: alert.kind,
            value: alert.level_value,
            limit: alert.limit,
            reading_id: alert.level_reading_id,
            at,
            alert_id: alert.id,
            level: alert.level,
            message,
            by: ack.map(|a| a.by.clone()),
            comment: ack.map(|a| a.comment.clone()),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::Phase;

    use Level::{Amber, Red};

    /// The defaults with an amber `ks_high` at 1.15 and an amber tilt at 0.05 m.
    fn limits() -> AlertLimits {
        let mut limits = AlertLimits::default();
        limits.amber.ks_high = Some(1.15);
        limits.amber.tilt = Some(0.05);
        limits
    }

    fn ks(value: f64) -> Measure {
        AlertKind::KsHigh.measure(value, &AlertLimits::default())
    }

    fn changes(open: &[(AlertKind, Level)], m: Measure) -> Vec<(Change, Level)> {
        transitions(open, &[m])
            .iter()
            .map(|t| (t.change, t.level))
            .collect()
    }

    /// The levels a stream of values takes an alert through, from none.
    fn walk(levels: &Levels, values: &[f64]) -> Vec<Option<Level>> {
        let mut at = None;
        values
            .iter()
            .map(|&v| {
                at = levels.level(at, v);
                at
            })
            .collect()
    }

    #[test]
    fn a_value_reaching_the_limit_raises_and_one_below_it_does_not() {
        assert_eq!(changes(&[], ks(1.25)), [(Change::Raised, Red)]);
        assert_eq!(changes(&[], ks(1.2499)), []);
    }

    #[test]
    fn an_open_state_is_not_raised_again_while_it_holds() {
        assert_eq!(changes(&[(AlertKind::KsHigh, Red)], ks(1.4)), []);
    }

    #[test]
    fn ks_high_clears_only_below_the_limit_minus_its_deadband() {
        let open = [(AlertKind::KsHigh, Red)];
        assert_eq!(changes(&open, ks(1.24)), []);
        assert_eq!(changes(&open, ks(1.2301)), []);
        assert_eq!(changes(&open, ks(1.2299)), [(Change::Cleared, Red)]);
    }

    #[test]
    fn tilt_is_left_only_ten_percent_below_each_level() {
        let tilt = |v| AlertKind::Tilt.measure(v, &limits());
        let red = [(AlertKind::Tilt, Red)];
        assert_eq!(changes(&red, tilt(0.0901)), []);
        assert_eq!(changes(&red, tilt(0.0899)), [(Change::Deescalated, Amber)]);
        let amber = [(AlertKind::Tilt, Amber)];
        assert_eq!(changes(&amber, tilt(0.0451)), []);
        assert_eq!(changes(&amber, tilt(0.0449)), [(Change::Cleared, Amber)]);
    }

    #[test]
    fn a_given_deadband_is_in_the_unit_of_its_levels() {
        let mut limits = limits();
        limits.deadband.tilt = Some(0.002);
        let levels = AlertKind::Tilt.levels(&limits);
        assert_eq!(levels.level(Some(Red), 0.0981), Some(Red));
        assert_eq!(levels.level(Some(Red), 0.0979), Some(Amber));
        assert_eq!(levels.level(Some(Amber), 0.0479), None);
    }

    #[test]
    fn a_level_difference_hovering_about_a_level_enters_it_once() {
        // GNSS scatter of ±8 mm about the red 0.10 m, then about the amber 0.05 m.
        let levels = AlertKind::Tilt.levels(&limits());
        let hover_red = [0.095, 0.101, 0.094, 0.108, 0.093, 0.100, 0.092];
        assert_eq!(
            walk(&levels, &hover_red),
            [
                Some(Amber),
                Some(Red),
                Some(Red),
                Some(Red),
                Some(Red),
                Some(Red),
                Some(Red)
            ]
        );
        let hover_amber = [0.049, 0.052, 0.047, 0.051, 0.046, 0.053];
        assert_eq!(walk(&levels, &hover_amber)[1..], [Some(Amber); 5]);
        // Without the deadband this stream would raise and clear three times.
        let raises = |values: &[f64]| {
            let mut open = vec![];
            let mut raised = 0;
            for &v in values {
                let m = AlertKind::Tilt.measure(v, &limits());
                for t in transitions(&open, &[m]) {
                    raised += usize::from(t.change == Change::Raised);
                    open = match t.change {
                        Change::Cleared => vec![],
                        _ => vec![(AlertKind::Tilt, t.level)],
                    };
                }
            }
            raised
        };
        assert_eq!(raises(&hover_amber), 1);
    }

    #[test]
    fn an_alert_goes_up_and_down_the_levels_while_it_is_open() {
        let m = |v| AlertKind::KsHigh.measure(v, &limits());
        assert_eq!(changes(&[], m(1.16)), [(Change::Raised, Amber)]);
        assert_eq!(changes(&[], m(1.30)), [(Change::Raised, Red)]);
        let amber = [(AlertKind::KsHigh, Amber)];
        assert_eq!(changes(&amber, m(1.26)), [(Change::Escalated, Red)]);
        let red = [(AlertKind::KsHigh, Red)];
        assert_eq!(changes(&red, m(1.20)), [(Change::Deescalated, Amber)]);
        // Straight from red to nothing when it falls past both deadbands.
        assert_eq!(changes(&red, m(1.0)), [(Change::Cleared, Red)]);
        let [t] = &transitions(&red, &[m(1.20)])[..] else {
            panic!()
        };
        assert_eq!(t.limit, 1.15);
    }

    #[test]
    fn an_unmeasurable_value_changes_nothing() {
        assert_eq!(changes(&[], ks(f64::NAN)), []);
        assert_eq!(changes(&[(AlertKind::KsHigh, Red)], ks(f64::NAN)), []);
    }

    #[test]
    fn kinds_are_judged_each_on_its_own() {
        let stale = stale_measure(&AlertLimits::default(), 5.0);
        let out = transitions(&[(AlertKind::KsHigh, Red)], &[ks(1.0), stale]);
        assert_eq!(
            out.iter().map(|t| (t.kind, t.change)).collect::<Vec<_>>(),
            [
                (AlertKind::KsHigh, Change::Cleared),
                (AlertKind::Stale, Change::Raised)
            ]
        );
    }

    #[test]
    fn reminders_are_off_at_zero_and_fractions_of_a_minute_count() {
        let mut limits = AlertLimits::default();
        assert_eq!(remind_after(&limits), Some(TimeDelta::minutes(30)));
        limits.remind_after_min = 0.05;
        assert_eq!(remind_after(&limits), Some(TimeDelta::seconds(3)));
        limits.remind_after_min = 0.0;
        assert_eq!(remind_after(&limits), None);
    }

    fn point(t_h: f64, depth_m: f64, ks: f64) -> TrajectoryPoint {
        TrajectoryPoint {
            t_h,
            depth_m,
            tilt_ns_deg: 0.0,
            tilt_ew_deg: 0.0,
            ks,
            excavated_m3: 0.0,
        }
    }

    fn assessment(ks: f64, ns: f64, ew: f64) -> Assessment {
        Assessment {
            ks,
            phase: Phase::General,
            level_diff_ns_m: ns,
            level_diff_ew_m: ew,
            stuck: false,
            excavation_to_breakaway_m3: None,
        }
    }

    #[test]
    fn ks_is_the_largest_of_the_reading_and_the_predicted_shift() {
        let trajectory = [
            point(0.0, 5.0, 1.0),
            point(6.0, 5.2, 1.3),
            point(12.0, 5.3, 1.1),
        ];
        let [ks, ..] = prediction_measures(
            &AlertLimits::default(),
            &assessment(1.0, 0.0, 0.0),
            &trajectory,
            &[],
        );
        assert_eq!(ks.value, 1.3);
    }

    #[test]
    fn tilt_is_the_level_difference_across_the_steepest_diameter() {
        let [_, _, tilt] = prediction_measures(
            &AlertLimits::default(),
            &assessment(1.0, 0.06, -0.08),
            &[point(0.0, 5.0, 1.0)],
            &[],
        );
        assert!((tilt.value - 0.10).abs() < 1e-12);
        assert_eq!(tilt.levels.red, 0.10);
    }

    #[test]
    fn sudden_sinking_takes_the_models_warning_and_else_the_samples() {
        // The default window, 10 min.
        let window_h = 1.0 / 6.0;
        let trajectory = [
            point(0.0, 5.0, 1.0),
            point(window_h, 5.04, 1.0),
            point(2.0 * window_h, 5.07, 1.0),
        ];
        let a = assessment(1.0, 0.0, 0.0);
        let limits = AlertLimits::default();
        let [_, quiet, _] = prediction_measures(&limits, &a, &trajectory, &[]);
        assert!((quiet.value - 0.04).abs() < 1e-12, "{quiet:?}");
        let warning = Warning {
            kind: WarningKind::SuddenSinking,
            t_h: 0.1,
            message: String::new(),
            value: 0.12,
        };
        let [_, sudden, _] = prediction_measures(&limits, &a, &trajectory, &[warning]);
        assert_eq!(sudden.value, 0.12);
        assert_eq!(changes(&[], sudden), [(Change::Raised, Red)]);
    }

    #[test]
    fn kinds_and_changes_are_stored_as_they_are_served() {
        use AlertKind::*;
        for kind in [KsHigh, SuddenSinking, Tilt, Stale] {
            assert_eq!(serde_json::json!(kind.as_ref()), serde_json::json!(kind));
            assert_eq!(kind.as_ref().parse::<AlertKind>(), Ok(kind));
        }
        for level in [Level::Amber, Level::Red] {
            assert_eq!(serde_json::json!(level.as_ref()), serde_json::json!(level));
        }
        for change in [Change::Raised, Change::Deescalated, Change::Reminder] {
            assert_eq!(
                serde_json::json!(change.as_ref()),
                serde_json::json!(change)
            );
            assert_eq!(change.as_ref().parse::<Change>(), Ok(change));
        }
    }
}
