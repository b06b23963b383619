//! People (API.md, "People"): users with roles per site, sessions with their
//! cookie and CSRF token, tokens owned by a user, and the limits of sign-in.

use caisson_watch::domain::access::{CreatedToken, Role, TokenInfo};
use caisson_watch::domain::people::{SessionInfo, User};
use reqwest::{Method, StatusCode};
use serde_json::{Value, json};

use caisson_watch::http::OIDC_CALLBACK;
use fantoccini::Locator;

use crate::helpers::browser::{click, displayed, type_into, wait_for, wait_for_text, with_browser};
use crate::helpers::oidc::Provider;
use crate::helpers::{ADMIN, Reply, SITE, TestApp, hours_ago, reading};
use crate::service_access::a_plan;

pub(crate) const PASSWORD: &str = "correct horse battery";

/// A user made by the admin, with `roles`.
pub(crate) async fn user(app: &TestApp, name: &str, roles: Value) -> User {
    let body = json!({"name": name, "password": PASSWORD, "roles": roles});
    app.post(ADMIN, "/api/v1/users", &body)
        .await
        .expect(StatusCode::CREATED)
}

/// The admin's ask for a token of `role` for `owner`, named "<their name>'s tablet".
async fn ask_token(app: &TestApp, owner: &User, role: &str) -> Reply {
    let name = format!("{}'s tablet", owner.name);
    let body = json!({"name": name, "role": role, "owner": owner.id});
    app.post(ADMIN, "/api/v1/tokens", &body).await
}

/// A token of `role` the admin makes for `owner`.
pub(crate) async fn owned_token(app: &TestApp, owner: &User, role: &str) -> CreatedToken {
    ask_token(app, owner, role)
        .await
        .expect(StatusCode::CREATED)
}

/// The admin's change of `user`'s roles.
pub(crate) async fn set_roles(app: &TestApp, user: &User, roles: Value) {
    let body = json!({ "roles": roles }).to_string();
    let path = format!("/api/v1/users/{}", user.id);
    app.send(Method::PATCH, &path, Some(ADMIN), Some(body), None)
        .await
        .expect::<User>(StatusCode::OK);
}

/// A browser's session: its cookie, and the CSRF token `GET /session` answers.
pub(crate) struct Session {
    cookie: String,
    csrf: String,
}

async fn send(
    app: &TestApp,
    method: Method,
    path: &str,
    headers: &[(&str, &str)],
    body: Option<Value>,
) -> Reply {
    let mut req = reqwest::Client::new().request(method, app.url(path));
    for (name, value) in headers {
        req = req.header(*name, *value);
    }
    if let Some(body) = body {
        req = req.json(&body);
    }
    let res = req.send().await.unwrap();
    Reply {
        status: res.status(),
        headers: res.headers().clone(),
        body: res.text().await.unwrap(),
    }
}

async fn try_sign_in(app: &TestApp, name: &str, password: &str) -> Reply {
    let body = json!({"name": name, "password": password});
    send(app, Method::POST, "/api/v1/session", &[], Some(body)).await
}

pub(crate) async fn sign_in(app: &TestApp, name: &str) -> Session {
    let reply = try_sign_in(app, name, PASSWORD).await;
    assert_eq!(reply.status, StatusCode::NO_CONTENT, "{}", reply.body);
    let set = reply.headers["set-cookie"].to_str().unwrap().to_string();
    for attribute in ["HttpOnly", "SameSite=Lax", "Path=/"] {
        assert!(set.contains(attribute), "{set}");
    }
    assert!(!set.contains("Secure"), "plain HTTP: {set}");
    let cookie = set.split(';').next().unwrap().to_string();
    let info: SessionInfo = send(
        app,
        Method::GET,
        "/api/v1/session",
        &[("cookie", &cookie)],
        None,
    )
    .await
    .expect(StatusCode::OK);
    assert_eq!(info.user.name, name);
    Session {
        cookie,
        csrf: info.csrf_token,
    }
}

impl Session {
    pub(crate) async fn send(
        &self,
        app: &TestApp,
        method: Method,
        path: &str,
        body: Option<Value>,
    ) -> Reply {
        let headers = [
            ("cookie", self.cookie.as_str()),
            ("x-csrf-token", &self.csrf),
        ];
        send(app, method, path, &headers, body).await
    }
}

