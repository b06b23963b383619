//! The forecast against a real caisson's record (issue 29): each CSV file in the
//! layout of the Zhangjinggao open caisson's `targets.csv` (`collect_time`,
//! `Decline_depth`: the sinking in each interval, m, negative down;
//! `Forward_inclination`, `Transverse_inclination`) replayed as the readings of a
//! site, one POST each, through the real release server on loopback, then the
//! site's own record read back (`GET …/forecast-skill`).
//!
//!     cargo build --release
//!     cargo run --release --example forecast -- phase1.csv [phase2.csv …] [--shifts 8,12]
//!
//! Each file is a site per shift length: the SB case with a design depth of 40 m
//! (which no phase reaches), `shift_hours` = `plan_lookback_h` = the shift, no
//! volumes; depth = 5 m + the cumulative sinking; times as UTC+8. Prints, per file
//! and shift, the site's record over every scored shift (the MAE of the next
//! shift's penetration, "the same as last shift", the skill, the bias, how often the
//! band held), and on the listed shifts (the latest 100) that have three shifts
//! before them the MAE of the service, the last shift and the mean of the last
//! three (computed here from the readings). The data is not part of this
//! repository: fetch it yourself.

#[path = "../tests/api/helpers/binary.rs"]
mod binary;

use std::path::PathBuf;
use std::time::{Duration, Instant};

use chrono::{DateTime, FixedOffset, NaiveDateTime};
use clap::Parser;
use serde_json::{Value, json};

use binary::{Server, median};

const ADMIN: &str = "forecast-admin-token";

#[derive(Parser, Debug)]
#[command(about = "The next shift's forecast scored on a real caisson's record (issue 29)")]
struct Args {
    /// CSV files in the `targets.csv` layout.
    #[arg(required = true)]
    files: Vec<PathBuf>,
    /// Shift lengths (h), a site each.
    #[arg(long, value_delimiter = ',', default_value = "8,12")]
    shifts: Vec<f64>,
    /// The binary to start (default: caisson-watch beside this example's directory).
    #[arg(long)]
    bin: Option<PathBuf>,
}

/// One row of the record: when, the depth (m, down) and the two tilts (°).
struct Row {
    taken_at: DateTime<FixedOffset>,
    depth_m: f64,
    tilt_ns_deg: f64,
    tilt_ew_deg: f64,
}

fn read_record(path: &PathBuf) -> Vec<Row> {
    let china = FixedOffset::east_opt(8 * 3600).unwrap();
    let mut reader = csv::Reader::from_path(path).unwrap();
    let headers = reader.headers().unwrap().clone();
    let column = |name: &str| {
        headers
            .iter()
            .position(|h| h == name)
            .unwrap_or_else(|| panic!("{} has no column {name}", path.display()))
    };
    let (time, sink, ns, ew) = (
        column("collect_time"),
        column("Decline_depth"),
        column("Forward_inclination"),
        column("Transverse_inclination"),
    );
    let mut depth_m = 5.0;
    reader
        .records()
        .map(|record| {
            let record = record.unwrap();
            let number = |i: usize| record[i].parse::<f64>().unwrap();
            depth_m -= number(sink);
            let local = NaiveDateTime::parse_from_str(&record[time], "%Y-%m-%d %H:%M:%S").unwrap();
            Row {
                taken_at: local.and_local_timezone(china).unwrap(),
                depth_m,
                tilt_ns_deg: number(ns),
                tilt_ew_deg: number(ew),
            }
        })
        .collect()
}

/// The depth at `at`, interpolated (the record is every 10 minutes, with no gap).
fn depth_at(rows: &[Row], at: DateTime<FixedOffset>) -> f64 {
    let i = rows
        .partition_point(|r| r.taken_at <= at)
        .clamp(1, rows.len() - 1);
    let (a, b) = (&rows[i - 1], &rows[i]);
    let f = (at - a.taken_at).as_seconds_f64() / (b.taken_at - a.taken_at).as_seconds_f64();
    a.depth_m + (b.depth_m - a.depth_m) * f.clamp(0.0, 1.0)
}

fn site_config(shift_h: f64) -> Value {
    let case: Value = serde_json::from_str(include_str!("../cases/sb-pump-station.json")).unwrap();
    let mut site = case["site"].clone();
    site["name"] = json!(format!("Replayed record, {shift_h} h shifts"));
    site["caisson"]["design_depth_m"] = json!(40.0);
    site["shift_hours"] = json!(shift_h);
    site["plan_lookback_h"] = json!(shift_h);
    site
}

/// Posts `rows` one by one; the record read back, and each post's time (ms).
async fn replay(client: &reqwest::Client, base: &str, id: &str, rows: &[Row]) -> (Value, Vec<f64>) {
    let mut posts_ms = Vec::with_capacity(rows.len());
    for (k, row) in rows.iter().enumerate() {
        let reading = json!({
            "taken_at": row.taken_at.to_rfc3339(),
            "depth_m": (row.depth_m * 1e4).round() / 1e4,
            "tilt_ns_deg": row.tilt_ns_deg,
            "tilt_ew_deg": row.tilt_ew_deg,
            "client_id": format!("replay-{k}"),
        });
        let t = Instant::now();
        let res = client
            .post(format!("{base}/sites/{id}/readings"))
            .bearer_auth(ADMIN)
            .json(&reading)
            .send()
            .await
            .unwrap();
        assert!(
            res.status().is_success(),
            "row {k}: {}",
            res.text().await.unwrap()
        );
        posts_ms.push(t.elapsed().as_secs_f64() * 1e3);
    }
    let record = client
        .get(format!("{base}/sites/{id}/forecast-skill"))
        .bearer_auth(ADMIN)
        .send()
        .await
        .unwrap()
        .json()
        .await
        .unwrap();
    (record, posts_ms)
}

