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
//! values (`--copies` sites of each size, the requests timed on the last), then
//! times each request (the median of `--repeat`), then the site
//! page in headless Chromium at a tablet's size (`chromedriver`: until its charts
//! show, and the bytes sent for it, through a counting proxy), and prints one
//! markdown table: a column per size, with the server's RSS after it all.
//!
//! With `--db-latency-ms D` (and `--db postgres://…`) it prints instead what a
//! database D ms away costs each request (see [`latency`]).

#[path = "../tests/api/helpers/binary.rs"]
mod binary;
#[path = "../tests/api/helpers/broker.rs"]
mod broker;
#[path = "../tests/api/helpers/db_proxy.rs"]
mod db_proxy;

use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};
use std::time::{Duration, Instant};

use chrono::{FixedOffset, TimeDelta, Utc};
use clap::Parser;
use serde_json::{Value, json};
use tokio::io::{AsyncReadExt, AsyncWriteExt};
use tokio::net::{TcpListener, TcpStream};

use binary::{Server, median};
use broker::Broker;
use db_proxy::DbProxy;

const ADMIN: &str = "history-admin-token";

#[derive(Parser, Debug)]
#[command(about = "Long-history benchmark of caisson-watch on loopback (issue 21)")]
struct Args {
    /// The database of the server it starts (default: a fresh SQLite file).
    #[arg(long)]
    db: Option<String>,
    /// Readings of each site, one site a size.
    #[arg(long, value_delimiter = ',', default_value = "500,20000,52560")]
    sizes: Vec<usize>,
    /// Sites made of each size, on one database: the requests are timed on the
    /// last made, beside the others (how a cost grows with the sites).
    #[arg(long, default_value_t = 1)]
    copies: usize,
    /// Times each request is made; the median is printed.
    #[arg(long, default_value_t = 5)]
    repeat: usize,
    /// Rows of each import file (default: the whole history in one file, as a
    /// site moving onto the service imports its backlog).
    #[arg(long)]
    rows_per_file: Option<usize>,
    /// Only import the histories and print how fast (readings/s) and the server's
    /// memory after each, no requests: each size by every one of `--paths`, each
    /// on a server and database of its own (with `--db postgres://…`, a new
    /// database of that cluster each).
    #[arg(long)]
    import_only: bool,
    /// Puts the `--db` PostgreSQL database D ms away (a proxy of its own that
    /// holds each packet D ms each way) and times only what crosses to it: a
    /// post, a poll, a calibration, the shift report and an import of the first
    /// size, at 0 and at D ms, with the round trips each waited for.
    #[arg(long, value_name = "D")]
    db_latency_ms: Option<f64>,
    /// With `--import-only`: `csv` (one file posted), `file` (one file put in the
    /// drop folder), `mqtt` (arrays published to mosquitto, which it starts).
    #[arg(long, value_delimiter = ',', default_value = "csv,file,mqtt")]
    paths: Vec<String>,
    /// With `--import-only`: readings in each MQTT message.
    #[arg(long, default_value_t = 5_000)]
    readings_per_message: usize,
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

async fn timed(repeat: usize, send: impl AsyncFnMut(usize) -> reqwest::Response) -> Timed {
    timed_after(repeat, async || {}, send).await
}

/// [`timed`], each time after `before` (not timed).
async fn timed_after(
    repeat: usize,
    mut before: impl AsyncFnMut(),
    mut send: impl AsyncFnMut(usize) -> reqwest::Response,
) -> Timed {
    let mut times = Vec::new();
    let mut bytes = 0;
    for i in 0..repeat.max(1) {
        before().await;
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
    Timed {
        ms: median(&mut times),
        bytes,
    }
}

/// Sends `request` as the admin, which must succeed.
async fn succeeds(request: reqwest::RequestBuilder) {
    let res = request.bearer_auth(ADMIN).send().await.unwrap();
    assert!(res.status().is_success(), "{}", res.text().await.unwrap());
}

/// The site's readings as import files of `rows_per_file` rows: every 10 minutes
/// up to now.
fn feed(site: &Value, readings: usize, rows_per_file: usize) -> Vec<String> {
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
    rows.chunks(rows_per_file.max(1))
        .map(|chunk| format!("{header}{}", chunk.concat()))
        .collect()
}

/// The site page's first visit and a visit again, in headless Chromium at a
/// tablet's size: from navigation until its charts show, and the bytes the
/// server sent for it.
struct PageVisits {
    first: Timed,
    again: Timed,
}

/// A tablet held upright.
const TABLET: (u32, u32) = (768, 1024);

/// Resolves with the time (ms since navigation) of the frame that draws the last
/// of the page's charts; when they were all in before it could look (it runs
/// after the load event), with the time the last one's answer ended, the page
/// putting each in at once.
const CHARTS_SHOWN: &str = "
    const done = arguments[arguments.length - 1];
    const figures = () => [...document.querySelectorAll('#charts figure')];
    const shown = () => figures().length > 0 && figures().every((f) => f.querySelector('svg'));
    const arrived = () => Math.max(...performance.getEntriesByType('resource')
        .filter((e) => e.name.includes('/charts/')).map((e) => e.responseEnd));
    if (shown()) {
        done(arrived());
    } else {
        const look = () => shown() ? requestAnimationFrame(() => done(performance.now()))
            : requestAnimationFrame(look);
        look();
    }";

/// A loopback proxy in front of the server that counts the bytes it answers: what
/// a page costs over the wire (compressed where the server compresses).
struct CountingProxy {
    addr: std::net::SocketAddr,
    answered: Arc<AtomicU64>,
}

impl CountingProxy {
    async fn start(server: std::net::SocketAddr) -> Self {
        let listener = TcpListener::bind("127.0.0.1:0").await.unwrap();
        let addr = listener.local_addr().unwrap();
        let answered = Arc::new(AtomicU64::new(0));
        let count = answered.clone();
        tokio::spawn(async move {
            while let Ok((browser, _)) = listener.accept().await {
                let count = count.clone();
                tokio::spawn(async move {
                    let Ok(upstream) = TcpStream::connect(server).await else {
                        return;
                    };
                    let (mut from_browser, mut to_browser) = browser.into_split();
                    let (mut from_server, mut to_server) = upstream.into_split();
                    let asked = tokio::io::copy(&mut from_browser, &mut to_server);
                    let answers = async {
                        let mut buf = vec![0; 64 * 1024];
                        while let Ok(n @ 1..) = from_server.read(&mut buf).await {
                            count.fetch_add(n as u64, Ordering::Relaxed);
                            if to_browser.write_all(&buf[..n]).await.is_err() {
                                break;
                            }
                        }
                        to_browser.shutdown().await.ok();
                    };
                    tokio::select! {
                        _ = asked => {}
                        () = answers => {}
                    }
                });
            }
        });
        Self { addr, answered }
    }

    fn answered(&self) -> u64 {
        self.answered.load(Ordering::Relaxed)
    }
}

/// `chromedriver` on a free port, stopped when dropped.
struct Driver {
    child: std::process::Child,
    url: String,
}

impl Driver {
    fn start() -> Self {
        let port = std::net::TcpListener::bind("127.0.0.1:0")
            .and_then(|l| l.local_addr())
            .unwrap()
            .port();
        let child = std::process::Command::new("chromedriver")
            .arg(format!("--port={port}"))
            .stdout(std::process::Stdio::null())
            .stderr(std::process::Stdio::null())
            .spawn()
            .expect("chromedriver (apt-get install chromium-driver)");
        Self {
            child,
            url: format!("http://127.0.0.1:{port}"),
        }
    }

    /// A fresh Chromium (an empty profile: no cache, no service worker yet).
    async fn browser(&self, profile: &std::path::Path) -> fantoccini::Client {
        let capabilities = json!({
            "browserName": "chrome",
            "goog:chromeOptions": {
                "binary": "/usr/bin/chromium",
                "args": binary::CHROMIUM_FLAGS.map(String::from).into_iter().chain([
                    format!("--user-data-dir={}", profile.display()),
                    format!("--window-size={},{}", TABLET.0, TABLET.1),
                ]).collect::<Vec<_>>(),
            },
        });
        let capabilities = capabilities.as_object().unwrap().clone();
        for _ in 0..100 {
            let connected = fantoccini::ClientBuilder::new(
                hyper_util::client::legacy::connect::HttpConnector::new(),
            )
            .capabilities(capabilities.clone())
            .connect(&self.url)
            .await;
            if let Ok(client) = connected {
                client.set_window_size(TABLET.0, TABLET.1).await.unwrap();
                return client;
            }
            // chromedriver takes a moment to listen.
            tokio::time::sleep(Duration::from_millis(100)).await;
        }
        panic!("chromedriver at {} does not answer", self.url);
    }
}

impl Drop for Driver {
    fn drop(&mut self) {
        self.child.kill().ok();
        self.child.wait().ok();
    }
}

/// One visit of `url`: when its charts showed, and what the server sent until
/// the page went quiet (nothing for half a second) after that.
async fn visit(browser: &fantoccini::Client, proxy: &CountingProxy, url: &str) -> (f64, u64) {
    let before = proxy.answered();
    browser.goto(url).await.unwrap();
    let shown = browser.execute_async(CHARTS_SHOWN, vec![]).await.unwrap();
    let mut sent = proxy.answered();
    loop {
        tokio::time::sleep(Duration::from_millis(500)).await;
        let now = proxy.answered();
        if now == sent {
            break;
        }
        sent = now;
    }
    (shown.as_f64().expect("a time"), sent - before)
}

/// The median of `repeat` first visits of the site page at `page` (signed in by
/// the token in its address), each in a fresh Chromium, and of the visits again
/// right after them (the token kept, the service worker in place).
async fn page_visits(
    driver: &Driver,
    proxy: &CountingProxy,
    page: &str,
    repeat: usize,
) -> PageVisits {
    let (mut first, mut again) = (Vec::new(), Vec::new());
    for _ in 0..repeat.max(1) {
        let profile = tempfile::tempdir().unwrap();
        let browser = driver.browser(profile.path()).await;
        first.push(visit(&browser, proxy, &format!("{page}#token={ADMIN}")).await);
        again.push(visit(&browser, proxy, page).await);
        browser.close().await.ok();
    }
    let median = |mut visits: Vec<(f64, u64)>| {
        visits.sort_by(|a, b| a.0.total_cmp(&b.0));
        let (ms, bytes) = visits[visits.len() / 2];
        Timed {
            ms,
            bytes: bytes as usize,
        }
    };
    PageVisits {
        first: median(first),
        again: median(again),
    }
}

/// Makes the site `id` of `size` readings, imported in files of `rows_per_file`,
/// and waits until the background job has derived every reading's chart values;
/// answers how long the import took (s).
async fn make_site(
    client: &reqwest::Client,
    server: &Server,
    base: &str,
    site: &Value,
    id: &str,
    size: usize,
    rows_per_file: usize,
) -> f64 {
    succeeds(client.post(format!("{base}/sites?id={id}")).json(site)).await;
    let files = feed(site, size, rows_per_file);
    let t = Instant::now();
    // Each file's time, to show whether a file costs more as the history grows.
    let mut files_ms = Vec::new();
    for file in files {
        let import = csv_import(client, &format!("{base}/sites/{id}"), file);
        let f = Instant::now();
        succeeds(import).await;
        files_ms.push(f.elapsed().as_secs_f64() * 1e3);
    }
    let imported_s = t.elapsed().as_secs_f64();
    let (first_ms, last_ms) = (files_ms[0], files_ms[files_ms.len() - 1]);
    let t = Instant::now();
    derived(client, server, id).await;
    let derived_s = t.elapsed().as_secs_f64();
    eprintln!(
        "{id}: imported in {imported_s:.1} s, {:.0} readings/s ({} files of up to \
         {rows_per_file} rows: the first {first_ms:.0} ms, the median {:.0} ms, the last \
         {last_ms:.0} ms), derived in {derived_s:.1} s",
        size as f64 / imported_s,
        files_ms.len(),
        median(&mut files_ms)
    );
    imported_s
}

/// The import of the CSV file `file` into the site at `site_url`.
fn csv_import(client: &reqwest::Client, site_url: &str, file: String) -> reqwest::RequestBuilder {
    client
        .post(format!("{site_url}/readings"))
        .header("content-type", "text/csv")
        .body(file)
}

/// Waits until the background job has derived every reading of the site `id`.
async fn derived(client: &reqwest::Client, server: &Server, id: &str) {
    loop {
        let pending = server
            .metrics(client, ADMIN)
            .await
            .lines()
            .find(|l| l.starts_with(&format!("caisson_readings_underived{{site=\"{id}\"}}")))
            .and_then(|l| l.split_whitespace().last()?.parse::<f64>().ok());
        if pending == Some(0.0) {
            break;
        }
        tokio::time::sleep(Duration::from_millis(200)).await;
    }
}

/// `n` posts of a reading each a second later than the one before, the latest,
/// with every chamber dug on.
async fn posts(client: &reqwest::Client, site: &Value, site_url: &str, n: usize) -> Timed {
    let mut next_depth = site["caisson"]["design_depth_m"].as_f64().unwrap() * 0.95 + 0.1;
    timed(n, async |i| {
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
    .await
}

/// `n` back-analyses, each from the case's own factors, as the first one: a fit
/// starts from the site's, so one right after another has little to do.
async fn calibrations(client: &reqwest::Client, site: &Value, site_url: &str, n: usize) -> Timed {
    timed_after(
        n,
        async || succeeds(client.put(site_url).json(site)).await,
        async |_| {
            client
                .post(format!("{site_url}/calibrate"))
                .bearer_auth(ADMIN)
                .json(&json!({}))
                .send()
                .await
                .unwrap()
        },
    )
    .await
}

/// The report of the shift that began 12 hours ago.
fn shift_report(site_url: &str) -> String {
    let shift =
        (Utc::now() - TimeDelta::hours(12)).to_rfc3339_opts(chrono::SecondsFormat::Secs, true);
    format!("{site_url}/report?shift={shift}")
}

/// What a database `delay_ms` away costs each request, through `proxy`: the same
/// requests with the proxy holding no packet and then each `delay_ms` each way, on
/// a fresh site of `size` readings each time (its import timed too). The round
/// trips a request waited for are its time over the time at 0 ms, over 2·D; the
/// turns are what the proxy counted, the pool's checks after a request included.
async fn latency(args: &Args, server: &Server, proxy: &DbProxy, delay_ms: f64) {
    let client = reqwest::Client::builder()
        .timeout(Duration::from_secs(600))
        .build()
        .unwrap();
    let base = format!("http://{}/api/v1", server.addr);
    let site = sb_case()["site"].clone();
    let size = args.sizes[0];
    let (r, mut runs) = (args.repeat, Vec::new());
    for (k, delay) in [0.0, delay_ms].into_iter().enumerate() {
        let id = format!("latency-{k}");
        succeeds(client.post(format!("{base}/sites?id={id}")).json(&site)).await;
        let site_url = format!("{base}/sites/{id}");
        proxy.set_delay(Duration::from_secs_f64(delay / 1e3));
        let turns = proxy.turns();
        let file = feed(&site, size, size).remove(0);
        let import = timed(1, async |_| {
            let import = csv_import(&client, &site_url, file.clone());
            import.bearer_auth(ADMIN).send().await.unwrap()
        })
        .await;
        let import_turns = proxy.turns() - turns;
        derived(&client, server, &id).await;
        let mut row = vec![(import, import_turns as f64)];
        let turns = proxy.turns();
        let post = posts(&client, &site, &site_url, r * 4).await;
        row.push((post, (proxy.turns() - turns) as f64 / (r * 4) as f64));
        let get = async |path: &str| {
            let turns = proxy.turns();
            let t = timed(r, async |_| {
                client.get(path).bearer_auth(ADMIN).send().await.unwrap()
            })
            .await;
            (t, (proxy.turns() - turns) as f64 / r as f64)
        };
        row.push(get(&format!("{site_url}/prediction")).await);
        let turns = proxy.turns();
        let calibrate = calibrations(&client, &site, &site_url, r).await;
        // The site's PUT before each is counted too.
        row.push((calibrate, (proxy.turns() - turns) as f64 / r as f64));
        row.push(get(&shift_report(&site_url)).await);
        runs.push(row);
    }
    proxy.set_delay(Duration::ZERO);
    println!(
        "| request | database on loopback | {delay_ms} ms away | round trips (time over 2·D) | turns counted by the proxy |"
    );
    println!("| --- | --- | --- | --- | --- |");
    let names = [
        format!("CSV import of {size} rows"),
        "POST a reading".into(),
        "GET the prediction (poll)".into(),
        "POST calibrate (after a PUT of the site)".into(),
        "shift report".into(),
    ];
    for (i, name) in names.iter().enumerate() {
        let ((at_0, _), (at_d, turns)) = (&runs[0][i], &runs[1][i]);
        let trips = (at_d.ms - at_0.ms) / (2.0 * delay_ms);
        let (trips, turns) = match i {
            0 => (
                format!(
                    "{trips:.0} ({:.2} per 100 rows)",
                    trips * 100.0 / size as f64
                ),
                format!(
                    "{turns:.0} ({:.2} per 100 rows)",
                    turns * 100.0 / size as f64
                ),
            ),
            _ => (format!("{trips:.1}"), format!("{turns:.1}")),
        };
        println!(
            "| {name} | {:.1} ms | {:.1} ms | {trips} | {turns} |",
            at_0.ms, at_d.ms
        );
    }
}

/// The readings of an import file of [`feed`] as the JSON of `POST …/readings`.
fn readings_json(file: &str) -> Vec<Value> {
    let mut lines = file.lines();
    let header: Vec<&str> = lines.next().unwrap().split(',').collect();
    let chambers: Vec<&str> = header[4..header.len() - 1]
        .iter()
        .map(|c| c.strip_suffix("_excavated_m3").unwrap())
        .collect();
    lines
        .map(|line| {
            let cells: Vec<&str> = line.split(',').collect();
            let number = |i: usize| cells[i].parse::<f64>().unwrap();
            let volumes: Vec<Value> = chambers
                .iter()
                .enumerate()
                .map(|(i, id)| json!({"id": id, "excavated_m3": number(4 + i)}))
                .collect();
            json!({
                "taken_at": cells[0], "depth_m": number(1), "tilt_ns_deg": number(2),
                "tilt_ew_deg": number(3), "chambers": volumes, "client_id": cells[cells.len() - 1],
            })
        })
        .collect()
}

/// Polls until `done` answers true.
async fn until(mut done: impl AsyncFnMut() -> bool) {
    while !done().await {
        tokio::time::sleep(Duration::from_millis(50)).await;
    }
}

/// `--import-only`: each size by every path of `--paths`, each on a server of
/// its own with a drop folder and an MQTT feed (mosquitto started here), on a
/// database of its own (a SQLite file, or a new database of the `--db`
/// PostgreSQL cluster): no import runs beside the background K_s job of one
/// before it. A table row per path, with the server's memory after it.
async fn imports(args: &Args, bin: &Path, dir: &Path) {
    let broker = Broker::start();
    let drop = tempfile::tempdir().unwrap();
    let (url, drop_dir) = (broker.url(), drop.path().display().to_string());
    let env = [
        ("CAISSON_WATCH_DROP_DIR", drop_dir.as_str()),
        ("CAISSON_WATCH_MQTT_URL", url.as_str()),
        // What is measured is the import's time, however long: not refused at 30 s.
        ("CAISSON_WATCH_REQUEST_TIMEOUT_S", "600"),
    ];
    let client = reqwest::Client::builder()
        .timeout(Duration::from_secs(300))
        .build()
        .unwrap();
    let site = sb_case()["site"].clone();
    println!(
        "| readings | path | stored in | readings/s | server RSS at start, after (peak) |\n| --- | --- | --- | --- | --- |"
    );
    for &size in &args.sizes {
        let file = feed(&site, size, size).remove(0);
        // Made before the clock starts: what is timed is the server's work.
        let messages: Vec<String> = readings_json(&file)
            .chunks(args.readings_per_message.max(1))
            .map(|message| serde_json::to_string(message).unwrap())
            .collect();
        for path in &args.paths {
            let id = format!("history-{size}-{path}");
            let db = match &args.db {
                Some(cluster) if cluster.starts_with("postgres") => {
                    PathBuf::from(binary::fresh_pg_database(cluster).await)
                }
                _ => dir.join(format!("{id}.db")),
            };
            let server = Server::start_with(bin, &db, "127.0.0.1:0", ADMIN, &env);
            let base = format!("http://{}/api/v1", server.addr);
            let at_start = server.memory_kib().unwrap().now_kib / 1024;
            succeeds(client.post(format!("{base}/sites?id={id}")).json(&site)).await;
            // What is published before the feed subscribes is not kept for it.
            until(async || {
                let health = client
                    .get(format!("{base}/health"))
                    .bearer_auth(ADMIN)
                    .send()
                    .await;
                let health: Value = match health {
                    Ok(health) => health.json().await.unwrap_or_default(),
                    Err(_) => Value::Null,
                };
                health["feeds"]["mqtt"]["connected"] == true
            })
            .await;
            let folder = drop.path().join(&id);
            if path == "file" {
                // Written as `.part`, and renamed once the folder's scan (every
                // 0.5 s) has seen it: taken at once, not after 2 s unchanged.
                std::fs::create_dir_all(&folder).unwrap();
                std::fs::write(folder.join("year.csv.part"), &file).unwrap();
                tokio::time::sleep(Duration::from_secs(1)).await;
            }
            let t = Instant::now();
            let how = match path.as_str() {
                "csv" => {
                    let post = client
                        .post(format!("{base}/sites/{id}/readings"))
                        .header("content-type", "text/csv")
                        .body(file.clone());
                    succeeds(post).await;
                    "CSV POST, one file".to_string()
                }
                "file" => {
                    std::fs::rename(folder.join("year.csv.part"), folder.join("year.csv")).unwrap();
                    let done = folder.join("done/year.csv");
                    until(async || {
                        assert!(!folder.join("failed").exists(), "the dropped file failed");
                        done.exists()
                    })
                    .await;
                    "drop folder, one file".to_string()
                }
                "mqtt" => {
                    let topic = format!("caisson/{id}/readings");
                    let n = messages.len() as u64;
                    for payload in &messages {
                        let (port, topic, payload) = (broker.port, topic.clone(), payload.clone());
                        let acked = tokio::task::spawn_blocking(move || {
                            Broker::publish_to(port, &topic, &payload)
                        });
                        assert!(acked.await.unwrap(), "{}", broker.log());
                    }
                    until(async || {
                        server.feed_messages(&client, ADMIN, "mqtt", "stored").await >= n
                    })
                    .await;
                    assert_eq!(
                        server
                            .feed_messages(&client, ADMIN, "mqtt", "rejected")
                            .await,
                        0
                    );
                    format!("MQTT, {n} arrays")
                }
                other => panic!("--paths: {other} is none of csv, file, mqtt"),
            };
            let s = t.elapsed().as_secs_f64();
            let memory = server.memory_kib().unwrap();
            println!(
                "| {size} | {how} | {s:.2} s | {:.0} | {at_start}, {} MB ({} MB) |",
                size as f64 / s,
                memory.now_kib / 1024,
                memory.peak_kib / 1024
            );
        }
    }
}

#[tokio::main]
async fn main() {
    let args = Args::parse();
    let bin = binary::release_binary(args.bin.clone());
    let dir = tempfile::tempdir().unwrap();
    let db = match &args.db {
        Some(db) => PathBuf::from(db),
        None => dir.path().join("history.db"),
    };
    if args.import_only {
        imports(&args, &bin, dir.path()).await;
        return;
    }
    // The page's files of this checkout, wherever the binary was built.
    let static_dir = concat!(env!("CARGO_MANIFEST_DIR"), "/static");
    if let Some(delay_ms) = args.db_latency_ms {
        let db = args
            .db
            .as_deref()
            .filter(|db| db.starts_with("postgres"))
            .expect("--db-latency-ms needs --db postgres://…");
        let proxy = DbProxy::start(db).await;
        let far = PathBuf::from(proxy.url(db));
        let server = Server::start(&bin, &far, "127.0.0.1:0", ADMIN);
        latency(&args, &server, &proxy, delay_ms).await;
        return;
    }
    let server = Server::start_with(
        &bin,
        &db,
        "127.0.0.1:0",
        ADMIN,
        &[("CAISSON_WATCH_STATIC_DIR", static_dir)],
    );
    let base = format!("http://{}/api/v1", server.addr);
    let proxy = CountingProxy::start(server.addr).await;
    let driver = Driver::start();
    let client = reqwest::Client::builder()
        .timeout(Duration::from_secs(120))
        .build()
        .unwrap();
    let site = sb_case()["site"].clone();
    let mut columns: Vec<Vec<String>> = Vec::new();
    for &size in &args.sizes {
        let mut id = String::new();
        let rows_per_file = args.rows_per_file.unwrap_or(size);
        let mut imported_s = 0.0;
        for copy in 1..=args.copies.max(1) {
            id = format!("history-{size}-{copy}");
            imported_s = make_site(&client, &server, &base, &site, &id, size, rows_per_file).await;
        }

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
        let post = posts(&client, &site, &site_url, args.repeat * 4).await;
        let r = args.repeat;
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
            ("GET the site", timed(r, get(site_url.clone(), "*/*")).await),
            (
                "GET the alerts",
                timed(r, get(format!("{site_url}/alerts"), "*/*")).await,
            ),
            (
                "GET the latest readings (the page's `last`)",
                timed(r, get(format!("{site_url}/readings?last=5"), "*/*")).await,
            ),
            (
                "GET /metrics",
                timed(r, get(format!("http://{}/metrics", server.addr), "*/*")).await,
            ),
            (
                "GET the audit trail",
                timed(r, get(format!("{site_url}/audit"), "*/*")).await,
            ),
            (
                "shift report",
                timed(r, get(shift_report(&site_url), "*/*")).await,
            ),
            (
                "POST calibrate",
                calibrations(&client, &site, &site_url, r).await,
            ),
        ];
        let page = format!("http://{}/sites/{id}", proxy.addr);
        let PageVisits { first, again } = page_visits(&driver, &proxy, &page, r).await;
        let rows = rows.into_iter().chain([
            ("site page, first visit: charts shown", first),
            ("site page, again: charts shown", again),
        ]);
        let rows: Vec<(&str, Timed)> = rows.collect();
        let memory = server.memory_kib().unwrap();
        let import = format!(
            "{imported_s:.2} s, {:.0} readings/s",
            size as f64 / imported_s
        );
        let mut column: Vec<String> = std::iter::once(import)
            .chain(
                rows.iter()
                    .map(|(_, t)| format!("{:.1} ms, {} KB", t.ms, t.bytes / 1000)),
            )
            .collect();
        column.push(format!(
            "{} MB (peak {} MB)",
            memory.now_kib / 1024,
            memory.peak_kib / 1024
        ));
        if columns.is_empty() {
            columns.push(
                std::iter::once("CSV import of the history".to_string())
                    .chain(rows.iter().map(|(name, _)| name.to_string()))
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
