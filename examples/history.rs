//! The long-history benchmark of issue 21: what each request a page, a tablet or
//! a dashboard makes costs with 500, 20,000 and 52,560 readings (a year every 10
//! minutes) on one site, against the real release server on loopback.
//!
//!     cargo build --release && cargo run --release --example history -- --help
//!
//! Starts `target/release/caisson-watch` on a fresh SQLite file in a temp dir (or
//! on `--db`, say an empty PostgreSQL database), makes one site per size from the
//! SB case, imports its readings as CSV files (a survey feed every 10 minutes,
//! every chamber dug alike, the caisson sinking to the design depth over the
//! history), waits until the background job has derived every reading's chart
//! values, then times each request (the median of `--repeat`) and prints one
//! markdown table: a column per size, with the server's RSS after it all.

#[path = "../tests/api/helpers/binary.rs"]
mod binary;

use std::path::PathBuf;
use std::time::{Duration, Instant};

use chrono::{FixedOffset, TimeDelta, Utc};
use clap::Parser;
use serde_json::{Value, json};

use binary::Server;

const ADMIN: &str = "history-admin-token";
/// Rows of one import file: an import is checked and stored twice (once to read
/// the model's input), so 3,000 rows outlast the write deadline on PostgreSQL.
const ROWS_PER_FILE: usize = 1_000;

#[derive(Parser, Debug)]
#[command(about = "Long-history benchmark of caisson-watch on loopback (issue 21)")]
struct Args {
    /// The database of the server it starts (default: a fresh SQLite file).
    #[arg(long)]
    db: Option<String>,
    /// Readings of each site, one site a size.
    #[arg(long, value_delimiter = ',', default_value = "500,20000,52560")]
    sizes: Vec<usize>,
    /// Times each request is made; the median is printed.
    #[arg(long, default_value_t = 5)]
    repeat: usize,
    /// The binary to start (default: caisson-watch beside this example's directory).
    #[arg(long)]
    bin: Option<PathBuf>,
}

fn sb_case() -> Value {
    serde_json::from_str(include_str!("../cases/sb-pump-station.json")).unwrap()
}

/// One timed request: its median time and the size of its answer.
struct Timed {
    ms: f64,
    bytes: usize,
}

async fn timed(repeat: usize, mut send: impl AsyncFnMut(usize) -> reqwest::Response) -> Timed {
    let mut times = Vec::new();
    let mut bytes = 0;
    for i in 0..repeat.max(1) {
        let t = Instant::now();
        let res = send(i).await;
        let status = res.status();
        let body = res.bytes().await.expect("the answer is read");
        assert!(
            status.is_success(),
            "{status}: {}",
            String::from_utf8_lossy(&body)
        );
        times.push(t.elapsed().as_secs_f64() * 1e3);
        bytes = body.len();
    }
    times.sort_by(f64::total_cmp);
    Timed {
        ms: times[times.len() / 2],
        bytes,
    }
}

/// The site's readings as import files: every 10 minutes up to now.
fn feed(site: &Value, readings: usize) -> Vec<String> {
    let chambers: Vec<&str> = site["chambers"]
        .as_array()
        .unwrap()
        .iter()
        .map(|c| c["id"].as_str().unwrap())
        .collect();
    let case = sb_case();
    let start_depth = case["start_state"]["depth_m"].as_f64().unwrap();
    let design_depth = site["caisson"]["design_depth_m"].as_f64().unwrap();
    let header = format!(
        "taken_at,depth_m,tilt_ns_deg,tilt_ew_deg,{},client_id\n",
        chambers
            .iter()
            .map(|c| format!("{c}_excavated_m3"))
            .collect::<Vec<_>>()
            .join(",")
    );
    let now = Utc::now().with_timezone(&FixedOffset::east_opt(8 * 3600).unwrap());
    let first = now - TimeDelta::minutes(10 * readings as i64 + 10);
    let rows: Vec<String> = (0..readings)
        .map(|k| {
            let f = k as f64 / readings as f64;
            let depth = start_depth + (design_depth - start_depth) * 0.95 * f;
            let volume = format!("{:.3}", 1.0 + 2_000.0 * f);
            format!(
                "{},{depth:.4},0.01,-0.02,{},feed-{k}\n",
                (first + TimeDelta::minutes(10 * k as i64)).to_rfc3339(),
                vec![volume; chambers.len()].join(",")
            )
        })
        .collect();
    rows.chunks(ROWS_PER_FILE)
        .map(|chunk| format!("{header}{}", chunk.concat()))
        .collect()
}

