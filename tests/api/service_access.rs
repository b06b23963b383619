//! Tokens and roles: who may do what, and what each refusal looks like.

use crate::helpers::*;
use caisson_watch::domain::access::CreatedToken;
use caisson_watch::domain::access::{Role, hash};
use caisson_watch::domain::reading::{NewReading, Recorded};
use caisson_watch::model::{Plan, PlanStep};
use reqwest::{Method, StatusCode};
use serde_json::{Value, json};

fn a_reading() -> NewReading {
    NewReading {
        chambers: all_chambers(10.0),
        ..reading(hours_ago(1.0), 4.0)
    }
}

pub(crate) fn a_plan() -> Plan {
    Plan {
        steps: vec![PlanStep {
            hours: 6.0,
            rates_m3_per_h: [("C1".to_string(), 1.0)].into(),
        }],
    }
}

#[tokio::test]
async fn a_request_without_a_token_is_refused_with_401() {
    let app = TestApp::start().await;
    app.create_site().await;
    for path in [
        "/api/v1/sites",
        "/api/v1/tokens",
        &format!("/api/v1/sites/{SITE}/prediction"),
    ] {
        let reply = app.send(Method::GET, path, None, None, None).await;
        assert_eq!(reply.error(StatusCode::UNAUTHORIZED).code, "unauthorized");
        assert_eq!(reply.headers["www-authenticate"], "Bearer");
    }
}

#[tokio::test]
async fn a_wrong_or_revoked_token_is_refused_with_401() {
    let app = TestApp::start().await;
    for wrong in ["not-a-token", "", "cw_", "cw_nosuchid_secret"] {
        app.get(wrong, "/api/v1/sites")
            .await
            .error(StatusCode::UNAUTHORIZED);
    }
    let created: CreatedToken = app
        .post(
            ADMIN,
            "/api/v1/tokens",
            &json!({"name": "tablet 1", "role": "engineer"}),
        )
        .await
        .expect(StatusCode::CREATED);
    app.get(&created.token, "/api/v1/sites")
        .await
        .expect::<Value>(StatusCode::OK);
    // The right id with a wrong secret.
    let forged = format!("cw_{}_{}", created.id, "A".repeat(43));
    app.get(&forged, "/api/v1/sites")
        .await
        .error(StatusCode::UNAUTHORIZED);

    let revoked = app
        .delete(ADMIN, &format!("/api/v1/tokens/{}", created.id))
        .await;
    assert_eq!(revoked.status, StatusCode::NO_CONTENT);
    app.get(&created.token, "/api/v1/sites")
        .await
        .error(StatusCode::UNAUTHORIZED);
}

#[tokio::test]
async fn a_viewer_may_read_but_cannot_post_a_reading_or_a_plan() {
    let app = TestApp::start().await;
    app.create_site().await;
    app.record(&a_reading()).await;
    let viewer = app.token(Role::Viewer).await;
    for path in [
        "/api/v1/sites".to_string(),
        format!("/api/v1/sites/{SITE}"),
        format!("/api/v1/sites/{SITE}/readings"),
        format!("/api/v1/sites/{SITE}/prediction"),
    ] {
        app.get(&viewer, &path)
            .await
            .expect::<Value>(StatusCode::OK);
    }
    let later = NewReading {
        chambers: all_chambers(11.0),
        ..reading(hours_ago(0.5), 4.1)
    };
    let refused = app
        .post_reading(&viewer, &later)
        .await
        .error(StatusCode::FORBIDDEN);
    assert_eq!(refused.code, "forbidden");
    assert!(refused.message.contains("surveyor"), "{}", refused.message);
    app.put(&viewer, &format!("/api/v1/sites/{SITE}/plan"), &a_plan())
        .await
        .error(StatusCode::FORBIDDEN);
    // Refused before the body is read: even a broken body gets the 403.
    app.post_raw(&viewer, &format!("/api/v1/sites/{SITE}/readings"), "{")
        .await
        .error(StatusCode::FORBIDDEN);
    assert_eq!(app.readings().await.len(), 1);
}

