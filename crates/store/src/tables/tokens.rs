//! `tokens`: only the SHA-256 of each token is kept.

use async_trait::async_trait;
use chrono::{DateTime, FixedOffset};

use crate::rows::{StoredTokenRow, TokenRow, sites_text, stored_token_from_row, token_from_row};
use crate::sql::{Sql, SqlWrite, sql};
use crate::{StoreResult, TokenReads, TokenWrites};
use caisson_domain::access::{StoredToken, TokenInfo};
use caisson_domain::time::time_text;

#[async_trait]
impl<S: Sql> TokenReads for S {
    async fn token(&mut self, id: &str) -> StoreResult<Option<StoredToken>> {
        let row: Option<StoredTokenRow> =
            // One whose owner was removed is dead, revoked or not.
            sql("SELECT t.role, t.sites, t.hash, t.owner, u.name, u.roles
                 FROM tokens t LEFT JOIN users u ON u.id = t.owner
                 WHERE t.id = $1 AND t.revoked_at IS NULL
                   AND (t.owner IS NULL OR u.id IS NOT NULL)")
            .bind(id)
            .fetch_optional(self.conn())
            .await?;
        row.map(stored_token_from_row).transpose()
    }

    async fn tokens(&mut self) -> StoreResult<Vec<TokenInfo>> {
        let rows: Vec<TokenRow> = sql(
            "SELECT t.id, t.name, t.role, t.sites, t.created_at, t.revoked_at, t.owner, u.name,
                    t.last_used_at
             FROM tokens t LEFT JOIN users u ON u.id = t.owner
             ORDER BY t.created_at, t.id",
        )
        .fetch_all(self.conn())
        .await?;
        rows.into_iter().map(token_from_row).collect()
    }

    async fn has_tokens(&mut self) -> StoreResult<bool> {
        Ok(sql("SELECT EXISTS (SELECT 1 FROM tokens)")
            .scalar(self.conn())
            .await?)
    }
}

#[async_trait]
impl<S: SqlWrite> TokenWrites for S {
    async fn insert_token(&mut self, token: &TokenInfo, hash: &[u8]) -> StoreResult<()> {
        sql(
            "INSERT INTO tokens (id, name, role, sites, hash, created_at, owner)
             VALUES ($1, $2, $3, $4, $5, $6, $7)",
        )
        .bind(&token.id)
        .bind(&token.name)
        .bind(token.role.as_ref())
        .bind(sites_text(token)?)
        .bind(hash)
        .bind(time_text(&token.created_at))
        .bind(token.owner.as_ref().map(|o| o.id.clone()))
        .execute(self.conn())
        .await?;
        Ok(())
    }

    async fn touch_token(&mut self, id: &str, at: DateTime<FixedOffset>) -> StoreResult<()> {
        sql("UPDATE tokens SET last_used_at = $1 WHERE id = $2")
            .bind(time_text(&at))
            .bind(id)
            .execute(self.conn())
            .await?;
        Ok(())
    }

    async fn revoke_token(&mut self, id: &str, at: DateTime<FixedOffset>) -> StoreResult<bool> {
        let done = sql("UPDATE tokens SET revoked_at = $1 WHERE id = $2 AND revoked_at IS NULL")
            .bind(time_text(&at))
            .bind(id)
            .execute(self.conn())
            .await?;
        self.notify("tokens").await?;
        Ok(done > 0)
    }
}
