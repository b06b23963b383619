//! Alert states per site and kind (issues 4 and 13): what a reading and its
//! prediction, or the clock, say about each kind, the level (amber, red) that puts
//! each at, which alerts that raises, moves or clears, and the event each sends.

use chrono::{DateTime, FixedOffset, TimeDelta};
use serde::{Deserialize, Serialize};
use utoipa::ToSchema;

use crate::people::UserRef;
use crate::site::SiteId;
use crate::time::hours_since;
use caisson_model::config::{AlertLimits, SiteConfig};
use caisson_model::request::{TrajectoryPoint, Warning, WarningKind};
use caisson_model::{Assessment, SimulationResponse};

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
    /// The depth gained over `alerts.rate_window_h`, per day, reaches
    /// `alerts.sinking_rate_m_per_day`: the caisson runs away.
    SinkingRate,
    /// The larger change of a level difference over `alerts.rate_window_h`, per
    /// day, reaches `alerts.tilt_rate_mm_per_day`.
    TiltRate,
    /// `K_s` below 1 for `alerts.stuck_h` while the volumes grow: the caisson
    /// hangs, building a sudden drop.
    Stuck,
    /// The forecast shift end within `alerts.overshoot_margin_m` of
    /// `caisson.design_depth_m`, or past it. Its value is the depth past the design
    /// depth (negative: short of it), its limit minus the margin.
    Overshoot,
}

impl AlertKind {
    pub const ALL: [AlertKind; 8] = [
        AlertKind::KsHigh,
        AlertKind::SuddenSinking,
        AlertKind::Tilt,
        AlertKind::Stale,
        AlertKind::SinkingRate,
        AlertKind::TiltRate,
        AlertKind::Stuck,
        AlertKind::Overshoot,
    ];

    pub fn unit(self) -> &'static str {
        match self {
            AlertKind::KsHigh => "",
            AlertKind::SuddenSinking | AlertKind::Tilt | AlertKind::Overshoot => " m",
            AlertKind::Stale | AlertKind::Stuck => " h",
            AlertKind::SinkingRate => " m/d",
            AlertKind::TiltRate => " mm/d",
        }
    }

    /// `value` of this kind against the site's levels; `None` when the site has
    /// the kind off.
    pub fn measure(self, value: f64, limits: &AlertLimits) -> Option<Measure> {
        Some(Measure {
            kind: self,
            value,
            levels: self.levels(limits)?,
        })
    }

    /// The site's levels of this kind; `None` when the site has it off.
    pub fn levels(self, limits: &AlertLimits) -> Option<Levels> {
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
            AlertKind::SinkingRate => (
                limits.amber.sinking_rate,
                limits.sinking_rate_m_per_day?,
                limits.deadband.sinking_rate,
            ),
            AlertKind::TiltRate => (
                limits.amber.tilt_rate,
                limits.tilt_rate_mm_per_day?,
                limits.deadband.tilt_rate,
            ),
            AlertKind::Stuck => (limits.amber.stuck, limits.stuck_h?, limits.deadband.stuck),
            AlertKind::Overshoot => {
                // Levels below zero, where a fraction of each would widen upwards:
                // the deadband is a tenth of the (red) margin, in metres.
                let margin = limits.overshoot_margin_m?;
                let band = limits
                    .deadband
                    .overshoot
                    .unwrap_or(margin * DEADBAND_FRACTION);
                (limits.amber.overshoot.map(|m| -m), -margin, Some(band))
            }
        };
        let deadband = match (band, self) {
            (Some(band), _) => Deadband::Absolute(band),
            (None, AlertKind::KsHigh) => Deadband::Absolute(KS_DEADBAND),
            (None, _) => Deadband::Fraction(DEADBAND_FRACTION),
        };
        Some(Levels {
            amber,
            red,
            deadband,
        })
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
            (Change::Raised | Change::Escalated, AlertKind::SinkingRate) => {
                format!("{now}sinking at {value:.2} m/d (limit {limit:.2} m/d)")
            }
            (Change::Raised | Change::Escalated, AlertKind::TiltRate) => format!(
                "{now}a level difference changes by {value:.1} mm/d (limit {limit:.1} mm/d)"
            ),
            (Change::Raised | Change::Escalated, AlertKind::Stuck) => format!(
                "{now}K_s below 1 for {value:.1} h while digging goes on (limit {limit:.1} h): \
                 a sudden drop builds up"
            ),
            (Change::Raised | Change::Escalated, AlertKind::Overshoot) => {
                let margin = -limit;
                if value >= 0.0 {
                    format!(
                        "{now}the shift is forecast to end {value:.2} m past the design depth \
                         (margin {margin:.2} m): dig slowly"
                    )
                } else {
                    let short = -value;
                    format!(
                        "{now}the shift is forecast to end {short:.2} m short of the design \
                         depth (margin {margin:.2} m): dig slowly"
                    )
                }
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
/// `tilt`, in that order.
pub fn prediction_measures(
    limits: &AlertLimits,
    current: &Assessment,
    trajectory: &[TrajectoryPoint],
    warnings: &[Warning],
) -> Vec<Measure> {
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
    .into_iter()
    .flatten()
    .collect()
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
pub fn stale_measure(limits: &AlertLimits, age_h: f64) -> Option<Measure> {
    AlertKind::Stale.measure(age_h, limits)
}

/// Where a reading put the caisson, as the rates compare two readings.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Surveyed {
    pub taken_at_us: i64,
    pub depth_m: f64,
    /// Across the outer diameter, as [`Assessment`]'s (m).
    pub level_diff_ns_m: f64,
    pub level_diff_ew_m: f64,
}

impl Surveyed {
    /// A reading's survey on a caisson of `outer_diameter_m`.
    pub fn of(
        taken_at_us: i64,
        depth_m: f64,
        tilts_deg: (f64, f64),
        outer_diameter_m: f64,
    ) -> Self {
        let across = |deg: f64| outer_diameter_m * deg.to_radians().tan();
        Self {
            taken_at_us,
            depth_m,
            level_diff_ns_m: across(tilts_deg.0),
            level_diff_ew_m: across(tilts_deg.1),
        }
    }
}

/// `K_s` and the volume dug at a reading, as `stuck` looks back at them (`None`
/// where not derived yet).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Dug {
    pub taken_at_us: i64,
    pub ks: Option<f64>,
    pub excavated_m3: Option<f64>,
}

