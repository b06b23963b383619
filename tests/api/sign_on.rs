//! Single sign-on with OpenID Connect (API.md, "People"), against a real provider
//! on loopback: the browser's trip followed by hand, redirect by redirect.

use caisson_watch::domain::people::{SessionInfo, User};
use caisson_watch::http::OIDC_CALLBACK;
use reqwest::StatusCode;
use reqwest::header::{COOKIE, LOCATION, SET_COOKIE};
use serde_json::{Value, json};

use crate::helpers::oidc::{PROVIDER_NAME, Provider, configure_issuer};
use crate::helpers::{ADMIN, SITE, TestApp, hours_ago, reading};

/// A browser that follows no redirect by itself.
fn browser() -> reqwest::Client {
    reqwest::Client::builder()
        .redirect(reqwest::redirect::Policy::none())
        .build()
        .unwrap()
}

/// Our service signing on with `provider`, the callback registered there.
async fn app_with(
    provider: &Provider,
    configure: impl FnOnce(&mut caisson_watch::config::Config),
) -> TestApp {
    let app = TestApp::start_with(|config| {
        provider.configure(config);
        configure(config);
    })
    .await;
    provider.register_redirect(&app.url(OIDC_CALLBACK)).await;
    app
}

/// A user the admin made, who signs on as `subject`.
async fn user_of_subject(app: &TestApp, name: &str, subject: &str, roles: Value) -> User {
    let body = json!({"name": name, "roles": roles, "oidc_subject": subject});
    app.post(ADMIN, "/api/v1/users", &body)
        .await
        .expect(StatusCode::CREATED)
}

/// The cookie `name=value` of an answer's `Set-Cookie`s.
fn set_cookie(res: &reqwest::Response, name: &str) -> String {
    res.headers()
        .get_all(SET_COOKIE)
        .iter()
        .filter_map(|v| v.to_str().ok())
        .map(|v| v.split(';').next().unwrap().to_string())
        .find(|pair| pair.starts_with(&format!("{name}=")))
        .unwrap_or_else(|| panic!("no {name} cookie in {:?}", res.headers()))
}

fn location(res: &reqwest::Response) -> String {
    res.headers()[LOCATION].to_str().unwrap().to_string()
}

/// Where the provider sends the browser back once `subject` has signed in there,
/// and the state cookie our service set at the start.
async fn to_the_callback(app: &TestApp, subject: &str, email: Option<&str>) -> (String, String) {
    to_the_callback_with(app, subject, email, None).await
}

/// As `to_the_callback`, the provider's `caisson_roles` claim `roles` if given.
async fn to_the_callback_with(
    app: &TestApp,
    subject: &str,
    email: Option<&str>,
    roles: Option<Value>,
) -> (String, String) {
    let browser = browser();
    let start = browser.get(app.url("/login/oidc")).send().await.unwrap();
    assert_eq!(
        start.status(),
        StatusCode::FOUND,
        "{}",
        start.text().await.unwrap()
    );
    let state_cookie = set_cookie(&start, "cw_oidc");
    let authorize = location(&start);
    let query: Vec<(String, String)> = url::Url::parse(&authorize)
        .unwrap()
        .query_pairs()
        .into_owned()
        .collect();
    let param = |name: &str| {
        query
            .iter()
            .find(|(k, _)| k == name)
            .map(|(_, v)| v.as_str())
    };
    assert_eq!(param("code_challenge_method"), Some("S256"));
    assert!(param("code_challenge").is_some() && param("nonce").is_some());
    assert_eq!(
        Some(state_cookie.split_once('=').unwrap().1),
        param("state")
    );
    let approved = browser
        .post(&authorize)
        .header("content-type", "application/x-www-form-urlencoded")
        .body(
            url::form_urlencoded::Serializer::new(String::new())
                .append_pair("subject", subject)
                .append_pair("email", email.unwrap_or(""))
                .append_pair("roles", &roles.map(|r| r.to_string()).unwrap_or_default())
                .finish(),
        )
        .send()
        .await
        .unwrap();
    assert_eq!(
        approved.status(),
        StatusCode::FOUND,
        "{}",
        approved.text().await.unwrap()
    );
    (location(&approved), state_cookie)
}

/// The callback's answer to the browser that began the sign-on.
async fn come_back(callback: &str, state_cookie: &str) -> reqwest::Response {
    browser()
        .get(callback)
        .header(COOKIE, state_cookie)
        .send()
        .await
        .unwrap()
}

/// Signs on as `subject` and returns the session's cookie.
async fn sign_on(app: &TestApp, subject: &str) -> String {
    let (callback, state_cookie) = to_the_callback(app, subject, None).await;
    let back = come_back(&callback, &state_cookie).await;
    assert_eq!(back.status(), StatusCode::SEE_OTHER);
    assert_eq!(location(&back), "/#signed-on");
    set_cookie(&back, "cw_session")
}

