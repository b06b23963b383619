//! The next shift from whatever the readings carry, and the record of how each
//! site's forecasts did (API.md, "Forecasts and their record").
//!
//! **The depth trend.** A feed that measures the caisson and not the grabs gives
//! the model no digging to run, and the default plan then says the caisson stays
//! where it is. Without volumes the next shift is the sinking rate of the recent
//! record carried forward, up to the design depth. The rate is a blend of
//! [`CANDIDATES`]: exponentially weighted mean rates with half-lives from an eighth
//! of a shift to sixteen, the medians of the last five and nine shifts' sinking
//! (which a stop or a sudden drop in one shift does not move) and a Theil–Sen line
//! through the last eight, each weighted by how well it would have forecast the
//! site's own last ten shifts (the inverse of its mean absolute error, the latest
//! shifts counting most, plus a millimetre): a crew that keeps its pace is followed
//! closely, one whose pace changes at random is forecast nearer its mean. Chosen by
//! measured skill (docs/MODEL.md, "Forecasts"): on a real caisson's record and on
//! the model's own streams it beat the last shift repeated, the mean of three
//! shifts, fixed windows, each single candidate, and state-space and stacked
//! forecasts.
//!
//! **The record.** Shifts begin every `shift_hours` from `shift_origin` (the first
//! reading's time when absent). A shift's forecast is the one in force at its
//! start; it is scored once a reading has passed its end, against the depths at its
//! ends interpolated between the readings around them.
//!
//! **The band from the record.** Split-conformal on the site's latest scored shifts:
//! each error scaled by the forecast penetration plus [`BAND_SCALE_FLOOR_M`] (a
//! shift's error grows with how far it sinks), the 10th and 90th percentiles of the
//! scaled errors taken with the finite-sample correction, so few shifts give a wide
//! band.

use chrono::{DateTime, FixedOffset};
use serde::{Deserialize, Serialize};
use utoipa::ToSchema;

use crate::time;
use caisson_model::band::{Band, BandPoint, BandSource, MAX_BAND_POINTS};
use caisson_model::{SimulationResponse, SiteConfig, State, assess, request::TrajectoryPoint};

/// What the forecast of a prediction is from.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize, ToSchema)]
#[serde(rename_all = "snake_case")]
pub enum ForecastSource {
    /// The model with the default plan from the readings' volumes.
    #[default]
    Volumes,
    /// No volumes within `plan_lookback_h`: the depth and tilt history carried on.
    DepthTrend,
    /// The model with a plan that was put.
    Plan,
}

/// How many shifts of the record the depth trend reads.
pub const TREND_SHIFTS: f64 = 20.0;
/// One rate the depth trend blends.
#[derive(Debug, Clone, Copy, PartialEq)]
enum Candidate {
    /// The exponentially weighted mean rate, its half-life in shifts.
    HalfLife(f64),
    /// The median of the last shifts' changes, per hour.
    MedianOfShifts(usize),
    /// The Theil–Sen line through the last shifts' changes, half a step on.
    TheilSenOfShifts(usize),
}

/// The rates blended: half-lives from the last eighth of a shift (a caisson that
/// sinks smoothly keeps its latest pace) to a long-run mean, the medians of five
/// and nine shifts (robust to one shift's stop or drop), and a robust line through
/// eight shifts (a pace that changes steadily).
const CANDIDATES: [Candidate; 9] = [
    Candidate::HalfLife(0.125),
    Candidate::HalfLife(0.5),
    Candidate::HalfLife(1.0),
    Candidate::HalfLife(2.0),
    Candidate::HalfLife(4.0),
    Candidate::HalfLife(16.0),
    Candidate::MedianOfShifts(5),
    Candidate::MedianOfShifts(9),
    Candidate::TheilSenOfShifts(8),
];
/// How many past shifts each candidate is judged on.
const JUDGED_SHIFTS: usize = 10;
/// A judged shift's error counts half as much every this many shifts back: a
/// crew's pace changes, and the candidate that fits it with it.
const JUDGED_HALF_LIFE: f64 = 3.0;
/// Fewer past shifts than this judge nothing: one shift's half-life alone.
const JUDGED_AT_LEAST: usize = 3;
/// Added to each candidate's mean error (m): a perfect record is not infinitely sure.
const ERROR_FLOOR_M: f64 = 0.001;