/// What the rates and `stuck` look back at before the latest reading.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Lookback {
    /// The latest reading at or before `alerts.rate_window_h` before the latest;
    /// `None` while the history is shorter: the rates are not measured yet.
    pub rate_from: Option<Surveyed>,
    /// The readings of the [`stuck_window_us`] before the latest, oldest first.
    pub dug: Vec<Dug>,
}

/// How far before the latest reading `stuck` looks (µs): twice its red level,
/// so that its value rides through its deadband; nothing when it is off.
pub fn stuck_window_us(limits: &AlertLimits) -> Option<i64> {
    limits.stuck_h.map(|h| (2.0 * h * 3.6e9) as i64)
}

/// `sinking_rate` (m/d) and `tilt_rate` (mm/d) from `from` to `latest`, each where
/// the site has it on; not measured (NaN, which keeps their state) without a
/// reading as old as the window.
pub fn rate_measures(
    limits: &AlertLimits,
    from: Option<&Surveyed>,
    latest: &Surveyed,
) -> Vec<Measure> {
    let days = from.map_or(0.0, |f| {
        (latest.taken_at_us - f.taken_at_us) as f64 / 86.4e9
    });
    let (sinking, tilt) = match from {
        Some(f) if days > 0.0 => {
            // Either axis may be the one that moves; a caisson righted fast is
            // pushed as hard as one that leans.
            let change = (latest.level_diff_ns_m - f.level_diff_ns_m)
                .abs()
                .max((latest.level_diff_ew_m - f.level_diff_ew_m).abs());
            ((latest.depth_m - f.depth_m) / days, change * 1e3 / days)
        }
        _ => (f64::NAN, f64::NAN),
    };
    [
        AlertKind::SinkingRate.measure(sinking, limits),
        AlertKind::TiltRate.measure(tilt, limits),
    ]
    .into_iter()
    .flatten()
    .collect()
}

