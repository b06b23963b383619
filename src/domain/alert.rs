//! Alert states per site and kind (issue 4): what a reading and its prediction, or
//! the clock, say about each kind, which states that raises or clears, and the
//! event each raise or clear sends.

use chrono::{DateTime, FixedOffset};
use serde::{Deserialize, Serialize};
use utoipa::ToSchema;

use crate::model::Assessment;
use crate::model::config::AlertLimits;
use crate::model::request::{TrajectoryPoint, Warning, WarningKind};

/// `ks_high` clears only below its limit minus this, so a `K_s` hovering at the
/// limit does not raise and clear on every reading.
pub const KS_HYSTERESIS: f64 = 0.02;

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

    /// How far below its limit a value must fall to clear an open state.
    fn hysteresis(self) -> f64 {
        match self {
            AlertKind::KsHigh => KS_HYSTERESIS,
            _ => 0.0,
        }
    }

    fn unit(self) -> &'static str {
        match self {
            AlertKind::KsHigh => "",
            AlertKind::SuddenSinking | AlertKind::Tilt => " m",
            AlertKind::Stale => " h",
        }
    }
}

/// One kind's value now, against its limit; a state holds while `value ≥ limit`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Measure {
    pub kind: AlertKind,
    pub value: f64,
    pub limit: f64,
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
    #[serde(rename = "alert.raised")]
    #[strum(serialize = "alert.raised")]
    Raised,
    #[serde(rename = "alert.cleared")]
    #[strum(serialize = "alert.cleared")]
    Cleared,
}

#[derive(Debug, Clone, PartialEq)]
pub struct Transition {
    pub change: Change,
    pub measure: Measure,
}

impl Transition {
    pub fn message(&self) -> String {
        let Measure { kind, value, limit } = self.measure;
        let unit = kind.unit();
        match (self.change, kind) {
            (Change::Raised, AlertKind::KsHigh) => {
                format!("K_s reaches {value:.3} (limit {limit:.2}): the caisson may drop")
            }
            (Change::Raised, AlertKind::SuddenSinking) => {
                format!("a sudden sinking of {value:.2} m is predicted (limit {limit:.2} m)")
            }
            (Change::Raised, AlertKind::Tilt) => {
                format!("level difference across the diameter {value:.3} m (limit {limit:.2} m)")
            }
            (Change::Raised, AlertKind::Stale) => {
                format!("no reading for {value:.1} h (limit {limit:.1} h)")
            }
            (Change::Cleared, _) => {
                format!("{kind} cleared at {value:.3}{unit} (limit {limit:.2}{unit})")
            }
        }
    }
}

/// The raises and clears that `measures` call for, given the kinds open now.
/// Entering raises, a value not yet below `limit − hysteresis` holds, and a kind
/// not measured (NaN, or absent from `measures`) keeps its state.
pub fn transitions(open: &[AlertKind], measures: &[Measure]) -> Vec<Transition> {
    measures
        .iter()
        .filter_map(|&m| {
            let is_open = open.contains(&m.kind);
            let change = if !is_open && m.value >= m.limit {
                Change::Raised
            } else if is_open && m.value < m.limit - m.kind.hysteresis() {
                Change::Cleared
            } else {
                return None;
            };
            Some(Transition { change, measure: m })
        })
        .collect()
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
        Measure {
            kind: AlertKind::KsHigh,
            value: ks,
            limit: limits.ks_high,
        },
        Measure {
            kind: AlertKind::SuddenSinking,
            value: sudden,
            limit: limits.sudden_sinking_m,
        },
        Measure {
            kind: AlertKind::Tilt,
            value: level_diff,
            limit: limits.max_level_diff_m,
        },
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
    Measure {
        kind: AlertKind::Stale,
        value: age_h,
        limit: limits.stale_after_h,
    }
}

/// One stay of a site in an alert state, from its raise to its clear.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct Alert {
    pub id: i64,
    pub kind: AlertKind,
    pub open: bool,
    pub limit: f64,
    pub raised_at: DateTime<FixedOffset>,
    /// `null` when not finite.
    pub raised_value: f64,
    pub raised_reading_id: Option<i64>,
    pub message: String,
    pub cleared_at: Option<DateTime<FixedOffset>>,
    pub cleared_value: Option<f64>,
    pub cleared_reading_id: Option<i64>,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct Alerts {
    /// Every state the site is in now, oldest first.
    pub open: Vec<Alert>,
    /// The latest cleared ones, newest first.
    pub recent: Vec<Alert>,
}

