//! caisson-watch, in layers that each name only those below them, each a crate
//! of the workspace (`crates/`): `model` ← `domain` ← `store` ← `service` (and
//! `worker` beside it) ← `http`, with `startup` and `config` on top. They are
//! named here under their layer's name, as the binary, the tests and the
//! benchmarks use them.

pub mod config;
pub mod startup;

pub use caisson_domain as domain;
pub use caisson_http as http;
pub use caisson_model as model;
pub use caisson_service as service;
pub use caisson_service::worker;
pub use caisson_store as store;