/// A counted reading as the forecast reads it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Observed {
    pub taken_at_us: i64,
    pub depth_m: f64,
    pub tilt_ns_deg: f64,
    pub tilt_ew_deg: f64,
    /// It was posted with excavated volumes.
    pub has_volumes: bool,
}

/// The rates the recent record shows, per hour.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Trend {
    pub depth_m_per_h: f64,
    pub tilt_ns_deg_per_h: f64,
    pub tilt_ew_deg_per_h: f64,
}

impl Trend {
    /// The rates of `history` (oldest first) for the next `shift_h`: the blend of
    /// [`CANDIDATES`] by each one's record over the last [`JUDGED_SHIFTS`] shifts
    /// of `shift_h` before the latest reading.
    pub fn of(history: &[Observed], shift_h: f64) -> Self {
        let (Some(first), Some(latest)) = (history.first(), history.last()) else {
            return Self::still();
        };
        let shift_us = (shift_h * 3.6e9) as i64;
        let mut errors = [0.0; CANDIDATES.len()];
        let (mut judged, mut weight) = (0, 0.0);
        for k in 1..=JUDGED_SHIFTS as i64 {
            let start = latest.taken_at_us - k * shift_us;
            if start - shift_us < first.taken_at_us {
                break;
            }
            let known = &history[..history.partition_point(|o| o.taken_at_us <= start)];
            let actual = change_along(history, start, start + shift_us).depth_m_per_h;
            let w = 0.5_f64.powf((k - 1) as f64 / JUDGED_HALF_LIFE);
            for (error, candidate) in errors.iter_mut().zip(CANDIDATES) {
                *error +=
                    w * (candidate.rates(known, shift_h).depth_m_per_h - actual).abs() * shift_h;
            }
            judged += 1;
            weight += w;
        }
        if judged < JUDGED_AT_LEAST {
            return Self::weighted(history, shift_h);
        }
        let weights = errors.map(|e| 1.0 / (e / weight + ERROR_FLOOR_M));
        let total: f64 = weights.iter().sum();
        CANDIDATES
            .iter()
            .zip(weights)
            .map(|(candidate, w)| (candidate.rates(history, shift_h), w / total))
            .fold(Self::still(), |sum, (t, w)| Self {
                depth_m_per_h: sum.depth_m_per_h + w * t.depth_m_per_h,
                tilt_ns_deg_per_h: sum.tilt_ns_deg_per_h + w * t.tilt_ns_deg_per_h,
                tilt_ew_deg_per_h: sum.tilt_ew_deg_per_h + w * t.tilt_ew_deg_per_h,
            })
    }

    /// The median of the changes over the last `shifts` shifts of `shift_h` that
    /// `history` (oldest first) covers, per hour; the last shift's weighted rates
    /// where it covers none. A caisson does not rise.
    fn median_of_shifts(history: &[Observed], shifts: usize, shift_h: f64) -> Self {
        Self::of_shifts(history, shifts, shift_h, median)
    }

    /// The Theil–Sen line (the median of the pairwise slopes, the median
    /// intercept) through the changes over the last `shifts` shifts of `shift_h`
    /// that `history` covers, per hour, half a shift past the latest: a steady
    /// change of pace is followed, damped, and no one shift tilts the line. Their
    /// median below three shifts.
    fn theil_sen_of_shifts(history: &[Observed], shifts: usize, shift_h: f64) -> Self {
        Self::of_shifts(history, shifts, shift_h, |rates| {
            let n = rates.len();
            if n < 3 {
                return median(rates);
            }
            let slopes: Vec<f64> = (0..n)
                .flat_map(|i| (i + 1..n).map(move |j| (i, j)))
                .map(|(i, j)| (rates[j] - rates[i]) / (j - i) as f64)
                .collect();
            let slope = median(&slopes);
            let offsets: Vec<f64> = rates
                .iter()
                .enumerate()
                .map(|(i, r)| r - slope * i as f64)
                .collect();
            median(&offsets) + slope * (n as f64 - 0.5)
        })
    }

