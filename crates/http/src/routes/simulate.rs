//! The stateless simulation of API.md, for any role.

use axum::Json;
use axum::extract::State;
use utoipa_axum::router::OpenApiRouter;
use utoipa_axum::routes;

use crate::AppState;
use crate::error::{AppError, ErrorBody};
use crate::extract::{Authorized, JsonBody, Viewer};
use caisson_model::{SimulationRequest, SimulationResponse};

pub fn router() -> OpenApiRouter<AppState> {
    OpenApiRouter::new().routes(routes!(post_simulate))
}

#[utoipa::path(post, path = "/simulate", tag = "simulation",
    request_body = SimulationRequest,
    responses(
        (status = 200, body = SimulationResponse),
        (status = 400, body = ErrorBody),
        (status = 422, body = ErrorBody),
    ))]
async fn post_simulate(
    State(app): State<AppState>,
    _: Authorized<Viewer>,
    JsonBody(request): JsonBody<SimulationRequest>,
) -> Result<Json<SimulationResponse>, AppError> {
    Ok(Json(app.service.simulate(request).await?))
}
