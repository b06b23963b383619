//! `users` and `sessions`: a password only as its argon2id hash, a session only as
//! the SHA-256 of its secret.

use async_trait::async_trait;
use chrono::{DateTime, FixedOffset};

use crate::sql::{Query, Sql, SqlWrite, sql};
use crate::{StoreResult, UserReads, UserWrites, parse_time};
use caisson_domain::people::{OidcLink, StoredSession, User};
use caisson_domain::time::time_text;

type UserRow = (
    String,
    String,
    Option<String>,
    String,
    String,
    Option<String>,
    Option<String>,
);

/// The columns of a `UserRow`, of `users` as `u`.
macro_rules! user_columns {
    () => {
        "u.id, u.name, u.email, u.roles, u.created_at, u.oidc_issuer, u.oidc_subject"
    };
}

fn user_from_row(
    (id, name, email, roles, created_at, issuer, subject): UserRow,
) -> StoreResult<User> {
    Ok(User {
        id,
        name,
        email,
        roles: serde_json::from_str(&roles)?,
        created_at: parse_time(&created_at)?,
        oidc: issuer
            .zip(subject)
            .map(|(issuer, subject)| OidcLink { issuer, subject }),
    })
}

/// The user `query` (of `user_columns!`) finds, if any.
async fn one_user(s: &mut impl Sql, query: Query<'_>) -> StoreResult<Option<User>> {
    let row: Option<UserRow> = query.fetch_optional(s.conn()).await?;
    row.map(user_from_row).transpose()
}

#[async_trait]
impl<S: Sql> UserReads for S {
    async fn users(&mut self) -> StoreResult<Vec<User>> {
        let rows: Vec<UserRow> = sql(concat!(
            "SELECT ",
            user_columns!(),
            " FROM users u ORDER BY u.name"
        ))
        .fetch_all(self.conn())
        .await?;
        rows.into_iter().map(user_from_row).collect()
    }

    async fn user(&mut self, id: &str) -> StoreResult<Option<User>> {
        let query = sql(concat!(
            "SELECT ",
            user_columns!(),
            " FROM users u WHERE u.id = $1"
        ));
        one_user(self, query.bind(id)).await
    }

    async fn user_by_subject(&mut self, link: &OidcLink) -> StoreResult<Option<User>> {
        let query = sql(concat!(
            "SELECT ",
            user_columns!(),
            " FROM users u WHERE u.oidc_issuer = $1 AND u.oidc_subject = $2"
        ));
        one_user(self, query.bind(&link.issuer).bind(&link.subject)).await
    }

    async fn user_by_name(&mut self, name: &str) -> StoreResult<Option<(User, Option<String>)>> {
        let query = sql(concat!(
            "SELECT ",
            user_columns!(),
            " FROM users u WHERE u.name = $1"
        ));
        let Some(user) = one_user(self, query.bind(name)).await? else {
            return Ok(None);
        };
        let hash: Option<(Option<String>,)> = sql("SELECT password_hash FROM users WHERE id = $1")
            .bind(&user.id)
            .fetch_optional(self.conn())
            .await?;
        Ok(Some((user, hash.and_then(|(hash,)| hash))))
    }

    async fn session(&mut self, hash: &[u8]) -> StoreResult<Option<StoredSession>> {
        type Row = (
            String,
            String,
            Option<String>,
            String,
            String,
            Option<String>,
            Option<String>,
            String,
            String,
            String,
        );
        let row: Option<Row> = sql(concat!(
            "SELECT ",
            user_columns!(),
            ", s.csrf, s.created_at, s.last_seen_at
             FROM sessions s JOIN users u ON u.id = s.user_id WHERE s.hash = $1"
        ))
        .bind(hash)
        .fetch_optional(self.conn())
        .await?;
        row.map(
            |(id, name, email, roles, created, issuer, subject, csrf, created_at, last_seen_at)| {
                Ok(StoredSession {
                    user: user_from_row((id, name, email, roles, created, issuer, subject))?,
                    csrf,
                    created_at: parse_time(&created_at)?,
                    last_seen_at: parse_time(&last_seen_at)?,
                })
            },
        )
        .transpose()
    }
}

