//! Every bad input is answered with the JSON error shape, names its field, and
//! leaves nothing stored.

use crate::helpers::*;
use caisson_watch::domain::reading::{NewReading, Recorded};
use caisson_watch::domain::site::Site;
use caisson_watch::model::{Plan, PlanStep};
use chrono::TimeDelta;
use reqwest::StatusCode;
use serde_json::{Value, json};

/// A site with one reading, 100 m³ in every chamber, two hours ago.
async fn site_with_a_reading() -> TestApp {
    let app = TestApp::start().await;
    app.create_site().await;
    app.record(&NewReading {
        chambers: all_chambers(100.0),
        ..reading(hours_ago(2.0), 5.0)
    })
    .await;
    app
}

fn later() -> NewReading {
    NewReading {
        chambers: all_chambers(101.0),
        ..reading(hours_ago(1.0), 5.1)
    }
}

/// Posts `body` as written and checks the refusal and that nothing changed.
async fn assert_refused(
    app: &TestApp,
    body: &str,
    status: StatusCode,
    field: Option<&str>,
) -> String {
    let readings = app.readings().await;
    let prediction = app.prediction().await.body;
    let reply = app
        .post_raw(ADMIN, &format!("/api/v1/sites/{SITE}/readings"), body)
        .await;
    let error = reply.error(status);
    assert_eq!(error.field.as_deref(), field, "{}", error.message);
    assert_eq!(
        app.readings().await,
        readings,
        "a refused reading was stored"
    );
    assert_eq!(
        app.prediction().await.body,
        prediction,
        "the prediction changed"
    );
    error.message
}

/// `later()` with one field of its JSON replaced.
fn later_with(key: &str, value: Value) -> String {
    let mut body = serde_json::to_value(later()).unwrap();
    body[key] = value;
    body.to_string()
}