/// The webhook payload (API.md, "Alert webhooks"), with `alert_id` and `message`
/// added after the fields the contract fixes.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct AlertEvent {
    /// Also the `webhook-id` header, the same on every retry.
    pub id: String,
    #[serde(rename = "type")]
    pub change: Change,
    pub site: String,
    pub kind: AlertKind,
    /// `K_s`, the gain (m), the level difference (m) or the hours since the latest
    /// reading; `null` when not finite.
    pub value: f64,
    pub limit: f64,
    /// The latest reading when it happened.
    pub reading_id: Option<i64>,
    pub at: DateTime<FixedOffset>,
    pub alert_id: i64,
    pub message: String,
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
        let Measure { kind, value, limit } = transition.measure;
        Self {
            id: format!("evt_{}", uuid::Uuid::new_v4().simple()),
            change: transition.change,
            site: site.to_string(),
            kind,
            value,
            limit,
            reading_id,
            at,
            alert_id,
            message: transition.message(),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::Phase;

    fn ks(value: f64) -> Measure {
        Measure {
            kind: AlertKind::KsHigh,
            value,
            limit: 1.25,
        }
    }

    fn changes(open: &[AlertKind], m: Measure) -> Vec<Change> {
        transitions(open, &[m]).iter().map(|t| t.change).collect()
    }

    #[test]
    fn a_value_reaching_the_limit_raises_and_one_below_it_does_not() {
        assert_eq!(changes(&[], ks(1.25)), [Change::Raised]);
        assert_eq!(changes(&[], ks(1.2499)), []);
    }

    #[test]
    fn an_open_state_is_not_raised_again_while_it_holds() {
        assert_eq!(changes(&[AlertKind::KsHigh], ks(1.4)), []);
    }

    #[test]
    fn ks_high_clears_only_below_the_limit_minus_the_hysteresis() {
        let open = [AlertKind::KsHigh];
        assert_eq!(changes(&open, ks(1.24)), []);
        assert_eq!(changes(&open, ks(1.2301)), []);
        assert_eq!(changes(&open, ks(1.2299)), [Change::Cleared]);
    }

    #[test]
    fn other_kinds_clear_as_soon_as_they_fall_below_the_limit() {
        let tilt = |value| Measure {
            kind: AlertKind::Tilt,
            value,
            limit: 0.10,
        };
        assert_eq!(changes(&[AlertKind::Tilt], tilt(0.0999)), [Change::Cleared]);
        assert_eq!(changes(&[AlertKind::Tilt], tilt(0.10)), []);
    }

    #[test]
    fn an_unmeasurable_value_changes_nothing() {
        assert_eq!(changes(&[], ks(f64::NAN)), []);
        assert_eq!(changes(&[AlertKind::KsHigh], ks(f64::NAN)), []);
    }

    #[test]
    fn kinds_are_judged_each_on_its_own() {
        let stale = stale_measure(&AlertLimits::default(), 5.0);
        let out = transitions(&[AlertKind::KsHigh], &[ks(1.0), stale]);
        assert_eq!(
            out.iter()
                .map(|t| (t.measure.kind, t.change))
                .collect::<Vec<_>>(),
            [
                (AlertKind::KsHigh, Change::Cleared),
                (AlertKind::Stale, Change::Raised)
            ]
        );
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
        assert_eq!(tilt.limit, 0.10);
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
        assert_eq!(changes(&[], sudden), [Change::Raised]);
    }

    #[test]
    fn kinds_and_changes_are_stored_as_they_are_served() {
        use AlertKind::*;
        for kind in [KsHigh, SuddenSinking, Tilt, Stale] {
            assert_eq!(serde_json::json!(kind.as_ref()), serde_json::json!(kind));
            assert_eq!(kind.as_ref().parse::<AlertKind>(), Ok(kind));
        }
        for change in [Change::Raised, Change::Cleared] {
            assert_eq!(
                serde_json::json!(change.as_ref()),
                serde_json::json!(change)
            );
            assert_eq!(change.as_ref().parse::<Change>(), Ok(change));
        }
    }
}
