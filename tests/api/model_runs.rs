//! Runs of the model are bounded in number, and a simulation whose request timed
//! out stops (issue 14).

use std::time::Duration;

use crate::helpers::{ADMIN, SITE, TestApp, eventually, hours_ago, reading};
use reqwest::StatusCode;
use serde_json::{Value, json};

/// The SB simulation, made slow: each chamber split in four (64 in all),
/// undamped, dug lopsided for 60 days, so that it follows a long oscillating
/// slide. A debug build takes about 3.3 s here.
fn slow_simulation() -> Value {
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
    request["plan"] = json!({"steps": vec![step; 120]});
    request["output_interval_min"] = json!(60);
    request
}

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
    let app = TestApp::start_with(|c| c.model_runs = Some(1)).await;
    let request = slow_simulation();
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
        c.request_timeout_s = 1;
    })
    .await;
    let timed_out = app
        .post(ADMIN, "/api/v1/simulate", &slow_simulation())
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

#[tokio::test]
async fn a_void_waiting_for_the_model_holds_up_no_other_write() {
    let app = TestApp::start_with(|c| c.model_runs = Some(1)).await;
    app.create_site().await;
    let first = app.record(&reading(hours_ago(2.0), 4.0)).await.reading;
    app.record(&reading(hours_ago(1.0), 4.1)).await;

    // A slow simulation takes the one run of the model.
    let slow = slow_simulation();
    let simulation = app.post(ADMIN, "/api/v1/simulate", &slow);
    let rest = async {
        eventually(
            Duration::from_secs(30),
            "the simulation running",
            || async { (model_runs(&app, "running").await == 1).then_some(()) },
        )
        .await;
        let path = format!("/api/v1/sites/{SITE}/readings/{}/void", first.id);
        let reason = json!({"reason": "typed on the wrong site"});
        let void = app.post(ADMIN, &path, &reason);
        let meanwhile = async {
            eventually(
                Duration::from_secs(30),
                "the void waiting for the model",
                || async { (model_runs(&app, "waiting").await == 1).then_some(()) },
            )
            .await;
            // A write of the whole database, while the void waits for its run.
            app.post(
                ADMIN,
                "/api/v1/tokens",
                &json!({"name": "meanwhile", "role": "viewer"}),
            )
            .await
            .expect::<Value>(StatusCode::CREATED);
            assert_eq!(model_runs(&app, "waiting").await, 1, "the void still waits");
        };
        let (void, ()) = tokio::join!(void, meanwhile);
        void.expect::<Value>(StatusCode::OK);
    };
    let (simulated, ()) = tokio::join!(simulation, rest);
    simulated.expect::<Value>(StatusCode::OK);
    let voided = app.readings().await;
    assert!(
        voided
            .iter()
            .find(|r| r.id == first.id)
            .unwrap()
            .void
            .is_some()
    );
}
