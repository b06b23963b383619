//! The service end to end: sites, readings, predictions, paging, CSV, restart.

use std::collections::BTreeMap;

use crate::helpers::*;
use caisson_watch::domain::access::Role;
use caisson_watch::domain::prediction::{PlanSource, Prediction};
use caisson_watch::domain::reading::{NewReading, Reading, Recorded};
use caisson_watch::domain::site::{Revision, Site};
use caisson_watch::model::{Plan, PlanStep, SimulationRequest, State, assess, simulate};
use caisson_watch::service::DEMO_SITE_ID;
use reqwest::{Method, StatusCode};
use serde_json::Value;

/// Two readings six hours apart; the second leaves C16 out.
async fn two_readings(app: &TestApp) -> (Recorded, Recorded) {
    let morning = hours_ago(7.0);
    let first = app
        .record(&NewReading {
            chambers: all_chambers(100.0),
            ..reading(morning, 5.0)
        })
        .await;
    let mut chambers = all_chambers(112.0);
    chambers.retain(|c| c.id != "C16");
    let second = app
        .record(&NewReading {
            chambers,
            ..reading(morning + chrono::TimeDelta::hours(6), 5.3)
        })
        .await;
    (first, second)
}

fn state(depth_m: f64, volumes: impl Fn(&str) -> f64) -> State {
    State {
        depth_m,
        tilt_ns_deg: 0.01,
        tilt_ew_deg: -0.02,
        excavated_m3: site_config()
            .chambers
            .iter()
            .map(|c| (c.id.clone(), volumes(&c.id)))
            .collect(),
    }
}

fn shift_at(rates: impl Fn(&str) -> f64) -> Plan {
    Plan {
        steps: vec![PlanStep {
            hours: site_config().shift_hours,
            rates_m3_per_h: site_config()
                .chambers
                .iter()
                .map(|c| (c.id.clone(), rates(&c.id)))
                .collect(),
        }],
    }
}

/// What the service must have stored: the model run directly on the same state and plan.
#[track_caller]
fn assert_predicts(prediction: &Prediction, state: &State, plan: &Plan) {
    let expected = simulate(&SimulationRequest {
        site: site_config(),
        state: state.clone(),
        plan: plan.clone(),
        output_interval_min: 10.0,
    })
    .unwrap();
    assert_eq!(&prediction.state, state);
    assert_eq!(&prediction.plan, plan);
    assert_eq!(prediction.simulation, expected);
    assert_eq!(prediction.current, assess(&site_config(), state));
    assert_eq!(prediction.warnings, expected.warnings);
}

#[tokio::test]
async fn the_whole_flow_from_site_to_prediction_matches_a_direct_simulation() {
    let app = TestApp::start().await;
    let site = app.create_site().await;
    assert_eq!((site.id.as_str(), site.revision), (SITE, 1));
    assert_eq!(site.config, site_config());
    let engineer = app.token(Role::Engineer).await;
    let viewer = app.token(Role::Viewer).await;

    // Exactly 6 h apart, whatever second the clock turns between the posts.
    let morning = hours_ago(7.0);
    let posted = NewReading {
        chambers: all_chambers(100.0),
        client_id: Some("6f1c3a52-4d0e-4a57-9d1e-8a4f2b7c9e01".into()),
        note: Some("after the morning shift".into()),
        ..reading(morning, 5.0)
    };
    let first: Recorded = app
        .post_reading(&engineer, &posted)
        .await
        .expect(StatusCode::CREATED);
    // Every posted field comes back, with the offset it was given in.
    assert_eq!(first.reading.taken_at, posted.taken_at);
    assert_eq!(first.reading.taken_at.offset().local_minus_utc(), 8 * 3600);
    assert_eq!(first.reading.chambers, posted.chambers);
    assert_eq!(first.reading.client_id, posted.client_id);
    assert_eq!(first.reading.note, posted.note);
    assert_eq!(first.reading.site_revision, 1);
    // One reading: the default plan digs nothing.
    assert_predicts(
        &first.prediction,
        &state(5.0, |_| 100.0),
        &shift_at(|_| 0.0),
    );

    let mut chambers = all_chambers(112.0);
    chambers.retain(|c| c.id != "C16");
    let second: Recorded = app
        .post_reading(
            &engineer,
            &NewReading {
                chambers,
                ..reading(morning + chrono::TimeDelta::hours(6), 5.3)
            },
        )
        .await
        .expect(StatusCode::CREATED);
    let p = &second.prediction;
    assert_eq!(p.reading_id, second.reading.id);
    assert_eq!(p.site_revision, 1);
    assert_eq!(p.plan_source, PlanSource::Default);
    // C16 keeps its 100 m³; the others dug 12 m³ in 6 h.
    let vol = |id: &str| if id == "C16" { 100.0 } else { 112.0 };
    let rate = |id: &str| if id == "C16" { 0.0 } else { 2.0 };
    assert_predicts(p, &state(5.3, vol), &shift_at(rate));

    // Polling serves the stored prediction, byte for byte the same each time.
    let polled = app
        .get(&viewer, &format!("/api/v1/sites/{SITE}/prediction"))
        .await;
    assert_eq!(polled.expect::<Prediction>(StatusCode::OK), *p);
    let again = app
        .get(&viewer, &format!("/api/v1/sites/{SITE}/prediction"))
        .await;
    assert_eq!(polled.body, again.body);
    let current: Value = serde_json::from_str(&polled.body).unwrap();
    assert!(current["current"]["ks"].is_f64());
    assert_eq!(current["current"]["phase"], "initial");
}

