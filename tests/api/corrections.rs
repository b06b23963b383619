//! Issue 12: nothing a user types can break a site, and a reading typed wrong can be
//! voided (API.md, "Readings that can be corrected, and who did what").

use crate::helpers::*;
use caisson_watch::domain::access::{CreatedToken, Role};
use caisson_watch::domain::alert::{AlertKind, Alerts};
use caisson_watch::domain::audit::{Action, AuditEntry};
use caisson_watch::domain::reading::{Imported, NewReading, Reading, Recorded, Voided};
use caisson_watch::domain::site::CalibrationResult;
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

/// Every read of the site answers 200, and its back-analysis a fit or a refusal
/// saying why (too few readings, too many far off): never a server error.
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
        assert_eq!(reply.status, StatusCode::OK, "{path}: {}", reply.body);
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
    if calibrated.status != StatusCode::OK {
        let refused = calibrated.error(StatusCode::UNPROCESSABLE_ENTITY);
        assert_eq!(refused.code, "invalid", "calibrate: {}", refused.message);
    }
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

/// What a prediction says, without when it was computed.
fn said(prediction: &Value) -> Value {
    let mut p = prediction.clone();
    p.as_object_mut().unwrap().remove("computed_at");
    p
}

async fn void(app: &TestApp, token: &str, id: i64, reason: &str) -> Reply {
    app.post(
        token,
        &format!("/api/v1/sites/{SITE}/readings/{id}/void"),
        &json!({ "reason": reason }),
    )
    .await
}

async fn engineer(app: &TestApp) -> CreatedToken {
    app.post(
        ADMIN,
        "/api/v1/tokens",
        &json!({"name": "tablet 3", "role": Role::Engineer}),
    )
    .await
    .expect(StatusCode::CREATED)
}

#[tokio::test]
async fn a_volume_typed_ten_times_too_large_is_voided_and_the_honest_reading_after_it_is_taken() {
    let app = site_with_a_reading().await;
    let tablet = engineer(&app).await;
    let before: Value = app.prediction().await.expect(StatusCode::OK);
    let typo = NewReading {
        chambers: all_chambers(1010.0),
        ..reading(hours_ago(0.75), 5.05)
    };
    let typo = app
        .post_reading(&tablet.token, &typo)
        .await
        .expect::<Recorded>(StatusCode::CREATED)
        .reading;
    assert_eq!(typo.recorded_by, tablet.id);
    let honest = NewReading {
        chambers: all_chambers(102.0),
        ..reading(hours_ago(0.5), 5.1)
    };
    // Volumes may not fall: the typo blocks every honest reading after it.
    app.post_reading(&tablet.token, &honest)
        .await
        .error(StatusCode::UNPROCESSABLE_ENTITY);

    let voided: Voided = void(&app, &tablet.token, typo.id, "C1-C16 typed 1010 for 101")
        .await
        .expect(StatusCode::OK);
    let mark = voided.reading.void.as_ref().expect("the reading is void");
    assert_eq!(
        (mark.by.as_str(), mark.reason.as_str()),
        (tablet.id.as_str(), "C1-C16 typed 1010 for 101")
    );
    // The prediction is the one of the reading before it, served as stored.
    let now: Value = app.prediction().await.expect(StatusCode::OK);
    assert_eq!(said(&now), said(&before));
    assert_eq!(
        said(&serde_json::to_value(voided.prediction).unwrap()),
        said(&before)
    );

    let honest = app
        .post_reading(&tablet.token, &honest)
        .await
        .expect::<Recorded>(StatusCode::CREATED);
    assert_eq!(honest.prediction.state.excavated_m3["C1"], 102.0);
    // The void one is still listed, with its mark; the others are not void, and
    // each names who posted it.
    let listed = app.readings().await;
    let marks: Vec<(i64, bool, &str)> = listed
        .iter()
        .map(|r| (r.id, r.void.is_some(), r.recorded_by.as_str()))
        .collect();
    assert_eq!(marks[1], (typo.id, true, tablet.id.as_str()));
    assert!(!marks[0].1 && !marks[2].1, "{marks:?}");
    assert_eq!(marks[0].2, "admin-env");
    let raw: Value = app
        .get(ADMIN, &format!("/api/v1/sites/{SITE}/readings"))
        .await
        .expect(StatusCode::OK);
    assert_eq!(
        raw[0].get("void"),
        Some(&Value::Null),
        "`void` is null, not absent"
    );
}