async fn session(app: &TestApp, cookie: &str) -> SessionInfo {
    let res = browser()
        .get(app.url("/api/v1/session"))
        .header(COOKIE, cookie)
        .send()
        .await
        .unwrap();
    assert_eq!(res.status(), StatusCode::OK);
    res.json().await.unwrap()
}

/// A refusal's status and the page's text.
async fn refused(res: reqwest::Response) -> (StatusCode, String) {
    let status = res.status();
    let content_type = res.headers()["content-type"].to_str().unwrap().to_string();
    assert!(content_type.starts_with("text/html"), "{content_type}");
    (status, res.text().await.unwrap())
}

/// The refusal of a sign-on as `subject` (with `email`), come back to the
/// browser that began it.
async fn sign_on_refused(
    app: &TestApp,
    subject: &str,
    email: Option<&str>,
) -> (StatusCode, String) {
    let (callback, state_cookie) = to_the_callback(app, subject, email).await;
    refused(come_back(&callback, &state_cookie).await).await
}

#[tokio::test]
async fn a_person_signs_on_with_the_provider_and_their_session_reads_and_writes() {
    let provider = Provider::start();
    let app = app_with(&provider, |_| {}).await;
    app.create_site().await;
    let options: Value = app
        .get(ADMIN, "/api/v1/session/sign-on")
        .await
        .expect(StatusCode::OK);
    assert_eq!(
        options,
        json!({"oidc": {"name": PROVIDER_NAME, "url": "/login/oidc"}})
    );
    let wu = user_of_subject(&app, "wu", "wu-123", json!({"*": "surveyor"})).await;
    assert_eq!(wu.oidc.as_ref().unwrap().subject, "wu-123");
    assert_eq!(wu.oidc.as_ref().unwrap().issuer, provider.issuer);

    let (callback, state_cookie) = to_the_callback(&app, "wu-123", None).await;
    let back = come_back(&callback, &state_cookie).await;
    assert_eq!(back.status(), StatusCode::SEE_OTHER);
    let cookie = set_cookie(&back, "cw_session");
    let info = session(&app, &cookie).await;
    assert_eq!(info.user.name, "wu");

    let path = format!("/api/v1/sites/{SITE}/readings");
    let post = |csrf: &str| {
        browser()
            .post(app.url(&path))
            .header(COOKIE, &cookie)
            .header("x-csrf-token", csrf)
            .json(&reading(hours_ago(1.0), 4.0))
            .send()
    };
    assert_eq!(post("wrong").await.unwrap().status(), StatusCode::FORBIDDEN);
    assert_eq!(
        post(&info.csrf_token).await.unwrap().status(),
        StatusCode::CREATED
    );
    let read = browser()
        .get(app.url(&path))
        .header(COOKIE, &cookie)
        .send()
        .await
        .unwrap();
    assert_eq!(read.status(), StatusCode::OK);

    // The same return again: its state was taken at the first.
    let (status, page) = refused(come_back(&callback, &state_cookie).await).await;
    assert_eq!(status, StatusCode::BAD_REQUEST);
    assert!(page.contains("has been used or has expired"), "{page}");
}

#[tokio::test]
async fn keys_rotated_at_the_provider_are_fetched_again_and_the_next_sign_on_works() {
    let provider = Provider::start();
    let app = app_with(&provider, |_| {}).await;
    user_of_subject(&app, "wu", "wu-123", json!({"*": "viewer"})).await;
    sign_on(&app, "wu-123").await;
    provider.rotate_key().await;
    let cookie = sign_on(&app, "wu-123").await;
    assert_eq!(session(&app, &cookie).await.user.name, "wu");
}

#[tokio::test]
async fn an_id_token_for_another_audience_is_refused() {
    let provider = Provider::start();
    let app = app_with(&provider, |_| {}).await;
    user_of_subject(&app, "wu", "wu-123", json!({"*": "viewer"})).await;
    provider.set_audience(Some("another-client")).await;
    let (status, page) = sign_on_refused(&app, "wu-123", None).await;
    assert_eq!(status, StatusCode::FORBIDDEN);
    assert!(page.contains("audience"), "{page}");
}

#[tokio::test]
async fn an_unknown_subject_a_removed_user_and_a_state_from_another_browser_are_refused() {
    let provider = Provider::start();
    let app = app_with(&provider, |_| {}).await;
    let (status, page) = sign_on_refused(&app, "stranger", None).await;
    assert_eq!(status, StatusCode::FORBIDDEN);
    assert!(
        page.contains("no user here signs on as &quot;stranger&quot;"),
        "{page}"
    );

    let wu = user_of_subject(&app, "wu", "wu-123", json!({"*": "viewer"})).await;
    let cookie = sign_on(&app, "wu-123").await;
    app.delete(ADMIN, &format!("/api/v1/users/{}", wu.id)).await;
    let res = browser()
        .get(app.url("/api/v1/session"))
        .header(COOKIE, &cookie)
        .send()
        .await
        .unwrap();
    assert_eq!(res.status(), StatusCode::UNAUTHORIZED);
    let (status, _) = sign_on_refused(&app, "wu-123", None).await;
    assert_eq!(status, StatusCode::FORBIDDEN);

    // Another browser brings the return (a link to sign its victim in).
    let (callback, _) = to_the_callback(&app, "wu-123", None).await;
    let (status, page) = refused(come_back(&callback, "cw_oidc=someone-elses").await).await;
    assert_eq!(status, StatusCode::BAD_REQUEST);
    assert!(page.contains("another browser"), "{page}");
}