#[tokio::test]
async fn the_first_start_makes_an_admin_user_beside_the_admin_token() {
    let app = TestApp::start().await;
    let users: Vec<User> = app.get(ADMIN, "/api/v1/users").await.expect(StatusCode::OK);
    assert_eq!(users.len(), 1);
    assert_eq!(users[0].name, "admin");
    assert_eq!(users[0].roles["*"], Role::Admin);
    let tokens: Vec<TokenInfo> = app
        .get(ADMIN, "/api/v1/tokens")
        .await
        .expect(StatusCode::OK);
    assert_eq!(
        tokens[0].owner.as_ref().map(|o| &o.name),
        Some(&users[0].name)
    );
}

#[tokio::test]
async fn a_user_is_engineer_on_one_site_and_viewer_on_another() {
    let app = TestApp::start().await;
    app.create_site().await;
    app.post(
        ADMIN,
        "/api/v1/sites?id=other-site",
        &crate::helpers::site_config(),
    )
    .await
    .expect::<Value>(StatusCode::CREATED);
    // A plan is of a site with readings.
    app.record(&reading(hours_ago(1.0), 4.0)).await;
    let made = user(
        &app,
        "wang",
        json!({SITE: "engineer", "other-site": "viewer"}),
    )
    .await;
    assert_eq!(
        app.get(ADMIN, &format!("/api/v1/users/{}", made.id))
            .await
            .expect::<User>(StatusCode::OK),
        made
    );
    let wang = sign_in(&app, "wang").await;
    let plan = serde_json::to_value(a_plan()).unwrap();
    let put = |site: &'static str| {
        let (wang, plan) = (&wang, plan.clone());
        let app = &app;
        async move {
            wang.send(
                app,
                Method::PUT,
                &format!("/api/v1/sites/{site}/plan"),
                Some(plan),
            )
            .await
            .status
        }
    };
    assert_eq!(put(SITE).await, StatusCode::OK);
    assert_eq!(put("other-site").await, StatusCode::FORBIDDEN);
    let sites: Vec<Value> = wang
        .send(&app, Method::GET, "/api/v1/sites", None)
        .await
        .expect(StatusCode::OK);
    assert_eq!(sites.len(), 2);
    // An admin's change of roles holds from the next request.
    set_roles(&app, &made, json!({"other-site": "viewer"})).await;
    assert_eq!(put(SITE).await, StatusCode::FORBIDDEN);
    let unknown = app
        .post(
            ADMIN,
            "/api/v1/users",
            &json!({"name": "li", "roles": {"no-such-site": "viewer"}}),
        )
        .await
        .error(StatusCode::UNPROCESSABLE_ENTITY);
    assert_eq!(unknown.field.as_deref(), Some("roles"));
    app.post(
        ADMIN,
        "/api/v1/users",
        &json!({"name": "wang", "roles": {}}),
    )
    .await
    .error(StatusCode::CONFLICT);
}

#[tokio::test]
async fn a_surveyor_posts_readings_but_does_not_plan() {
    let app = TestApp::start().await;
    app.create_site().await;
    user(&app, "zhao", json!({"*": "surveyor"})).await;
    let zhao = sign_in(&app, "zhao").await;
    let posted = zhao
        .send(
            &app,
            Method::POST,
            &format!("/api/v1/sites/{SITE}/readings"),
            Some(serde_json::to_value(reading(hours_ago(1.0), 4.0)).unwrap()),
        )
        .await;
    assert_eq!(posted.status, StatusCode::CREATED, "{}", posted.body);
    let plan = serde_json::to_value(a_plan()).unwrap();
    let refused = zhao
        .send(
            &app,
            Method::PUT,
            &format!("/api/v1/sites/{SITE}/plan"),
            Some(plan),
        )
        .await
        .error(StatusCode::FORBIDDEN);
    assert!(refused.message.contains("engineer"), "{}", refused.message);
    // The trail names the person, and `by` says what it said: the session here,
    // the admin's token (of no one) for the site.
    let audit: Vec<Value> = app
        .get(ADMIN, &format!("/api/v1/sites/{SITE}/audit"))
        .await
        .expect(StatusCode::OK);
    let recorded = audit
        .iter()
        .find(|e| e["action"] == "reading.recorded")
        .unwrap();
    assert_eq!(recorded["user"]["name"], "zhao");
    assert_eq!(recorded["by"], "user:zhao");
    let created = audit
        .iter()
        .find(|e| e["action"] == "site.created")
        .unwrap();
    assert_eq!(created["user"], Value::Null);
}

