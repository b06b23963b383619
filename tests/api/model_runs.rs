//! Runs of the model are bounded in number, and a simulation whose request timed
//! out stops (issue 14).

use std::time::Duration;

use crate::helpers::{ADMIN, Reply, SITE, TestApp, eventually, hours_ago, reading, site_config};
use reqwest::StatusCode;
use serde_json::{Value, json};

/// The SB simulation, made slow: each chamber split in four (64 in all),
/// undamped, dug lopsided for `days`, so that it follows a long oscillating
/// slide. A debug build takes about 3.3 s for 60 days.
fn slow_simulation(days: usize) -> Value {
    let worked: Value =
        serde_json::from_str(include_str!("../../cases/sb-worked-values.json")).unwrap();
    let mut request = worked["simulation"]["request"].clone();
    let coefficients = &mut request["site"]["coefficients"];
    coefficients["sinking_damping_per_s"] = json!(1e-9);
    coefficients["tilt_damping_per_s"] = json!(1e-9);
    let (mut chambers, mut volumes, mut rates) = (vec![], json!({}), json!({}));
    for (i, chamber) in request["site"]["chambers"]
        .as_array()
        .unwrap()
        .iter()
        .enumerate()
    {
        let id = chamber["id"].as_str().unwrap();
        for k in 0..4 {
            let part = format!("{id}.{k}");
            let mut quarter = chamber.clone();
            quarter["id"] = json!(part);
            quarter["plan_area_m2"] = json!(chamber["plan_area_m2"].as_f64().unwrap() / 4.0);
            quarter["blade_length_m"] = json!(chamber["blade_length_m"].as_f64().unwrap() / 4.0);
            chambers.push(quarter);
            volumes[&part] = json!(request["state"]["excavated_m3"][id].as_f64().unwrap() / 4.0);
            rates[&part] = json!(if i % 3 == 0 { 25.0 } else { 0.0 });
        }
    }
    request["site"]["chambers"] = json!(chambers);
    request["state"]["excavated_m3"] = volumes;
    let step = json!({"hours": 12, "rates_m3_per_h": rates});
    request["plan"] = json!({"steps": vec![step; 2 * days]});
    request["output_interval_min"] = json!(60);
    request
}

/// Long enough that a few requests' turns (the metrics, a waiting write) fall
/// within one run, even on a loaded machine, where the model slows as much.
const HOLDING_DAYS: usize = 30;

/// `caisson_model_runs{state}` as scraped now.
async fn model_runs(app: &TestApp, state: &str) -> i64 {
    let text = app.get(ADMIN, "/metrics").await.body;
    let prefix = format!("caisson_model_runs{{state=\"{state}\"}} ");
    text.lines()
        .find_map(|l| l.strip_prefix(&prefix))
        .unwrap_or_else(|| panic!("no {prefix} in {text}"))
        .parse()
        .unwrap()
}

#[tokio::test]
async fn simulations_beyond_the_bound_wait_their_turn_and_are_all_answered() {
    // The second waits out the first: on two cores shared with the rest of the
    // suite (browsers among it) the pair may take longer than the default 30 s
    // request timeout, which is not what this test is about.
    let app = TestApp::start_with(|c| {
        c.model_runs = Some(1);
        c.request_timeout_s = 300.0;
    })
    .await;
    let request = slow_simulation(HOLDING_DAYS);
    let posts = (0..2).map(|_| app.post(ADMIN, "/api/v1/simulate", &request));
    let all = futures_util::future::join_all(posts);
    let watch = async {
        eventually(
            Duration::from_secs(30),
            "one running, one waiting",
            || async {
                let seen = (
                    model_runs(&app, "running").await,
                    model_runs(&app, "waiting").await,
                );
                assert!(seen.0 <= 1, "more runs than the bound: {seen:?}");
                (seen == (1, 1)).then_some(())
            },
        )
        .await
    };
    let (replies, ()) = tokio::join!(all, watch);
    for reply in replies {
        reply.expect::<Value>(StatusCode::OK);
    }
    assert_eq!(model_runs(&app, "running").await, 0);
}

