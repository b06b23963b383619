//! The integration tests, as one binary (one link instead of one per file):
//! `cargo test --test api`, or one module of it, say `cargo test --test api page::`.
//! `helpers` is what they share, and all they share: `TestApp`, the demo site, the
//! browser, the webhook receiver, the real binary as processes, synthetic histories.

mod helpers;

mod advice;
mod alarm_kinds;
mod alarms;
mod alerts;
mod alerts_restart;
mod backup;
mod bands;
mod caching;
mod calibration;
mod channels;
mod cli_simulate;
mod copy;
mod corrections;
mod crash;
mod daily_report;
mod dashboards;
mod drop_processes;
mod feeds;
mod forecast;
mod full_disk;
mod fuzz;
mod headers;
mod history;
mod import_round_trips;
mod layers;
mod model;
mod model_runs;
mod mqtt;
mod multiprocess;
mod openapi_refusals;
mod outage;
mod page;
mod page_alarms;
mod page_corrections;
mod page_field;
mod page_glance;
mod people;
mod postgres;
mod round_trips;
mod route_roles;
mod serve_binary;
mod service_access;
mod service_back_analysis;
mod service_flow;
mod service_validation;
mod shutdown;
mod sign_on;
mod webhook_security;
mod who;