    /// `fit` of each rate's series over the last `shifts` shifts of `shift_h`
    /// that `history` (oldest first) covers, oldest first; the last shift's
    /// weighted rates where it covers none. A caisson does not rise.
    fn of_shifts(
        history: &[Observed],
        shifts: usize,
        shift_h: f64,
        fit: fn(&[f64]) -> f64,
    ) -> Self {
        let (Some(first), Some(latest)) = (history.first(), history.last()) else {
            return Self::still();
        };
        let shift_us = (shift_h * 3.6e9) as i64;
        let mut changes: Vec<Self> = (0..shifts as i64)
            .map(|i| latest.taken_at_us - i * shift_us)
            .take_while(|end| end - shift_us >= first.taken_at_us)
            .map(|end| change_along(history, end - shift_us, end))
            .collect();
        if changes.is_empty() {
            return Self::weighted(history, shift_h);
        }
        changes.reverse();
        let along = |pick: fn(&Self) -> f64| fit(&changes.iter().map(pick).collect::<Vec<_>>());
        Self {
            depth_m_per_h: along(|c| c.depth_m_per_h).max(0.0),
            tilt_ns_deg_per_h: along(|c| c.tilt_ns_deg_per_h),
            tilt_ew_deg_per_h: along(|c| c.tilt_ew_deg_per_h),
        }
    }

    /// The weighted mean rates of `history` (oldest first), each interval weighted
    /// by `0.5^(age / half_life_h)` of its end's age before the latest reading. A
    /// caisson does not rise: a net upward rate (survey noise) is no sinking.
    fn weighted(history: &[Observed], half_life_h: f64) -> Self {
        let Some(latest) = history.last() else {
            return Self::still();
        };
        let (mut dt, mut dz, mut dn, mut de) = (0.0, 0.0, 0.0, 0.0);
        for pair in history.windows(2) {
            let (a, b) = (pair[0], pair[1]);
            let hours = (b.taken_at_us - a.taken_at_us) as f64 / 3.6e9;
            let age_h = (latest.taken_at_us - b.taken_at_us) as f64 / 3.6e9;
            let w = 0.5_f64.powf(age_h / half_life_h);
            dt += w * hours;
            dz += w * (b.depth_m - a.depth_m);
            dn += w * (b.tilt_ns_deg - a.tilt_ns_deg);
            de += w * (b.tilt_ew_deg - a.tilt_ew_deg);
        }
        if dt <= 0.0 {
            return Self::still();
        }
        Self {
            depth_m_per_h: (dz / dt).max(0.0),
            tilt_ns_deg_per_h: dn / dt,
            tilt_ew_deg_per_h: de / dt,
        }
    }

    fn still() -> Self {
        Self {
            depth_m_per_h: 0.0,
            tilt_ns_deg_per_h: 0.0,
            tilt_ew_deg_per_h: 0.0,
        }
    }
}

impl Candidate {
    fn rates(self, history: &[Observed], shift_h: f64) -> Trend {
        match self {
            Self::HalfLife(shifts) => Trend::weighted(history, shifts * shift_h),
            Self::MedianOfShifts(shifts) => Trend::median_of_shifts(history, shifts, shift_h),
            Self::TheilSenOfShifts(shifts) => Trend::theil_sen_of_shifts(history, shifts, shift_h),
        }
    }
}

/// The median of `values` (not empty).
fn median(values: &[f64]) -> f64 {
    let mut values = values.to_vec();
    values.sort_by(f64::total_cmp);
    let n = values.len();
    (values[(n - 1) / 2] + values[n / 2]) / 2.0
}

/// The change along `history` (oldest first, not empty) from `from_us` to `to_us`,
/// per hour: each end interpolated between the readings around it, the nearest
/// one's outside them.
fn change_along(history: &[Observed], from_us: i64, to_us: i64) -> Trend {
    let along = |at_us: i64, pick: fn(&Observed) -> f64| {
        let i = history.partition_point(|o| o.taken_at_us <= at_us);
        match (i.checked_sub(1).map(|j| &history[j]), history.get(i)) {
            (Some(a), Some(b)) => depth_at(
                Some((a.taken_at_us, pick(a))),
                Some((b.taken_at_us, pick(b))),
                at_us,
                i64::MAX,
            )
            .unwrap_or(pick(a)),
            (Some(a), None) => pick(a),
            (None, b) => b.map_or(0.0, pick),
        }
    };
    let hours = (to_us - from_us) as f64 / 3.6e9;
    let per_h = |pick: fn(&Observed) -> f64| (along(to_us, pick) - along(from_us, pick)) / hours;
    Trend {
        depth_m_per_h: per_h(|o| o.depth_m),
        tilt_ns_deg_per_h: per_h(|o| o.tilt_ns_deg),
        tilt_ew_deg_per_h: per_h(|o| o.tilt_ew_deg),
    }
}

