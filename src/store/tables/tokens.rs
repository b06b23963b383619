//! `tokens`: only the SHA-256 of each token is kept.

use async_trait::async_trait;
use chrono::{DateTime, FixedOffset};

use crate::domain::access::{StoredToken, TokenInfo};
use crate::domain::time::time_text;
use crate::store::rows::{
    StoredTokenRow, TokenRow, sites_text, stored_token_from_row, token_from_row,
};
use crate::store::sql::{Sql, SqlWrite, sql};
use crate::store::{StoreResult, TokenReads, TokenWrites};

#[async_trait]
impl<S: Sql> TokenReads for S {
    async fn token(&mut self, id: &str) -> StoreResult<Option<StoredToken>> {
        let row: Option<StoredTokenRow> =
            sql("SELECT role, sites, hash FROM tokens WHERE id = $1 AND revoked_at IS NULL")
                .bind(id)
                .fetch_optional(self.conn())
                .await?;
        row.map(stored_token_from_row).transpose()
    }

    async fn tokens(&mut self) -> StoreResult<Vec<TokenInfo>> {
        let rows: Vec<TokenRow> = sql(
            "SELECT id, name, role, sites, created_at, revoked_at FROM tokens
             ORDER BY created_at, id",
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
            "INSERT INTO tokens (id, name, role, sites, hash, created_at)
             VALUES ($1, $2, $3, $4, $5, $6)",
        )
        .bind(&token.id)
        .bind(&token.name)
        .bind(token.role.as_ref())
        .bind(sites_text(token)?)
        .bind(hash)
        .bind(time_text(&token.created_at))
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
