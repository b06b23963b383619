//! `caisson-watch simulate` as a script on site would call it.

use std::io::Write;
use std::process::{Command, Output, Stdio};

use serde_json::Value;

use crate::helpers::processes::BIN;

fn simulate_stdin(input: &[u8]) -> Output {
    let mut child = Command::new(BIN)
        .arg("simulate")
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    child.stdin.take().unwrap().write_all(input).unwrap();
    child.wait_with_output().unwrap()
}

fn worked_request() -> Value {
    let worked: Value =
        serde_json::from_str(include_str!("../../cases/sb-worked-values.json")).unwrap();
    worked["simulation"]["request"].clone()
}

fn one_line_error(out: &Output) -> String {
    assert_eq!(out.status.code(), Some(2), "exit code");
    assert!(out.stdout.is_empty(), "nothing on stdout");
    let err = String::from_utf8(out.stderr.clone()).unwrap();
    assert_eq!(err.trim_end().lines().count(), 1, "one line: {err}");
    err
}

#[test]
fn simulate_reads_a_file_and_prints_the_response() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("request.json");
    std::fs::write(&path, worked_request().to_string()).unwrap();
    let out = Command::new(BIN)
        .arg("simulate")
        .arg(&path)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let resp: Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(resp["trajectory"].as_array().unwrap().len(), 25);
    let depth = resp["final"]["depth_m"].as_f64().unwrap();
    assert!((depth - 10.151658).abs() < 0.005, "{depth}");
    assert!(resp["slips"].is_array() && resp["warnings"].is_array());
}

#[test]
fn simulate_reads_standard_input_without_a_file() {
    let out = simulate_stdin(worked_request().to_string().as_bytes());
    assert!(out.status.success());
    let resp: Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(resp["final"]["t_h"].as_f64(), Some(12.0));
}

#[test]
fn a_gap_between_layers_is_named_on_one_line_with_exit_2() {
    let mut req = worked_request();
    req["site"]["soil"]["layers"][1]["top_m"] = 2.0.into();
    let err = one_line_error(&simulate_stdin(req.to_string().as_bytes()));
    assert!(err.contains("site.soil.layers[1].top_m"), "{err}");
}

#[test]
fn a_missing_field_is_named_by_its_path() {
    let mut req = worked_request();
    req["site"]["caisson"]
        .as_object_mut()
        .unwrap()
        .remove("weight_kn");
    let err = one_line_error(&simulate_stdin(req.to_string().as_bytes()));
    assert!(
        err.contains("site.caisson") && err.contains("weight_kn"),
        "{err}"
    );
}

#[test]
fn an_unknown_chamber_in_the_plan_is_refused() {
    let mut req = worked_request();
    req["plan"]["steps"][0]["rates_m3_per_h"]["C99"] = 1.0.into();
    let err = one_line_error(&simulate_stdin(req.to_string().as_bytes()));
    assert!(err.contains("plan.steps[0].rates_m3_per_h.C99"), "{err}");
}

#[test]
fn malformed_json_and_empty_input_are_refused_without_a_panic() {
    for input in [
        &b"{\"site\": "[..],
        b"",
        b"\xff\xfe",
        b"[1, 2, 3]",
        b"{\"site\": 1e999}",
    ] {
        let err = one_line_error(&simulate_stdin(input));
        assert!(!err.contains("panicked"), "{err}");
    }
}

#[test]
fn a_layer_with_neither_friction_nor_cohesion_is_refused() {
    let mut req = worked_request();
    req["site"]["soil"]["layers"][3]["friction_angle_deg"] = 0.0.into();
    req["site"]["soil"]["layers"][3]["cohesion_kpa"] = 0.0.into();
    let err = one_line_error(&simulate_stdin(req.to_string().as_bytes()));
    assert!(err.contains("site.soil.layers[3].cohesion_kpa"), "{err}");
}