#[tokio::test]
async fn a_late_reading_is_stored_in_taken_at_order_and_the_latest_still_drives_the_prediction() {
    let app = TestApp::start().await;
    app.create_site().await;
    let (first, second) = two_readings(&app).await;
    // An offline tablet syncs a reading taken between the two, with C16 at 105 m³.
    let late = app
        .record(&NewReading {
            chambers: vec![chamber("C1", 106.0), chamber("C16", 105.0)],
            ..reading(hours_ago(4.0), 5.1)
        })
        .await;
    let ids: Vec<i64> = app.readings().await.iter().map(|r| r.id).collect();
    assert_eq!(ids, [first.reading.id, late.reading.id, second.reading.id]);
    let p = late.prediction;
    assert_eq!(p.reading_id, second.reading.id);
    // The latest reading left C16 out, so it now carries the late 105 m³.
    let vol = |id: &str| if id == "C16" { 105.0 } else { 112.0 };
    let rate = |id: &str| if id == "C16" { 5.0 / 6.0 } else { 2.0 };
    assert_predicts(&p, &state(5.3, vol), &shift_at(rate));
}

#[tokio::test]
async fn a_retried_post_stores_nothing_new_and_answers_200_with_the_stored_reading() {
    let app = TestApp::start().await;
    app.create_site().await;
    let posted = NewReading {
        chambers: all_chambers(50.0),
        client_id: Some("tablet-2-reading-0042".into()),
        ..reading(hours_ago(2.0), 4.0)
    };
    let stored = app.record(&posted).await;
    let retried: Recorded = app
        .post_reading(ADMIN, &posted)
        .await
        .expect(StatusCode::OK);
    assert_eq!(retried.reading, stored.reading);
    assert_eq!(retried.prediction, stored.prediction);
    assert_eq!(app.readings().await.len(), 1);
}