/// How long (h) `K_s` has been below 1 up to `latest` while the volume grew: from
/// the first of the readings since the latest one at or above 1 (those not
/// derived are passed over), when the volume at `latest` is above the volume
/// there; 0 otherwise.
pub fn stuck_hours(dug: &[Dug], latest: &Dug) -> f64 {
    let below = |d: &Dug| d.ks.is_some_and(|ks| ks < 1.0);
    if !below(latest) {
        return 0.0;
    }
    let start = dug
        .iter()
        .rev()
        .filter(|d| d.ks.is_some())
        .take_while(|d| below(d))
        .last()
        .unwrap_or(latest);
    let grew = match (start.excavated_m3, latest.excavated_m3) {
        (Some(then), Some(now)) => now > then,
        _ => false,
    };
    if grew {
        (latest.taken_at_us - start.taken_at_us) as f64 / 3.6e9
    } else {
        0.0
    }
}

/// `overshoot` for a forecast shift end at `forecast_depth_m`: the depth past the
/// design depth (negative: short of it).
pub fn overshoot_measure(site: &SiteConfig, forecast_depth_m: f64) -> Option<Measure> {
    AlertKind::Overshoot.measure(forecast_depth_m - site.caisson.design_depth_m, &site.alerts)
}

/// The latest reading as the alerts judge it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Latest {
    pub taken_at: DateTime<FixedOffset>,
    pub surveyed: Surveyed,
    pub dug: Dug,
}

/// The raises and clears a new prediction calls for, every kind evaluated against
/// it, the latest reading it starts from and what the history before it says.
pub fn after_prediction(
    site: &SiteConfig,
    open: &[(AlertKind, Level)],
    current: &Assessment,
    simulation: &SimulationResponse,
    latest: &Latest,
    lookback: &Lookback,
    now: DateTime<FixedOffset>,
) -> Vec<Transition> {
    let limits = &site.alerts;
    let mut measures = prediction_measures(
        limits,
        current,
        &simulation.trajectory,
        &simulation.warnings,
    );
    measures.extend(stale_measure(limits, hours_since(latest.taken_at, now)));
    measures.extend(rate_measures(
        limits,
        lookback.rate_from.as_ref(),
        &latest.surveyed,
    ));
    let stuck = stuck_hours(&lookback.dug, &latest.dug);
    measures.extend(AlertKind::Stuck.measure(stuck, limits));
    measures.extend(overshoot_measure(site, simulation.final_point.depth_m));
    transitions(open, &measures)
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
    /// The token's id (`admin-env` for `CAISSON_WATCH_ADMIN_TOKEN`), or
    /// `user:<name>` for a session.
    pub by: String,
    pub comment: String,
    /// The person who acknowledged it (directly or through a token they own);
    /// `null` for a token of no one.
    pub user: Option<UserRef>,
}

impl Acknowledgement {
    /// Who, as people read it: their name, else `by`.
    pub fn who(&self) -> &str {
        UserRef::who(&self.by, self.user.as_ref())
    }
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
    #[schema(value_type = String)]
    pub site: SiteId,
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
    /// Of `alert.acknowledged`: the person, when a person acted.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub user: Option<UserRef>,
}

fn event_id() -> String {
    format!("evt_{}", uuid::Uuid::new_v4().simple())
}

impl AlertEvent {
    /// The event of `transition` of alert `alert_id`, with a new id.
    pub fn new(
        site: &SiteId,
        alert_id: i64,
        reading_id: Option<i64>,
        transition: &Transition,
        at: DateTime<FixedOffset>,
    ) -> Self {
        Self {
            id: event_id(),
            change: transition.change,
            site: site.clone(),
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
            user: None,
        }
    }

