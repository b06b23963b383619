//! The tasks beside the service, on the store and the domain: the delivery of the
//! webhook outbox, and the timer that raises `stale` when a site falls silent.

pub mod delivery;
pub mod schedule;
pub mod signing;
pub mod stale;