#[tokio::test]
async fn a_cookie_write_needs_the_csrf_token_and_a_read_does_not() {
    let app = TestApp::start().await;
    app.create_site().await;
    user(&app, "qian", json!({"*": "engineer"})).await;
    let qian = sign_in(&app, "qian").await;
    let cookie = [("cookie", qian.cookie.as_str())];
    let path = format!("/api/v1/sites/{SITE}/readings");
    let body = serde_json::to_value(reading(hours_ago(1.0), 4.0)).unwrap();
    let refused = send(&app, Method::POST, &path, &cookie, Some(body.clone()))
        .await
        .error(StatusCode::FORBIDDEN);
    assert!(
        refused.message.contains("X-CSRF-Token"),
        "{}",
        refused.message
    );
    let wrong = [("cookie", qian.cookie.as_str()), ("x-csrf-token", "guess")];
    send(&app, Method::POST, &path, &wrong, Some(body))
        .await
        .error(StatusCode::FORBIDDEN);
    assert!(app.readings().await.is_empty());
    send(&app, Method::GET, &path, &cookie, None)
        .await
        .expect::<Value>(StatusCode::OK);
}

#[tokio::test]
async fn signing_out_ends_the_session_and_an_admin_signs_a_user_out_everywhere() {
    let app = TestApp::start().await;
    let made = user(&app, "sun", json!({"*": "viewer"})).await;
    let (tablet, office) = (sign_in(&app, "sun").await, sign_in(&app, "sun").await);
    assert_ne!(tablet.cookie, office.cookie, "a new id at each sign-in");
    let reply = tablet
        .send(&app, Method::DELETE, "/api/v1/session", None)
        .await;
    assert_eq!(reply.status, StatusCode::NO_CONTENT, "{}", reply.body);
    assert!(
        reply.headers["set-cookie"]
            .to_str()
            .unwrap()
            .contains("Max-Age=0")
    );
    let sites = |s: &Session| {
        let cookie = s.cookie.clone();
        let app = &app;
        async move {
            send(
                app,
                Method::GET,
                "/api/v1/sites",
                &[("cookie", &cookie)],
                None,
            )
            .await
            .status
        }
    };
    assert_eq!(sites(&tablet).await, StatusCode::UNAUTHORIZED);
    assert_eq!(sites(&office).await, StatusCode::OK);
    let ended = app
        .delete(ADMIN, &format!("/api/v1/users/{}/sessions", made.id))
        .await;
    assert_eq!(ended.status, StatusCode::NO_CONTENT, "{}", ended.body);
    assert_eq!(sites(&office).await, StatusCode::UNAUTHORIZED);
}

#[tokio::test]
async fn a_token_owned_by_a_user_is_listed_with_its_last_use_and_dies_with_them() {
    let app = TestApp::start().await;
    let made = user(&app, "zhou", json!({"*": "engineer"})).await;
    let created = owned_token(&app, &made, "surveyor").await;
    let token = created.token.as_str();
    app.get(token, "/api/v1/sites")
        .await
        .expect::<Value>(StatusCode::OK);
    let listed = crate::helpers::eventually(
        std::time::Duration::from_secs(5),
        "the token's last use is listed",
        || async {
            let tokens: Vec<TokenInfo> = app
                .get(ADMIN, "/api/v1/tokens")
                .await
                .expect(StatusCode::OK);
            tokens
                .into_iter()
                .find(|t| t.last_used_at.is_some() && t.name == "zhou's tablet")
        },
    )
    .await;
    assert_eq!(listed.owner.map(|o| o.id), Some(made.id.clone()));
    app.create_site().await;
    app.post_reading(token, &reading(hours_ago(1.0), 4.0))
        .await
        .expect::<Value>(StatusCode::CREATED);
    let removed = app
        .delete(ADMIN, &format!("/api/v1/users/{}", made.id))
        .await;
    assert_eq!(removed.status, StatusCode::NO_CONTENT, "{}", removed.body);
    app.get(token, "/api/v1/sites")
        .await
        .error(StatusCode::UNAUTHORIZED);
    app.get(ADMIN, &format!("/api/v1/users/{}", made.id))
        .await
        .error(StatusCode::NOT_FOUND);
    // What they did through it still names them.
    let audit: Vec<Value> = app
        .get(ADMIN, &format!("/api/v1/sites/{SITE}/audit"))
        .await
        .expect(StatusCode::OK);
    let recorded = audit
        .iter()
        .find(|e| e["action"] == "reading.recorded")
        .unwrap();
    assert_eq!(recorded["user"]["name"], "zhou");
    assert_eq!(recorded["by"], listed.id);
    let removed = audit
        .iter()
        .find(|e| e["action"] == "user.removed")
        .unwrap();
    assert_eq!(
        removed["user"],
        Value::Null,
        "the environment's admin token"
    );
}

