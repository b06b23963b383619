//! Site configuration, as shared/spec/API.md ("Site config") writes it.
//!
//! Field names and defaults are the contract; `validate` checks the rules
//! (contiguous layers, positive sizes, angle ranges) that serde cannot.

use std::collections::BTreeMap;

use serde::{Deserialize, Serialize};

/// A whole site: the caisson, its soil and its chambers.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[serde(deny_unknown_fields)]
pub struct SiteConfig {
    pub name: String,
    pub caisson: Caisson,
    pub soil: Soil,
    #[serde(default)]
    pub coefficients: Coefficients,
    pub chambers: Vec<Chamber>,
    #[serde(default)]
    pub alerts: AlertLimits,
    #[serde(default = "default_shift_hours")]
    pub shift_hours: f64,
    #[serde(default = "default_plan_lookback_h")]
    pub plan_lookback_h: f64,
    /// When the first shift began; shifts follow every `shift_hours` (before it
    /// too). The site's first reading when absent.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub shift_origin: Option<chrono::DateTime<chrono::FixedOffset>>,
    /// Planned sinking rate (m/day): each shift's excavation advice aims this far
    /// deeper, up to the design depth.
    #[serde(default = "default_planned_rate")]
    pub planned_rate_m_per_day: f64,
    /// Re-fit `blade_factor` and `friction_factor` after every this many readings.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub recalibrate_every_readings: Option<u32>,
    /// How the site's automated feeds are read.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub feeds: Option<Feeds>,
}

/// How a site's automated feeds are read (API.md, "Feeds").
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[serde(deny_unknown_fields)]
pub struct Feeds {
    /// The columns of the Campbell Scientific TOA5 files dropped for the site.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub toa5: Option<Toa5Mapping>,
}