#[tokio::test]
async fn an_engineer_may_post_readings_and_plans_but_cannot_manage_sites_or_tokens() {
    let app = TestApp::start().await;
    app.create_site().await;
    let engineer = app.token(Role::Engineer).await;
    app.post_reading(&engineer, &a_reading())
        .await
        .expect::<Recorded>(StatusCode::CREATED);
    app.put(&engineer, &format!("/api/v1/sites/{SITE}/plan"), &a_plan())
        .await
        .expect::<Value>(StatusCode::OK);

    let mut config = site_config();
    config.name = "Another caisson".into();
    for reply in [
        app.post(&engineer, "/api/v1/sites", &config).await,
        app.put(&engineer, &format!("/api/v1/sites/{SITE}"), &config)
            .await,
        app.post(
            &engineer,
            "/api/v1/tokens",
            &json!({"name": "me", "role": "admin"}),
        )
        .await,
        app.get(&engineer, "/api/v1/tokens").await,
    ] {
        let refused = reply.error(StatusCode::FORBIDDEN);
        assert!(refused.message.contains("admin"), "{}", refused.message);
    }
    let sites: Vec<Value> = app.get(ADMIN, "/api/v1/sites").await.expect(StatusCode::OK);
    assert_eq!(sites.len(), 1, "the test site only");
}

#[tokio::test]
async fn tokens_are_stored_only_as_hashes_and_shown_only_when_created() {
    let app = TestApp::start_sqlite_with(|_| {}).await;
    let created: CreatedToken = app
        .post(
            ADMIN,
            "/api/v1/tokens",
            &json!({"name": "dashboard", "role": "viewer"}),
        )
        .await
        .expect(StatusCode::CREATED);
    let listed = app.get(ADMIN, "/api/v1/tokens").await;
    assert!(!listed.body.contains(&created.token));
    assert!(listed.body.contains(&created.id));

    let db = sqlx::SqlitePool::connect(&app.config.db).await.unwrap();
    let rows: Vec<(String, Vec<u8>)> = sqlx::query_as("SELECT id, hash FROM tokens")
        .fetch_all(&db)
        .await
        .unwrap();
    let (_, stored) = rows.iter().find(|(id, _)| *id == created.id).unwrap();
    assert_eq!(stored.as_slice(), hash(&created.token));
    let file = std::fs::read(app.db_file()).unwrap();
    let wal = std::fs::read(format!("{}-wal", app.db_file().display())).unwrap_or_default();
    for bytes in [file, wal] {
        assert!(
            !bytes
                .windows(created.token.len())
                .any(|w| w == created.token.as_bytes()),
            "the token itself is on disk"
        );
    }
}

#[tokio::test]
async fn an_unknown_role_is_a_422_naming_the_field() {
    let app = TestApp::start().await;
    let refused = app
        .post(
            ADMIN,
            "/api/v1/tokens",
            &json!({"name": "x", "role": "superuser"}),
        )
        .await
        .error(StatusCode::UNPROCESSABLE_ENTITY);
    assert_eq!(refused.field.as_deref(), Some("role"));
}

/// A client on loopback address `ip` (all of 127/8 is loopback).
fn client_from(ip: &str) -> reqwest::Client {
    reqwest::Client::builder()
        .local_address(ip.parse::<std::net::IpAddr>().unwrap())
        .build()
        .unwrap()
}

async fn status_of(request: reqwest::RequestBuilder) -> StatusCode {
    request.send().await.unwrap().status()
}

