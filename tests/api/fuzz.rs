//! Hostile input for the site-config and reading parsers and for `simulate`
//! (issue 7): arbitrary bytes, arbitrary JSON, and the SB case's site, reading and
//! simulation request with fields replaced by extreme numbers, wrong types, nulls,
//! emptied or swollen arrays. Nothing may panic, and a simulation must finish in
//! bounded time. Readings go through the real service: never a 5xx, and a refused
//! reading stores nothing.
//!
//! A few dozen cases per target keep `cargo test` quick; for a longer run:
//!
//!     FUZZ_CASES=5000 cargo test --release --test fuzz

use std::sync::mpsc;
use std::time::Duration;

use crate::helpers::{ADMIN, SITE, TestApp, all_chambers, hours_ago, sb_case};
use caisson_watch::domain::json;
use caisson_watch::domain::reading::NewReading;
use caisson_watch::model::validate::validate_site;
use caisson_watch::model::{Plan, SimulationRequest, SiteConfig, simulate};
use proptest::prelude::*;
use proptest::test_runner::{Config, TestRunner};
use reqwest::StatusCode;
use serde_json::{Value, json};

/// The longest one simulation may take, in a debug build on a loaded 2-core machine.
/// A plan the model cannot follow runs until its work budget is spent, which takes
/// about 20 s of CPU in a debug build (1 s in release): a swollen, lopsided SB plan
/// measured 19.8 s, and failed a 20 s limit about once in twelve runs.
const SIMULATION_LIMIT: Duration = Duration::from_secs(60);

fn config(default_cases: u32) -> Config {
    let cases = std::env::var("FUZZ_CASES")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(default_cases);
    Config {
        cases,
        // Hostile inputs are mostly refused fast; shrinking stays bounded too.
        max_shrink_iters: 2000,
        ..Config::default()
    }
}

/// Any JSON value, nested a few levels.
fn any_json() -> impl Strategy<Value = Value> {
    let leaf = prop_oneof![
        Just(Value::Null),
        any::<bool>().prop_map(Value::from),
        any::<i64>().prop_map(Value::from),
        extreme_number().prop_map(|x| json!(x)),
        ".{0,12}".prop_map(Value::from),
    ];
    leaf.prop_recursive(4, 48, 6, |inner| {
        prop_oneof![
            prop::collection::vec(inner.clone(), 0..6).prop_map(Value::Array),
            prop::collection::btree_map("[a-z_]{0,12}", inner, 0..6)
                .prop_map(|m| Value::Object(m.into_iter().collect())),
        ]
    })
}

/// Finite numbers a config or a reading should never get: zero, signed, tiny,
/// huge, and a value near an everyday one.
fn extreme_number() -> impl Strategy<Value = f64> {
    prop_oneof![
        Just(0.0),
        Just(-0.0),
        Just(-1.0),
        Just(1e-300),
        Just(5e-324),
        Just(1e300),
        Just(-1e300),
        Just(f64::MAX),
        Just(f64::MIN),
        Just(89.999_999),
        Just(90.0),
        Just(200.0),
        Just(1440.0),
        -1e6..1e6f64,
        0.0..2.0f64,
        any::<f64>().prop_filter("finite", |x| x.is_finite()),
    ]
}

/// What replaces a field: an extreme number, a near-everyday number (so the model
/// runs on configs that pass validation), a wrong type, or nothing.
fn replacement() -> impl Strategy<Value = Option<Value>> {
    prop_oneof![
        4 => extreme_number().prop_map(|x| Some(json!(x))),
        4 => (0.001..1000.0f64).prop_map(|x| Some(json!(x))),
        1 => Just(Some(Value::Null)),
        1 => Just(Some(json!("12"))),
        1 => Just(Some(json!([]))),
        1 => Just(None),
    ]
}

#[derive(Debug, Clone)]
enum Mutation {
    /// The `n`-th field (in document order, modulo their number) replaced or removed.
    Field(usize, Option<Value>),
    /// The `n`-th array cut to `len` elements.
    Truncate(usize, usize),
    /// The `n`-th array's elements repeated until it has `len`, ids made unique.
    Swell(usize, usize),
}

fn mutation() -> impl Strategy<Value = Mutation> {
    prop_oneof![
        6 => (any::<usize>(), replacement()).prop_map(|(n, v)| Mutation::Field(n, v)),
        1 => (any::<usize>(), 0..3usize).prop_map(|(n, len)| Mutation::Truncate(n, len)),
        1 => (any::<usize>(), 17..400usize).prop_map(|(n, len)| Mutation::Swell(n, len)),
    ]
}

fn mutations() -> impl Strategy<Value = Vec<Mutation>> {
    prop::collection::vec(mutation(), 1..5)
}

