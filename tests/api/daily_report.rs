//! The daily report (issue 31): a printable page and an XLSX workbook of a past
//! day, on the duty's clock, the workbook opened by a real reader (`openpyxl`).

use caisson_watch::domain::reading::NewReading;
use chrono::DateTime;
use reqwest::StatusCode;
use serde_json::{Value, json};

use crate::helpers::python::python_with;
use crate::helpers::*;

fn at(text: &str, depth_m: f64) -> NewReading {
    NewReading {
        chambers: all_chambers(10.0 * depth_m),
        ..reading(DateTime::parse_from_rfc3339(text).unwrap(), depth_m)
    }
}

/// Readings around 1 December on the +08:00 clock: one the evening before, three
/// that day (the first at 00:30, still 30 November in UTC), one the day after.
async fn site_with_a_day(app: &TestApp) {
    app.create_site().await;
    let duty = json!({"utc_offset": "+08:00", "shifts": [
        {"name": "day", "starts": "08:00", "people": [{"name": "Wang"}]}]});
    let put = app
        .put(ADMIN, &format!("/api/v1/sites/{SITE}/duty"), &duty)
        .await;
    assert_eq!(put.status, StatusCode::OK, "{}", put.body);
    for (t, d) in [
        ("2026-11-30T20:00:00+08:00", 5.00),
        ("2026-12-01T00:30:00+08:00", 5.10),
        ("2026-12-01T09:00:00+08:00", 5.25),
        ("2026-12-01T18:00:00+08:00", 5.40),
        ("2026-12-02T00:30:00+08:00", 5.60),
    ] {
        app.record(&at(t, d)).await;
    }
}

fn path(query: &str) -> String {
    format!("/api/v1/sites/{SITE}/daily-report?date=2026-12-01{query}")
}

#[tokio::test]
async fn the_workbook_of_a_day_holds_its_readings_with_their_changes_as_openpyxl_reads_it() {
    let app = TestApp::start().await;
    site_with_a_day(&app).await;
    let reply = reqwest::Client::new()
        .get(app.url(&path("&format=xlsx&lang=en")))
        .bearer_auth(ADMIN)
        .send()
        .await
        .unwrap();
    assert_eq!(reply.status(), StatusCode::OK);
    let bytes = reply.bytes().await.unwrap();
    let dir = tempfile::tempdir().unwrap();
    let file = dir.path().join("day.xlsx");
    std::fs::write(&file, &bytes).unwrap();
    let script = r#"
import json, sys, openpyxl
ws = openpyxl.load_workbook(sys.argv[1]).active
print(json.dumps({"title": ws.title, "rows": [[c for c in r] for r in ws.iter_rows(values_only=True)]}))
"#;
    let out = std::process::Command::new(python_with("openpyxl", "openpyxl"))
        .args(["-c", script])
        .arg(&file)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let sheet: Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(sheet["title"], "2026-12-01");
    let rows = sheet["rows"].as_array().unwrap();
    assert_eq!(rows[0][0], "Daily monitoring report");
    assert_eq!(rows[3][0], "Time");
    assert_eq!(rows[3][1], "Depth (m)");
    // The day's three readings, the first at 00:30 on the site's clock.
    let data: Vec<&Vec<Value>> = rows[4..7].iter().map(|r| r.as_array().unwrap()).collect();
    assert_eq!(data[0][0], "2026-12-01 00:30");
    let num = |v: &Value| v.as_f64().unwrap();
    assert_eq!(
        data.iter().map(|r| num(&r[1])).collect::<Vec<_>>(),
        [5.10, 5.25, 5.40]
    );
    // Since the reading before (the evening before for the first) and over the day.
    assert!((num(&data[0][2]) - 0.10).abs() < 1e-9);
    assert!((num(&data[2][2]) - 0.15).abs() < 1e-9);
    assert!((num(&data[2][3]) - 0.40).abs() < 1e-9);
    assert_eq!(data[0][9], "admin-env");
    assert!(
        rows[7].as_array().unwrap().iter().all(Value::is_null),
        "{:?}",
        rows[7]
    );
    // The alarm values, K_s first at its default 1.25.
    assert_eq!(rows[8][0], "Alarm values and state");
    assert_eq!(rows[10][0], "K_s high");
    assert_eq!(num(&rows[10][2]), 1.25);
}

#[tokio::test]
async fn the_printable_page_speaks_chinese_when_asked_and_a_bad_date_is_refused() {
    let app = TestApp::start().await;
    site_with_a_day(&app).await;
    let reply = reqwest::Client::new()
        .get(app.url(&path("")))
        .bearer_auth(ADMIN)
        .header("accept-language", "zh-CN,zh;q=0.9")
        .send()
        .await
        .unwrap();
    assert_eq!(reply.status(), StatusCode::OK);
    assert!(
        reply.headers()["content-type"]
            .to_str()
            .unwrap()
            .starts_with("text/html")
    );
    let page = reply.text().await.unwrap();
    assert!(page.contains("沉井监测日报表"), "{page}");
    // The day's readings on the site's clock, not the evening before.
    for time in ["00:30", "09:00", "18:00"] {
        assert!(
            page.contains(&format!("<tr><td>{time}</td>")),
            "{time}: {page}"
        );
    }
    assert!(!page.contains("<tr><td>20:00</td>"), "{page}");
    for (query, field) in [
        (
            "/api/v1/sites/test-site/daily-report?date=2026-13-01",
            "date",
        ),
        ("/api/v1/sites/test-site/daily-report", "date"),
        (
            "/api/v1/sites/test-site/daily-report?date=2026-12-01&format=pdf",
            "format",
        ),
    ] {
        let error = app
            .get(ADMIN, query)
            .await
            .error(StatusCode::UNPROCESSABLE_ENTITY);
        assert_eq!(error.field.as_deref(), Some(field), "{query}");
    }
}