#[tokio::test]
async fn a_reading_whose_tablet_hangs_up_before_the_answer_is_stored_and_polled_with_its_prediction()
 {
    let app = TestApp::start().await;
    app.create_site().await;
    let first = app.record(&reading(hours_ago(3.0), 4.0)).await;
    // Polled now, the first prediction is what the server keeps in memory.
    let polled: Prediction = app.prediction().await.expect(StatusCode::OK);
    assert_eq!(polled.reading_id, first.reading.id);

    // While the turn is held here the post waits, until the tablet gives up.
    let turn = app.hold_site_turn().await;
    let later = NewReading {
        client_id: Some("tablet-3-reading-0007".into()),
        ..reading(hours_ago(1.0), 4.1)
    };
    let impatient = reqwest::Client::builder()
        .timeout(std::time::Duration::from_millis(300))
        .build()
        .unwrap();
    let hung_up = impatient
        .post(app.url(&format!("/api/v1/sites/{SITE}/readings")))
        .bearer_auth(ADMIN)
        .json(&later)
        .send()
        .await
        .expect_err("no answer while the turn is held");
    assert!(hung_up.is_timeout(), "{hung_up}");
    drop(turn);

    let within = std::time::Duration::from_secs(5);
    let stored = eventually(within, "the reading is stored", || async {
        let readings = app.readings().await;
        readings
            .into_iter()
            .find(|r| r.client_id == later.client_id)
    })
    .await;
    let polled: Prediction = eventually(within, "the poll shows its prediction", || async {
        let p: Prediction = app.prediction().await.expect(StatusCode::OK);
        (p.reading_id == stored.id).then_some(p)
    })
    .await;
    assert_eq!(polled.state.depth_m, 4.1);
}

#[tokio::test]
async fn a_plan_overrides_the_default_until_the_next_reading() {
    let app = TestApp::start().await;
    app.create_site().await;
    let engineer = app.token(Role::Engineer).await;
    let (_, second) = two_readings(&app).await;
    let plan = Plan {
        steps: vec![
            PlanStep {
                hours: 4.0,
                rates_m3_per_h: BTreeMap::from([("C1".to_string(), 5.0)]),
            },
            PlanStep {
                hours: 2.0,
                rates_m3_per_h: BTreeMap::new(),
            },
        ],
    };
    let planned: Prediction = app
        .put(&engineer, &format!("/api/v1/sites/{SITE}/plan"), &plan)
        .await
        .expect(StatusCode::OK);
    assert_eq!(planned.plan_source, PlanSource::Override);
    assert_eq!(planned.reading_id, second.reading.id);
    let vol = |id: &str| if id == "C16" { 100.0 } else { 112.0 };
    assert_predicts(&planned, &state(5.3, vol), &plan);
    assert_eq!(
        app.prediction().await.expect::<Prediction>(StatusCode::OK),
        planned
    );

    let next = app
        .record(&NewReading {
            chambers: vec![chamber("C1", 113.0)],
            ..reading(hours_ago(0.5), 5.35)
        })
        .await;
    assert_eq!(next.prediction.plan_source, PlanSource::Default);
}

#[tokio::test]
async fn a_config_change_keeps_the_old_revision_and_later_readings_record_the_new_one() {
    let app = TestApp::start().await;
    app.create_site().await;
    let (first, _) = two_readings(&app).await;
    let mut heavier = site_config();
    heavier.caisson.weight_kn += 5000.0;
    let site: Site = app
        .put(ADMIN, &format!("/api/v1/sites/{SITE}"), &heavier)
        .await
        .expect(StatusCode::OK);
    assert_eq!(site.revision, 2);
    assert_eq!(site.config, heavier);
    // The stored prediction is recomputed with the new config at once.
    let p = app.prediction().await.expect::<Prediction>(StatusCode::OK);
    assert_eq!(p.site_revision, 2);
    assert_eq!(p.current, assess(&heavier, &p.state));

    let revisions: Vec<Revision> = app
        .get(ADMIN, &format!("/api/v1/sites/{SITE}/revisions"))
        .await
        .expect(StatusCode::OK);
    let configs: Vec<_> = revisions.iter().map(|r| (r.revision, &r.config)).collect();
    assert_eq!(configs, [(1, &site_config()), (2, &heavier)]);

    let later = app
        .record(&NewReading {
            chambers: vec![chamber("C1", 120.0)],
            ..reading(hours_ago(0.5), 5.4)
        })
        .await;
    assert_eq!(later.reading.site_revision, 2);
    let readings = app.readings().await;
    assert_eq!(readings[0].id, first.reading.id);
    assert_eq!(readings[0].site_revision, 1);
}