/// JSON pointers of every field (object member or array element) under `v`.
fn fields(v: &Value, at: String, out: &mut Vec<String>) {
    match v {
        Value::Object(m) => {
            for (k, x) in m {
                let p = format!("{at}/{k}");
                out.push(p.clone());
                fields(x, p, out);
            }
        }
        Value::Array(a) => {
            for (i, x) in a.iter().enumerate() {
                let p = format!("{at}/{i}");
                out.push(p.clone());
                fields(x, p, out);
            }
        }
        _ => {}
    }
}

fn arrays(v: &Value) -> Vec<String> {
    let mut all = vec![String::new()];
    fields(v, String::new(), &mut all);
    all.into_iter()
        .filter(|p| v.pointer(p).is_some_and(Value::is_array))
        .collect()
}

fn apply(doc: &mut Value, mutations: &[Mutation]) {
    for m in mutations {
        match m {
            Mutation::Field(n, replacement) => {
                let mut all = Vec::new();
                fields(doc, String::new(), &mut all);
                if all.is_empty() {
                    continue;
                }
                let path = &all[n % all.len()];
                let (parent, key) = path.rsplit_once('/').unwrap();
                match (doc.pointer_mut(parent), replacement) {
                    (Some(Value::Object(m)), Some(v)) => {
                        m.insert(key.to_string(), v.clone());
                    }
                    (Some(Value::Object(m)), None) => {
                        m.remove(key);
                    }
                    (Some(Value::Array(a)), Some(v)) => {
                        a[key.parse::<usize>().unwrap()] = v.clone();
                    }
                    (Some(Value::Array(a)), None) => {
                        a.remove(key.parse::<usize>().unwrap());
                    }
                    _ => {}
                }
            }
            Mutation::Truncate(n, len) => {
                let all = arrays(doc);
                if all.is_empty() {
                    continue;
                }
                if let Some(Value::Array(a)) = doc.pointer_mut(&all[n % all.len()]) {
                    a.truncate(*len);
                }
            }
            Mutation::Swell(n, len) => {
                let all = arrays(doc);
                if all.is_empty() {
                    continue;
                }
                if let Some(Value::Array(a)) = doc.pointer_mut(&all[n % all.len()])
                    && !a.is_empty()
                {
                    let original = a.clone();
                    for i in a.len()..*len {
                        let mut x = original[i % original.len()].clone();
                        if let Some(id) = x.get_mut("id") {
                            *id = json!(format!("X{i}"));
                        }
                        a.push(x);
                    }
                }
            }
        }
    }
}

/// Runs `simulate` on its own thread and fails the case if it has not finished
/// within `SIMULATION_LIMIT` (the thread is left behind: the test fails anyway).
fn simulate_in_time(req: SimulationRequest) -> Result<(), TestCaseError> {
    let (done, finished) = mpsc::channel();
    let shown = format!("{req:?}");
    std::thread::spawn(move || {
        let outcome = std::panic::catch_unwind(|| simulate(&req).map(|_| ()));
        done.send(outcome.is_ok()).ok();
    });
    match finished.recv_timeout(SIMULATION_LIMIT) {
        Ok(true) => Ok(()),
        Ok(false) => Err(TestCaseError::fail(format!("simulate panicked on {shown}"))),
        Err(_) => Err(TestCaseError::fail(format!(
            "simulate took over {SIMULATION_LIMIT:?} on {shown}"
        ))),
    }
}

fn sb_site() -> Value {
    sb_case()["site"].clone()
}

fn sb_request() -> Value {
    let worked: Value =
        serde_json::from_str(include_str!("../../cases/sb-worked-values.json")).unwrap();
    worked["simulation"]["request"].clone()
}

fn bytes_of(v: &Value) -> Vec<u8> {
    serde_json::to_vec(v).unwrap()
}

#[test]
fn no_bytes_at_all_panic_the_parsers() {
    let mut runner = TestRunner::new(config(256));
    runner
        .run(&prop::collection::vec(any::<u8>(), 0..512), |bytes| {
            let _ = json::parse::<SiteConfig>(&bytes);
            let _ = json::parse::<NewReading>(&bytes);
            let _ = json::parse::<SimulationRequest>(&bytes);
            let _ = json::parse::<Plan>(&bytes);
            Ok(())
        })
        .unwrap();
}

#[test]
fn no_json_value_panics_the_parsers_or_the_site_rules() {
    let mut runner = TestRunner::new(config(256));
    runner
        .run(&any_json(), |v| {
            let bytes = bytes_of(&v);
            if let Ok(site) = json::parse::<SiteConfig>(&bytes) {
                let _ = validate_site(&site);
            }
            let _ = json::parse::<NewReading>(&bytes);
            if let Ok(req) = json::parse::<SimulationRequest>(&bytes) {
                simulate_in_time(req)?;
            }
            Ok(())
        })
        .unwrap();
}