#[tokio::test]
async fn a_token_is_no_stronger_than_its_owner_and_falls_with_their_role_at_once() {
    let app = TestApp::start().await;
    app.create_site().await;
    let wu = user(&app, "wu", json!({"*": "viewer"})).await;
    let refused = ask_token(&app, &wu, "engineer")
        .await
        .error(StatusCode::UNPROCESSABLE_ENTITY);
    assert_eq!(refused.field.as_deref(), Some("role"));
    assert!(refused.message.contains("viewer"), "{}", refused.message);
    let tokens: Vec<TokenInfo> = app
        .get(ADMIN, "/api/v1/tokens")
        .await
        .expect(StatusCode::OK);
    assert!(
        tokens
            .iter()
            .all(|t| t.owner.as_ref().is_none_or(|o| o.id != wu.id)),
        "none stored"
    );

    let ma = user(&app, "ma", json!({"*": "engineer"})).await;
    let token = owned_token(&app, &ma, "engineer").await.token;
    let until = (chrono::Utc::now() + chrono::TimeDelta::hours(1)).to_rfc3339();
    let silence = json!({"until": until, "reason": "lifting the pump"});
    let silences = format!("/api/v1/sites/{SITE}/silences");
    let silence_status = || async { app.post(&token, &silences, &silence).await.status };
    assert_eq!(silence_status().await, StatusCode::CREATED);
    // Ma is a surveyor now: so is her token, from the next request.
    set_roles(&app, &ma, json!({"*": "surveyor"})).await;
    assert_eq!(silence_status().await, StatusCode::FORBIDDEN);
    app.post_reading(&token, &reading(hours_ago(1.0), 4.0))
        .await
        .expect::<Value>(StatusCode::CREATED);
    // On no site at all: it reaches none.
    set_roles(&app, &ma, json!({})).await;
    app.get(&token, &format!("/api/v1/sites/{SITE}"))
        .await
        .error(StatusCode::FORBIDDEN);
}

#[tokio::test]
async fn failed_sign_ins_lock_their_account_and_never_another_accounts_right_password() {
    let app = TestApp::start().await;
    user(&app, "wu", json!({"*": "viewer"})).await;
    user(&app, "zheng", json!({"*": "viewer"})).await;
    for _ in 0..20 {
        try_sign_in(&app, "wu", "a wrong guess")
            .await
            .error(StatusCode::UNAUTHORIZED);
    }
    // The account is limited, whatever the password, and so is this address's
    // wrong guess at another account…
    try_sign_in(&app, "wu", PASSWORD)
        .await
        .error(StatusCode::TOO_MANY_REQUESTS);
    try_sign_in(&app, "zheng", "another guess")
        .await
        .error(StatusCode::TOO_MANY_REQUESTS);
    // …but a right password for another account is accepted, as a valid token is.
    sign_in(&app, "zheng").await;
    app.get(ADMIN, "/api/v1/sites")
        .await
        .expect::<Value>(StatusCode::OK);
}

