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

#[tokio::test]
async fn a_client_trickling_its_headers_is_dropped_after_the_header_timeout() {
    use tokio::io::{AsyncReadExt, AsyncWriteExt};
    let app = TestApp::start_with(|c| c.header_timeout_s = 1.0).await;
    let mut slow = tokio::net::TcpStream::connect(app.addr).await.unwrap();
    slow.write_all(b"GET /api/v1/health HTTP/1.1\r\nHost: caisson\r\n")
        .await
        .unwrap();
    let started = std::time::Instant::now();
    let mut closed = false;
    // A header line every 200 ms: never idle, never done.
    while started.elapsed() < std::time::Duration::from_secs(5) {
        tokio::time::sleep(std::time::Duration::from_millis(200)).await;
        if slow.write_all(b"X-Trickle: 1\r\n").await.is_err() {
            closed = true;
            break;
        }
        let mut buf = [0u8; 512];
        match tokio::time::timeout(std::time::Duration::from_millis(10), slow.read(&mut buf)).await
        {
            Ok(Ok(0)) | Ok(Err(_)) => {
                closed = true;
                break;
            }
            // A 408 before closing is as good.
            Ok(Ok(_)) => {}
            Err(_) => {}
        }
    }
    assert!(closed, "still open after {:?}", started.elapsed());
    assert!(started.elapsed() < std::time::Duration::from_secs(3));
    // Everyone else is still served.
    let health = app
        .send(Method::GET, "/api/v1/health", None, None, None)
        .await;
    assert_eq!(health.status, StatusCode::OK);
}