/// The shift from `state` with `trend` carried on, sampled every `interval_min`
/// like a simulation: the depth up to the design depth (never past it, nor back
/// from a caisson already past it), `K_s` as the model assesses each sample's
/// state, the volumes as they stand.
pub fn trend_simulation(
    site: &SiteConfig,
    state: &State,
    trend: &Trend,
    interval_min: f64,
) -> SimulationResponse {
    let horizon_h = site.shift_hours;
    let step_h = interval_min / 60.0;
    let stop_m = site.caisson.design_depth_m.max(state.depth_m);
    let excavated: f64 = state.excavated_m3.values().sum();
    let steps = (horizon_h / step_h).ceil() as usize;
    let trajectory = (0..=steps)
        .map(|k| {
            let t_h = (k as f64 * step_h).min(horizon_h);
            let at = State {
                depth_m: (state.depth_m + trend.depth_m_per_h * t_h).min(stop_m),
                tilt_ns_deg: state.tilt_ns_deg + trend.tilt_ns_deg_per_h * t_h,
                tilt_ew_deg: state.tilt_ew_deg + trend.tilt_ew_deg_per_h * t_h,
                excavated_m3: state.excavated_m3.clone(),
            };
            TrajectoryPoint {
                t_h,
                depth_m: at.depth_m,
                tilt_ns_deg: at.tilt_ns_deg,
                tilt_ew_deg: at.tilt_ew_deg,
                ks: assess(site, &at).ks,
                excavated_m3: excavated,
            }
        })
        .collect::<Vec<_>>();
    SimulationResponse {
        final_point: *trajectory.last().expect("a shift has its start"),
        trajectory,
        slips: Vec::new(),
        warnings: Vec::new(),
    }
}

/// The site's shifts: every `length_us` from `origin_us`, before it too.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Shifts {
    pub origin_us: i64,
    pub length_us: i64,
}

impl Shifts {
    /// `shift_origin`, else the first reading's time (`first_us`).
    pub fn of(site: &SiteConfig, first_us: i64) -> Self {
        Self {
            origin_us: site.shift_origin.map_or(first_us, |o| o.timestamp_micros()),
            length_us: ((site.shift_hours * 3.6e9).round() as i64).max(1),
        }
    }

    /// The ends of shifts after `after_us` up to `to_us`, oldest first, that a
    /// reading may lie within `reach_us` of (the others cannot be scored): those
    /// near either end of a gap in the readings.
    pub fn ends_near(&self, after_us: i64, to_us: i64, reach_us: i64) -> Vec<i64> {
        let k_of = |t: i64| (t - self.origin_us).div_euclid(self.length_us);
        let end = |k: i64| self.origin_us + k * self.length_us;
        let (first, last) = (k_of(after_us) + 1, k_of(to_us));
        let early_last = k_of(after_us.saturating_add(reach_us)).min(last);
        let late_first = (k_of(to_us.saturating_sub(reach_us)) + 1).max(early_last + 1);
        (first..=early_last)
            .chain(late_first.max(first)..=last)
            .map(end)
            .collect()
    }
}

/// The depth at `at_us`, interpolated between the readings around it (`before` at
/// or before it, `after` at or after it: `(taken_at_us, depth_m)`); `None` where
/// one side has no reading or neither lies within `reach_us` of it.
pub fn depth_at(
    before: Option<(i64, f64)>,
    after: Option<(i64, f64)>,
    at_us: i64,
    reach_us: i64,
) -> Option<f64> {
    let ((t0, d0), (t1, d1)) = (before?, after?);
    if at_us - t0 > reach_us && t1 - at_us > reach_us {
        return None;
    }
    if t1 == t0 {
        return Some(d0);
    }
    Some(d0 + (d1 - d0) * (at_us - t0) as f64 / (t1 - t0) as f64)
}

/// What a prediction forecast for the shift after its reading, as penetrations
/// below the reading's depth (m, positive down).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Issued {
    pub predicted_m: f64,
    pub p10_m: Option<f64>,
    pub p90_m: Option<f64>,
}

impl Issued {
    pub fn of(state: &State, simulation: &SimulationResponse, band: Option<&Band>) -> Self {
        Self {
            predicted_m: simulation.final_point.depth_m - state.depth_m,
            p10_m: band.map(|b| b.p10_m - state.depth_m),
            p90_m: band.map(|b| b.p90_m - state.depth_m),
        }
    }
}

