//! API tokens (admin only). A token's secret is shown once, in the answer that
//! creates it; afterwards only its hash exists.

use axum::Json;
use axum::extract::{Path, State};
use axum::http::StatusCode;
use chrono::{DateTime, FixedOffset};
use serde::{Deserialize, Serialize};
use utoipa::ToSchema;
use utoipa_axum::router::OpenApiRouter;
use utoipa_axum::routes;

use crate::app::AppState;
use crate::auth::{self, Admin, Authorized, Role};
use crate::db;
use crate::error::{AppError, ErrorBody};
use crate::extract::JsonBody;

pub fn router() -> OpenApiRouter<AppState> {
    OpenApiRouter::new()
        .routes(routes!(create_token, list_tokens))
        .routes(routes!(revoke_token))
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct NewToken {
    /// Who or what holds it ("tablet 3", "dashboard").
    pub name: String,
    pub role: Role,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct CreatedToken {
    pub id: String,
    pub name: String,
    pub role: Role,
    pub created_at: DateTime<FixedOffset>,
    /// The bearer token; shown only in this answer.
    pub token: String,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct TokenInfo {
    pub id: String,
    pub name: String,
    pub role: Role,
    pub created_at: DateTime<FixedOffset>,
    pub revoked_at: Option<DateTime<FixedOffset>>,
}

#[utoipa::path(post, path = "/tokens", tag = "tokens",
    request_body = NewToken,
    responses((status = 201, body = CreatedToken), (status = 422, body = ErrorBody)))]
async fn create_token(
    State(app): State<AppState>,
    _: Authorized<Admin>,
    JsonBody(new): JsonBody<NewToken>,
) -> Result<(StatusCode, Json<CreatedToken>), AppError> {
    let name = new.name.trim();
    if name.is_empty() || name.chars().count() > 200 {
        return Err(AppError::invalid("name", "must be 1 to 200 characters"));
    }
    let mut conn = app.db.acquire().await?;
    let issued = auth::issue(&mut conn, name, new.role).await?;
    tracing::info!(token = %issued.id, role = %new.role, "token created");
    Ok((
        StatusCode::CREATED,
        Json(CreatedToken {
            id: issued.id,
            name: name.to_string(),
            role: new.role,
            created_at: issued.created_at,
            token: issued.token,
        }),
    ))
}

#[utoipa::path(get, path = "/tokens", tag = "tokens",
    responses((status = 200, description = "Every token, without its secret", body = Vec<TokenInfo>)))]
async fn list_tokens(
    State(app): State<AppState>,
    _: Authorized<Admin>,
) -> Result<Json<Vec<TokenInfo>>, AppError> {
    let rows: Vec<(String, String, String, String, Option<String>)> = sqlx::query_as(
        "SELECT id, name, role, created_at, revoked_at FROM tokens ORDER BY created_at, id",
    )
    .fetch_all(&app.db)
    .await?;
    let tokens = rows
        .into_iter()
        .map(|(id, name, role, created_at, revoked_at)| {
            Ok(TokenInfo {
                id,
                name,
                role: role.parse()?,
                created_at: db::parse_time(&created_at)?,
                revoked_at: revoked_at.as_deref().map(db::parse_time).transpose()?,
            })
        })
        .collect::<Result<_, AppError>>()?;
    Ok(Json(tokens))
}

/// A revoked token is refused from then on (401).
#[utoipa::path(delete, path = "/tokens/{id}", tag = "tokens",
    params(("id" = String, Path, description = "Token id")),
    responses((status = 204, description = "Revoked"), (status = 404, body = ErrorBody)))]
async fn revoke_token(
    State(app): State<AppState>,
    _: Authorized<Admin>,
    Path(id): Path<String>,
) -> Result<StatusCode, AppError> {
    let done = sqlx::query("UPDATE tokens SET revoked_at = ? WHERE id = ? AND revoked_at IS NULL")
        .bind(db::time_text(&db::now()))
        .bind(&id)
        .execute(&app.db)
        .await?;
    // Whatever the outcome: a role read before the revocation is never kept.
    app.tokens.clear();
    if done.rows_affected() == 0 {
        return Err(AppError::not_found(format!("token {id:?}")));
    }
    tracing::info!(token = %id, "token revoked");
    Ok(StatusCode::NO_CONTENT)
}
