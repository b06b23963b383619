//! What a use case answers when it does not do what was asked.

use caisson_model::ValidationError;
use caisson_store::StoreError;

#[derive(Debug, thiserror::Error)]
pub enum ServiceError {
    /// Well-formed input that breaks a rule; `field` is its JSON path when one is at fault.
    #[error("{message}")]
    Invalid {
        field: Option<String>,
        message: String,
    },
    #[error("{0} not found")]
    NotFound(String),
    #[error("{0}")]
    Conflict(String),
    /// The change was made over another revision than the current one.
    #[error("{0}")]
    Stale(String),
    /// A `client_id` posted again with another reading than the one stored under it.
    #[error("client_id {0:?} is stored with another reading; a new reading needs a new client_id")]
    ClientIdReused(String),
    /// The database cannot be reached (or did not answer in time); nothing of the
    /// request was stored.
    #[error("database unavailable: {0}")]
    Unavailable(String),
    /// The disk under the database is full; nothing of the request was stored.
    #[error("the disk under the database is full; nothing was stored")]
    StorageFull,
    /// The commit was sent but its answer was lost: it may be stored. A retry
    /// with the same `client_id` finds out.
    #[error("the database took the write but did not confirm it: it may be stored")]
    OutcomeUnknown,
    /// A fault of the service or its database: logged, never shown.
    #[error(transparent)]
    Internal(#[from] anyhow::Error),
}

impl ServiceError {
    pub fn not_found(what: impl Into<String>) -> Self {
        Self::NotFound(what.into())
    }

    pub fn internal(message: &'static str) -> Self {
        Self::Internal(anyhow::anyhow!(message))
    }
}

impl From<ValidationError> for ServiceError {
    fn from(e: ValidationError) -> Self {
        Self::Invalid {
            field: Some(e.field),
            message: e.message,
        }
    }
}

impl From<StoreError> for ServiceError {
    fn from(e: StoreError) -> Self {
        match e {
            StoreError::Unavailable(why) => Self::Unavailable(why),
            StoreError::DeadlinePassed => Self::Unavailable(e.to_string()),
            StoreError::Full(why) => {
                tracing::error!(error = %why, "the disk under the database is full");
                Self::StorageFull
            }
            StoreError::OutcomeUnknown(why) => {
                tracing::warn!(error = %why, "a commit's outcome is unknown");
                Self::OutcomeUnknown
            }
            e => Self::Internal(e.into()),
        }
    }
}

/// The model runs on its own threads; one that panicked is a fault of the service.
impl From<tokio::task::JoinError> for ServiceError {
    fn from(e: tokio::task::JoinError) -> Self {
        Self::Internal(e.into())
    }
}

/// Only ever from data the service made itself.
impl From<serde_json::Error> for ServiceError {
    fn from(e: serde_json::Error) -> Self {
        Self::Internal(e.into())
    }
}

pub type ServiceResult<T> = Result<T, ServiceError>;