#[tokio::test]
async fn a_void_clears_the_alert_the_void_reading_raised() {
    let app = site_with_a_reading().await;
    let tilted = app
        .record(&NewReading {
            tilt_ns_deg: 0.5,
            ..reading(hours_ago(0.5), 5.1)
        })
        .await
        .reading;
    let alerts: Alerts = app
        .get(ADMIN, &format!("/api/v1/sites/{SITE}/alerts"))
        .await
        .expect(StatusCode::OK);
    assert_eq!(
        alerts.open.iter().map(|a| a.kind).collect::<Vec<_>>(),
        [AlertKind::Tilt]
    );

    void(&app, ADMIN, tilted.id, "typed 0.5 for 0.05")
        .await
        .expect::<Voided>(StatusCode::OK);
    let alerts: Alerts = app
        .get(ADMIN, &format!("/api/v1/sites/{SITE}/alerts"))
        .await
        .expect(StatusCode::OK);
    assert!(alerts.open.is_empty(), "{:?}", alerts.open);
    assert_eq!(alerts.recent[0].kind, AlertKind::Tilt);
}

#[tokio::test]
async fn voiding_the_only_reading_leaves_no_prediction_and_the_site_takes_the_right_one() {
    let app = TestApp::start().await;
    app.create_site().await;
    let wrong = app
        .record(&NewReading {
            chambers: all_chambers(1000.0),
            ..reading(hours_ago(1.0), 5.0)
        })
        .await
        .reading;
    let voided: Voided = void(&app, ADMIN, wrong.id, "volumes ten times too large")
        .await
        .expect(StatusCode::OK);
    assert_eq!(voided.prediction, None);
    app.prediction().await.error(StatusCode::NOT_FOUND);
    app.record(&NewReading {
        chambers: all_chambers(100.0),
        ..reading(hours_ago(1.0), 5.0)
    })
    .await;
}

#[tokio::test]
async fn a_void_is_refused_twice_for_an_unknown_reading_without_a_reason_and_to_a_viewer() {
    let app = site_with_a_reading().await;
    let id = app.readings().await[0].id;
    let viewer = app.token(Role::Viewer).await;
    void(&app, &viewer, id, "no")
        .await
        .error(StatusCode::FORBIDDEN);
    for reason in ["", "   ", &"x".repeat(501)] {
        let error = void(&app, ADMIN, id, reason)
            .await
            .error(StatusCode::UNPROCESSABLE_ENTITY);
        assert_eq!(error.field.as_deref(), Some("reason"));
    }
    void(&app, ADMIN, id + 1000, "typo")
        .await
        .error(StatusCode::NOT_FOUND);
    let prediction = app.prediction().await.body;
    assert!(
        app.readings()
            .await
            .iter()
            .all(|r: &Reading| r.void.is_none())
    );
    assert_eq!(app.prediction().await.body, prediction);
    void(&app, ADMIN, id, "typo")
        .await
        .expect::<Voided>(StatusCode::OK);
    void(&app, ADMIN, id, "typo again")
        .await
        .error(StatusCode::CONFLICT);
}

#[tokio::test]
async fn every_write_is_in_the_audit_trail_newest_first_with_who_did_it() {
    let app = site_with_a_reading().await;
    let tablet = engineer(&app).await;
    let site = format!("/api/v1/sites/{SITE}");
    let posted = app
        .post_reading(
            &tablet.token,
            &NewReading {
                chambers: all_chambers(101.0),
                ..reading(hours_ago(0.5), 5.1)
            },
        )
        .await
        .expect::<Recorded>(StatusCode::CREATED)
        .reading;
    void(&app, &tablet.token, posted.id, "wrong chamber")
        .await
        .expect::<Voided>(StatusCode::OK);
    let plan = json!({"steps": [{"hours": 6, "rates_m3_per_h": {"C1": 1.0}}]});
    app.put(&tablet.token, &format!("{site}/plan"), &plan)
        .await
        .expect::<Value>(StatusCode::OK);
    app.put(ADMIN, &site, &site_config())
        .await
        .expect::<Value>(StatusCode::OK);
    let hook: Value = app
        .post(
            ADMIN,
            &format!("{site}/webhooks"),
            &json!({"url": "http://127.0.0.1:9/h"}),
        )
        .await
        .expect(StatusCode::CREATED);
    let hook_id = hook["id"].as_str().unwrap();
    app.delete(ADMIN, &format!("{site}/webhooks/{hook_id}"))
        .await;

    let trail: Vec<AuditEntry> = app
        .get(&tablet.token, &format!("{site}/audit"))
        .await
        .expect(StatusCode::OK);
    let seen: Vec<(Action, &str, &str)> = trail
        .iter()
        .map(|e| (e.action, e.by.as_str(), e.target.as_str()))
        .collect();
    let posted_id = posted.id.to_string();
    let first_id = app.readings().await[0].id.to_string();
    assert_eq!(
        seen,
        [
            (Action::WebhookDeleted, "admin-env", hook_id),
            (Action::WebhookCreated, "admin-env", hook_id),
            (Action::SiteRevised, "admin-env", "2"),
            (Action::PlanSet, tablet.id.as_str(), first_id.as_str()),
            (
                Action::ReadingVoided,
                tablet.id.as_str(),
                posted_id.as_str()
            ),
            (
                Action::ReadingRecorded,
                tablet.id.as_str(),
                posted_id.as_str()
            ),
            (Action::TokenCreated, "admin-env", tablet.id.as_str()),
            (Action::ReadingRecorded, "admin-env", first_id.as_str()),
            (Action::SiteCreated, "admin-env", SITE),
        ]
    );
    assert_eq!(trail[4].detail, "wrong chamber");
    assert_eq!(
        trail[1].detail, "127.0.0.1",
        "a webhook's host, not its URL"
    );
    let latest: Vec<AuditEntry> = app
        .get(ADMIN, &format!("{site}/audit?limit=2"))
        .await
        .expect(StatusCode::OK);
    assert_eq!(latest, trail[..2]);
}

