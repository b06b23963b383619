//! Issue 12: nothing a user types can break a site, and a reading typed wrong can be
//! voided (API.md, "Readings that can be corrected, and who did what").

use crate::helpers::*;
use caisson_watch::domain::reading::{NewReading, Recorded};
use reqwest::StatusCode;
use serde_json::{Value, json};

/// The SB site with one honest reading an hour ago, 100 m³ in every chamber.
async fn site_with_a_reading() -> TestApp {
    let app = TestApp::start().await;
    app.create_site().await;
    app.record(&NewReading {
        chambers: all_chambers(100.0),
        client_id: Some("first".into()),
        ..reading(hours_ago(1.0), 5.0)
    })
    .await;
    app
}

/// A later reading's JSON with `key` set to `value` (a dotted path into chambers[0]
/// for `chambers.excavated_m3`).
fn later_with(key: &str, value: Value) -> Value {
    let mut body = serde_json::to_value(NewReading {
        chambers: all_chambers(101.0),
        ..reading(hours_ago(0.5), 5.1)
    })
    .unwrap();
    match key {
        "chambers.excavated_m3" => body["chambers"][0]["excavated_m3"] = value,
        _ => body[key] = value,
    }
    body
}

/// Every read of the site answers without a server error.
async fn assert_every_read_answers(app: &TestApp) {
    let site = format!("/api/v1/sites/{SITE}");
    for path in [
        format!("{site}/readings"),
        format!("{site}/prediction"),
        format!("{site}/charts/depth-time.svg"),
        format!("{site}/charts/depth-excavation.svg"),
        format!("{site}/charts/ks-time.svg"),
        format!("{site}/alerts"),
    ] {
        let reply = app.get(ADMIN, &path).await;
        assert!(
            reply.status.is_success(),
            "{path}: {} {}",
            reply.status,
            reply.body
        );
    }
    let csv = app
        .send(
            reqwest::Method::GET,
            &format!("{site}/readings"),
            Some(ADMIN),
            None,
            Some("text/csv"),
        )
        .await;
    assert_eq!(csv.status, StatusCode::OK, "{}", csv.body);
    let calibrated = app
        .post(ADMIN, &format!("{site}/calibrate"), &json!({}))
        .await;
    assert!(
        !calibrated.status.is_server_error(),
        "calibrate: {} {}",
        calibrated.status,
        calibrated.body
    );
}

#[tokio::test]
async fn values_out_of_bounds_are_refused_naming_the_field_and_nothing_is_stored() {
    let app = site_with_a_reading().await;
    let before = app.readings().await;
    // SB: height 15.9 m, design depth 16.9 m, chambers of 114 m².
    let cases = [
        ("taken_at", json!("-0001-01-01T00:00:00Z"), "taken_at"),
        ("taken_at", json!("1999-12-31T23:59:59Z"), "taken_at"),
        ("depth_m", json!(32.9), "depth_m"),
        ("depth_m", json!(-16.0), "depth_m"),
        ("tilt_ns_deg", json!(10.5), "tilt_ns_deg"),
        ("tilt_ew_deg", json!(-10.5), "tilt_ew_deg"),
        (
            "chambers.excavated_m3",
            json!(1e308),
            "chambers[0].excavated_m3",
        ),
        (
            "chambers.excavated_m3",
            json!(3740.0),
            "chambers[0].excavated_m3",
        ),
    ];
    for (key, value, field) in cases {
        let body = later_with(key, value.clone());
        let error = app
            .post(ADMIN, &format!("/api/v1/sites/{SITE}/readings"), &body)
            .await
            .error(StatusCode::UNPROCESSABLE_ENTITY);
        assert_eq!(
            error.field.as_deref(),
            Some(field),
            "{key} = {value}: {}",
            error.message
        );
    }
    assert_eq!(app.readings().await, before, "a refused reading was stored");
    // The edges themselves are readings a site may have.
    app.record(
        &serde_json::from_value(later_with("chambers.excavated_m3", json!(3739.2))).unwrap(),
    )
    .await;
}

#[tokio::test]
async fn extremes_in_every_field_leave_every_read_of_the_site_answering() {
    let app = site_with_a_reading().await;
    let extremes = [
        ("taken_at", json!("-0001-01-01T00:00:00Z")),
        ("taken_at", json!("9999-12-31T23:59:59Z")),
        ("taken_at", json!("2000-01-01T00:00:00Z")),
        ("depth_m", json!(1e308)),
        ("depth_m", json!(-1e308)),
        ("depth_m", json!(32.8)),
        ("depth_m", json!(0.0)),
        ("tilt_ns_deg", json!(1e308)),
        ("tilt_ns_deg", json!(10.0)),
        ("tilt_ew_deg", json!(-10.0)),
        ("chambers.excavated_m3", json!(1e308)),
        ("chambers.excavated_m3", json!(f64::MAX)),
        ("chambers.excavated_m3", json!(3739.2)),
    ];
    for (i, (key, value)) in extremes.into_iter().enumerate() {
        // Each a little later than the one before, volumes only where they are the
        // extreme, so that no other rule refuses it first.
        let mut body = later_with(key, value.clone());
        if key != "taken_at" {
            body["taken_at"] = json!(hours_ago(0.9 - 0.05 * i as f64));
        }
        if key != "chambers.excavated_m3" {
            body["chambers"] = json!([]);
        } else {
            body["chambers"] = json!([body["chambers"][0]]);
        }
        let reply = app
            .post(ADMIN, &format!("/api/v1/sites/{SITE}/readings"), &body)
            .await;
        assert!(
            [StatusCode::CREATED, StatusCode::UNPROCESSABLE_ENTITY].contains(&reply.status),
            "{key} = {value}: {} {}",
            reply.status,
            reply.body
        );
        assert_every_read_answers(&app).await;
    }
}

#[tokio::test]
async fn a_client_id_posted_again_with_another_depth_is_a_conflict_and_nothing_is_stored() {
    let app = site_with_a_reading().await;
    let first = NewReading {
        chambers: all_chambers(101.0),
        client_id: Some("tablet-1-0002".into()),
        ..reading(hours_ago(0.5), 5.1)
    };
    let stored: Recorded = app.record(&first).await;
    // The same reading with its time in another offset is the same reading.
    let same = NewReading {
        taken_at: first.taken_at.to_utc().fixed_offset(),
        ..first.clone()
    };
    let again: Recorded = app.post_reading(ADMIN, &same).await.expect(StatusCode::OK);
    assert_eq!(again.reading, stored.reading);

    let readings = app.readings().await;
    let prediction = app.prediction().await.body;
    let changes = [
        NewReading {
            depth_m: 5.2,
            ..first.clone()
        },
        NewReading {
            tilt_ns_deg: 0.2,
            ..first.clone()
        },
        NewReading {
            chambers: all_chambers(102.0),
            ..first.clone()
        },
        NewReading {
            note: Some("C3 pump down".into()),
            ..first.clone()
        },
        NewReading {
            taken_at: hours_ago(0.25),
            ..first.clone()
        },
    ];
    for changed in changes {
        let error = app
            .post_reading(ADMIN, &changed)
            .await
            .error(StatusCode::CONFLICT);
        assert_eq!(error.code, "client_id_reused", "{}", error.message);
    }
    assert_eq!(app.readings().await, readings);
    assert_eq!(app.prediction().await.body, prediction);
}
