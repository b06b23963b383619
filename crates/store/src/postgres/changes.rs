//! What other processes serving the database commit, heard by `LISTEN` on one
//! channel: a site's id or the tokens, so that caches of them are made again.

use std::time::Duration;

use sqlx::PgPool;
use sqlx::postgres::PgListener;
use tokio::sync::mpsc;

use crate::RemoteChange;

/// The channel of the notifications below.
pub(super) const CHANGES: &str = "caisson_watch_changes";

/// Hears the changes other processes commit, until `heard` is dropped. A
/// notification is sent in the transaction of its change, so it is heard after
/// that commit, and only then; whenever the listening connection is (re)made,
/// what was committed meanwhile is unknown: `Missed`.
pub(super) async fn listen(
    pool: &PgPool,
    origin: &str,
    heard: &mpsc::UnboundedSender<RemoteChange>,
) {
    while !heard.is_closed() {
        let mut listener = match PgListener::connect_with(pool).await {
            Ok(listener) => listener,
            Err(e) => {
                tracing::warn!(error = %e, "cannot listen for changes of other processes");
                tokio::time::sleep(Duration::from_secs(1)).await;
                continue;
            }
        };
        if let Err(e) = listener.listen(CHANGES).await {
            tracing::warn!(error = %e, "cannot listen for changes of other processes");
            tokio::time::sleep(Duration::from_secs(1)).await;
            continue;
        }
        heard.send(RemoteChange::Missed).ok();
        loop {
            let next = match listener.try_recv().await {
                // Lost and made again (listening again) by the next call.
                Ok(None) => Some(RemoteChange::Missed),
                Ok(Some(n)) => parse_change(n.payload(), origin),
                Err(e) => {
                    tracing::warn!(error = %e, "lost the changes of other processes");
                    break;
                }
            };
            if let Some(next) = next
                && heard.send(next).is_err()
            {
                return;
            }
        }
    }
}

/// `<origin> site <id>` or `<origin> tokens`; `None` for this store's own.
fn parse_change(payload: &str, origin: &str) -> Option<RemoteChange> {
    let mut parts = payload.splitn(3, ' ');
    if parts.next()? == origin {
        return None;
    }
    match (parts.next()?, parts.next()) {
        ("site", Some(id)) => Some(RemoteChange::Site(id.into())),
        ("tokens", None) => Some(RemoteChange::Tokens),
        _ => Some(RemoteChange::Missed),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_change_is_heard_from_other_stores_only() {
        assert_eq!(parse_change("me site sb-1", "me"), None);
        assert_eq!(
            parse_change("other site sb 1", "me"),
            Some(RemoteChange::Site("sb 1".into()))
        );
        assert_eq!(
            parse_change("other tokens", "me"),
            Some(RemoteChange::Tokens)
        );
        assert_eq!(parse_change("other what", "me"), Some(RemoteChange::Missed));
    }
}
