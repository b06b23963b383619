//! The statements of every table, written once for both backends (`sql`): each
//! module the only writer of its tables, its reads implemented for any session
//! and its writes for any write transaction.

mod alerts;
mod audit;
mod calibrations;
mod forecasts;
mod history;
mod outbox;
mod predictions;
mod readings;
mod rejected;
mod silences;
mod sites;
mod tokens;
mod users;
mod webhooks;