/// Waits until the text of `css` holds `part`.
async fn wait_for_part(browser: &fantoccini::Client, css: &str, part: &str) {
    // Found anew at each look: the page redraws it, and reloads at a sign-in.
    wait_for(&format!("{css} to hold {part:?}"), async || {
        let el = browser.find(fantoccini::Locator::Css(css)).await.ok()?;
        el.text().await.ok()?.contains(part).then_some(())
    })
    .await;
}

/// Fills the page's sign-in form with a name and the password, and sends it.
async fn sign_in_on_the_page(browser: &fantoccini::Client, name: &str) {
    let field = wait_for("the sign-in form", async || {
        browser
            .find(Locator::Css("#sign-in [name=name]"))
            .await
            .ok()
    })
    .await;
    field.send_keys(name).await.unwrap();
    let password = browser
        .find(Locator::Css("#sign-in [name=password]"))
        .await
        .unwrap();
    password.send_keys(PASSWORD).await.unwrap();
    click(browser, "#sign-in button[type=submit]").await;
}

#[tokio::test]
async fn a_crew_hands_the_tablet_over_and_each_queued_reading_goes_as_who_typed_it() {
    let provider = Provider::start();
    let app = TestApp::start_with(|c| provider.configure(c)).await;
    provider.register_redirect(&app.url(OIDC_CALLBACK)).await;
    app.create_site().await;
    app.record(&reading(hours_ago(1.0), 4.0)).await;
    let li = user(&app, "li", json!({"*": "surveyor"})).await;
    user(&app, "chen", json!({"*": "surveyor"})).await;
    let wu = json!({"name": "wu", "roles": {"*": "surveyor"}, "oidc_subject": "wu-123"});
    app.post(ADMIN, "/api/v1/users", &wu)
        .await
        .expect::<User>(StatusCode::CREATED);
    let page = app.url(&format!("/sites/{SITE}"));
    with_browser(|browser| async move {
        browser.goto(&page).await.unwrap();
        sign_in_on_the_page(&browser, "li").await;
        wait_for_text(&browser, "#current-depth", "4.00 m").await;
        wait_for_text(&browser, "#switch-user", "Change user (li)").await;

        // Li's session ends (an admin's sign-out); what she types then waits.
        app.delete(ADMIN, &format!("/api/v1/users/{}/sessions", li.id))
            .await;
        type_into(&browser, "depth_m", "14.5").await;
        type_into(&browser, "level_ns_mm", "0").await;
        type_into(&browser, "level_ew_mm", "0").await;
        type_into(&browser, "note", "typed by li").await;
        click(&browser, "#reading-form button[type=submit]").await;
        wait_for_text(&browser, "#outbox-count", "Waiting to send: 1").await;

        // Chen takes the tablet over: li's reading stays, not sent as his.
        sign_in_on_the_page(&browser, "chen").await;
        wait_for_text(&browser, "#switch-user", "Change user (chen)").await;
        wait_for_part(&browser, "#outbox-count", "typed by li").await;

        // Li is a viewer now: back on the tablet, her reading is refused, visibly.
        set_roles(&app, &li, json!({"*": "viewer"})).await;
        click(&browser, "#switch-user").await;
        sign_in_on_the_page(&browser, "li").await;
        wait_for_part(&browser, "#refused-list", "(li)").await;
        wait_for_part(&browser, "#refused-list", "surveyor").await;
        assert!(!displayed(&browser, "#outbox-count").await);
        let stored = app.readings().await;
        assert!(
            stored
                .iter()
                .all(|r| r.note.as_deref() != Some("typed by li"))
        );

        // Wu signs on with the company's provider instead of a password.
        click(&browser, "#switch-user").await;
        wait_for_text(&browser, "#sign-on", "Sign in with Test provider").await;
        click(&browser, "#sign-on").await;
        let subject = wait_for("the provider's sign-in", async || {
            browser.find(Locator::Css("[name=subject]")).await.ok()
        })
        .await;
        subject.send_keys("wu-123").await.unwrap();
        click(&browser, "#approve").await;
        // Back on the site list, signed in as wu.
        wait_for_text(&browser, "#switch-user", "Change user (wu)").await;
        wait_for(&format!("{SITE} in the list"), async || {
            browser
                .find(Locator::Css(&format!("[data-site={SITE:?}]")))
                .await
                .ok()
        })
        .await;
    })
    .await;
}
