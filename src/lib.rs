//! caisson-watch, in layers that each name only those below them:
//! `model` ← `domain` ← `store` ← `service` (and `worker` beside it) ← `http`,
//! with `startup` and `config` on top.

pub mod config;
pub mod domain;
pub mod http;
pub mod model;
pub mod service;
pub mod startup;
pub mod store;
pub mod worker;
