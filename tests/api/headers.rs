//! The headers every answer carries (API.md, "Access, headers and limits"): no
//! sniffing anywhere, a content security policy on the pages, and API answers that
//! no cache keeps.

use reqwest::{Method, StatusCode};

use crate::helpers::{ADMIN, TestApp};

#[tokio::test]
async fn pages_forbid_framing_and_foreign_scripts_and_api_answers_are_not_stored() {
    let app = TestApp::start().await;
    for path in ["/", "/sites/any-site", "/static/site.js"] {
        let reply = app.send(Method::GET, path, None, None, None).await;
        assert_eq!(reply.status, StatusCode::OK, "{path}");
        assert_eq!(reply.headers["x-content-type-options"], "nosniff", "{path}");
        let csp = reply.headers["content-security-policy"].to_str().unwrap();
        assert!(csp.contains("default-src 'self'"), "{path}: {csp}");
        assert!(csp.contains("frame-ancestors 'none'"), "{path}: {csp}");
        assert!(!csp.contains("script-src 'self' 'unsafe-inline'"), "{csp}");
    }
    let created = app
        .post(
            ADMIN,
            "/api/v1/tokens",
            &serde_json::json!({"name": "tablet", "role": "engineer"}),
        )
        .await;
    let listed = app.get(ADMIN, "/api/v1/sites").await;
    let refused = app.get("nope", "/api/v1/sites").await;
    let document = app
        .send(Method::GET, "/api/v1/openapi.json", None, None, None)
        .await;
    for (what, reply) in [
        ("a new token", &created),
        ("a list", &listed),
        ("a refusal", &refused),
        ("the document", &document),
    ] {
        assert_eq!(reply.headers["cache-control"], "no-store", "{what}");
        assert_eq!(reply.headers["x-content-type-options"], "nosniff", "{what}");
    }
}