#[tokio::test]
async fn a_restart_keeps_sites_readings_predictions_and_tokens() {
    let app = TestApp::start_with_demo().await;
    app.create_site().await;
    let engineer = app.token(Role::Engineer).await;
    two_readings(&app).await;
    let readings = app.readings().await;
    let prediction = app.prediction().await.body;
    let sites = app.get(ADMIN, "/api/v1/sites").await.body;

    let app = app.restart().await;
    assert_eq!(app.readings().await, readings);
    assert_eq!(app.prediction().await.body, prediction);
    assert_eq!(app.get(ADMIN, "/api/v1/sites").await.body, sites);
    let later = NewReading {
        chambers: vec![chamber("C1", 113.0)],
        ..reading(hours_ago(0.5), 5.35)
    };
    app.post_reading(&engineer, &later)
        .await
        .expect::<Recorded>(StatusCode::CREATED);
    // A restart does not seed again: still one site besides the demo.
    let sites: Vec<Site> = app.get(ADMIN, "/api/v1/sites").await.expect(StatusCode::OK);
    assert_eq!(sites.len(), 2);
}

#[tokio::test]
async fn readings_page_by_limit_and_after_in_taken_at_order() {
    let app = TestApp::start().await;
    app.create_site().await;
    for (i, h) in [5.0, 1.0, 3.0, 4.0, 2.0].into_iter().enumerate() {
        app.record(&NewReading {
            note: Some(format!("posted {i}")),
            ..reading(hours_ago(h), 5.0)
        })
        .await;
    }
    let all = app.readings().await;
    let times: Vec<_> = all.iter().map(|r| r.taken_at).collect();
    assert!(times.is_sorted(), "{times:?}");
    let page = |query: String| {
        let app = &app;
        async move {
            app.get(ADMIN, &format!("/api/v1/sites/{SITE}/readings?{query}"))
                .await
                .expect::<Vec<Reading>>(StatusCode::OK)
        }
    };
    assert_eq!(page("limit=2".into()).await, all[..2]);
    assert_eq!(
        page(format!("limit=2&after={}", all[1].id)).await,
        all[2..4]
    );
    assert_eq!(page(format!("after={}", all[3].id)).await, all[4..]);
    let unknown = app
        .get(ADMIN, &format!("/api/v1/sites/{SITE}/readings?after=999"))
        .await
        .error(StatusCode::UNPROCESSABLE_ENTITY);
    assert_eq!(unknown.field.as_deref(), Some("after"));
    let bad = app
        .get(ADMIN, &format!("/api/v1/sites/{SITE}/readings?limit=many"))
        .await
        .error(StatusCode::BAD_REQUEST);
    assert!(bad.message.contains("limit"), "{}", bad.message);
}

#[tokio::test]
async fn readings_come_as_csv_for_spreadsheets() {
    let app = TestApp::start().await;
    app.create_site().await;
    two_readings(&app).await;
    let csv = app
        .send(
            Method::GET,
            &format!("/api/v1/sites/{SITE}/readings"),
            Some(ADMIN),
            None,
            Some("text/csv"),
        )
        .await;
    assert_eq!(csv.status, StatusCode::OK);
    assert!(
        csv.headers["content-type"]
            .to_str()
            .unwrap()
            .starts_with("text/csv")
    );
    let mut rows = csv::Reader::from_reader(csv.body.as_bytes());
    let header = rows.headers().unwrap().clone();
    assert_eq!(
        header.iter().take(3).collect::<Vec<_>>(),
        ["id", "taken_at", "depth_m"]
    );
    assert_eq!(
        header
            .iter()
            .filter(|h| h.ends_with("_excavated_m3"))
            .count(),
        16
    );
    let c16 = header.iter().position(|h| h == "C16_excavated_m3").unwrap();
    let records: Vec<csv::StringRecord> = rows.records().map(Result::unwrap).collect();
    assert_eq!(records.len(), 2);
    assert_eq!(&records[0][c16], "100");
    // Left out of the second reading: an empty cell, as posted.
    assert_eq!(&records[1][c16], "");
    assert_eq!(&records[1][2], "5.3");
}