#[tokio::test]
async fn twenty_wrong_tokens_lock_out_further_wrong_ones_from_that_address_but_never_a_right_one() {
    let app = TestApp::start().await;
    let engineer = app.token(Role::Engineer).await;
    for _ in 0..20 {
        let refused = app.get("cw_guess_wrong", "/api/v1/sites").await;
        assert_eq!(refused.status, StatusCode::UNAUTHORIZED);
    }
    let locked = app.get("cw_guess_again", "/api/v1/sites").await;
    assert_eq!(
        locked.error(StatusCode::TOO_MANY_REQUESTS).code,
        "too_many_requests"
    );
    let wait: u64 = locked.headers["retry-after"]
        .to_str()
        .unwrap()
        .parse()
        .unwrap();
    assert!((59..=60).contains(&wait), "Retry-After: {wait}");
    // The right tokens from the same address are served as before.
    assert_eq!(app.get(ADMIN, "/api/v1/sites").await.status, StatusCode::OK);
    assert_eq!(
        app.get(&engineer, "/api/v1/sites").await.status,
        StatusCode::OK
    );
    // Another address is not locked out (with a token naming no id, which the
    // guesses above have locked out too).
    let elsewhere = client_from("127.0.0.2").get(app.url("/api/v1/sites"));
    assert_eq!(
        status_of(elsewhere.bearer_auth("not-a-token")).await,
        StatusCode::UNAUTHORIZED
    );
}

#[tokio::test]
async fn guesses_at_one_token_from_many_addresses_lock_out_that_token_id_but_not_the_token() {
    let app = TestApp::start().await;
    let target = app.created_token(Role::Viewer).await;
    let guess = format!("cw_{}_{}", target.id, "A".repeat(43));
    for i in 0..20 {
        let client = client_from(&format!("127.0.1.{}", i + 1));
        let request = client.get(app.url("/api/v1/sites")).bearer_auth(&guess);
        assert_eq!(status_of(request).await, StatusCode::UNAUTHORIZED);
    }
    let fresh = client_from("127.0.2.1");
    let request = fresh.get(app.url("/api/v1/sites")).bearer_auth(&guess);
    assert_eq!(status_of(request).await, StatusCode::TOO_MANY_REQUESTS);
    let request = fresh
        .get(app.url("/api/v1/sites"))
        .bearer_auth(&target.token);
    assert_eq!(status_of(request).await, StatusCode::OK);
}

#[tokio::test]
async fn behind_a_trusted_proxy_failures_count_for_the_forwarded_client_and_elsewhere_the_header_is_ignored()
 {
    let app =
        TestApp::start_with(|c| c.trusted_proxies = vec!["127.0.0.1/32".parse().unwrap()]).await;
    let wrong = |from: &str, forwarded: &str| {
        client_from(from)
            .get(app.url("/api/v1/sites"))
            .bearer_auth("not-a-token")
            .header("x-forwarded-for", forwarded)
    };
    for _ in 0..20 {
        assert_eq!(
            status_of(wrong("127.0.0.1", "203.0.113.7")).await,
            StatusCode::UNAUTHORIZED
        );
    }
    let proxy = "127.0.0.1";
    assert_eq!(
        status_of(wrong(proxy, "203.0.113.7")).await,
        StatusCode::TOO_MANY_REQUESTS
    );
    // Another client behind the same proxy is not locked out.
    assert_eq!(
        status_of(wrong(proxy, "203.0.113.8")).await,
        StatusCode::UNAUTHORIZED
    );
    // From an untrusted peer the header names nothing: it is that peer that is counted.
    assert_eq!(
        status_of(wrong("127.0.0.3", "203.0.113.7")).await,
        StatusCode::UNAUTHORIZED
    );
}

/// A token for `sites` with `role`.
async fn token_for(app: &TestApp, role: &str, sites: &[&str]) -> CreatedToken {
    app.post(
        ADMIN,
        "/api/v1/tokens",
        &json!({"name": "site tablet", "role": role, "sites": sites}),
    )
    .await
    .expect(StatusCode::CREATED)
}