    /// `alert.acknowledged` or `alert.reminder` of `alert` as it is now, with a new id.
    pub fn about(site: &SiteId, alert: &Alert, change: Change, at: DateTime<FixedOffset>) -> Self {
        let ack = alert
            .acknowledged
            .as_ref()
            .filter(|_| change == Change::Acknowledged);
        let message = match ack {
            Some(ack) => format!(
                "{} {} acknowledged by {}: {}",
                alert.level,
                alert.kind,
                ack.who(),
                ack.comment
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
            site: site.clone(),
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
            user: ack.and_then(|a| a.user.clone()),
        }
    }

    /// Of `alert.acknowledged`: who, as people read it (their name, else `by`).
    pub fn acknowledged_by(&self) -> Option<&str> {
        Some(UserRef::who(self.by.as_deref()?, self.user.as_ref()))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use caisson_model::Phase;

    use Level::{Amber, Red};

    /// The defaults with an amber `ks_high` at 1.15 and an amber tilt at 0.05 m.
    fn limits() -> AlertLimits {
        let mut limits = AlertLimits::default();
        limits.amber.ks_high = Some(1.15);
        limits.amber.tilt = Some(0.05);
        limits
    }

    fn ks(value: f64) -> Measure {
        AlertKind::KsHigh
            .measure(value, &AlertLimits::default())
            .unwrap()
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
        let tilt = |v| AlertKind::Tilt.measure(v, &limits()).unwrap();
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
        let levels = AlertKind::Tilt.levels(&limits).unwrap();
        assert_eq!(levels.level(Some(Red), 0.0981), Some(Red));
        assert_eq!(levels.level(Some(Red), 0.0979), Some(Amber));
        assert_eq!(levels.level(Some(Amber), 0.0479), None);
    }

    #[test]
    fn a_level_difference_hovering_about_a_level_enters_it_once() {
        // GNSS scatter of ±8 mm about the red 0.10 m, then about the amber 0.05 m.
        let levels = AlertKind::Tilt.levels(&limits()).unwrap();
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
                let m = AlertKind::Tilt.measure(v, &limits()).unwrap();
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
        let m = |v| AlertKind::KsHigh.measure(v, &limits()).unwrap();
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
        let stale = stale_measure(&AlertLimits::default(), 5.0).unwrap();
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
        let ks = &prediction_measures(
            &AlertLimits::default(),
            &assessment(1.0, 0.0, 0.0),
            &trajectory,
            &[],
        )[0];
        assert_eq!(ks.value, 1.3);
    }

    #[test]
    fn tilt_is_the_level_difference_across_the_steepest_diameter() {
        let tilt = &prediction_measures(
            &AlertLimits::default(),
            &assessment(1.0, 0.06, -0.08),
            &[point(0.0, 5.0, 1.0)],
            &[],
        )[2];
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
        let quiet = &prediction_measures(&limits, &a, &trajectory, &[])[1];
        assert!((quiet.value - 0.04).abs() < 1e-12, "{quiet:?}");
        let warning = Warning {
            kind: WarningKind::SuddenSinking,
            t_h: 0.1,
            message: String::new(),
            value: 0.12,
        };
        let sudden = prediction_measures(&limits, &a, &trajectory, &[warning])[1];
        assert_eq!(sudden.value, 0.12);
        assert_eq!(changes(&[], sudden), [(Change::Raised, Red)]);
    }

    const DAY_US: i64 = 86_400_000_000;

    fn surveyed(day: f64, depth_m: f64, ns_m: f64, ew_m: f64) -> Surveyed {
        Surveyed {
            taken_at_us: (day * DAY_US as f64) as i64,
            depth_m,
            level_diff_ns_m: ns_m,
            level_diff_ew_m: ew_m,
        }
    }

    fn rates() -> AlertLimits {
        let mut limits = AlertLimits {
            sinking_rate_m_per_day: Some(1.0),
            tilt_rate_mm_per_day: Some(20.0),
            ..AlertLimits::default()
        };
        limits.amber.sinking_rate = Some(0.6);
        limits
    }

    #[test]
    fn the_rates_are_per_day_over_the_span_back_to_the_reading_taken_before_the_window() {
        let from = surveyed(0.0, 10.0, 0.010, -0.020);
        // 1.5 days later: 1.2 m deeper, the east-west difference 45 mm larger.
        let latest = surveyed(1.5, 11.2, 0.016, -0.065);
        let [sinking, tilt] = &rate_measures(&rates(), Some(&from), &latest)[..] else {
            panic!()
        };
        assert_eq!(sinking.kind, AlertKind::SinkingRate);
        assert!((sinking.value - 0.8).abs() < 1e-9, "{sinking:?}");
        assert_eq!(changes(&[], *sinking), [(Change::Raised, Amber)]);
        assert!((tilt.value - 30.0).abs() < 1e-9, "{tilt:?}");
        assert_eq!(changes(&[], *tilt), [(Change::Raised, Red)]);
    }

    #[test]
    fn rates_are_off_when_absent_and_unmeasured_without_a_reading_as_old_as_the_window() {
        let latest = surveyed(1.0, 11.0, 0.0, 0.0);
        assert_eq!(rate_measures(&AlertLimits::default(), None, &latest), []);
        let unmeasured = rate_measures(&rates(), None, &latest);
        assert_eq!(unmeasured.len(), 2);
        assert!(unmeasured.iter().all(|m| m.value.is_nan()));
        // Unmeasured keeps an open alert where it is.
        assert_eq!(changes(&[(AlertKind::SinkingRate, Red)], unmeasured[0]), []);
    }

    #[test]
    fn a_rate_is_left_only_ten_percent_below_its_level() {
        let levels = AlertKind::SinkingRate.levels(&rates()).unwrap();
        assert_eq!(levels.level(Some(Red), 0.91), Some(Red));
        assert_eq!(levels.level(Some(Red), 0.89), Some(Amber));
        assert_eq!(levels.level(Some(Amber), 0.55), Some(Amber));
        assert_eq!(levels.level(Some(Amber), 0.53), None);
    }

    fn dug(h: f64, ks: Option<f64>, excavated_m3: f64) -> Dug {
        Dug {
            taken_at_us: (h * 3.6e9) as i64,
            ks,
            excavated_m3: Some(excavated_m3),
        }
    }

    #[test]
    fn stuck_counts_from_the_first_reading_below_one_while_the_volume_grows() {
        let before = [
            dug(0.0, Some(1.02), 100.0),
            dug(2.0, Some(0.97), 120.0),
            dug(4.0, None, 130.0),
            dug(6.0, Some(0.95), 140.0),
        ];
        assert_eq!(stuck_hours(&before, &dug(9.0, Some(0.96), 170.0)), 7.0);
        // Not digging: resting, not hanging.
        assert_eq!(stuck_hours(&before, &dug(9.0, Some(0.96), 120.0)), 0.0);
        // Free again.
        assert_eq!(stuck_hours(&before, &dug(9.0, Some(1.01), 170.0)), 0.0);
        assert_eq!(stuck_hours(&[], &dug(9.0, Some(0.9), 170.0)), 0.0);
    }

    #[test]
    fn overshoot_measures_the_forecast_end_against_the_design_depth_less_its_margins() {
        let mut site: SiteConfig =
            serde_json::from_str(include_str!("../../../cases/sb-pump-station.json"))
                .map(|case: serde_json::Value| serde_json::from_value(case["site"].clone()))
                .unwrap()
                .unwrap();
        assert_eq!(overshoot_measure(&site, 16.8), None);
        // The SB caisson's design depth is 16.9 m.
        site.alerts.overshoot_margin_m = Some(0.3);
        site.alerts.amber.overshoot = Some(1.0);
        let at = |depth| changes(&[], overshoot_measure(&site, depth).unwrap());
        assert_eq!(at(15.8), []);
        assert_eq!(at(16.0), [(Change::Raised, Amber)]);
        assert_eq!(at(16.7), [(Change::Raised, Red)]);
        assert_eq!(at(17.2), [(Change::Raised, Red)]);
        // A tenth of the red margin, 3 cm, keeps red.
        let m = overshoot_measure(&site, 16.58).unwrap();
        assert_eq!(m.levels.level(Some(Red), m.value), Some(Red));
        let m = overshoot_measure(&site, 16.56).unwrap();
        assert_eq!(m.levels.level(Some(Red), m.value), Some(Amber));
        let [t] = &transitions(&[], &[overshoot_measure(&site, 16.7).unwrap()])[..] else {
            panic!()
        };
        assert!(
            t.message().contains("0.20 m short of the design depth"),
            "{}",
            t.message()
        );
    }

    #[test]
    fn kinds_and_changes_are_stored_as_they_are_served() {
        for kind in AlertKind::ALL {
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
