//! The service's types and pure rules: what a site, a reading, a prediction, an
//! alert, a webhook and a token are, and what makes them valid. Names the model and
//! nothing above it; nothing here does I/O.

pub mod access;
pub mod actor;
pub mod alert;
pub mod audit;
pub mod channel;
pub mod daily;
pub mod daily_sheet;
pub mod dashboard;
pub mod duty;
pub mod feed;
pub mod forecast;
pub mod history;
pub mod i18n;
pub mod import;
pub mod json;
pub mod people;
pub mod prediction;
pub mod reading;
pub mod report;
pub mod secret;
pub mod silence;
pub mod site;
pub mod text;
pub mod time;
pub mod webhook;