#[tokio::test]
async fn a_token_limited_to_one_site_is_refused_on_every_other_sites_paths() {
    let app = TestApp::start_with_demo().await;
    app.create_site().await;
    let tablet = token_for(&app, "engineer", &[SITE]).await;
    assert_eq!(tablet.sites, Some(vec![SITE.to_string()]));

    app.post_reading(&tablet.token, &a_reading())
        .await
        .expect::<Recorded>(StatusCode::CREATED);
    let other = "sb-pump-station";
    for path in [
        format!("/api/v1/sites/{other}"),
        format!("/api/v1/sites/{other}/prediction"),
        format!("/api/v1/sites/{other}/readings"),
        format!("/api/v1/sites/{other}/alerts"),
        // An unknown site is refused the same way, so the token learns nothing.
        "/api/v1/sites/no-such-site/readings".to_string(),
    ] {
        let refused = app.get(&tablet.token, &path).await;
        assert_eq!(
            refused.error(StatusCode::FORBIDDEN).code,
            "forbidden",
            "{path}"
        );
    }
    let before = app
        .get(ADMIN, &format!("/api/v1/sites/{other}/readings"))
        .await
        .expect::<Vec<Value>>(StatusCode::OK)
        .len();
    let posted = app
        .post(
            &tablet.token,
            &format!("/api/v1/sites/{other}/readings"),
            &a_reading(),
        )
        .await;
    posted.error(StatusCode::FORBIDDEN);
    let after = app
        .get(ADMIN, &format!("/api/v1/sites/{other}/readings"))
        .await
        .expect::<Vec<Value>>(StatusCode::OK)
        .len();
    assert_eq!(before, after, "nothing is stored on the other site");
}

#[tokio::test]
async fn a_token_limited_to_sites_lists_and_measures_only_its_sites() {
    let app = TestApp::start_with_demo().await;
    app.create_site().await;
    let viewer = token_for(&app, "viewer", &[SITE]).await;
    let sites: Vec<Value> = app
        .get(&viewer.token, "/api/v1/sites")
        .await
        .expect(StatusCode::OK);
    let ids: Vec<&str> = sites.iter().map(|s| s["id"].as_str().unwrap()).collect();
    assert_eq!(ids, [SITE]);
    let all: Vec<Value> = app.get(ADMIN, "/api/v1/sites").await.expect(StatusCode::OK);
    assert!(all.len() > 1, "the demo site is there too");

    let metrics = app.get(&viewer.token, "/metrics").await;
    assert_eq!(metrics.status, StatusCode::OK);
    assert!(
        metrics.body.contains(&format!("site=\"{SITE}\"")),
        "{}",
        metrics.body
    );
    assert!(
        !metrics.body.contains("site=\"sb-pump-station\""),
        "{}",
        metrics.body
    );
}

#[tokio::test]
async fn a_sites_admin_may_not_make_tokens_or_sites_that_reach_further() {
    let app = TestApp::start().await;
    app.create_site().await;
    let site_admin = token_for(&app, "admin", &[SITE]).await;
    let wider = app
        .post(
            &site_admin.token,
            "/api/v1/tokens",
            &json!({"name": "wider", "role": "admin"}),
        )
        .await;
    wider.error(StatusCode::FORBIDDEN);
    app.post(
        &site_admin.token,
        "/api/v1/sites?id=another",
        &site_config(),
    )
    .await
    .error(StatusCode::FORBIDDEN);
    // Its own site's admin paths are open to it.
    app.get(&site_admin.token, &format!("/api/v1/sites/{SITE}/webhooks"))
        .await
        .expect::<Value>(StatusCode::OK);
}

#[tokio::test]
async fn a_token_for_no_site_or_an_unknown_site_is_a_422_naming_sites() {
    let app = TestApp::start().await;
    for sites in [json!([]), json!(["no-such-site"])] {
        let refused = app
            .post(
                ADMIN,
                "/api/v1/tokens",
                &json!({"name": "tablet", "role": "engineer", "sites": sites}),
            )
            .await;
        assert_eq!(
            refused
                .error(StatusCode::UNPROCESSABLE_ENTITY)
                .field
                .as_deref(),
            Some("sites")
        );
    }
    let tokens: Vec<Value> = app
        .get(ADMIN, "/api/v1/tokens")
        .await
        .expect(StatusCode::OK);
    assert!(
        tokens.iter().all(|t| t["name"] != "tablet"),
        "nothing stored"
    );
}
