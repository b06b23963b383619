//! What an import costs when PostgreSQL is on another machine (issues 30 and
//! 36): at most one round trip per 100 rows, whatever the rows. The proxy of
//! `round_trips.rs` counts the turns of each connection while the import is
//! answered: on PostgreSQL a site write reads and writes on the one connection
//! that holds the site's lock, the busiest, while the timers', the outage
//! watch's and the background job's statements meanwhile go to others (as many
//! as the import, in a debug build).

use reqwest::StatusCode;

use crate::feeds::csv_of;
use crate::helpers::{ADMIN, SITE, all_chambers, behind_a_db_proxy, hours_ago, reading};
use caisson_watch::domain::reading::{Imported, NewReading};

/// Rows imported: 500 hours of 10-minute readings, which pass 41 shift ends.
const ROWS: usize = 3_000;
/// What an import takes whatever its rows (24 now): the site's lock with its
/// transaction's beginning, the reads of the checks and of the model, the
/// count, the prediction's and the alerts' writes, the commit.
const BESIDES_THE_ROWS: u64 = 30;

#[tokio::test]
#[ignore = "needs a PostgreSQL cluster in CAISSON_WATCH_TEST_PG: .ci/run's PostgreSQL pass runs it"]
async fn an_import_takes_at_most_a_round_trip_per_hundred_rows_to_postgresql() {
    let (proxy, app) = behind_a_db_proxy().await;
    // Posts first, so that the import has neighbours, a prediction and a record
    // of forecasts to score the shifts it passes against.
    for k in 0..3 {
        let post = NewReading {
            chambers: all_chambers(50.0 + k as f64),
            ..reading(hours_ago(510.0 - k as f64), 5.0)
        };
        app.record(&post).await;
    }
    let rows: Vec<NewReading> = (0..ROWS)
        .map(|k| NewReading {
            chambers: all_chambers(100.0 + 0.1 * k as f64),
            client_id: Some(format!("row-{k}")),
            ..reading(hours_ago(500.0 - k as f64 / 6.0), 5.0 + 0.001 * k as f64)
        })
        .collect();
    let before = proxy.turns_by_connection();
    let imported: Imported = app
        .post_csv(
            ADMIN,
            &format!("/api/v1/sites/{SITE}/readings"),
            &csv_of(&rows),
        )
        .await
        .expect(StatusCode::CREATED);
    let after = proxy.turns_by_connection();
    let busiest = after
        .iter()
        .enumerate()
        .map(|(i, turns)| turns - before.get(i).unwrap_or(&0));
    let turns = busiest.max().unwrap_or_default();
    assert_eq!(imported.imported, ROWS, "{imported:?}");
    let at_most = ROWS as u64 / 100 + BESIDES_THE_ROWS;
    assert!(
        turns <= at_most,
        "an import of {ROWS} rows took {turns} round trips to the database (at most {at_most})"
    );
}
