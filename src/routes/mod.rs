//! One router per resource, merged in `app::build_app`.

pub mod calibrate;
pub mod charts;
pub mod health;
pub mod prediction;
pub mod readings;
pub mod simulate;
pub mod sites;
pub mod tokens;
