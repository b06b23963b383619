//! The audit trail: who changed what on a site, one entry per write.

use chrono::{DateTime, FixedOffset};
use serde::{Deserialize, Serialize};
use utoipa::ToSchema;

use super::actor::Actor;
use super::people::UserRef;

/// What a write did (API.md, "Readings that can be corrected, and who did what").
#[derive(
    Debug,
    Clone,
    Copy,
    PartialEq,
    Eq,
    Serialize,
    Deserialize,
    ToSchema,
    strum::EnumString,
    strum::AsRefStr,
)]
pub enum Action {
    #[serde(rename = "site.created")]
    #[strum(serialize = "site.created")]
    SiteCreated,
    #[serde(rename = "site.revised")]
    #[strum(serialize = "site.revised")]
    SiteRevised,
    #[serde(rename = "reading.recorded")]
    #[strum(serialize = "reading.recorded")]
    ReadingRecorded,
    #[serde(rename = "reading.voided")]
    #[strum(serialize = "reading.voided")]
    ReadingVoided,
    #[serde(rename = "plan.set")]
    #[strum(serialize = "plan.set")]
    PlanSet,
    #[serde(rename = "calibrated")]
    #[strum(serialize = "calibrated")]
    Calibrated,
    #[serde(rename = "alert.acknowledged")]
    #[strum(serialize = "alert.acknowledged")]
    AlertAcknowledged,
    #[serde(rename = "silence.created")]
    #[strum(serialize = "silence.created")]
    SilenceCreated,
    /// Ended early (`DELETE`); one that runs to its `until` ends by itself.
    #[serde(rename = "silence.ended")]
    #[strum(serialize = "silence.ended")]
    SilenceEnded,
    #[serde(rename = "webhook.created")]
    #[strum(serialize = "webhook.created")]
    WebhookCreated,
    #[serde(rename = "webhook.deleted")]
    #[strum(serialize = "webhook.deleted")]
    WebhookDeleted,
    #[serde(rename = "channel.created")]
    #[strum(serialize = "channel.created")]
    ChannelCreated,
    #[serde(rename = "channel.deleted")]
    #[strum(serialize = "channel.deleted")]
    ChannelDeleted,
    #[serde(rename = "duty.set")]
    #[strum(serialize = "duty.set")]
    DutySet,
    #[serde(rename = "token.created")]
    #[strum(serialize = "token.created")]
    TokenCreated,
    #[serde(rename = "token.revoked")]
    #[strum(serialize = "token.revoked")]
    TokenRevoked,
    #[serde(rename = "user.created")]
    #[strum(serialize = "user.created")]
    UserCreated,
    /// Their email, roles or password (the detail names which).
    #[serde(rename = "user.changed")]
    #[strum(serialize = "user.changed")]
    UserChanged,
    #[serde(rename = "user.removed")]
    #[strum(serialize = "user.removed")]
    UserRemoved,
    /// An admin signed the user out everywhere.
    #[serde(rename = "user.signed_out")]
    #[strum(serialize = "user.signed_out")]
    SessionsEnded,
}

/// One write: when, by whom (an [`Actor`] as it is recorded), what, on what (a
/// reading id, a revision, a webhook or token id), and a line for people.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct AuditEntry {
    pub at: DateTime<FixedOffset>,
    pub by: String,
    pub action: Action,
    pub target: String,
    pub detail: String,
    /// The person who acted, directly or through a token they own; `null` for a
    /// feed, the service itself or a token without an owner. Written by the store
    /// from `by`.
    pub user: Option<UserRef>,
}

impl AuditEntry {
    pub fn new(
        at: DateTime<FixedOffset>,
        by: &Actor,
        action: Action,
        target: impl ToString,
        detail: impl Into<String>,
    ) -> Self {
        Self {
            at,
            by: by.to_string(),
            action,
            target: target.to_string(),
            detail: detail.into(),
            user: None,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn an_action_reads_back_from_its_text_as_served() {
        for action in [
            Action::SiteCreated,
            Action::ReadingVoided,
            Action::Calibrated,
        ] {
            let served = serde_json::to_value(action).unwrap();
            assert_eq!(served, action.as_ref());
            assert_eq!(action.as_ref().parse::<Action>(), Ok(action));
        }
    }
}
