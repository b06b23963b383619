//! Liveness for load balancers and the compose healthcheck; needs no token.

use axum::Json;
use axum::extract::State;
use chrono::{DateTime, FixedOffset};
use serde::{Deserialize, Serialize};
use utoipa::ToSchema;
use utoipa_axum::router::OpenApiRouter;
use utoipa_axum::routes;

use crate::AppState;
use crate::error::{AppError, ErrorBody};
use caisson_service::ServiceError;

pub fn router() -> OpenApiRouter<AppState> {
    OpenApiRouter::new().routes(routes!(health))
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct Health {
    /// `ok`
    pub status: String,
    pub version: String,
    /// The feeds configured (absent when none is).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub feeds: Option<FeedsHealth>,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct FeedsHealth {
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub mqtt: Option<MqttHealth>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub drop_dir: Option<DropDirHealth>,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct MqttHealth {
    /// Connected to the broker now.
    pub connected: bool,
    /// Since when it is connected, or not.
    pub since: DateTime<FixedOffset>,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct DropDirHealth {
    /// Files in the sites' folders not imported yet (still growing, or waiting
    /// for the database).
    pub pending: usize,
}

/// Answers 200 once the database answers a query, within 2 s; 503
/// `database_unavailable` while it does not, `storage_full` while its disk is full.
#[utoipa::path(get, path = "/health", tag = "health", security(()),
    responses((status = 200, body = Health),
              (status = 503, description = "`database_unavailable` or `storage_full`", body = ErrorBody)))]
async fn health(State(app): State<AppState>) -> Result<Json<Health>, AppError> {
    app.service.ping().await.map_err(|e| {
        tracing::warn!(error = %e, "health check failed");
        match e {
            e @ (ServiceError::Unavailable(_) | ServiceError::StorageFull) => AppError::from(e),
            // Its text may name hosts; the log has it.
            _ => AppError::Unavailable {
                code: "database_unavailable",
                message: "database unavailable".into(),
            },
        }
    })?;
    let status = app.service.feed_status();
    let drop_dir = status
        .drop_dir_pending()
        .map(|pending| DropDirHealth { pending });
    let mqtt = status
        .mqtt_connected()
        .map(|(connected, since)| MqttHealth { connected, since });
    let feeds = (drop_dir.is_some() || mqtt.is_some()).then_some(FeedsHealth { mqtt, drop_dir });
    Ok(Json(Health {
        status: "ok".into(),
        version: env!("CARGO_PKG_VERSION").into(),
        feeds,
    }))
}
