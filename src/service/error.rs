//! What a use case answers when it does not do what was asked.

use crate::model::ValidationError;
use crate::store::StoreError;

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
    /// A `client_id` posted again with another reading than the one stored under it.
    #[error("client_id {0:?} is stored with another reading; a new reading needs a new client_id")]
    ClientIdReused(String),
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
        Self::Internal(e.into())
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