#[tokio::test]
async fn a_newcomer_is_made_a_user_by_an_allowed_domain_without_a_role_or_by_the_roles_claim() {
    let provider = Provider::start();
    let app = app_with(&provider, |c| {
        c.oidc.email_domains = vec!["example.com".into()];
        c.oidc.roles_claim = Some("caisson_roles".into());
    })
    .await;
    let (callback, state_cookie) = to_the_callback(&app, "new-1", Some("ann@example.com")).await;
    let back = come_back(&callback, &state_cookie).await;
    assert_eq!(back.status(), StatusCode::SEE_OTHER);
    let info = session(&app, &set_cookie(&back, "cw_session")).await;
    assert_eq!(info.user.name, "ann@example.com");
    assert!(info.user.roles.is_empty());

    let (status, _) = sign_on_refused(&app, "new-2", Some("bob@example.org")).await;
    assert_eq!(status, StatusCode::FORBIDDEN);

    // The provider gives this one a role: enough, whatever the domain.
    let roles = json!({"*": "engineer"});
    let (callback, state_cookie) =
        to_the_callback_with(&app, "new-4", Some("dan@example.org"), Some(roles)).await;
    let back = come_back(&callback, &state_cookie).await;
    assert_eq!(back.status(), StatusCode::SEE_OTHER);
    let info = session(&app, &set_cookie(&back, "cw_session")).await;
    assert_eq!(info.user.name, "dan@example.org");
    assert_eq!(json!(info.user.roles), json!({"*": "engineer"}));
    let (callback, state_cookie) =
        to_the_callback_with(&app, "new-5", None, Some(json!("root"))).await;
    let (status, page) = refused(come_back(&callback, &state_cookie).await).await;
    assert_eq!(status, StatusCode::FORBIDDEN);
    assert!(page.contains("caisson_roles"), "{page}");
    let (callback, state_cookie) =
        to_the_callback_with(&app, "new-6", None, Some(json!({"no-such-site": "viewer"}))).await;
    let (status, page) = refused(come_back(&callback, &state_cookie).await).await;
    assert_eq!(status, StatusCode::FORBIDDEN);
    assert!(page.contains("no-such-site"), "{page}");

    // Someone of that name has a password already: not taken over by a newcomer.
    app.post(ADMIN, "/api/v1/users", &json!({"name": "cai@example.com"}))
        .await
        .expect::<User>(StatusCode::CREATED);
    let (status, page) = sign_on_refused(&app, "new-3", Some("cai@example.com")).await;
    assert_eq!(status, StatusCode::CONFLICT);
    assert!(
        page.contains("is named &quot;cai@example.com&quot; already"),
        "{page}"
    );
}

#[tokio::test]
async fn with_the_provider_down_sign_on_says_so_and_passwords_still_work() {
    // A port nothing listens on.
    let port = std::net::TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port();
    let app =
        TestApp::start_with(|c| configure_issuer(c, &format!("http://127.0.0.1:{port}"))).await;
    let (status, page) = refused(browser().get(app.url("/login/oidc")).send().await.unwrap()).await;
    assert_eq!(status, StatusCode::SERVICE_UNAVAILABLE);
    assert!(page.contains("cannot be reached"), "{page}");

    let body = json!({"name": "li", "password": "correct horse battery", "roles": {"*": "viewer"}});
    app.post(ADMIN, "/api/v1/users", &body)
        .await
        .expect::<User>(StatusCode::CREATED);
    let signed_in = app
        .post(
            ADMIN,
            "/api/v1/session",
            &json!({"name": "li", "password": "correct horse battery"}),
        )
        .await;
    assert_eq!(
        signed_in.status,
        StatusCode::NO_CONTENT,
        "{}",
        signed_in.body
    );
}

#[tokio::test]
async fn without_sign_on_configured_its_routes_answer_404_and_no_subject_is_taken() {
    let app = TestApp::start().await;
    let options: Value = app
        .get(ADMIN, "/api/v1/session/sign-on")
        .await
        .expect(StatusCode::OK);
    assert_eq!(options, json!({"oidc": null}));
    let (status, _) = refused(browser().get(app.url("/login/oidc")).send().await.unwrap()).await;
    assert_eq!(status, StatusCode::NOT_FOUND);
    let body = json!({"name": "wu", "oidc_subject": "wu-123"});
    let error = app
        .post(ADMIN, "/api/v1/users", &body)
        .await
        .error(StatusCode::UNPROCESSABLE_ENTITY);
    assert_eq!(error.field.as_deref(), Some("oidc_subject"));
}