/// A shift whose outcome is known, with its forecast and "the same as last shift".
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct ScoredShift {
    pub start: DateTime<FixedOffset>,
    pub end: DateTime<FixedOffset>,
    /// The penetration forecast in force at the shift's start (m, positive down).
    pub predicted_m: f64,
    /// The penetration the readings show, between depths interpolated at its ends.
    pub actual_m: f64,
    /// The penetration of the shift before it.
    pub persistence_m: f64,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub p10_m: Option<f64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub p90_m: Option<f64>,
}

impl ScoredShift {
    /// Scores the shift from `start_us` to `end_us`: the forecast in force at its
    /// start and the depths at its start, its end and the start of the shift
    /// before; `None` where any of them is unknown.
    pub fn score(
        start_us: i64,
        end_us: i64,
        forecast: Option<Issued>,
        depths: [Option<f64>; 3],
    ) -> Option<Self> {
        let forecast = forecast?;
        let [before, start, end] = depths;
        let (before, start, end) = (before?, start?, end?);
        Some(Self {
            start: time::from_micros(start_us),
            end: time::from_micros(end_us),
            predicted_m: forecast.predicted_m,
            actual_m: end - start,
            persistence_m: start - before,
            p10_m: forecast.p10_m,
            p90_m: forecast.p90_m,
        })
    }

    fn within_band(&self) -> Option<bool> {
        Some((self.p10_m?..=self.p90_m?).contains(&self.actual_m))
    }
}

/// How the forecasts of some of the latest scored shifts did.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct SkillWindow {
    /// The latest this many scored shifts; `null`: every scored shift.
    pub last: Option<u32>,
    pub scored: u32,
    pub mae_m: Option<f64>,
    /// The mean of forecast − actual: above 0, the forecasts were too deep.
    pub bias_m: Option<f64>,
    pub rmse_m: Option<f64>,
    /// The mean absolute error of "the same as last shift".
    pub persistence_mae_m: Option<f64>,
    /// 1 − `mae_m` / `persistence_mae_m`: above 0, better than the last shift repeated.
    pub skill: Option<f64>,
    /// Shifts whose forecast had a band.
    pub banded: u32,
    /// The share of the banded shifts whose outcome lay within p10–p90.
    pub band_coverage: Option<f64>,
}

/// The windows of API.md: the latest 10, the latest 30, and every scored shift.
pub const WINDOWS: [Option<u32>; 3] = [Some(10), Some(30), None];

impl SkillWindow {
    /// The window of the latest `last` of `newest_first`.
    pub fn of(newest_first: &[ScoredShift], last: Option<u32>) -> Self {
        let n = last.map_or(newest_first.len(), |l| (l as usize).min(newest_first.len()));
        let shifts = &newest_first[..n];
        let mean = |f: &dyn Fn(&ScoredShift) -> f64| {
            (n > 0).then(|| shifts.iter().map(f).sum::<f64>() / n as f64)
        };
        let mae = mean(&|s| (s.predicted_m - s.actual_m).abs());
        let persistence = mean(&|s| (s.persistence_m - s.actual_m).abs());
        let inside: Vec<bool> = shifts.iter().filter_map(ScoredShift::within_band).collect();
        Self {
            last,
            scored: n as u32,
            mae_m: mae,
            bias_m: mean(&|s| s.predicted_m - s.actual_m),
            rmse_m: mean(&|s| (s.predicted_m - s.actual_m).powi(2)).map(f64::sqrt),
            persistence_mae_m: persistence,
            skill: mae
                .zip(persistence)
                .filter(|(_, p)| *p > 0.0)
                .map(|(m, p)| 1.0 - m / p),
            banded: inside.len() as u32,
            band_coverage: (!inside.is_empty())
                .then(|| inside.iter().filter(|i| **i).count() as f64 / inside.len() as f64),
        }
    }
}

/// The record of a site's forecasts, as `GET …/forecast-skill` answers it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct ForecastSkill {
    pub shift_hours: f64,
    /// The latest 10, the latest 30, every scored shift.
    pub windows: Vec<SkillWindow>,
    /// The scored shifts, newest first, at most [`SHIFTS_SHOWN`].
    pub shifts: Vec<ScoredShift>,
}

/// The most scored shifts the record lists.
pub const SHIFTS_SHOWN: usize = 100;

impl ForecastSkill {
    /// From every scored shift, newest first.
    pub fn of(shift_hours: f64, mut newest_first: Vec<ScoredShift>) -> Self {
        let windows = WINDOWS
            .iter()
            .map(|last| SkillWindow::of(&newest_first, *last))
            .collect();
        newest_first.truncate(SHIFTS_SHOWN);
        Self {
            shift_hours,
            windows,
            shifts: newest_first,
        }
    }
}