#[tokio::test]
async fn the_first_start_seeds_the_demo_site_with_history_and_a_prediction() {
    let app = TestApp::start_with_demo().await;
    let site: Site = app
        .get(ADMIN, &format!("/api/v1/sites/{DEMO_SITE_ID}"))
        .await
        .expect(StatusCode::OK);
    // The case's site, back-analysed on its own replayed readings: the factors it
    // was replayed with (1, 1) found again, in a second revision.
    let mut fitted = site.config.clone();
    let factors = &mut fitted.coefficients;
    for factor in [factors.blade_factor, factors.friction_factor] {
        assert!((factor - 1.0).abs() < 0.01, "{factor}");
    }
    (factors.blade_factor, factors.friction_factor) = (1.0, 1.0);
    assert_eq!(fitted, site_config());
    assert_eq!(site.revision, 2);
    let readings: Vec<Reading> = app
        .get(ADMIN, &format!("/api/v1/sites/{DEMO_SITE_ID}/readings"))
        .await
        .expect(StatusCode::OK);
    assert!(readings.len() > 100, "{} readings", readings.len());
    let depths: Vec<f64> = readings.iter().map(|r| r.depth_m).collect();
    // Surveyed with a scatter of millimetres (page_glance), never by centimetres.
    assert!(
        depths.windows(2).all(|w| w[1] > w[0] - 0.02),
        "the replayed caisson only sinks: {depths:?}"
    );
    assert!(
        depths[0] < 4.0 && *depths.last().unwrap() > 12.0,
        "{depths:?}"
    );
    let prediction: Prediction = app
        .get(ADMIN, &format!("/api/v1/sites/{DEMO_SITE_ID}/prediction"))
        .await
        .expect(StatusCode::OK);
    assert_eq!(prediction.reading_id, readings.last().unwrap().id);
    let rates = &prediction.plan.steps[0].rates_m3_per_h;
    assert!(rates.values().all(|r| (r - 1.86).abs() < 0.01), "{rates:?}");
    assert_one_admin_token_was_made(&app).await;
}

#[tokio::test]
async fn a_first_start_without_the_demo_makes_only_the_admin_token() {
    let app = TestApp::start().await;
    assert!(app.config.no_demo, "TestApp starts as `serve --no-demo`");
    let sites: Vec<Site> = app.get(ADMIN, "/api/v1/sites").await.expect(StatusCode::OK);
    assert_eq!(sites.len(), 0);
    assert_one_admin_token_was_made(&app).await;
}

/// The first start made one admin token, besides the configured one.
async fn assert_one_admin_token_was_made(app: &TestApp) {
    let tokens: Vec<Value> = app
        .get(ADMIN, "/api/v1/tokens")
        .await
        .expect(StatusCode::OK);
    assert_eq!(tokens.len(), 1);
    assert_eq!(tokens[0]["role"], "admin");
}

#[tokio::test]
async fn the_openapi_document_is_generated_from_every_route_and_needs_no_token() {
    let app = TestApp::start().await;
    let reply = app
        .send(Method::GET, "/api/v1/openapi.json", None, None, None)
        .await;
    let doc: Value = reply.expect(StatusCode::OK);
    assert!(doc["openapi"].as_str().unwrap().starts_with("3."));
    let paths = doc["paths"].as_object().unwrap();
    for (path, method) in [
        ("/api/v1/health", "get"),
        ("/api/v1/sites", "post"),
        ("/api/v1/sites", "get"),
        ("/api/v1/sites/{site}", "put"),
        ("/api/v1/sites/{site}/readings", "post"),
        ("/api/v1/sites/{site}/readings", "get"),
        ("/api/v1/sites/{site}/prediction", "get"),
        ("/api/v1/sites/{site}/plan", "put"),
        ("/api/v1/simulate", "post"),
        ("/api/v1/tokens", "post"),
    ] {
        assert!(paths[path].get(method).is_some(), "{method} {path}");
    }
    let schemas = &doc["components"]["schemas"];
    assert_eq!(schemas["Reading"]["properties"]["id"]["type"], "integer");
    assert!(schemas["ErrorBody"].is_object());
    assert_eq!(
        doc["components"]["securitySchemes"]["bearer"]["scheme"],
        "bearer"
    );
}

#[tokio::test]
async fn health_answers_without_a_token() {
    let app = TestApp::start().await;
    let health: Value = app
        .send(Method::GET, "/api/v1/health", None, None, None)
        .await
        .expect(StatusCode::OK);
    assert_eq!(health["status"], "ok");
}

