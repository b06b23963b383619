//! Users (admin only): people with a password and roles per site.

use axum::Json;
use axum::extract::{Path, State};
use axum::http::StatusCode;
use utoipa_axum::router::OpenApiRouter;
use utoipa_axum::routes;

use crate::AppState;
use crate::error::{AppError, ErrorBody};
use crate::extract::{Admin, Authorized, JsonBody};
use caisson_domain::people::{NewUser, User, UserPatch};

pub fn router() -> OpenApiRouter<AppState> {
    OpenApiRouter::new()
        .routes(routes!(create_user, list_users))
        .routes(routes!(get_user, update_user, delete_user))
        .routes(routes!(end_sessions))
}

#[utoipa::path(post, path = "/users", tag = "users",
    request_body = NewUser,
    responses((status = 201, body = User), (status = 409, description = "The name is taken", body = ErrorBody),
              (status = 422, body = ErrorBody)))]
async fn create_user(
    State(app): State<AppState>,
    auth: Authorized<Admin>,
    JsonBody(new): JsonBody<NewUser>,
) -> Result<(StatusCode, Json<User>), AppError> {
    let user = app.service.create_user(new, auth.caller()).await?;
    Ok((StatusCode::CREATED, Json(user)))
}

#[utoipa::path(get, path = "/users", tag = "users",
    responses((status = 200, description = "Every user, by name", body = Vec<User>)))]
async fn list_users(
    State(app): State<AppState>,
    _: Authorized<Admin>,
) -> Result<Json<Vec<User>>, AppError> {
    Ok(Json(app.service.users().await?))
}

#[utoipa::path(get, path = "/users/{id}", tag = "users",
    params(("id" = String, Path, description = "User id")),
    responses((status = 200, body = User), (status = 404, body = ErrorBody)))]
async fn get_user(
    State(app): State<AppState>,
    _: Authorized<Admin>,
    Path(id): Path<String>,
) -> Result<Json<User>, AppError> {
    Ok(Json(app.service.user(&id).await?))
}

/// Each field given replaces the stored one; roles take effect at the user's
/// next request.
#[utoipa::path(patch, path = "/users/{id}", tag = "users",
    params(("id" = String, Path, description = "User id")),
    request_body = UserPatch,
    responses((status = 200, body = User), (status = 404, body = ErrorBody), (status = 422, body = ErrorBody)))]
async fn update_user(
    State(app): State<AppState>,
    auth: Authorized<Admin>,
    Path(id): Path<String>,
    JsonBody(patch): JsonBody<UserPatch>,
) -> Result<Json<User>, AppError> {
    Ok(Json(
        app.service.update_user(&id, patch, auth.caller()).await?,
    ))
}

/// Their sessions end and their tokens die with them.
#[utoipa::path(delete, path = "/users/{id}", tag = "users",
    params(("id" = String, Path, description = "User id")),
    responses((status = 204, description = "Removed"), (status = 404, body = ErrorBody)))]
async fn delete_user(
    State(app): State<AppState>,
    auth: Authorized<Admin>,
    Path(id): Path<String>,
) -> Result<StatusCode, AppError> {
    app.service.delete_user(&id, auth.caller()).await?;
    Ok(StatusCode::NO_CONTENT)
}

/// Signs the user out everywhere (their tokens stay).
#[utoipa::path(delete, path = "/users/{id}/sessions", tag = "users",
    params(("id" = String, Path, description = "User id")),
    responses((status = 204, description = "Signed out"), (status = 404, body = ErrorBody)))]
async fn end_sessions(
    State(app): State<AppState>,
    auth: Authorized<Admin>,
    Path(id): Path<String>,
) -> Result<StatusCode, AppError> {
    app.service.end_sessions(&id, auth.caller()).await?;
    Ok(StatusCode::NO_CONTENT)
}