/// What the site keeps of a reading as posted: all but its id, arrival and poster.
fn as_posted(r: &Reading) -> Value {
    json!({
        "taken_at": r.taken_at, "depth_m": r.depth_m, "tilt_ns_deg": r.tilt_ns_deg,
        "tilt_ew_deg": r.tilt_ew_deg, "chambers": r.chambers, "client_id": r.client_id,
        "note": r.note, "void_reason": r.void.as_ref().map(|v| &v.reason),
    })
}

async fn readings_of(app: &TestApp, site: &str) -> Vec<Value> {
    let readings: Vec<Reading> = app
        .get(ADMIN, &format!("/api/v1/sites/{site}/readings"))
        .await
        .expect(StatusCode::OK);
    readings.iter().map(as_posted).collect()
}

#[tokio::test]
async fn an_export_imported_into_a_new_site_gives_the_same_readings_and_prediction() {
    let app = site_with_a_reading().await;
    let typo = app
        .record(&NewReading {
            chambers: all_chambers(1010.0),
            client_id: Some("typo".into()),
            note: Some("=HYPERLINK(\"http://evil\",\"click\")".into()),
            ..reading(hours_ago(0.75), 5.05)
        })
        .await
        .reading;
    void(&app, ADMIN, typo.id, "-typed 1010 for 101")
        .await
        .expect::<Voided>(StatusCode::OK);
    app.record(&NewReading {
        chambers: vec![chamber("C1", 103.0), chamber("C2", 102.5)],
        client_id: Some("third".into()),
        note: Some("@C3 pump down, \"quoted\", two\nlines".into()),
        ..reading(hours_ago(0.5), 5.1)
    })
    .await;

    let csv = app.readings_csv(SITE).await;
    assert!(csv.contains("'=HYPERLINK"), "{csv}");
    assert!(csv.contains("'-typed 1010 for 101"), "{csv}");
    assert!(
        csv.lines()
            .next()
            .unwrap()
            .ends_with(",recorded_by,void_reason")
    );

    app.post(ADMIN, "/api/v1/sites?id=moved", &site_config())
        .await
        .expect::<Value>(StatusCode::CREATED);
    let imported: Imported = app
        .post_csv(ADMIN, "/api/v1/sites/moved/readings", &csv)
        .await
        .expect(StatusCode::CREATED);
    assert_eq!((imported.imported, imported.skipped), (3, 0));
    assert_eq!(
        readings_of(&app, "moved").await,
        readings_of(&app, SITE).await
    );
    let (there, here): (Value, Value) = (
        app.get(ADMIN, "/api/v1/sites/moved/prediction")
            .await
            .expect(StatusCode::OK),
        app.prediction().await.expect(StatusCode::OK),
    );
    for part in ["state", "plan", "simulation", "current", "advice"] {
        assert_eq!(there[part], here[part], "{part}");
    }
    assert_eq!(serde_json::to_value(&imported.prediction).unwrap(), there);

    // The same file again: every row's client_id is stored, so nothing changes.
    let again: Imported = app
        .post_csv(ADMIN, "/api/v1/sites/moved/readings", &csv)
        .await
        .expect(StatusCode::CREATED);
    assert_eq!((again.imported, again.skipped), (0, 3));
    assert_eq!(readings_of(&app, "moved").await.len(), 3);
}

