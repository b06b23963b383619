//! The simulation request and response of shared/spec/API.md ("Simulation").

use std::collections::BTreeMap;

use serde::{Deserialize, Serialize};

use super::config::SiteConfig;

/// A measured (or assumed) state of the caisson: where a simulation starts.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[serde(deny_unknown_fields)]
pub struct State {
    /// `h`, blade-tip depth at the plan centre (m).
    pub depth_m: f64,
    /// `θn`, positive when the north side is deeper (degrees).
    #[serde(default)]
    pub tilt_ns_deg: f64,
    /// `θe`, positive when the east side is deeper (degrees).
    #[serde(default)]
    pub tilt_ew_deg: f64,
    /// Cumulative volume removed per chamber (m³); a missing chamber is 0.
    #[serde(default)]
    pub excavated_m3: BTreeMap<String, f64>,
}

/// An excavation plan: consecutive steps of constant rates.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[serde(deny_unknown_fields)]
pub struct Plan {
    pub steps: Vec<PlanStep>,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[serde(deny_unknown_fields)]
pub struct PlanStep {
    pub hours: f64,
    /// m³/h per chamber; a chamber missing here digs nothing in this step.
    #[serde(default)]
    pub rates_m3_per_h: BTreeMap<String, f64>,
}

impl Plan {
    pub fn horizon_h(&self) -> f64 {
        self.steps.iter().map(|s| s.hours).sum()
    }
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[serde(deny_unknown_fields)]
pub struct SimulationRequest {
    pub site: SiteConfig,
    pub state: State,
    pub plan: Plan,
    #[serde(default = "default_interval")]
    pub output_interval_min: f64,
}

pub fn default_interval() -> f64 {
    10.0
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
pub struct SimulationResponse {
    pub trajectory: Vec<TrajectoryPoint>,
    #[serde(rename = "final")]
    pub final_point: TrajectoryPoint,
    pub slips: Vec<Slip>,
    #[serde(default)]
    pub warnings: Vec<Warning>,
}

#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
pub struct TrajectoryPoint {
    pub t_h: f64,
    pub depth_m: f64,
    pub tilt_ns_deg: f64,
    pub tilt_ew_deg: f64,
    pub ks: f64,
    /// Total over all chambers (m³).
    pub excavated_m3: f64,
}

/// One sliding interval, from breakaway to sticking (or the horizon).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
pub struct Slip {
    pub start_h: f64,
    pub end_h: f64,
    pub gain_m: f64,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[serde(rename_all = "snake_case")]
pub enum WarningKind {
    KsHigh,
    SuddenSinking,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
pub struct Warning {
    pub kind: WarningKind,
    pub t_h: f64,
    pub message: String,
    /// The value that raised it: `K_s`, or the depth gained in the window (m).
    pub value: f64,
}