#[async_trait]
impl<S: SqlWrite> UserWrites for S {
    async fn insert_user(&mut self, user: &User, password_hash: Option<&str>) -> StoreResult<()> {
        sql(
            "INSERT INTO users (id, name, email, password_hash, roles, created_at,
                                oidc_issuer, oidc_subject)
             VALUES ($1, $2, $3, $4, $5, $6, $7, $8)",
        )
        .bind(&user.id)
        .bind(&user.name)
        .bind(user.email.as_deref())
        .bind(password_hash)
        .bind(serde_json::to_string(&user.roles)?)
        .bind(time_text(&user.created_at))
        .bind(user.oidc.as_ref().map(|l| l.issuer.as_str()))
        .bind(user.oidc.as_ref().map(|l| l.subject.as_str()))
        .execute(self.conn())
        .await?;
        Ok(())
    }

    async fn update_user(&mut self, user: &User, password_hash: Option<&str>) -> StoreResult<()> {
        sql("UPDATE users SET email = $2, roles = $3,
                    password_hash = COALESCE($4, password_hash),
                    oidc_issuer = $5, oidc_subject = $6
             WHERE id = $1")
        .bind(&user.id)
        .bind(user.email.as_deref())
        .bind(serde_json::to_string(&user.roles)?)
        .bind(password_hash)
        .bind(user.oidc.as_ref().map(|l| l.issuer.as_str()))
        .bind(user.oidc.as_ref().map(|l| l.subject.as_str()))
        .execute(self.conn())
        .await?;
        // Their roles cap their tokens': other processes read them again.
        self.notify("tokens").await?;
        Ok(())
    }

    async fn delete_user(&mut self, id: &str, at: DateTime<FixedOffset>) -> StoreResult<bool> {
        sql("DELETE FROM sessions WHERE user_id = $1")
            .bind(id)
            .execute(self.conn())
            .await?;
        sql("UPDATE tokens SET revoked_at = $1 WHERE owner = $2 AND revoked_at IS NULL")
            .bind(time_text(&at))
            .bind(id)
            .execute(self.conn())
            .await?;
        let done = sql("DELETE FROM users WHERE id = $1")
            .bind(id)
            .execute(self.conn())
            .await?;
        self.notify("tokens").await?;
        Ok(done > 0)
    }

    async fn insert_session(
        &mut self,
        hash: &[u8],
        user_id: &str,
        csrf: &str,
        at: DateTime<FixedOffset>,
    ) -> StoreResult<()> {
        sql(
            "INSERT INTO sessions (hash, user_id, csrf, created_at, last_seen_at)
             VALUES ($1, $2, $3, $4, $4)",
        )
        .bind(hash)
        .bind(user_id)
        .bind(csrf)
        .bind(time_text(&at))
        .execute(self.conn())
        .await?;
        Ok(())
    }

    async fn touch_session(&mut self, hash: &[u8], at: DateTime<FixedOffset>) -> StoreResult<()> {
        sql("UPDATE sessions SET last_seen_at = $1 WHERE hash = $2")
            .bind(time_text(&at))
            .bind(hash)
            .execute(self.conn())
            .await?;
        Ok(())
    }

    async fn delete_session(&mut self, hash: &[u8]) -> StoreResult<()> {
        sql("DELETE FROM sessions WHERE hash = $1")
            .bind(hash)
            .execute(self.conn())
            .await?;
        Ok(())
    }

    async fn purge_sessions(
        &mut self,
        seen_before: DateTime<FixedOffset>,
        created_before: DateTime<FixedOffset>,
    ) -> StoreResult<()> {
        sql("DELETE FROM sessions WHERE last_seen_at < $1 OR created_at < $2")
            .bind(time_text(&seen_before))
            .bind(time_text(&created_before))
            .execute(self.conn())
            .await?;
        Ok(())
    }

    async fn delete_sessions_of(&mut self, user_id: &str) -> StoreResult<u64> {
        sql("DELETE FROM sessions WHERE user_id = $1")
            .bind(user_id)
            .execute(self.conn())
            .await
    }
}