/// A band from the record is given from this many scored shifts on.
pub const RECORD_BAND_FROM: usize = 10;
/// The latest this many scored shifts make a band from the record.
pub const RECORD_BAND_SHIFTS: usize = 30;
/// Added to the forecast penetration to scale its errors (m): a shift that is
/// forecast to stand still is still off by the surveys' scatter and a start.
pub const BAND_SCALE_FLOOR_M: f64 = 0.03;

/// The band of `central` (a forecast from `state`) from the errors of the latest
/// scored shifts (`newest_first`), or `None` before [`RECORD_BAND_FROM`] of them.
/// Its `p_ks_high` is whether the forecast's own `K_s` reaches the limit: the record
/// scores depths, not `K_s`.
pub fn record_band(
    site: &SiteConfig,
    state: &State,
    central: &SimulationResponse,
    newest_first: &[ScoredShift],
) -> Option<Band> {
    let recent = &newest_first[..newest_first.len().min(RECORD_BAND_SHIFTS)];
    let n = recent.len();
    if n < RECORD_BAND_FROM {
        return None;
    }
    let scale = |predicted_m: f64| predicted_m.max(0.0) + BAND_SCALE_FLOOR_M;
    let mut scaled: Vec<f64> = recent
        .iter()
        .map(|s| (s.actual_m - s.predicted_m) / scale(s.predicted_m))
        .collect();
    if scaled.iter().any(|e| !e.is_finite()) {
        return None;
    }
    scaled.sort_by(f64::total_cmp);
    // Split-conformal: the ⌈(n + 1)·0.9⌉-th of n from each side.
    let k = (((n + 1) as f64 * 0.9).ceil() as usize).min(n);
    let (lo, hi) = (scaled[n - k], scaled[k - 1]);
    let penetration = central.final_point.depth_m - state.depth_m;
    let width = scale(penetration);
    let shift_h = site.shift_hours;
    let points = &central.trajectory;
    let stride = points.len().div_ceil(MAX_BAND_POINTS - 1).max(1);
    let over_shift = points
        .iter()
        .enumerate()
        .filter(|(i, _)| i % stride == 0 || *i == points.len() - 1)
        .map(|(_, p)| {
            let part = if shift_h > 0.0 { p.t_h / shift_h } else { 1.0 };
            BandPoint {
                t_h: p.t_h,
                p10_m: p.depth_m + lo * width * part,
                p90_m: p.depth_m + hi * width * part,
            }
        })
        .collect::<Vec<_>>();
    let end = central.final_point.depth_m;
    let (p10, p90) = (end + lo * width, end + hi * width);
    let ks_max = points
        .iter()
        .map(|p| p.ks)
        .fold(f64::NEG_INFINITY, f64::max);
    Some(Band {
        p10_m: p10,
        p50_m: end.clamp(p10, p90),
        p90_m: p90,
        p_ks_high: if ks_max >= site.alerts.ks_high {
            1.0
        } else {
            0.0
        },
        over_shift,
        source: BandSource::Record,
        scored_shifts: Some(n as u32),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    const HOUR: i64 = 3_600_000_000;

    fn site() -> SiteConfig {
        let case: serde_json::Value =
            serde_json::from_str(include_str!("../../../cases/sb-pump-station.json")).unwrap();
        serde_json::from_value(case["site"].clone()).unwrap()
    }

    fn observed(hour: f64, depth_m: f64) -> Observed {
        Observed {
            taken_at_us: (hour * HOUR as f64) as i64,
            depth_m,
            tilt_ns_deg: 0.0,
            tilt_ew_deg: 0.0,
            has_volumes: false,
        }
    }

    fn shift(predicted_m: f64, actual_m: f64, band: Option<(f64, f64)>) -> ScoredShift {
        ScoredShift {
            start: time::from_micros(0),
            end: time::from_micros(8 * HOUR),
            predicted_m,
            actual_m,
            persistence_m: 0.1,
            p10_m: band.map(|b| b.0),
            p90_m: band.map(|b| b.1),
        }
    }

    #[test]
    fn a_steady_sinking_is_its_own_trend_whatever_the_weights() {
        let history: Vec<_> = (0..=48)
            .map(|h| observed(h as f64, 5.0 + 0.02 * h as f64))
            .collect();
        let trend = Trend::of(&history, 8.0);
        assert!((trend.depth_m_per_h - 0.02).abs() < 1e-12, "{trend:?}");
        let one = Trend::weighted(&history, 8.0);
        assert!((one.depth_m_per_h - 0.02).abs() < 1e-12, "{one:?}");
    }

    #[test]
    fn the_latest_shift_weighs_most_in_the_trend() {
        // 0.01 m/h for a day, then 0.03 m/h for the last 8 h.
        let mut history: Vec<_> = (0..=24)
            .map(|h| observed(h as f64, 5.0 + 0.01 * h as f64))
            .collect();
        history.extend((25..=32).map(|h| observed(h as f64, 5.24 + 0.03 * (h - 24) as f64)));
        let rate = Trend::weighted(&history, 8.0).depth_m_per_h;
        assert!(rate > 0.02 && rate < 0.03, "{rate}");
    }

    #[test]
    fn survey_noise_that_rises_is_no_sinking() {
        let history = [observed(0.0, 5.0), observed(1.0, 4.99)];
        assert_eq!(Trend::of(&history, 8.0).depth_m_per_h, 0.0);
    }

    /// Hourly readings over shifts of 8 h, each dug at its pace (m/h).
    fn dug_at(paces: &[f64]) -> Vec<Observed> {
        let mut depth = 5.0;
        let mut history = vec![observed(0.0, depth)];
        for h in 1..=8 * paces.len() {
            depth += paces[(h - 1) / 8];
            history.push(observed(h as f64, depth));
        }
        history
    }

    #[test]
    fn a_pace_that_grows_is_followed_and_one_that_swings_is_forecast_nearer_its_mean() {
        let growing: Vec<f64> = (0..12).map(|k| 0.005 + 0.002 * k as f64).collect();
        let swinging: Vec<f64> = (0..12)
            .map(|k| if k % 2 == 0 { 0.01 } else { 0.03 })
            .collect();
        let grows = Trend::of(&dug_at(&growing), 8.0).depth_m_per_h;
        let swings = Trend::of(&dug_at(&swinging), 8.0).depth_m_per_h;
        // The last shift went at 0.027 and 0.03 m/h; the means are 0.016 and 0.02.
        assert!(grows > 0.022, "{grows}");
        assert!((0.015..0.025).contains(&swings), "{swings}");
    }

    #[test]
    fn a_shift_that_stopped_does_not_move_the_median_of_five() {
        let paces = [0.02, 0.02, 0.0, 0.02, 0.02];
        let median = Trend::median_of_shifts(&dug_at(&paces), 5, 8.0);
        assert!((median.depth_m_per_h - 0.02).abs() < 1e-12, "{median:?}");
        // Fewer shifts than five: the median of those there are.
        let two = Trend::median_of_shifts(&dug_at(&[0.01, 0.03]), 5, 8.0);
        assert!((two.depth_m_per_h - 0.02).abs() < 1e-12, "{two:?}");
    }

    #[test]
    fn a_robust_line_follows_a_steady_change_of_pace_whatever_one_shift_did() {
        let mut paces: Vec<f64> = (0..8).map(|k| 0.005 + 0.002 * k as f64).collect();
        let line = Trend::theil_sen_of_shifts(&dug_at(&paces), 8, 8.0);
        // Half a shift past the last: 0.019 + 0.001.
        assert!((line.depth_m_per_h - 0.02).abs() < 1e-12, "{line:?}");
        paces[5] = 0.0;
        let stopped = Trend::theil_sen_of_shifts(&dug_at(&paces), 8, 8.0);
        assert!((stopped.depth_m_per_h - 0.02).abs() < 0.002, "{stopped:?}");
        // Two shifts: their median.
        let two = Trend::theil_sen_of_shifts(&dug_at(&[0.01, 0.03]), 8, 8.0);
        assert!((two.depth_m_per_h - 0.02).abs() < 1e-12, "{two:?}");
    }

    #[test]
    fn the_trend_stops_at_the_design_depth() {
        let site = site();
        let state = State {
            depth_m: site.caisson.design_depth_m - 0.05,
            tilt_ns_deg: 0.0,
            tilt_ew_deg: 0.0,
            excavated_m3: Default::default(),
        };
        let trend = Trend {
            depth_m_per_h: 0.1,
            tilt_ns_deg_per_h: 0.0,
            tilt_ew_deg_per_h: 0.0,
        };
        let sim = trend_simulation(&site, &state, &trend, 10.0);
        assert_eq!(sim.final_point.depth_m, site.caisson.design_depth_m);
        assert_eq!(sim.final_point.t_h, site.shift_hours);
        assert_eq!(sim.trajectory[1].depth_m, state.depth_m + 0.1 / 6.0);
    }

    #[test]
    fn shift_ends_are_counted_from_the_origin_and_only_near_readings() {
        let shifts = Shifts {
            origin_us: 2 * HOUR,
            length_us: 8 * HOUR,
        };
        assert_eq!(
            shifts.ends_near(0, 30 * HOUR, i64::MAX / 4),
            vec![2 * HOUR, 10 * HOUR, 18 * HOUR, 26 * HOUR]
        );
        assert_eq!(
            shifts.ends_near(10 * HOUR, 18 * HOUR, i64::MAX / 4),
            vec![18 * HOUR]
        );
        // A gap of ten days: only the ends within 9 h of either side.
        assert_eq!(
            shifts.ends_near(0, 240 * HOUR, 9 * HOUR),
            vec![2 * HOUR, 234 * HOUR]
        );
    }

    #[test]
    fn a_depth_is_interpolated_only_near_a_reading() {
        let (b, a) = (Some((0, 5.0)), Some((4 * HOUR, 5.4)));
        assert_eq!(depth_at(b, a, HOUR, 2 * HOUR), Some(5.1));
        assert_eq!(depth_at(b, a, 2 * HOUR, HOUR), None);
        assert_eq!(depth_at(None, a, HOUR, 2 * HOUR), None);
        assert_eq!(depth_at(a, a, 4 * HOUR, 0), Some(5.4));
    }

    #[test]
    fn a_window_scores_against_persistence_and_counts_the_band() {
        let shifts = [
            shift(0.10, 0.12, Some((0.05, 0.15))),
            shift(0.10, 0.06, Some((0.08, 0.12))),
            shift(0.10, 0.10, None),
        ];
        let w = SkillWindow::of(&shifts, Some(10));
        assert_eq!(w.scored, 3);
        assert!((w.mae_m.unwrap() - 0.02).abs() < 1e-12);
        assert!((w.bias_m.unwrap() - 0.02 / 3.0).abs() < 1e-12);
        assert!((w.persistence_mae_m.unwrap() - 0.02).abs() < 1e-12);
        assert!(w.skill.unwrap().abs() < 1e-12);
        assert_eq!((w.banded, w.band_coverage), (2, Some(0.5)));
        let first = SkillWindow::of(&shifts, Some(1));
        assert_eq!(first.scored, 1);
        let none = SkillWindow::of(&[], None);
        assert_eq!(
            (none.scored, none.mae_m, none.skill, none.band_coverage),
            (0, None, None, None)
        );
    }

    #[test]
    fn a_band_from_the_record_comes_with_the_tenth_shift_and_is_wide_while_few() {
        let site = site();
        let state = State {
            depth_m: 8.0,
            tilt_ns_deg: 0.0,
            tilt_ew_deg: 0.0,
            excavated_m3: Default::default(),
        };
        let trend = Trend {
            depth_m_per_h: 0.01,
            tilt_ns_deg_per_h: 0.0,
            tilt_ew_deg_per_h: 0.0,
        };
        let central = trend_simulation(&site, &state, &trend, 10.0);
        let errors = [
            -0.05, 0.04, -0.02, 0.01, 0.03, -0.01, 0.02, -0.04, 0.0, 0.05, 0.015,
        ];
        let record: Vec<_> = errors.iter().map(|e| shift(0.1, 0.1 + e, None)).collect();
        assert_eq!(record_band(&site, &state, &central, &record[..9]), None);
        let band = record_band(&site, &state, &central, &record[..10]).unwrap();
        // Ten shifts: the band reaches the widest errors seen.
        let width = 0.01 * site.shift_hours + BAND_SCALE_FLOOR_M;
        let end = central.final_point.depth_m;
        assert!(
            (band.p10_m - (end - 0.05 / 0.13 * width)).abs() < 1e-9,
            "{band:?}"
        );
        assert!(
            (band.p90_m - (end + 0.05 / 0.13 * width)).abs() < 1e-9,
            "{band:?}"
        );
        assert_eq!(band.source, BandSource::Record);
        assert_eq!(band.scored_shifts, Some(10));
        assert_eq!(band.over_shift.last().unwrap().p90_m, band.p90_m);
        assert!(band.p10_m <= band.p50_m && band.p50_m <= band.p90_m);
    }
}
