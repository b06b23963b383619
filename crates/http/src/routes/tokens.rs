//! API tokens (admin only). A token's secret is shown once, in the answer that
//! creates it; afterwards only its hash exists.

use axum::Json;
use axum::extract::{Path, State};
use axum::http::StatusCode;
use utoipa_axum::router::OpenApiRouter;
use utoipa_axum::routes;

use crate::AppState;
use crate::error::{AppError, ErrorBody};
use crate::extract::{Admin, Authorized, JsonBody};
use caisson_domain::access::{CreatedToken, NewToken, TokenInfo};

pub fn router() -> OpenApiRouter<AppState> {
    OpenApiRouter::new()
        .routes(routes!(create_token, list_tokens))
        .routes(routes!(revoke_token))
}

#[utoipa::path(post, path = "/tokens", tag = "tokens",
    request_body = NewToken,
    responses((status = 201, body = CreatedToken), (status = 422, body = ErrorBody)))]
async fn create_token(
    State(app): State<AppState>,
    auth: Authorized<Admin>,
    JsonBody(new): JsonBody<NewToken>,
) -> Result<(StatusCode, Json<CreatedToken>), AppError> {
    let created = app.service.create_token(new, auth.caller()).await?;
    Ok((StatusCode::CREATED, Json(created)))
}

#[utoipa::path(get, path = "/tokens", tag = "tokens",
    responses((status = 200, description = "Every token, without its secret", body = Vec<TokenInfo>)))]
async fn list_tokens(
    State(app): State<AppState>,
    _: Authorized<Admin>,
) -> Result<Json<Vec<TokenInfo>>, AppError> {
    Ok(Json(app.service.tokens().await?))
}

/// A revoked token is refused from then on (401).
#[utoipa::path(delete, path = "/tokens/{id}", tag = "tokens",
    params(("id" = String, Path, description = "Token id")),
    responses((status = 204, description = "Revoked"), (status = 404, body = ErrorBody)))]
async fn revoke_token(
    State(app): State<AppState>,
    auth: Authorized<Admin>,
    Path(id): Path<String>,
) -> Result<StatusCode, AppError> {
    app.service.revoke_token(&id, auth.caller()).await?;
    Ok(StatusCode::NO_CONTENT)
}
