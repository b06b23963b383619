//! The one error type of the HTTP API and its JSON shape
//! `{"error": {"code", "message", "field"?}}` (API.md, "Errors").

use axum::http::{HeaderValue, StatusCode, header};
use axum::response::{IntoResponse, Response};
use serde::{Deserialize, Serialize};
use utoipa::ToSchema;

use caisson_domain::access::Role;
use caisson_domain::json::JsonError;
use caisson_model::ValidationError;
use caisson_service::ServiceError;

#[derive(Debug, thiserror::Error)]
pub enum AppError {
    #[error("malformed JSON: {0}")]
    MalformedJson(String),
    /// Well-formed input that breaks a rule; `field` is its JSON path when one is at fault.
    #[error("{message}")]
    Invalid {
        field: Option<String>,
        message: String,
    },
    #[error("a valid bearer token is required")]
    Unauthorized,
    #[error("this needs the {0} role")]
    Forbidden(Role),
    /// The token is limited to sites, and this is not one of theirs; or a cookie's
    /// write lacks its CSRF token.
    #[error("{0}")]
    OutOfScope(String),
    #[error("{0} not found")]
    NotFound(String),
    #[error("{0}")]
    Conflict(String),
    /// A 409 with its own code, which a client acts on.
    #[error("{message}")]
    ConflictCode { code: &'static str, message: String },
    /// `If-Match` names another revision than the current one.
    #[error("{0}")]
    PreconditionFailed(String),
    /// Too many failed authentications from the caller's address; try after this.
    #[error("too many failed authentications from this address; try again later")]
    Throttled(std::time::Duration),
    /// The database or its disk failed; nothing stored unless `code` is
    /// `outcome_unknown`. A client retries (readings with the same `client_id`).
    #[error("{message}")]
    Unavailable { code: &'static str, message: String },
    /// A refusal of the HTTP layer itself (body limit, timeout, unknown route).
    #[error("{message}")]
    Http { status: StatusCode, message: String },
    /// Never shown to the caller: logged, answered with a bare 500.
    #[error(transparent)]
    Internal(#[from] anyhow::Error),
}

impl AppError {
    pub fn invalid(field: impl Into<String>, message: impl Into<String>) -> Self {
        Self::Invalid {
            field: Some(field.into()),
            message: message.into(),
        }
    }

    pub fn not_found(what: impl Into<String>) -> Self {
        Self::NotFound(what.into())
    }

    fn status(&self) -> StatusCode {
        match self {
            Self::MalformedJson(_) => StatusCode::BAD_REQUEST,
            Self::Invalid { .. } => StatusCode::UNPROCESSABLE_ENTITY,
            Self::Unauthorized => StatusCode::UNAUTHORIZED,
            Self::Throttled(_) => StatusCode::TOO_MANY_REQUESTS,
            Self::Forbidden(_) | Self::OutOfScope(_) => StatusCode::FORBIDDEN,
            Self::NotFound(_) => StatusCode::NOT_FOUND,
            Self::Conflict(_) | Self::ConflictCode { .. } => StatusCode::CONFLICT,
            Self::PreconditionFailed(_) => StatusCode::PRECONDITION_FAILED,
            Self::Http { status, .. } => *status,
            Self::Unavailable { .. } => StatusCode::SERVICE_UNAVAILABLE,
            Self::Internal(_) => StatusCode::INTERNAL_SERVER_ERROR,
        }
    }

    fn code(&self) -> String {
        match self {
            Self::MalformedJson(_) => "malformed_json".into(),
            Self::Invalid { .. } => "invalid".into(),
            Self::Unauthorized => "unauthorized".into(),
            Self::Throttled(_) => "too_many_requests".into(),
            Self::Forbidden(_) | Self::OutOfScope(_) => "forbidden".into(),
            Self::NotFound(_) => "not_found".into(),
            Self::Conflict(_) => "conflict".into(),
            Self::ConflictCode { code, .. } | Self::Unavailable { code, .. } => (*code).into(),
            Self::PreconditionFailed(_) => "precondition_failed".into(),
            Self::Http { status, .. } => status
                .canonical_reason()
                .unwrap_or("error")
                .to_lowercase()
                .replace([' ', '-'], "_"),
            Self::Internal(_) => "internal".into(),
        }
    }
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct ErrorBody {
    pub error: ErrorDetail,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct ErrorDetail {
    /// Stable, machine-readable: `malformed_json`, `invalid`, `unauthorized`,
    /// `forbidden`, `not_found`, `conflict`, `client_id_reused`, `payload_too_large`,
    /// `precondition_failed`, `database_unavailable`, `storage_full`,
    /// `outcome_unknown` (503: may be stored; retry with the same `client_id`),
    /// `internal`, …
    pub code: String,
    pub message: String,
    /// JSON path of the one field at fault (`chambers[1].excavated_m3`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub field: Option<String>,
}

impl IntoResponse for AppError {
    fn into_response(self) -> Response {
        let status = self.status();
        let message = match &self {
            Self::Internal(e) => {
                tracing::error!(error = ?e, "internal error");
                "internal error".to_string()
            }
            other => other.to_string(),
        };
        let field = match &self {
            Self::Invalid { field, .. } => field.clone().filter(|f| !f.is_empty()),
            _ => None,
        };
        let body = ErrorBody {
            error: ErrorDetail {
                code: self.code(),
                message,
                field,
            },
        };
        let mut response = (status, axum::Json(body)).into_response();
        if status == StatusCode::UNAUTHORIZED {
            response
                .headers_mut()
                .insert(header::WWW_AUTHENTICATE, HeaderValue::from_static("Bearer"));
        }
        if let Self::Throttled(wait) = &self {
            // Whole seconds, rounded up, as Retry-After takes them.
            let seconds = wait.as_secs() + u64::from(wait.subsec_nanos() > 0);
            response
                .headers_mut()
                .insert(header::RETRY_AFTER, HeaderValue::from(seconds));
        }
        response
    }
}

impl From<JsonError> for AppError {
    fn from(e: JsonError) -> Self {
        match e {
            JsonError::Syntax(msg) => Self::MalformedJson(msg),
            JsonError::Data { field, message } => Self::Invalid {
                field: Some(field),
                message,
            },
        }
    }
}

impl From<ValidationError> for AppError {
    fn from(e: ValidationError) -> Self {
        Self::invalid(e.field, e.message)
    }
}

impl From<ServiceError> for AppError {
    fn from(e: ServiceError) -> Self {
        match e {
            ServiceError::Invalid { field, message } => Self::Invalid { field, message },
            ServiceError::NotFound(what) => Self::NotFound(what),
            ServiceError::Conflict(message) => Self::Conflict(message),
            ServiceError::Stale(message) => Self::PreconditionFailed(message),
            e @ ServiceError::ClientIdReused(_) => Self::ConflictCode {
                code: "client_id_reused",
                message: e.to_string(),
            },
            e @ ServiceError::Unavailable(_) => Self::Unavailable {
                code: "database_unavailable",
                message: e.to_string(),
            },
            e @ ServiceError::StorageFull => Self::Unavailable {
                code: "storage_full",
                message: e.to_string(),
            },
            e @ ServiceError::OutcomeUnknown => Self::Unavailable {
                code: "outcome_unknown",
                message: e.to_string(),
            },
            ServiceError::Internal(e) => Self::Internal(e),
        }
    }
}

impl From<tokio::task::JoinError> for AppError {
    fn from(e: tokio::task::JoinError) -> Self {
        Self::Internal(e.into())
    }
}

/// Gives the JSON shape to the error responses that axum and tower-http make
/// themselves (unknown route, wrong method, bad path or query, timeout), keeping
/// their text as the message, so every error is JSON.
pub async fn json_error_bodies(response: Response) -> Response {
    let status = response.status();
    // A page a browser was sent to (a sign-on's refusal) stays a page.
    let shaped = response
        .headers()
        .get(header::CONTENT_TYPE)
        .is_some_and(|v| {
            v.as_bytes().starts_with(b"application/json") || v.as_bytes().starts_with(b"text/html")
        });
    if !(status.is_client_error() || status.is_server_error()) || shaped {
        return response;
    }
    // These bodies are one short line; past 4 KiB the status's reason stands in.
    let text = axum::body::to_bytes(response.into_body(), 4096)
        .await
        .map(|b| String::from_utf8_lossy(&b).trim().to_string())
        .unwrap_or_default();
    let message = if text.is_empty() {
        status.canonical_reason().unwrap_or("error").to_lowercase()
    } else {
        text
    };
    AppError::Http { status, message }.into_response()
}