fn number(v: &Value) -> f64 {
    v.as_f64().unwrap_or(f64::NAN)
}

#[tokio::main]
async fn main() {
    let args = Args::parse();
    let bin = binary::release_binary(args.bin.clone());
    let dir = tempfile::tempdir().unwrap();
    let server = Server::start(&bin, &dir.path().join("forecast.db"), "127.0.0.1:0", ADMIN);
    let base = format!("http://{}/api/v1", server.addr);
    let client = reqwest::Client::builder()
        .timeout(Duration::from_secs(60))
        .build()
        .unwrap();
    println!(
        "| file | shift | scored | service MAE | same as last shift | skill | bias | band held | listed shifts with 3 before: service / last shift / mean of 3 |"
    );
    println!("| --- | --- | --- | --- | --- | --- | --- | --- | --- |");
    // Per shift length: the sums over every file of scored shifts, absolute errors
    // of the service and of persistence, banded shifts and those the band held.
    let mut pooled = vec![[0.0; 5]; args.shifts.len()];
    for (f, path) in args.files.iter().enumerate() {
        let rows = read_record(path);
        for (s, &shift_h) in args.shifts.iter().enumerate() {
            let id = format!("record-{f}-{s}");
            let res = client
                .post(format!("{base}/sites?id={id}"))
                .bearer_auth(ADMIN)
                .json(&site_config(shift_h))
                .send()
                .await
                .unwrap();
            assert!(res.status().is_success(), "{}", res.text().await.unwrap());
            let t = Instant::now();
            let (skill, posts_ms) = replay(&client, &base, &id, &rows).await;
            let all = &skill["windows"][2];
            let scored = number(&all["scored"]);
            let banded = number(&all["banded"]);
            for (sum, value) in pooled[s].iter_mut().zip([
                scored,
                number(&all["mae_m"]) * scored,
                number(&all["persistence_mae_m"]) * scored,
                banded,
                number(&all["band_coverage"]) * banded,
            ]) {
                *sum += value;
            }
            // On the listed shifts with three before them: the service, persistence
            // and the mean of the last three shifts, from the readings.
            let shift = chrono::TimeDelta::milliseconds((shift_h * 3.6e6) as i64);
            let first = rows[0].taken_at;
            let errors: Vec<[f64; 3]> = skill["shifts"]
                .as_array()
                .unwrap()
                .iter()
                .filter_map(|s| {
                    let start = DateTime::parse_from_rfc3339(s["start"].as_str()?).ok()?;
                    (start - shift * 3 >= first).then(|| {
                        let actual = number(&s["actual_m"]);
                        let mean3 =
                            (depth_at(&rows, start) - depth_at(&rows, start - shift * 3)) / 3.0;
                        [
                            number(&s["predicted_m"]),
                            number(&s["persistence_m"]),
                            mean3,
                        ]
                        .map(|f| (f - actual).abs())
                    })
                })
                .collect();
            let mae = |i: usize| errors.iter().map(|e| e[i]).sum::<f64>() / errors.len() as f64;
            println!(
                "| {} | {shift_h} h | {} | {:.3} m | {:.3} m | {:+.3} | {:+.3} m | {} of {} ({:.0} %) | {}: {:.3} / {:.3} / {:.3} m |",
                path.file_name().unwrap().to_string_lossy(),
                all["scored"],
                number(&all["mae_m"]),
                number(&all["persistence_mae_m"]),
                number(&all["skill"]),
                number(&all["bias_m"]),
                (number(&all["band_coverage"]) * number(&all["banded"])).round(),
                all["banded"],
                number(&all["band_coverage"]) * 100.0,
                errors.len(),
                mae(0),
                mae(1),
                mae(2),
            );
            // What a post costs as the record grows: its first and its last 500.
            let n = posts_ms.len().min(500);
            eprintln!(
                "{id}: {} readings in {:.1} s; a post's median {:.2} ms over the first {n}, {:.2} ms over the last {n}",
                rows.len(),
                t.elapsed().as_secs_f64(),
                median(&mut posts_ms[..n].to_vec()),
                median(&mut posts_ms[posts_ms.len() - n..].to_vec()),
            );
        }
    }
    for (&shift_h, [scored, errors, persistence, banded, held]) in args.shifts.iter().zip(&pooled) {
        println!(
            "| pooled | {shift_h} h | {scored} | {:.4} m | {:.4} m | {:+.3} | | {held:.0} of {banded} ({:.0} %) | |",
            errors / scored,
            persistence / scored,
            1.0 - errors / persistence,
            held / banded * 100.0,
        );
    }
}