/// Which column of a TOA5 file (by its name in the file's second line) holds
/// each value of a reading; a tilt without a column is 0.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[serde(deny_unknown_fields)]
pub struct Toa5Mapping {
    /// The logger's time, `YYYY-MM-DD hh:mm:ss[.f]`, at `utc_offset`.
    pub taken_at: String,
    pub depth_m: String,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub tilt_ns_deg: Option<String>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub tilt_ew_deg: Option<String>,
    /// Chamber id to column.
    #[serde(default)]
    pub chambers: BTreeMap<String, String>,
    /// The logger clock's offset from UTC, `+08:00` (default `+00:00`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub utc_offset: Option<String>,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[serde(deny_unknown_fields)]
pub struct Caisson {
    /// `G`, including any added ballast (kN).
    pub weight_kn: f64,
    /// `H` (m).
    pub height_m: f64,
    /// `d1` (m).
    pub outer_diameter_m: f64,
    /// `d2` (m).
    pub inner_diameter_m: f64,
    /// `b`, the blade tread (m).
    pub blade_width_m: f64,
    /// `η` (degrees).
    pub blade_angle_deg: f64,
    pub design_depth_m: f64,
    /// `U1`; π·d1 when absent.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub outer_perimeter_m: Option<f64>,
    /// `A_wall`; π(d1² − d2²)/4 when absent.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub wall_plan_area_m2: Option<f64>,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[serde(rename_all = "snake_case")]
pub enum Excavation {
    #[default]
    Drained,
    Undrained,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[serde(deny_unknown_fields)]
pub struct Soil {
    pub layers: Vec<Layer>,
    /// `δ` (degrees).
    pub wall_friction_angle_deg: f64,
    /// `z_r` (m).
    #[serde(default = "default_ramp")]
    pub friction_ramp_depth_m: f64,
    /// `e0` (m).
    #[serde(default)]
    pub initial_inner_soil_depth_m: f64,
    /// `z_out` (m).
    #[serde(default)]
    pub outer_soil_depth_m: f64,
    #[serde(default)]
    pub excavation: Excavation,
    /// `z_w` (m).
    #[serde(default)]
    pub groundwater_depth_m: f64,
    /// `γ_w` (kN/m³).
    #[serde(default = "default_water")]
    pub water_unit_weight_kn_m3: f64,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[serde(deny_unknown_fields)]
pub struct Layer {
    pub id: String,
    #[serde(default)]
    pub name: String,
    pub top_m: f64,
    /// `None` only for the last, unbounded layer.
    pub bottom_m: Option<f64>,
    pub unit_weight_kn_m3: f64,
    pub friction_angle_deg: f64,
    pub cohesion_kpa: f64,
    pub skin_friction_kpa: f64,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[serde(deny_unknown_fields)]
pub struct Coefficients {
    #[serde(default = "one")]
    pub k_m: f64,
    #[serde(default = "one")]
    pub k_mp: f64,
    #[serde(default = "default_gravity")]
    pub gravity_m_s2: f64,
    /// `λt` (1/s).
    #[serde(default = "default_sinking_damping")]
    pub sinking_damping_per_s: f64,
    /// `λr` (1/s).
    #[serde(default = "default_tilt_damping")]
    pub tilt_damping_per_s: f64,
    /// Back-analysis factor on `K_m·K_mp` (1 until a calibration sets it).
    #[serde(default = "one")]
    pub blade_factor: f64,
    /// Back-analysis factor on every layer's skin friction (1 until calibrated).
    #[serde(default = "one")]
    pub friction_factor: f64,
}

impl Default for Coefficients {
    fn default() -> Self {
        Self {
            k_m: 1.0,
            k_mp: 1.0,
            gravity_m_s2: default_gravity(),
            sinking_damping_per_s: default_sinking_damping(),
            tilt_damping_per_s: default_tilt_damping(),
            blade_factor: 1.0,
            friction_factor: 1.0,
        }
    }
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[serde(deny_unknown_fields)]
pub struct Chamber {
    pub id: String,
    /// `A_i` (m²).
    pub plan_area_m2: f64,
    /// `U_i`, the outer-wall blade bordering the chamber; 0 for an interior one (m).
    pub blade_length_m: f64,
    /// Plan centroid of the blade segment, east (m).
    pub x_m: f64,
    /// Plan centroid of the blade segment, north (m).
    pub y_m: f64,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[serde(deny_unknown_fields)]
pub struct AlertLimits {
    #[serde(default = "default_ks_high")]
    pub ks_high: f64,
    #[serde(default = "default_sudden_m")]
    pub sudden_sinking_m: f64,
    #[serde(default = "default_sudden_window")]
    pub sudden_sinking_window_min: f64,
    #[serde(default = "default_level_diff")]
    pub max_level_diff_m: f64,
    /// A site with no reading for longer than this raises a `stale` alert (h).
    #[serde(default = "default_stale_after")]
    pub stale_after_h: f64,
    /// Amber levels, each below its red limit above and in its unit: watch more
    /// often and prepare. A kind without one has its red limit only.
    #[serde(default)]
    pub amber: PerKind,
    /// How far below a level a value must fall to leave it, in the level's unit:
    /// `ks_high` 0.02 and the others 10 % of each level when absent.
    #[serde(default)]
    pub deadband: PerKind,
    /// `alert.reminder` every this many minutes while an alert is red and not
    /// acknowledged; 0: never.
    #[serde(default = "default_remind_after")]
    pub remind_after_min: f64,
    /// `sinking_rate`: the depth gained over `rate_window_h`, per day (m/d); off
    /// when absent.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub sinking_rate_m_per_day: Option<f64>,
    /// `tilt_rate`: the change of the larger level difference over
    /// `rate_window_h`, per day (mm/d); off when absent.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub tilt_rate_mm_per_day: Option<f64>,
    /// The span both rates are taken over (h): from the latest reading at or before
    /// this long before the latest one.
    #[serde(default = "default_rate_window")]
    pub rate_window_h: f64,
    /// `stuck`: `K_s` below 1 this long (h) while the volumes grow; off when absent.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub stuck_h: Option<f64>,
    /// `overshoot`: the forecast depth at the shift's end within this of
    /// `caisson.design_depth_m`, or past it (m); off when absent.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub overshoot_margin_m: Option<f64>,
}

/// A number for some of the kinds that have levels (`alerts.amber`, `alerts.deadband`).
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[serde(deny_unknown_fields)]
pub struct PerKind {
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub ks_high: Option<f64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub tilt: Option<f64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub sudden_sinking: Option<f64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub sinking_rate: Option<f64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub tilt_rate: Option<f64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub stuck: Option<f64>,
    /// Amber: a margin (m) above `overshoot_margin_m`, so that amber comes first.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub overshoot: Option<f64>,
}

impl Default for AlertLimits {
    fn default() -> Self {
        Self {
            ks_high: default_ks_high(),
            sudden_sinking_m: default_sudden_m(),
            sudden_sinking_window_min: default_sudden_window(),
            max_level_diff_m: default_level_diff(),
            stale_after_h: default_stale_after(),
            amber: PerKind::default(),
            deadband: PerKind::default(),
            remind_after_min: default_remind_after(),
            sinking_rate_m_per_day: None,
            tilt_rate_mm_per_day: None,
            rate_window_h: default_rate_window(),
            stuck_h: None,
            overshoot_margin_m: None,
        }
    }
}

fn one() -> f64 {
    1.0
}
fn default_shift_hours() -> f64 {
    12.0
}
fn default_plan_lookback_h() -> f64 {
    12.0
}
fn default_planned_rate() -> f64 {
    // The SB caisson's 13.9 m in 35 days.
    0.4
}
fn default_ramp() -> f64 {
    5.0
}
fn default_water() -> f64 {
    10.0
}
fn default_gravity() -> f64 {
    9.81
}
fn default_sinking_damping() -> f64 {
    0.2
}
fn default_tilt_damping() -> f64 {
    0.5
}
fn default_ks_high() -> f64 {
    1.25
}
fn default_sudden_m() -> f64 {
    0.10
}
fn default_sudden_window() -> f64 {
    10.0
}
fn default_level_diff() -> f64 {
    0.10
}
fn default_stale_after() -> f64 {
    4.0
}
fn default_remind_after() -> f64 {
    30.0
}
fn default_rate_window() -> f64 {
    // GB 50497-2019 states its rate alarm values per day.
    24.0
}