#[tokio::test]
async fn a_simulation_whose_request_timed_out_stops_running() {
    let app = TestApp::start_with(|c| {
        c.model_runs = Some(1);
        // Well under the run's time: with the model built optimised even in
        // tests, 60 days take about half a second on this machine.
        c.request_timeout_s = 0.2;
    })
    .await;
    let timed_out = app
        .post(ADMIN, "/api/v1/simulate", &slow_simulation(60))
        .await;
    assert_eq!(
        timed_out.status,
        StatusCode::SERVICE_UNAVAILABLE,
        "{}",
        timed_out.body
    );
    // Left to run, it would hold the one run for seconds more.
    eventually(Duration::from_millis(1000), "the run given up", || async {
        (model_runs(&app, "running").await == 0).then_some(())
    })
    .await;
}

/// Runs `write` while a slow simulation holds the one run of the model, and checks
/// that a write of the whole database (a new token) is answered while `write`
/// waits for its turn of the model: so `write` holds no write transaction then.
async fn waits_for_the_model_alone(app: &TestApp, write: impl Future<Output = Reply>) -> Reply {
    let slow = slow_simulation(HOLDING_DAYS);
    let simulation = app.post(ADMIN, "/api/v1/simulate", &slow);
    let rest = async {
        eventually(
            Duration::from_secs(30),
            "the simulation running",
            || async { (model_runs(app, "running").await == 1).then_some(()) },
        )
        .await;
        let meanwhile = async {
            eventually(
                Duration::from_secs(30),
                "the write waiting for the model",
                || async { (model_runs(app, "waiting").await == 1).then_some(()) },
            )
            .await;
            app.post(
                ADMIN,
                "/api/v1/tokens",
                &json!({"name": "meanwhile", "role": "viewer"}),
            )
            .await
            .expect::<Value>(StatusCode::CREATED);
            assert_eq!(model_runs(app, "waiting").await, 1, "the write still waits");
        };
        tokio::join!(write, meanwhile).0
    };
    let (simulated, written) = tokio::join!(simulation, rest);
    simulated.expect::<Value>(StatusCode::OK);
    written
}

#[tokio::test]
async fn a_void_waiting_for_the_model_holds_up_no_other_write() {
    let app = TestApp::start_with(|c| c.model_runs = Some(1)).await;
    app.create_site().await;
    let first = app.record(&reading(hours_ago(2.0), 4.0)).await.reading;
    app.record(&reading(hours_ago(1.0), 4.1)).await;
    let path = format!("/api/v1/sites/{SITE}/readings/{}/void", first.id);
    let reason = json!({"reason": "typed on the wrong site"});
    waits_for_the_model_alone(&app, app.post(ADMIN, &path, &reason))
        .await
        .expect::<Value>(StatusCode::OK);
    let first = app.readings().await.into_iter().find(|r| r.id == first.id);
    let void = first
        .and_then(|r| r.void)
        .expect("the first reading voided");
    assert_eq!(void.reason, "typed on the wrong site");
}

#[tokio::test]
async fn an_import_waiting_for_the_model_holds_up_no_other_write() {
    let app = TestApp::start_with(|c| c.model_runs = Some(1)).await;
    app.create_site().await;
    app.record(&reading(hours_ago(2.0), 4.0)).await;
    app.record(&reading(hours_ago(1.0), 4.1)).await;
    let csv = app.readings_csv(SITE).await;
    let path = "/api/v1/sites/moved/readings";
    app.post(ADMIN, "/api/v1/sites?id=moved", &site_config())
        .await
        .expect::<Value>(StatusCode::CREATED);
    let imported: Value = waits_for_the_model_alone(&app, app.post_csv(ADMIN, path, &csv))
        .await
        .expect(StatusCode::CREATED);
    assert_eq!(imported["imported"], 2, "{imported}");
    // The prediction is of the latest reading as stored.
    let latest: Vec<Value> = app.get(ADMIN, path).await.expect(StatusCode::OK);
    assert_eq!(
        imported["prediction"]["reading_id"], latest[1]["id"],
        "{imported}"
    );
}