#[tokio::test]
async fn a_bad_row_refuses_the_whole_file_naming_the_row_and_cell() {
    let app = site_with_a_reading().await;
    let before = app.readings().await;
    let header = "taken_at,depth_m,tilt_ns_deg,tilt_ew_deg,C1_excavated_m3,client_id,note";
    let good = |minutes: i64, c1: f64| {
        let at = hours_ago(0.9) + chrono::TimeDelta::minutes(minutes);
        format!("{},5.1,0.01,0.0,{c1},row-{minutes},", at.to_rfc3339())
    };
    let cases = [
        (
            format!(
                "{}\n{}\n{}",
                good(1, 101.0),
                good(2, 102.0),
                "2026-12-01T08:00:00+08:00,abc,0,0,,,"
            ),
            "row 4: depth_m",
        ),
        (
            format!("{}\n{}", good(1, 101.0), good(2, 4000.0)),
            "row 3: C1_excavated_m3",
        ),
        // Falls below the row before it.
        (
            format!("{}\n{}", good(1, 101.0), good(2, 100.5)),
            "row 3: C1_excavated_m3",
        ),
        (
            format!("{}\n{}", good(1, 101.0), "not a time,5,0,0,,,"),
            "row 3: taken_at",
        ),
        (
            format!("{}\n{}", good(1, 101.0), "1999-01-01T00:00:00Z,5,0,0,,,"),
            "row 3: taken_at",
        ),
    ];
    for (rows, field) in cases {
        let error = app
            .post_csv(
                ADMIN,
                &format!("/api/v1/sites/{SITE}/readings"),
                &format!("{header}\n{rows}\n"),
            )
            .await
            .error(StatusCode::UNPROCESSABLE_ENTITY);
        assert_eq!(error.field.as_deref(), Some(field), "{}", error.message);
        assert_eq!(app.readings().await, before, "a refused file stored rows");
    }
    let error = app
        .post_csv(
            ADMIN,
            &format!("/api/v1/sites/{SITE}/readings"),
            "when,depth\n1,2\n",
        )
        .await
        .error(StatusCode::UNPROCESSABLE_ENTITY);
    assert_eq!(error.field.as_deref(), Some("row 1"), "{}", error.message);
    let fine: Imported = app
        .post_csv(
            ADMIN,
            &format!("/api/v1/sites/{SITE}/readings"),
            &format!("{header}\n{}\n{}\n", good(1, 101.0), good(2, 102.0)),
        )
        .await
        .expect(StatusCode::CREATED);
    assert_eq!(fine.imported, 2);
    assert_eq!(fine.prediction.unwrap().state.excavated_m3["C1"], 102.0);
}

#[tokio::test]
async fn back_analysis_fits_as_if_the_void_reading_were_not_there() {
    let history = crate::helpers::histories::history(1.3, 0.8, 4);
    let calibrate = async |app: &TestApp| -> CalibrationResult {
        app.post(
            ADMIN,
            &format!("/api/v1/sites/{SITE}/calibrate"),
            &json!({}),
        )
        .await
        .expect(StatusCode::OK)
    };
    let clean = TestApp::start().await;
    clean.create_site().await;
    for r in &history {
        clean.record(r).await;
    }
    let app = TestApp::start().await;
    app.create_site().await;
    for r in &history {
        app.record(r).await;
    }
    // Typed 5 m too deep, a minute after the fourth reading, with its volumes.
    let typo = app
        .record(&NewReading {
            taken_at: history[3].taken_at + chrono::TimeDelta::minutes(1),
            depth_m: history[3].depth_m + 5.0,
            ..history[3].clone()
        })
        .await
        .reading;
    void(&app, ADMIN, typo.id, "typed 5 m too deep")
        .await
        .expect::<Voided>(StatusCode::OK);
    let (fitted, expected) = (calibrate(&app).await, calibrate(&clean).await);
    // Counted, it would be screened out and reported as a likely typing error.
    assert!(!fitted.outliers.contains(&typo.id), "{fitted:?}");
    assert_eq!(fitted.outliers.len(), expected.outliers.len());
    assert_eq!(
        (
            fitted.blade_factor,
            fitted.friction_factor,
            fitted.rms_after_m,
            fitted.readings_used
        ),
        (
            expected.blade_factor,
            expected.friction_factor,
            expected.rms_after_m,
            expected.readings_used
        )
    );
}

#[tokio::test]
async fn the_latest_readings_are_listed_with_last_oldest_first() {
    let app = site_with_a_reading().await;
    for (i, h) in [0.75, 0.5, 0.25].into_iter().enumerate() {
        app.record(&NewReading {
            chambers: all_chambers(101.0 + i as f64),
            ..reading(hours_ago(h), 5.1 + 0.01 * i as f64)
        })
        .await;
    }
    let all = app.readings().await;
    let last: Vec<Reading> = app
        .get(ADMIN, &format!("/api/v1/sites/{SITE}/readings?last=2"))
        .await
        .expect(StatusCode::OK);
    assert_eq!(last, all[2..]);
    let both = app
        .get(
            ADMIN,
            &format!("/api/v1/sites/{SITE}/readings?last=2&limit=1"),
        )
        .await
        .error(StatusCode::UNPROCESSABLE_ENTITY);
    assert_eq!(both.field.as_deref(), Some("last"));
}
