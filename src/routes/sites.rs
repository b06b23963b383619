//! Sites and their config revisions. A config change adds a revision; the old
//! ones stay, since readings and predictions name the revision they were made with.

use axum::Json;
use axum::extract::{Path, Query, State};
use axum::http::StatusCode;
use chrono::{DateTime, FixedOffset};
use serde::{Deserialize, Serialize};
use sqlx::SqliteConnection;
use utoipa::{IntoParams, ToSchema};
use utoipa_axum::router::OpenApiRouter;
use utoipa_axum::routes;

use crate::app::AppState;
use crate::auth::{Admin, Authorized, Viewer};
use crate::db;
use crate::error::{AppError, ErrorBody};
use crate::extract::JsonBody;
use crate::model::SiteConfig;
use crate::model::validate::validate_site;
use crate::predict;

pub fn router() -> OpenApiRouter<AppState> {
    OpenApiRouter::new()
        .routes(routes!(create_site, list_sites))
        .routes(routes!(get_site, update_site))
        .routes(routes!(list_revisions))
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct Site {
    /// URL-safe: lowercase letters, digits and `-`.
    pub id: String,
    /// The current config revision, 1 for a new site.
    pub revision: i64,
    pub created_at: DateTime<FixedOffset>,
    pub updated_at: DateTime<FixedOffset>,
    pub config: SiteConfig,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct Revision {
    pub revision: i64,
    pub created_at: DateTime<FixedOffset>,
    pub config: SiteConfig,
}

#[derive(Debug, Deserialize, IntoParams)]
#[into_params(parameter_in = Query)]
pub struct NewSiteParams {
    /// The id to give the site; derived from its name when absent.
    pub id: Option<String>,
}

type SiteRow = (String, i64, String, String, String);

fn site_from_row(
    (id, revision, created_at, updated_at, config): SiteRow,
) -> Result<Site, AppError> {
    Ok(Site {
        id,
        revision,
        created_at: db::parse_time(&created_at)?,
        updated_at: db::parse_time(&updated_at)?,
        config: serde_json::from_str(&config)?,
    })
}

/// Sites with their current config, then `$tail`.
macro_rules! select_sites {
    ($tail:literal) => {
        concat!(
            "SELECT s.id, s.revision, s.created_at, s.updated_at, r.config
             FROM sites s JOIN site_revisions r ON r.site_id = s.id AND r.revision = s.revision ",
            $tail
        )
    };
}

/// The site with its current config, or a 404.
pub async fn load(conn: &mut SqliteConnection, id: &str) -> Result<Site, AppError> {
    let row: Option<SiteRow> = sqlx::query_as(select_sites!("WHERE s.id = ?"))
        .bind(id)
        .fetch_optional(conn)
        .await?;
    site_from_row(row.ok_or_else(|| AppError::not_found(format!("site {id:?}")))?)
}

/// Stores a new site (revision 1) under `id`, or under an id made from its name.
pub async fn insert(
    conn: &mut SqliteConnection,
    id: Option<&str>,
    config: &SiteConfig,
) -> Result<Site, AppError> {
    validate_site(config)?;
    let id = match id {
        Some(id) => {
            check_id(id)?;
            if exists(conn, id).await? {
                return Err(AppError::Conflict(format!("site {id:?} already exists")));
            }
            id.to_string()
        }
        None => free_id(conn, &slug(&config.name)).await?,
    };
    let now = db::time_text(&db::now());
    sqlx::query("INSERT INTO sites (id, revision, created_at, updated_at) VALUES (?, 1, ?, ?)")
        .bind(&id)
        .bind(&now)
        .bind(&now)
        .execute(&mut *conn)
        .await?;
    insert_revision(conn, &id, 1, config, &now).await?;
    load(conn, &id).await
}

async fn insert_revision(
    conn: &mut SqliteConnection,
    id: &str,
    revision: i64,
    config: &SiteConfig,
    now: &str,
) -> Result<(), AppError> {
    let json = serde_json::to_string(config)?;
    sqlx::query(
        "INSERT INTO site_revisions (site_id, revision, config, created_at) VALUES (?, ?, ?, ?)",
    )
    .bind(id)
    .bind(revision)
    .bind(json)
    .bind(now)
    .execute(conn)
    .await?;
    Ok(())
}

async fn exists(conn: &mut SqliteConnection, id: &str) -> sqlx::Result<bool> {
    sqlx::query_scalar("SELECT EXISTS (SELECT 1 FROM sites WHERE id = ?)")
        .bind(id)
        .fetch_one(conn)
        .await
}

fn check_id(id: &str) -> Result<(), AppError> {
    let ok = (1..=64).contains(&id.len())
        && id
            .bytes()
            .all(|b| b.is_ascii_lowercase() || b.is_ascii_digit() || b == b'-')
        && !id.starts_with('-');
    if ok {
        Ok(())
    } else {
        Err(AppError::invalid(
            "id",
            "must be 1 to 64 lowercase letters, digits or '-', not starting with '-'",
        ))
    }
}

/// `"SB pump station, Shanghai"` → `"sb-pump-station-shanghai"`, cut at a word
/// within 40 characters.
fn slug(name: &str) -> String {
    let mut out = String::new();
    for word in name
        .split(|c: char| !c.is_ascii_alphanumeric())
        .filter(|w| !w.is_empty())
    {
        if !out.is_empty() && out.len() + 1 + word.len() > 40 {
            break;
        }
        if !out.is_empty() {
            out.push('-');
        }
        out.extend(word.chars().take(40).map(|c| c.to_ascii_lowercase()));
    }
    if out.is_empty() { "site".into() } else { out }
}

/// `base`, or `base-2`, `base-3` … whichever is free.
async fn free_id(conn: &mut SqliteConnection, base: &str) -> sqlx::Result<String> {
    let mut candidate = base.to_string();
    let mut n = 1;
    while exists(conn, &candidate).await? {
        n += 1;
        candidate = format!("{base}-{n}");
    }
    Ok(candidate)
}

#[utoipa::path(post, path = "/sites", tag = "sites",
    params(NewSiteParams),
    request_body = SiteConfig,
    responses(
        (status = 201, description = "Created", body = Site),
        (status = 409, description = "The id is taken", body = ErrorBody),
        (status = 422, description = "A rule of the config is broken", body = ErrorBody),
    ))]
