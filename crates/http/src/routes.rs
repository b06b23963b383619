//! One router per resource, merged in `http::build_app`: handlers only, each
//! reading its request, calling the service, and shaping the answer.

pub mod alerts;
pub mod audit;
pub mod calibrate;
pub mod channels;
pub mod charts;
pub mod health;
pub mod login;
pub mod prediction;
pub mod readings;
pub mod rejected;
pub mod report;
pub mod session;
pub mod silences;
pub mod simulate;
pub mod sites;
pub mod tokens;
pub mod users;
pub mod webhooks;
