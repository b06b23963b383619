//! The caisson sinking model of MODEL.md: pure computation, no I/O.

pub mod advice;
pub mod assess;
pub mod band;
pub mod calibrate;
pub mod config;
mod locate;
pub mod request;
pub mod resistance;
pub mod simulate;
pub mod soil;
pub mod validate;

pub use assess::{Assessment, Phase, assess};
pub use config::SiteConfig;
pub use request::{Plan, PlanStep, SimulationRequest, SimulationResponse, State};
pub use resistance::{Forces, Loads, Model, Pose};
pub use simulate::{Simulation, dig_steps, simulate, simulate_until, static_balance};
pub use validate::ValidationError;
