//! The JSON body extractor, whose rejections are `AppError`s.

use axum::body::Bytes;
use axum::extract::rejection::BytesRejection;
use axum::extract::{FromRequest, Request};
use serde::de::DeserializeOwned;

use crate::error::AppError;
use crate::json;

/// A JSON request body decoded by `json::parse`: 400 for broken JSON, 422 naming
/// the field for JSON of the wrong shape. The content type is not checked, so a
/// tablet that forgets the header is still understood.
pub struct JsonBody<T>(pub T);

impl<T: DeserializeOwned, S: Send + Sync> FromRequest<S> for JsonBody<T> {
    type Rejection = AppError;

    async fn from_request(req: Request, state: &S) -> Result<Self, AppError> {
        let bytes = Bytes::from_request(req, state).await?;
        Ok(Self(json::parse(&bytes)?))
    }
}

impl From<BytesRejection> for AppError {
    fn from(e: BytesRejection) -> Self {
        // The body limit answers 413 here.
        AppError::Http {
            status: e.status(),
            message: e.body_text(),
        }
    }
}