#[tokio::test]
async fn malformed_json_is_a_400() {
    let app = site_with_a_reading().await;
    let message = assert_refused(&app, r#"{"taken_at": "#, StatusCode::BAD_REQUEST, None).await;
    assert!(message.starts_with("malformed JSON"), "{message}");
    assert_refused(&app, "depth_m=5", StatusCode::BAD_REQUEST, None).await;
}

#[tokio::test]
async fn bytes_after_the_json_body_make_it_malformed_and_store_nothing() {
    let app = site_with_a_reading().await;
    let body = serde_json::to_string(&later()).unwrap();
    for tail in ["xyz", &body] {
        let message = assert_refused(
            &app,
            &format!("{body}{tail}"),
            StatusCode::BAD_REQUEST,
            None,
        )
        .await;
        assert!(message.starts_with("malformed JSON"), "{message}");
    }
}

#[tokio::test]
async fn a_reading_without_taken_at_is_refused() {
    let app = site_with_a_reading().await;
    let mut body = serde_json::to_value(later()).unwrap();
    body.as_object_mut().unwrap().remove("taken_at");
    let message = assert_refused(
        &app,
        &body.to_string(),
        StatusCode::UNPROCESSABLE_ENTITY,
        Some("taken_at"),
    )
    .await;
    assert!(message.contains("taken_at"), "{message}");
}

#[tokio::test]
async fn a_taken_at_without_offset_or_far_ahead_is_refused() {
    let app = site_with_a_reading().await;
    let naive = later_with("taken_at", json!("2026-12-01T08:00:00"));
    assert_refused(
        &app,
        &naive,
        StatusCode::UNPROCESSABLE_ENTITY,
        Some("taken_at"),
    )
    .await;
    let ahead = NewReading {
        taken_at: hours_ago(0.0) + TimeDelta::minutes(11),
        ..later()
    };
    let body = serde_json::to_string(&ahead).unwrap();
    let message = assert_refused(
        &app,
        &body,
        StatusCode::UNPROCESSABLE_ENTITY,
        Some("taken_at"),
    )
    .await;
    assert!(message.contains("10 minutes"), "{message}");
    // A tablet clock a few minutes fast is fine.
    let slightly = NewReading {
        taken_at: hours_ago(0.0) + TimeDelta::minutes(8),
        ..later()
    };
    app.record(&slightly).await;
}

#[tokio::test]
async fn depths_and_tilts_out_of_range_or_not_numbers_are_refused() {
    let app = site_with_a_reading().await;
    for (key, value) in [
        ("depth_m", json!(-0.1)),
        ("depth_m", json!(200.5)),
        ("depth_m", json!("NaN")),
        ("depth_m", json!(null)),
        ("tilt_ns_deg", json!(10.5)),
        ("tilt_ew_deg", json!(-10.01)),
        ("tilt_ew_deg", json!("Infinity")),
    ] {
        let body = later_with(key, value);
        assert_refused(&app, &body, StatusCode::UNPROCESSABLE_ENTITY, Some(key)).await;
    }
}

#[tokio::test]
async fn bad_chamber_volumes_and_ids_are_refused_naming_the_chamber() {
    let app = site_with_a_reading().await;
    let cases = [
        (
            json!([{"id": "C1", "excavated_m3": -1.0}]),
            "chambers[0].excavated_m3",
        ),
        (
            json!([{"id": "C1", "excavated_m3": "lots"}]),
            "chambers[0].excavated_m3",
        ),
        (
            json!([{"id": "C1", "excavated_m3": 101.0}, {"id": "C99", "excavated_m3": 1.0}]),
            "chambers[1].id",
        ),
        (
            json!([{"id": "C2", "excavated_m3": 101.0}, {"id": "C2", "excavated_m3": 102.0}]),
            "chambers[1].id",
        ),
        (
            json!([{"id": "C1", "excavated_m3": 101.0, "extra": 1}]),
            "chambers[0].extra",
        ),
    ];
    for (chambers, field) in cases {
        let body = later_with("chambers", chambers);
        assert_refused(&app, &body, StatusCode::UNPROCESSABLE_ENTITY, Some(field)).await;
    }
    let unknown_field = later_with("temperature_c", json!(21));
    assert_refused(
        &app,
        &unknown_field,
        StatusCode::UNPROCESSABLE_ENTITY,
        Some("temperature_c"),
    )
    .await;
}

#[tokio::test]
async fn a_volume_below_an_earlier_reading_is_refused_since_a_correction_is_a_new_reading() {
    let app = site_with_a_reading().await;
    let lower = NewReading {
        chambers: vec![chamber("C1", 101.0), chamber("C3", 99.5)],
        ..later()
    };
    let body = serde_json::to_string(&lower).unwrap();
    let message = assert_refused(
        &app,
        &body,
        StatusCode::UNPROCESSABLE_ENTITY,
        Some("chambers[1].excavated_m3"),
    )
    .await;
    assert!(
        message.contains("C3") && message.contains("100"),
        "{message}"
    );
}

#[tokio::test]
async fn a_late_reading_above_a_later_one_is_refused() {
    let app = site_with_a_reading().await;
    app.record(&later()).await;
    // Taken between the two, but with more dug out of C2 than the later 101 m³.
    let late = NewReading {
        chambers: vec![chamber("C2", 104.0)],
        ..reading(hours_ago(1.5), 5.05)
    };
    let body = serde_json::to_string(&late).unwrap();
    let message = assert_refused(
        &app,
        &body,
        StatusCode::UNPROCESSABLE_ENTITY,
        Some("chambers[0].excavated_m3"),
    )
    .await;
    assert!(message.contains("later"), "{message}");
    // Between its neighbours it is welcome.
    let fits = NewReading {
        chambers: vec![chamber("C2", 100.5)],
        ..late
    };
    app.post_reading(ADMIN, &fits)
        .await
        .expect::<Recorded>(StatusCode::CREATED);
}

#[tokio::test]
async fn a_body_over_the_limit_is_a_413() {
    let app = site_with_a_reading().await;
    let note = "x".repeat(app.config.body_limit_bytes + 1);
    let body = later_with("note", json!(note));
    let error = assert_refused(&app, &body, StatusCode::PAYLOAD_TOO_LARGE, None).await;
    assert!(!error.is_empty());
}

#[tokio::test]
async fn a_bad_plan_is_refused_naming_the_step() {
    let app = site_with_a_reading().await;
    let prediction = app.prediction().await.body;
    let plan = |hours: f64, chamber: &str| Plan {
        steps: vec![PlanStep {
            hours,
            rates_m3_per_h: [(chamber.to_string(), 1.0)].into(),
        }],
    };
    for (plan, field) in [
        (plan(0.0, "C1"), "steps[0].hours"),
        (plan(2.0, "C42"), "steps[0].rates_m3_per_h.C42"),
        (Plan { steps: vec![] }, "steps"),
    ] {
        let error = app
            .put(ADMIN, &format!("/api/v1/sites/{SITE}/plan"), &plan)
            .await
            .error(StatusCode::UNPROCESSABLE_ENTITY);
        assert_eq!(error.field.as_deref(), Some(field));
    }
    assert_eq!(app.prediction().await.body, prediction);
}

#[tokio::test]
async fn a_bad_site_config_is_refused_and_no_site_is_made() {
    let app = TestApp::start().await;
    let sites = app.get(ADMIN, "/api/v1/sites").await.body;
    let mut gap = serde_json::to_value(site_config()).unwrap();
    gap["soil"]["layers"][1]["top_m"] = json!(2.0);
    let error = app
        .post(ADMIN, "/api/v1/sites", &gap)
        .await
        .error(StatusCode::UNPROCESSABLE_ENTITY);
    assert_eq!(error.field.as_deref(), Some("soil.layers[1].top_m"));
    let error = app
        .post(ADMIN, "/api/v1/sites?id=Not%20A%20Slug", &site_config())
        .await
        .error(StatusCode::UNPROCESSABLE_ENTITY);
    assert_eq!(error.field.as_deref(), Some("id"));
    assert_eq!(app.get(ADMIN, "/api/v1/sites").await.body, sites);

    // A taken id is a conflict; without an id one is made from the name.
    app.create_site().await;
    app.post(ADMIN, &format!("/api/v1/sites?id={SITE}"), &site_config())
        .await
        .error(StatusCode::CONFLICT);
    let named: Site = app
        .post(ADMIN, "/api/v1/sites", &site_config())
        .await
        .expect(StatusCode::CREATED);
    assert_eq!(named.id, "sb-pump-station-shanghai-idealised-from");
}

#[tokio::test]
async fn a_bad_simulation_request_is_a_422_naming_the_field() {
    let app = TestApp::start().await;
    let mut request = sb_case();
    request["state"] = json!({"depth_m": 3.0, "excavated_m3": {"C1": -5.0}});
    request["plan"] = request["replay_plan"].take();
    let request =
        json!({"site": request["site"], "state": request["state"], "plan": request["plan"]});
    let error = app
        .post(ADMIN, "/api/v1/simulate", &request)
        .await
        .error(StatusCode::UNPROCESSABLE_ENTITY);
    assert_eq!(error.field.as_deref(), Some("state.excavated_m3.C1"));
}

#[tokio::test]
async fn a_control_character_in_any_free_text_is_a_422_naming_the_field_on_either_backend() {
    let app = TestApp::start().await;
    app.create_site().await;
    let stored = app
        .record(&NewReading {
            chambers: all_chambers(100.0),
            ..reading(hours_ago(2.0), 5.0)
        })
        .await
        .reading;
    let site = format!("/api/v1/sites/{SITE}");
    let nul = "bad \u{0} text";
    let mut named = serde_json::to_value(site_config()).unwrap();
    named["name"] = json!(nul);
    let mut layered = serde_json::to_value(site_config()).unwrap();
    layered["soil"]["layers"][1]["name"] = json!("clay\u{1b}[31m");
    let until = (chrono::Utc::now() + TimeDelta::hours(2)).to_rfc3339();
    let cases = [
        (
            format!("{site}/readings"),
            later_with("note", json!(nul)),
            "note",
        ),
        (
            format!("{site}/readings"),
            later_with("client_id", json!(nul)),
            "client_id",
        ),
        (
            format!("{site}/readings/{}/void", stored.id),
            json!({"reason": nul}).to_string(),
            "reason",
        ),
        (
            format!("{site}/silences"),
            json!({"until": until, "reason": nul}).to_string(),
            "reason",
        ),
        (
            "/api/v1/tokens".into(),
            json!({"name": nul, "role": "viewer"}).to_string(),
            "name",
        ),
        ("/api/v1/sites?id=other".into(), named.to_string(), "name"),
        (
            "/api/v1/sites?id=other".into(),
            layered.to_string(),
            "soil.layers[1].name",
        ),
        (
            format!("{site}/webhooks"),
            json!({"url": "http://example.com/\u{0}"}).to_string(),
            "url",
        ),
    ];
    for (path, body, field) in cases {
        let error = app
            .post_raw(ADMIN, &path, &body)
            .await
            .error(StatusCode::UNPROCESSABLE_ENTITY);
        assert_eq!(
            error.field.as_deref(),
            Some(field),
            "{path}: {}",
            error.message
        );
        assert!(
            error.message.contains("control character"),
            "{}",
            error.message
        );
    }
    // Nor in a path's ids.
    for (method, path) in [
        (reqwest::Method::GET, "/api/v1/sites/a%00b".to_string()),
        (reqwest::Method::DELETE, "/api/v1/tokens/%00".into()),
        (reqwest::Method::DELETE, format!("{site}/webhooks/x%00")),
    ] {
        let reply = app.send(method, &path, Some(ADMIN), None, None).await;
        assert_eq!(
            reply.error(StatusCode::BAD_REQUEST).code,
            "bad_request",
            "{path}"
        );
    }
    // A config change is a PUT.
    let error = app
        .put(ADMIN, &site, &named)
        .await
        .error(StatusCode::UNPROCESSABLE_ENTITY);
    assert_eq!(error.field.as_deref(), Some("name"));
    // Nothing of it was stored; tab and line breaks still are.
    assert_eq!(app.readings().await, vec![stored]);
    let lines = NewReading {
        note: Some("line one\r\nline two\tend".into()),
        ..later()
    };
    let kept = app.record(&lines).await.reading;
    assert_eq!(kept.note, lines.note);
}