async fn create_site(
    State(app): State<AppState>,
    _: Authorized<Admin>,
    Query(params): Query<NewSiteParams>,
    JsonBody(config): JsonBody<SiteConfig>,
) -> Result<(StatusCode, Json<Site>), AppError> {
    let mut tx = db::begin_write(&app.db).await?;
    let site = insert(&mut tx, params.id.as_deref(), &config).await?;
    tx.commit().await?;
    tracing::info!(site = %site.id, "site created");
    Ok((StatusCode::CREATED, Json(site)))
}

#[utoipa::path(get, path = "/sites", tag = "sites",
    responses((status = 200, body = Vec<Site>)))]
async fn list_sites(
    State(app): State<AppState>,
    _: Authorized<Viewer>,
) -> Result<Json<Vec<Site>>, AppError> {
    let rows: Vec<SiteRow> = sqlx::query_as(select_sites!("ORDER BY s.created_at, s.id"))
        .fetch_all(&app.db)
        .await?;
    Ok(Json(
        rows.into_iter()
            .map(site_from_row)
            .collect::<Result<_, _>>()?,
    ))
}

#[utoipa::path(get, path = "/sites/{site}", tag = "sites",
    params(("site" = String, Path, description = "Site id")),
    responses((status = 200, body = Site), (status = 404, body = ErrorBody)))]
async fn get_site(
    State(app): State<AppState>,
    _: Authorized<Viewer>,
    Path(site): Path<String>,
) -> Result<Json<Site>, AppError> {
    let mut conn = app.db.acquire().await?;
    Ok(Json(load(&mut conn, &site).await?))
}

/// Replaces the config with a new revision and recomputes the stored prediction
/// with it (from the latest reading, with the default plan; chambers the new
/// config lacks are left out of the state).
#[utoipa::path(put, path = "/sites/{site}", tag = "sites",
    params(("site" = String, Path, description = "Site id")),
    request_body = SiteConfig,
    responses(
        (status = 200, description = "The site at its new revision", body = Site),
        (status = 404, body = ErrorBody),
        (status = 422, description = "A rule of the config is broken", body = ErrorBody),
    ))]
async fn update_site(
    State(app): State<AppState>,
    _: Authorized<Admin>,
    Path(site): Path<String>,
    JsonBody(config): JsonBody<SiteConfig>,
) -> Result<Json<Site>, AppError> {
    validate_site(&config)?;
    let id = site.clone();
    let updated = app
        .write_site(&site, move |app| async move {
            let _turn = db::site_turn(&app.db, &id).await;
            let mut tx = db::begin_write(&app.db).await?;
            let updated = revise(&mut tx, &id, &config).await?;
            predict::refresh(&mut tx, &updated, None).await?;
            tx.commit().await?;
            app.outbox.notify_one();
            Ok((updated, None))
        })
        .await?;
    tracing::info!(site = %site, revision = updated.revision, "site config changed");
    Ok(Json(updated))
}

/// Makes `config` (validated) the site's new current revision.
pub async fn revise(
    conn: &mut SqliteConnection,
    site: &str,
    config: &SiteConfig,
) -> Result<Site, AppError> {
    let old = load(conn, site).await?;
    let revision = old.revision + 1;
    let now = db::time_text(&db::now());
    insert_revision(conn, site, revision, config, &now).await?;
    sqlx::query("UPDATE sites SET revision = ?, updated_at = ? WHERE id = ?")
        .bind(revision)
        .bind(&now)
        .bind(site)
        .execute(&mut *conn)
        .await?;
    load(conn, site).await
}

#[utoipa::path(get, path = "/sites/{site}/revisions", tag = "sites",
    params(("site" = String, Path, description = "Site id")),
    responses((status = 200, description = "Every config the site had, oldest first", body = Vec<Revision>),
               (status = 404, body = ErrorBody)))]
async fn list_revisions(
    State(app): State<AppState>,
    _: Authorized<Viewer>,
    Path(site): Path<String>,
) -> Result<Json<Vec<Revision>>, AppError> {
    let mut conn = app.db.acquire().await?;
    load(&mut conn, &site).await?;
    let rows: Vec<(i64, String, String)> = sqlx::query_as(
        "SELECT revision, created_at, config FROM site_revisions WHERE site_id = ? ORDER BY revision",
    )
    .bind(&site)
    .fetch_all(&mut *conn)
    .await?;
    let revisions = rows
        .into_iter()
        .map(|(revision, created_at, config)| {
            Ok(Revision {
                revision,
                created_at: db::parse_time(&created_at)?,
                config: serde_json::from_str(&config)?,
            })
        })
        .collect::<Result<_, AppError>>()?;
    Ok(Json(revisions))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_slug_keeps_whole_words_within_forty_characters() {
        assert_eq!(
            slug("SB pump station, Shanghai (idealised from the paper)"),
            "sb-pump-station-shanghai-idealised-from"
        );
        assert_eq!(slug("  ~~ "), "site");
    }
}
