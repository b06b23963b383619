//! Every route checks roles: each operation of the served OpenAPI document, asked
//! by each role and by no one, is allowed or refused (401/403) as one table says.

use caisson_watch::domain::access::Role;
use reqwest::{Method, StatusCode};
use serde_json::Value;

use crate::helpers::{SITE, TestApp};

/// Who may use an operation.
#[derive(Debug, Clone, Copy, PartialEq)]
enum Needs {
    /// Anyone, without a token.
    Open,
    /// At least this role.
    Role(Role),
    /// A session's cookie: no bearer token will do.
    Cookie,
}

use Needs::{Cookie, Open};
const VIEWER: Needs = Needs::Role(Role::Viewer);
const SURVEYOR: Needs = Needs::Role(Role::Surveyor);
const ENGINEER: Needs = Needs::Role(Role::Engineer);
const ADMIN: Needs = Needs::Role(Role::Admin);

/// The one table: every operation, and who may use it.
const TABLE: &[(&str, &str, Needs)] = &[
    ("get", "/api/v1/health", Open),
    ("post", "/api/v1/session", Open),
    ("get", "/api/v1/session", Cookie),
    ("delete", "/api/v1/session", Cookie),
    ("get", "/api/v1/session/sign-on", Open),
    ("get", "/login/oidc", Open),
    ("get", "/login/oidc/callback", Open),
    ("post", "/api/v1/simulate", VIEWER),
    ("get", "/metrics", VIEWER),
    ("get", "/api/v1/sites", VIEWER),
    ("post", "/api/v1/sites", ADMIN),
    ("get", "/api/v1/sites/{site}", VIEWER),
    ("put", "/api/v1/sites/{site}", ADMIN),
    ("get", "/api/v1/sites/{site}/revisions", VIEWER),
    ("get", "/api/v1/sites/{site}/alerts", VIEWER),
    (
        "post",
        "/api/v1/sites/{site}/alerts/{alert_id}/ack",
        ENGINEER,
    ),
    ("get", "/api/v1/sites/{site}/audit", VIEWER),
    ("post", "/api/v1/sites/{site}/calibrate", ENGINEER),
    ("get", "/api/v1/sites/{site}/duty", VIEWER),
    ("put", "/api/v1/sites/{site}/duty", ENGINEER),
    ("get", "/api/v1/sites/{site}/channels", ADMIN),
    ("post", "/api/v1/sites/{site}/channels", ADMIN),
    ("delete", "/api/v1/sites/{site}/channels/{id}", ADMIN),
    ("get", "/api/v1/sites/{site}/charts/{chart}", VIEWER),
    ("get", "/api/v1/sites/{site}/forecast-skill", VIEWER),
    ("get", "/api/v1/sites/{site}/prediction", VIEWER),
    ("put", "/api/v1/sites/{site}/plan", ENGINEER),
    ("get", "/api/v1/sites/{site}/readings", VIEWER),
    ("post", "/api/v1/sites/{site}/readings", SURVEYOR),
    ("get", "/api/v1/sites/{site}/readings/{id}", VIEWER),
    ("get", "/api/v1/sites/{site}/rejected", ENGINEER),
    ("post", "/api/v1/sites/{site}/readings/{id}/void", SURVEYOR),
    ("get", "/api/v1/sites/{site}/daily-report", VIEWER),
    ("get", "/api/v1/sites/{site}/report", VIEWER),
    ("get", "/api/v1/sites/{site}/silences", VIEWER),
    ("post", "/api/v1/sites/{site}/silences", ENGINEER),
    ("delete", "/api/v1/sites/{site}/silences/{id}", ENGINEER),
    ("get", "/api/v1/sites/{site}/webhooks", ADMIN),
    ("post", "/api/v1/sites/{site}/webhooks", ADMIN),
    ("delete", "/api/v1/sites/{site}/webhooks/{id}", ADMIN),
    ("get", "/api/v1/sites/{site}/deliveries", VIEWER),
    ("get", "/api/v1/tokens", ADMIN),
    ("post", "/api/v1/tokens", ADMIN),
    ("delete", "/api/v1/tokens/{id}", ADMIN),
    ("get", "/api/v1/users", ADMIN),
    ("post", "/api/v1/users", ADMIN),
    ("get", "/api/v1/users/{id}", ADMIN),
    ("patch", "/api/v1/users/{id}", ADMIN),
    ("delete", "/api/v1/users/{id}", ADMIN),
    ("delete", "/api/v1/users/{id}/sessions", ADMIN),
];

const ROLES: [Option<Role>; 5] = [
    None,
    Some(Role::Viewer),
    Some(Role::Surveyor),
    Some(Role::Engineer),
    Some(Role::Admin),
];

/// The path with each parameter filled: the test site, and ids that find nothing.
fn filled(path: &str) -> String {
    path.replace("{site}", SITE)
        .replace("{chart}", "depth")
        .replace("{alert_id}", "1")
        .replace("{id}", "1")
}

/// Whether a caller of `role` is let through an operation that `needs` it.
fn allowed(needs: Needs, role: Option<Role>) -> bool {
    match needs {
        Open => true,
        Cookie => false,
        Needs::Role(needs) => role.is_some_and(|role| role >= needs),
    }
}

#[tokio::test]
async fn every_route_of_the_document_allows_and_refuses_each_role_as_the_table_says() {
    let app = TestApp::start().await;
    app.create_site().await;
    let mut tokens = Vec::new();
    for role in ROLES {
        let token = match role {
            Some(role) => Some(app.token(role).await),
            None => None,
        };
        tokens.push((role, token));
    }
    let doc: Value = app
        .send(Method::GET, "/api/v1/openapi.json", None, None, None)
        .await
        .expect(StatusCode::OK);
    let mut in_document = Vec::new();
    let mut wrong = Vec::new();
    for (path, item) in doc["paths"].as_object().unwrap() {
        for method in item.as_object().unwrap().keys() {
            in_document.push(format!("{method} {path}"));
            let Some(&(_, _, needs)) = TABLE.iter().find(|(m, p, _)| m == method && p == path)
            else {
                wrong.push(format!("{method} {path}: not in the table"));
                continue;
            };
            let method = Method::from_bytes(method.to_uppercase().as_bytes()).unwrap();
            let body = matches!(method, Method::POST | Method::PUT | Method::PATCH)
                .then(|| "{}".to_string());
            for (role, token) in &tokens {
                let reply = app
                    .send(
                        method.clone(),
                        &filled(path),
                        token.as_deref(),
                        body.clone(),
                        None,
                    )
                    .await;
                let refused = matches!(
                    reply.status,
                    StatusCode::UNAUTHORIZED | StatusCode::FORBIDDEN
                );
                let expected_refusal = if role.is_none() || needs == Cookie {
                    StatusCode::UNAUTHORIZED
                } else {
                    StatusCode::FORBIDDEN
                };
                let right = if allowed(needs, *role) {
                    !refused
                } else {
                    reply.status == expected_refusal
                };
                if !right {
                    wrong.push(format!(
                        "{method} {path} as {role:?}: {} {}",
                        reply.status, reply.body
                    ));
                }
            }
        }
    }
    for (method, path, _) in TABLE {
        if !in_document.contains(&format!("{method} {path}")) {
            wrong.push(format!(
                "{method} {path}: in the table, not in the document"
            ));
        }
    }
    assert!(wrong.is_empty(), "{}", wrong.join("\n"));
    assert_eq!(in_document.len(), TABLE.len());
}