#[tokio::test]
async fn the_stateless_simulation_answers_what_the_model_answers() {
    let app = TestApp::start().await;
    let viewer = app.token(Role::Viewer).await;
    let request = SimulationRequest {
        site: site_config(),
        state: state(8.2, |_| 120.0),
        plan: shift_at(|_| 2.0),
        output_interval_min: 30.0,
    };
    let answer = app.post(&viewer, "/api/v1/simulate", &request).await;
    assert_eq!(
        answer.expect::<caisson_watch::model::SimulationResponse>(StatusCode::OK),
        simulate(&request).unwrap()
    );
}

#[tokio::test]
async fn a_prediction_before_any_reading_is_a_404_and_so_is_an_unknown_site() {
    let app = TestApp::start().await;
    app.create_site().await;
    let none = app.prediction().await.error(StatusCode::NOT_FOUND);
    assert!(none.message.contains("no reading yet"), "{}", none.message);
    let plan = shift_at(|_| 1.0);
    app.put(ADMIN, &format!("/api/v1/sites/{SITE}/plan"), &plan)
        .await
        .error(StatusCode::CONFLICT);
    app.get(ADMIN, "/api/v1/sites/nowhere")
        .await
        .error(StatusCode::NOT_FOUND);
    app.post_reading(ADMIN, &reading(hours_ago(1.0), 5.0))
        .await
        .expect::<Recorded>(StatusCode::CREATED);
    app.post(
        ADMIN,
        "/api/v1/sites/nowhere/readings",
        &reading(hours_ago(1.0), 5.0),
    )
    .await
    .error(StatusCode::NOT_FOUND);
}

#[tokio::test]
async fn unknown_routes_and_methods_answer_json_errors() {
    let app = TestApp::start().await;
    let missing = app.get(ADMIN, "/api/v1/nothing-here").await;
    assert_eq!(missing.error(StatusCode::NOT_FOUND).code, "not_found");
    let wrong = app
        .send(Method::DELETE, "/api/v1/health", None, None, None)
        .await;
    assert_eq!(
        wrong.error(StatusCode::METHOD_NOT_ALLOWED).code,
        "method_not_allowed"
    );
}

#[tokio::test]
async fn of_two_config_changes_over_one_revision_the_second_is_a_412_and_nothing_is_lost() {
    let app = TestApp::start().await;
    app.create_site().await;
    let path = format!("/api/v1/sites/{SITE}");
    let got = app.get(ADMIN, &path).await;
    let tag = got.headers["etag"].to_str().unwrap().to_string();
    assert_eq!(tag, "\"r1\"");
    let edit = |name: &str| {
        let mut config = site_config();
        config.name = name.into();
        reqwest::Client::new()
            .put(app.url(&path))
            .bearer_auth(ADMIN)
            .header("if-match", &tag)
            .json(&config)
            .send()
    };
    let (a, b) = tokio::join!(edit("first editor"), edit("second editor"));
    let mut statuses = [a.unwrap().status(), b.unwrap().status()];
    statuses.sort();
    assert_eq!(statuses, [StatusCode::OK, StatusCode::PRECONDITION_FAILED]);
    let revisions: Vec<serde_json::Value> = app
        .get(ADMIN, &format!("{path}/revisions"))
        .await
        .expect(StatusCode::OK);
    assert_eq!(revisions.len(), 2, "one change over revision 1, not two");
    // A stale tag is refused with the code a client acts on; none, or `*`, as before.
    let stale = reqwest::Client::new()
        .put(app.url(&path))
        .bearer_auth(ADMIN)
        .header("if-match", &tag)
        .json(&site_config())
        .send()
        .await
        .unwrap();
    assert_eq!(stale.status(), StatusCode::PRECONDITION_FAILED);
    let body: serde_json::Value = stale.json().await.unwrap();
    assert_eq!(body["error"]["code"], "precondition_failed");
    let plain = app.put(ADMIN, &path, &site_config()).await;
    assert_eq!(plain.status, StatusCode::OK, "{}", plain.body);
    assert_eq!(plain.headers["etag"], "\"r3\"");
}
