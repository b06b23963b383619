//! Alert webhooks (API.md, "Alert webhooks"): the endpoints an admin registers per
//! site, the Standard Webhooks signature, the retry schedule and the worker that
//! delivers the outbox that `alerts::store` fills.

pub mod routes;
pub mod schedule;
pub mod signing;
pub mod worker;

use serde::{Deserialize, Serialize};
use utoipa::ToSchema;

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, ToSchema)]
#[serde(rename_all = "snake_case")]
pub enum DeliveryStatus {
    /// Not sent yet, or to be tried again at `next_attempt_at`.
    Pending,
    /// A try was answered with a 2xx.
    Delivered,
    /// The last try of the schedule failed too.
    Failed,
    /// Its webhook was deleted before it was delivered.
    Cancelled,
}

impl DeliveryStatus {
    pub fn as_str(self) -> &'static str {
        match self {
            DeliveryStatus::Pending => "pending",
            DeliveryStatus::Delivered => "delivered",
            DeliveryStatus::Failed => "failed",
            DeliveryStatus::Cancelled => "cancelled",
        }
    }
}

impl std::str::FromStr for DeliveryStatus {
    type Err = anyhow::Error;

    fn from_str(s: &str) -> anyhow::Result<Self> {
        [
            Self::Pending,
            Self::Delivered,
            Self::Failed,
            Self::Cancelled,
        ]
        .into_iter()
        .find(|k| k.as_str() == s)
        .ok_or_else(|| anyhow::anyhow!("unknown delivery status {s:?}"))
    }
}
