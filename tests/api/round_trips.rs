//! What a post of a reading costs when PostgreSQL is on another machine: each
//! round trip to it is then a network's (issue 36). A proxy in front of the
//! database counts the service's turns that send statements (what it sends
//! after the database has answered: statements sent together are one) while a
//! post is answered, so that the count cannot creep back up one statement at a
//! time. The pool's checks of a connection (before lending one idle over a
//! second, as under a loaded machine's slow posts, and on taking one back) and
//! the preparing of a statement new to its connection are not counted.

use reqwest::StatusCode;

use crate::helpers::{ADMIN, all_chambers, behind_a_db_proxy, hours_ago, reading};

/// What a post takes now (about 28 before issue 36, then 19): the lock with its
/// transaction's beginning, the site and the reads gathered ahead as one
/// statement, the volumes at the lookback's first reading (not known ahead), the
/// writes as one statement, the commit.
const AT_MOST: u64 = 5;

#[tokio::test]
#[ignore = "needs a PostgreSQL cluster in CAISSON_WATCH_TEST_PG: .ci/run's PostgreSQL pass runs it"]
async fn a_post_of_a_reading_takes_a_handful_of_round_trips_to_postgresql() {
    let (proxy, app) = behind_a_db_proxy().await;
    // A history first, so that a post has neighbours, a prediction and a record.
    for k in 0..3 {
        app.record(&reading(hours_ago(10.0 - k as f64), 5.0 + 0.1 * k as f64))
            .await;
    }
    // The fewest of a few posts: a timer's or the outage watch's statement may
    // fall within one of them.
    let mut fewest = u64::MAX;
    for k in 0..5 {
        let post = reading(hours_ago(4.0 - 0.5 * k as f64), 5.5 + 0.1 * k as f64);
        let post = caisson_watch::domain::reading::NewReading {
            chambers: all_chambers(100.0 + k as f64),
            client_id: Some(format!("tablet-{k}")),
            ..post
        };
        let before = proxy.statements();
        let answer = app.post_reading(ADMIN, &post).await;
        fewest = fewest.min(proxy.statements() - before);
        assert_eq!(answer.status, StatusCode::CREATED, "{}", answer.body);
    }
    assert!(
        fewest <= AT_MOST,
        "a post of a reading took {fewest} round trips to the database (at most {AT_MOST})"
    );
}