#[test]
fn a_hostile_site_config_is_parsed_and_checked_without_panic() {
    let mut runner = TestRunner::new(config(128));
    runner
        .run(&mutations(), |m| {
            let mut site = sb_site();
            apply(&mut site, &m);
            if let Ok(site) = json::parse::<SiteConfig>(&bytes_of(&site)) {
                let _ = validate_site(&site);
            }
            Ok(())
        })
        .unwrap();
}

#[test]
fn a_hostile_simulation_request_is_answered_or_refused_in_bounded_time() {
    let mut runner = TestRunner::new(config(48));
    runner
        .run(&mutations(), |m| {
            let mut req = sb_request();
            apply(&mut req, &m);
            match json::parse::<SimulationRequest>(&bytes_of(&req)) {
                Ok(req) => simulate_in_time(req),
                Err(_) => Ok(()),
            }
        })
        .unwrap();
}

/// The service of `TestApp`, with the SB site, for the reading targets.
fn service() -> (tokio::runtime::Runtime, TestApp) {
    let rt = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_all()
        .build()
        .unwrap();
    let app = rt.block_on(async {
        let app = TestApp::start().await;
        app.create_site().await;
        app
    });
    (rt, app)
}

fn sb_reading(k: usize) -> Value {
    json!({
        "taken_at": (hours_ago(6.0) + chrono::TimeDelta::minutes(k as i64)).to_rfc3339(),
        "depth_m": 3.0 + 0.01 * k as f64,
        "tilt_ns_deg": 0.01,
        "tilt_ew_deg": -0.02,
        // Every chamber dug alike, as on site (a lopsided dig makes the shift
        // advice search long: seconds in a debug build).
        "chambers": all_chambers(2.0 * k as f64),
        "client_id": format!("fuzz-{k}"),
        "note": "fuzz",
    })
}

/// A hostile `taken_at`: odd offsets, far past and future, not RFC 3339 at all.
fn hostile_time() -> impl Strategy<Value = Value> {
    prop_oneof![
        Just(json!("0001-01-01T00:00:00+00:00")),
        Just(json!("0001-01-01T00:00:00-23:59")),
        Just(json!("9999-12-31T23:59:59+23:59")),
        Just(json!("2026-02-30T08:00:00+08:00")),
        Just(json!("2026-12-01T08:00:00")),
        Just(json!("2026-12-01T24:00:00Z")),
        Just(json!("1970-01-01T00:00:00.999999999Z")),
        (0i64..4_000_000_000).prop_map(|s| json!(
            chrono::DateTime::from_timestamp(s - 1_000_000_000, 0)
                .unwrap()
                .to_rfc3339()
        )),
    ]
}

#[test]
fn a_hostile_reading_is_stored_or_refused_never_a_server_error_and_a_refusal_stores_nothing() {
    let (rt, app) = service();
    let path = format!("/api/v1/sites/{SITE}/readings");
    // A few readings first, so a hostile one may fall before, between or after them.
    for k in [0, 30, 60] {
        let r = rt.block_on(app.post_raw(ADMIN, &path, &sb_reading(k).to_string()));
        assert_eq!(r.status, StatusCode::CREATED, "{}", r.body);
    }
    let strategy = (0..120usize, mutations(), prop::option::of(hostile_time()));
    let mut runner = TestRunner::new(config(48));
    runner
        .run(&strategy, |(k, m, time)| {
            let mut reading = sb_reading(k);
            reading["client_id"] = json!(format!("fuzz-{k}-{}", uuid::Uuid::new_v4()));
            apply(&mut reading, &m);
            if let (Some(t), Some(obj)) = (time, reading.as_object_mut()) {
                obj.insert("taken_at".into(), t);
            }
            let body = reading.to_string();
            let before = rt.block_on(app.readings()).len();
            let r = rt.block_on(app.post_raw(ADMIN, &path, &body));
            let after = rt.block_on(app.readings()).len();
            prop_assert!(
                [
                    StatusCode::CREATED,
                    StatusCode::OK,
                    StatusCode::BAD_REQUEST,
                    StatusCode::CONFLICT,
                    StatusCode::UNPROCESSABLE_ENTITY
                ]
                .contains(&r.status),
                "{} for {body}: {}",
                r.status,
                r.body
            );
            // 200 or 409: a client_id the mutations made equal to an earlier one's,
            // with the same reading or another.
            let stored = usize::from(r.status == StatusCode::CREATED);
            prop_assert_eq!(after, before + stored, "for {}", body);
            // The prediction is still served after whatever was posted.
            let p = rt.block_on(app.prediction());
            prop_assert_eq!(p.status, StatusCode::OK, "{}", p.body);
            Ok(())
        })
        .unwrap();
}
