//! The OpenAPI document names every status the service answers, refusals included
//! (schemathesis found 400, 401 and 403 answered but undocumented).

use crate::helpers::TestApp;
use reqwest::StatusCode;
use serde_json::Value;

async fn document(app: &TestApp) -> Value {
    app.send(
        reqwest::Method::GET,
        "/api/v1/openapi.json",
        None,
        None,
        None,
    )
    .await
    .expect(StatusCode::OK)
}

#[tokio::test]
async fn every_operation_documents_the_refusals_it_can_answer() {
    let app = TestApp::start().await;
    let doc = document(&app).await;
    let mut checked = 0;
    for (path, item) in doc["paths"].as_object().unwrap() {
        for (method, op) in item.as_object().unwrap() {
            let responses = op["responses"].as_object().unwrap();
            let open = op["security"] == serde_json::json!([{}]);
            let takes_input = op.get("requestBody").is_some()
                || op["parameters"].as_array().is_some_and(|p| !p.is_empty());
            let mut expected = Vec::new();
            if !open {
                expected.extend(["401", "403"]);
            }
            if takes_input {
                expected.push("400");
            }
            if op.get("requestBody").is_some() {
                expected.push("413");
            }
            for status in expected {
                assert!(
                    responses.contains_key(status),
                    "{method} {path} does not document {status}"
                );
                assert_eq!(
                    responses[status]["content"]["application/json"]["schema"]["$ref"],
                    "#/components/schemas/ErrorBody",
                    "{method} {path} {status}"
                );
            }
            checked += 1;
        }
    }
    assert!(checked > 20, "only {checked} operations in the document");
    let health = &doc["paths"]["/api/v1/health"]["get"]["responses"];
    assert!(health.get("401").is_none(), "health needs no token");
}

/// The largest value an integer query parameter may have by its documented
/// schema: its `maximum`, or the end of its format's range.
fn documented_max(schema: &Value) -> Option<u64> {
    if schema["type"] != "integer" {
        return None;
    }
    schema["maximum"]
        .as_u64()
        .or(match schema["format"].as_str() {
            Some("int32") => Some(i32::MAX as u64),
            _ => None,
        })
}

#[tokio::test]
async fn an_integer_query_parameter_takes_its_documented_maximum_and_refuses_one_more() {
    let app = TestApp::start().await;
    app.create_site().await;
    let doc = document(&app).await;
    let mut checked = 0;
    for (path, item) in doc["paths"].as_object().unwrap() {
        let Some(op) = item.get("get") else { continue };
        for param in op["parameters"].as_array().into_iter().flatten() {
            let Some(max) = documented_max(&param["schema"]) else {
                continue;
            };
            if param["in"] != "query" || path.contains("{id}") {
                continue;
            }
            let base = format!(
                "{}?{}=",
                path.replace("{site}", crate::helpers::SITE),
                param["name"].as_str().unwrap()
            );
            let at_max = app
                .get(crate::helpers::ADMIN, &format!("{base}{max}"))
                .await;
            assert_eq!(
                at_max.status,
                StatusCode::OK,
                "{base}{max}: {}",
                at_max.body
            );
            let over = app
                .get(crate::helpers::ADMIN, &format!("{base}{}", max + 1))
                .await;
            assert_eq!(over.status, StatusCode::BAD_REQUEST, "{base}{}", max + 1);
            checked += 1;
        }
    }
    assert!(checked >= 4, "only {checked} parameters checked");
}
