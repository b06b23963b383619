//! Who is acting: the name a write is recorded by (a reading's `recorded_by`, an
//! audit entry's `by`, a silence's or an acknowledgement's `by`, a re-fit's
//! requester). A type apart from the other texts a use case and a store write
//! take, so that none is passed for it; made only where the acting identity is
//! known: a caller's when the request's token or session is checked (service's
//! `access` and `people`), the service's own for its feeds and seed, and one
//! read back where a row kept it (a re-fit asked for by a post). What it is
//! recorded as is the text the audit trail and the API have always shown.

use std::borrow::Cow;

use super::people::User;

#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Actor(Cow<'static, str>);

impl Actor {
    /// The holder of `CAISSON_WATCH_ADMIN_TOKEN`: that token is never stored, so
    /// it has no id.
    pub const ADMIN_ENV: Actor = Actor(Cow::Borrowed("admin-env"));

    /// A stored token's holder, by the token's id.
    pub fn token(id: &str) -> Self {
        Self(Cow::Owned(id.to_string()))
    }

    /// A person signed in with a session: `user:<name>`.
    pub fn session(user: &User) -> Self {
        Self(Cow::Owned(format!("user:{}", user.name)))
    }

    /// The service itself, as one of its parts (`seed`, `feed:file`).
    pub const fn service(part: &'static str) -> Self {
        Self(Cow::Borrowed(part))
    }

    /// As a row recorded it, to act again in its name (a re-fit run later for
    /// the post that made it due).
    pub fn recorded(text: String) -> Self {
        Self(Cow::Owned(text))
    }

    pub fn as_str(&self) -> &str {
        &self.0
    }
}

impl std::fmt::Display for Actor {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(&self.0)
    }
}
