//! `tokens`: only the SHA-256 of each token is kept.

use async_trait::async_trait;
use chrono::{DateTime, FixedOffset};

use super::{Connection, Session, WriteTx, parse_text, parse_time};
use crate::domain::access::{StoredToken, TokenInfo};
use crate::domain::time::time_text;
use crate::store::{StoreResult, TokenReads, TokenWrites};

/// `sites` is a JSON array of site ids, or NULL for every site.
fn parse_sites(sites: Option<String>) -> StoreResult<Option<Vec<String>>> {
    Ok(sites.as_deref().map(serde_json::from_str).transpose()?)
}

#[async_trait]
impl<C: Connection> TokenReads for Session<C> {
    async fn token(&mut self, id: &str) -> StoreResult<Option<StoredToken>> {
        let row: Option<(String, Option<String>, Vec<u8>)> = sqlx::query_as(
            "SELECT role, sites, hash FROM tokens WHERE id = ? AND revoked_at IS NULL",
        )
        .bind(id)
        .fetch_optional(self.conn())
        .await?;
        row.map(|(role, sites, hash)| {
            Ok(StoredToken {
                role: parse_text(&role)?,
                sites: parse_sites(sites)?,
                hash,
            })
        })
        .transpose()
    }

    async fn tokens(&mut self) -> StoreResult<Vec<TokenInfo>> {
        let rows: Vec<(
            String,
            String,
            String,
            Option<String>,
            String,
            Option<String>,
        )> = sqlx::query_as(
            "SELECT id, name, role, sites, created_at, revoked_at FROM tokens \
                 ORDER BY created_at, id",
        )
        .fetch_all(self.conn())
        .await?;
        rows.into_iter()
            .map(|(id, name, role, sites, created_at, revoked_at)| {
                Ok(TokenInfo {
                    id,
                    name,
                    role: parse_text(&role)?,
                    sites: parse_sites(sites)?,
                    created_at: parse_time(&created_at)?,
                    revoked_at: revoked_at.as_deref().map(parse_time).transpose()?,
                })
            })
            .collect()
    }

    async fn has_tokens(&mut self) -> StoreResult<bool> {
        Ok(sqlx::query_scalar("SELECT EXISTS (SELECT 1 FROM tokens)")
            .fetch_one(self.conn())
            .await?)
    }
}

#[async_trait]
impl TokenWrites for Session<WriteTx> {
    async fn insert_token(&mut self, token: &TokenInfo, hash: &[u8]) -> StoreResult<()> {
        let sites = token
            .sites
            .as_ref()
            .map(serde_json::to_string)
            .transpose()?;
        sqlx::query(
            "INSERT INTO tokens (id, name, role, sites, hash, created_at) VALUES (?, ?, ?, ?, ?, ?)",
        )
        .bind(&token.id)
        .bind(&token.name)
        .bind(token.role.as_ref())
        .bind(sites)
        .bind(hash)
        .bind(time_text(&token.created_at))
        .execute(self.conn())
        .await?;
        Ok(())
    }

    async fn revoke_token(&mut self, id: &str, at: DateTime<FixedOffset>) -> StoreResult<bool> {
        let done =
            sqlx::query("UPDATE tokens SET revoked_at = ? WHERE id = ? AND revoked_at IS NULL")
                .bind(time_text(&at))
                .bind(id)
                .execute(self.conn())
                .await?;
        Ok(done.rows_affected() > 0)
    }
}