#[tokio::main]
async fn main() {
    let args = Args::parse();
    let bin = args.bin.clone().unwrap_or_else(|| {
        let exe = std::env::current_exe().unwrap();
        exe.parent()
            .and_then(|examples| examples.parent())
            .unwrap()
            .join("caisson-watch")
    });
    assert!(
        bin.exists(),
        "{} is not built: cargo build --release",
        bin.display()
    );
    let dir = tempfile::tempdir().unwrap();
    let db = match &args.db {
        Some(db) => PathBuf::from(db),
        None => dir.path().join("history.db"),
    };
    let server = Server::start(&bin, &db, "127.0.0.1:0", ADMIN);
    let base = format!("http://{}/api/v1", server.addr);
    let client = reqwest::Client::builder()
        .timeout(Duration::from_secs(120))
        .build()
        .unwrap();
    let site = sb_case()["site"].clone();
    let mut columns: Vec<Vec<String>> = Vec::new();
    for &size in &args.sizes {
        let id = format!("history-{size}");
        let res = client
            .post(format!("{base}/sites?id={id}"))
            .bearer_auth(ADMIN)
            .json(&site)
            .send()
            .await
            .unwrap();
        assert!(res.status().is_success(), "{}", res.text().await.unwrap());
        let t = Instant::now();
        for file in feed(&site, size) {
            let res = client
                .post(format!("{base}/sites/{id}/readings"))
                .bearer_auth(ADMIN)
                .header("content-type", "text/csv")
                .body(file)
                .send()
                .await
                .unwrap();
            assert!(res.status().is_success(), "{}", res.text().await.unwrap());
        }
        let imported_s = t.elapsed().as_secs_f64();
        let t = Instant::now();
        loop {
            let metrics = client
                .get(format!("http://{}/metrics", server.addr))
                .bearer_auth(ADMIN)
                .send()
                .await
                .unwrap()
                .text()
                .await
                .unwrap();
            let pending = metrics
                .lines()
                .find(|l| l.starts_with(&format!("caisson_readings_underived{{site=\"{id}\"}}")))
                .and_then(|l| l.split_whitespace().last()?.parse::<f64>().ok());
            if pending == Some(0.0) {
                break;
            }
            tokio::time::sleep(Duration::from_millis(200)).await;
        }
        let derived_s = t.elapsed().as_secs_f64();
        eprintln!("{size}: imported in {imported_s:.1} s, derived in {derived_s:.1} s");

        let site_url = format!("{base}/sites/{id}");
        let get = |path: String, accept: &'static str| {
            let client = client.clone();
            async move |_: usize| {
                client
                    .get(&path)
                    .bearer_auth(ADMIN)
                    .header("accept", accept)
                    .send()
                    .await
                    .unwrap()
            }
        };
        let mut next_depth = site["caisson"]["design_depth_m"].as_f64().unwrap() * 0.95 + 0.1;
        let post = timed(args.repeat * 4, async |i| {
            next_depth += 0.001;
            let taken_at = Utc::now().with_timezone(&FixedOffset::east_opt(8 * 3600).unwrap())
                - TimeDelta::seconds(30 - i as i64);
            let chambers: Vec<Value> = site["chambers"]
                .as_array()
                .unwrap()
                .iter()
                .map(|c| json!({"id": c["id"], "excavated_m3": 2_001.0 + i as f64}))
                .collect();
            client
                .post(format!("{site_url}/readings"))
                .bearer_auth(ADMIN)
                .json(
                    &json!({"taken_at": taken_at.to_rfc3339(), "depth_m": next_depth,
                              "tilt_ns_deg": 0.01, "tilt_ew_deg": -0.02, "chambers": chambers}),
                )
                .send()
                .await
                .unwrap()
        })
        .await;
        let r = args.repeat;
        let shift =
            (Utc::now() - TimeDelta::hours(12)).to_rfc3339_opts(chrono::SecondsFormat::Secs, true);
        let rows = [
            ("POST a reading", post),
            (
                "GET the prediction",
                timed(r, get(format!("{site_url}/prediction"), "*/*")).await,
            ),
            (
                "K_s chart, last 72 h",
                timed(
                    r,
                    get(format!("{site_url}/charts/ks-time.svg?hours=72"), "*/*"),
                )
                .await,
            ),
            (
                "K_s chart, all",
                timed(r, get(format!("{site_url}/charts/ks-time.svg"), "*/*")).await,
            ),
            (
                "depth–excavation chart",
                timed(
                    r,
                    get(format!("{site_url}/charts/depth-excavation.svg"), "*/*"),
                )
                .await,
            ),
            (
                "GET readings (JSON, all)",
                timed(r, get(format!("{site_url}/readings"), "application/json")).await,
            ),
            (
                "GET readings (CSV)",
                timed(r, get(format!("{site_url}/readings"), "text/csv")).await,
            ),
            (
                "GET the audit trail",
                timed(r, get(format!("{site_url}/audit"), "*/*")).await,
            ),
            (
                "shift report",
                timed(r, get(format!("{site_url}/report?shift={shift}"), "*/*")).await,
            ),
            (
                "POST calibrate",
                timed(1, async |_| {
                    client
                        .post(format!("{site_url}/calibrate"))
                        .bearer_auth(ADMIN)
                        .json(&json!({}))
                        .send()
                        .await
                        .unwrap()
                })
                .await,
            ),
        ];
        let memory = server.memory_kib().unwrap();
        let mut column: Vec<String> = rows
            .iter()
            .map(|(_, t)| format!("{:.1} ms, {} KB", t.ms, t.bytes / 1000))
            .collect();
        column.push(format!(
            "{} MB (peak {} MB)",
            memory.now_kib / 1024,
            memory.peak_kib / 1024
        ));
        if columns.is_empty() {
            columns.push(
                rows.iter()
                    .map(|(name, _)| name.to_string())
                    .chain(["server RSS after these".to_string()])
                    .collect(),
            );
        }
        columns.push(column);
    }
    let header: Vec<String> = std::iter::once("request".to_string())
        .chain(args.sizes.iter().map(|s| format!("{s} readings")))
        .collect();
    println!("| {} |", header.join(" | "));
    println!("|{}", " --- |".repeat(header.len()));
    for i in 0..columns[0].len() {
        let row: Vec<&str> = columns.iter().map(|c| c[i].as_str()).collect();
        println!("| {} |", row.join(" | "));
    }
}
