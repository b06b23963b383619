//! The load benchmark of issue 7, against the real server on loopback.
//!
//!     cargo run --release --example load -- --help
//!
//! Starts `target/release/caisson-watch` on a fresh database in a temp dir (or on
//! `--db`, `--processes` of them on one PostgreSQL database; or uses `--url`), creates `--sites` copies of the SB case's site, then for `--duration-s`
//! runs `--posters` tasks posting valid, increasing readings (every one re-runs the
//! prediction) at `--post-rate` readings/s in all, and `--pollers` tasks getting
//! predictions at `--poll-rate` requests/s in all, like dashboards. Latency is
//! measured from when a request was due, so a stalled server cannot hide behind
//! requests that were never sent. At the end it checks that every reading answered
//! 201 is stored, and prints throughput, latency percentiles, errors, the server's
//! peak RSS and the CPU time it used. `--conditional` makes the pollers send the
//! `ETag` they last got as `If-None-Match`, as the page does (a 304 counts as an
//! answer). `--check` exits 1 when a target of issue 7 is missed.

#[path = "../tests/api/helpers/binary.rs"]
mod binary;

use std::collections::BTreeMap;
use std::path::PathBuf;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::time::{Duration, Instant};

use chrono::{FixedOffset, TimeDelta, Utc};
use clap::Parser;
use hdrhistogram::Histogram;
use serde_json::{Value, json};
use tokio::sync::Mutex;

use binary::{Memory, Server};

const ADMIN: &str = "load-admin-token";

#[derive(Parser, Debug, Clone)]
#[command(about = "Load benchmark of caisson-watch on loopback (issue 7)")]
struct Args {
    /// A running server to load instead of starting one (its admin token: --admin-token);
    /// several, comma-separated, of one database, take turns.
    #[arg(long)]
    url: Option<String>,
    /// The database of the servers it starts (default: a fresh SQLite file in a temp dir).
    #[arg(long)]
    db: Option<String>,
    /// Servers to start on `--db`, each taking its share of posters and pollers
    /// (several need PostgreSQL).
    #[arg(long, default_value_t = 1)]
    processes: usize,
    /// Admin token of the server given by --url.
    #[arg(long, env = "CAISSON_WATCH_ADMIN_TOKEN", hide_env_values = true)]
    admin_token: Option<String>,
    /// PID of the server given by --url, to report its memory.
    #[arg(long)]
    pid: Option<u32>,
    /// The binary to start (default: caisson-watch beside this example's directory).
    #[arg(long)]
    bin: Option<PathBuf>,
    #[arg(long, default_value_t = 16)]
    sites: usize,
    /// Posting tasks, spread over the sites.
    #[arg(long, default_value_t = 32)]
    posters: usize,
    /// Readings per second offered in all; 0 posts as fast as the answers come.
    #[arg(long, default_value_t = 320.0)]
    post_rate: f64,
    /// Polling tasks (dashboards), spread over the sites.
    #[arg(long, default_value_t = 64)]
    pollers: usize,
    /// Prediction GETs per second offered in all; 0 polls as fast as the answers come.
    #[arg(long, default_value_t = 5000.0)]
    poll_rate: f64,
    /// Pollers send `If-None-Match` with the last `ETag` they got.
    #[arg(long)]
    conditional: bool,
    /// How long the load runs.
    #[arg(long, default_value_t = 20.0)]
    duration_s: f64,
    /// Stop posting after this many readings in all, whatever the time.
    #[arg(long, default_value_t = 100_000)]
    max_readings: u64,
    /// Minutes between a site's readings in `taken_at` (a survey every 10 minutes is
    /// a busy site; the digging between two readings follows the SB case's pace).
    #[arg(long, default_value_t = 10.0)]
    reading_interval_min: f64,
    /// Excavation rate of every chamber, m³/h (default: the SB case's replay plan,
    /// 25,000 m³ over 35 days). Far faster digging makes every prediction a fall
    /// through several layers, which costs the model several times more.
    #[arg(long)]
    dig_rate_m3_per_h: Option<f64>,
    /// Exit 1 when a target is missed (≥ 300 readings/s with p99 < 100 ms, the
    /// offered poll rate reached, no errors, RSS < 100 MB).
    #[arg(long)]
    check: bool,
}

#[derive(Default)]
struct Stats {
    latency_us: Option<Histogram<u64>>,
    ok: u64,
    errors: BTreeMap<String, u64>,
    bytes: u64,
}

impl Stats {
    fn new() -> Self {
        Self {
            latency_us: Some(Histogram::new_with_bounds(1, 120_000_000, 3).unwrap()),
            ..Self::default()
        }
    }

    fn record(&mut self, due: Instant) {
        let us = due.elapsed().as_micros().max(1) as u64;
        self.latency_us.as_mut().unwrap().saturating_record(us);
    }

    fn error(&mut self, what: String) {
        *self.errors.entry(what).or_default() += 1;
    }

    fn merge(&mut self, other: Stats) {
        self.latency_us
            .as_mut()
            .unwrap()
            .add(other.latency_us.unwrap())
            .unwrap();
        self.ok += other.ok;
        self.bytes += other.bytes;
        for (k, n) in other.errors {
            *self.errors.entry(k).or_default() += n;
        }
    }

    fn ms(&self, q: f64) -> f64 {
        self.latency_us.as_ref().unwrap().value_at_quantile(q) as f64 / 1000.0
    }

    fn max_ms(&self) -> f64 {
        self.latency_us.as_ref().unwrap().max() as f64 / 1000.0
    }

    fn error_count(&self) -> u64 {
        self.errors.values().sum()
    }
}

struct Target {
    /// The servers' base URLs; poster and poller `i` uses the `i % len`-th.
    bases: Vec<String>,
    admin: String,
    servers: Vec<Server>,
    pids: Vec<u32>,
    _dir: Option<tempfile::TempDir>,
}

impl Target {
    fn base(&self, i: usize) -> String {
        self.bases[i % self.bases.len()].clone()
    }

    /// The CPU time all the servers have used, when their PIDs are known.
    fn cpu_seconds(&self) -> Option<f64> {
        (!self.pids.is_empty()).then(|| self.pids.iter().filter_map(|&p| cpu_seconds(p)).sum())
    }

    /// Their memory, summed.
    fn memory(&self) -> Option<Memory> {
        let each: Vec<Memory> = self.pids.iter().filter_map(|&p| Memory::of(p)).collect();
        (!each.is_empty()).then(|| Memory {
            now_kib: each.iter().map(|m| m.now_kib).sum(),
            peak_kib: each.iter().map(|m| m.peak_kib).sum(),
        })
    }
}

fn start(args: &Args) -> Target {
    if let Some(url) = &args.url {
        return Target {
            bases: url
                .split(',')
                .map(|u| u.trim_end_matches('/').to_string())
                .collect(),
            admin: args
                .admin_token
                .clone()
                .expect("--url needs --admin-token or CAISSON_WATCH_ADMIN_TOKEN"),
            servers: Vec::new(),
            pids: args.pid.into_iter().collect(),
            _dir: None,
        };
    }
    let bin = binary::release_binary(args.bin.clone());
    let dir = tempfile::tempdir().unwrap();
    let db = match &args.db {
        Some(db) => PathBuf::from(db),
        None => dir.path().join("load.db"),
    };
    let servers: Vec<Server> = (0..args.processes.max(1))
        .map(|_| Server::start(&bin, &db, "127.0.0.1:0", ADMIN))
        .collect();
    Target {
        bases: servers
            .iter()
            .map(|s| format!("http://{}", s.addr))
            .collect(),
        admin: ADMIN.into(),
        pids: servers.iter().map(Server::pid).collect(),
        servers,
        _dir: Some(dir),
    }
}

fn sb_case() -> Value {
    serde_json::from_str(include_str!("../cases/sb-pump-station.json")).unwrap()
}

/// How a site's readings go: from the SB case's start, every chamber dug at one
/// rate and the depth sinking at the paper's mean pace.
struct Pace {
    start: chrono::DateTime<FixedOffset>,
    interval: TimeDelta,
    start_depth_m: f64,
    sink_m_per_h: f64,
    dig_m3_per_h: f64,
}

impl Pace {
    fn of_case(args: &Args, readings_per_site: u64) -> Self {
        let case = sb_case();
        let record = &case["paper_record"];
        let start_depth_m = case["start_state"]["depth_m"].as_f64().unwrap();
        let hours = record["days"].as_f64().unwrap() * 24.0;
        let replay_rate = case["replay_plan"]["steps"][0]["rates_m3_per_h"]["C1"]
            .as_f64()
            .unwrap();
        let interval = TimeDelta::milliseconds((args.reading_interval_min * 60e3) as i64);
        Self {
            start: Utc::now().with_timezone(&FixedOffset::east_opt(8 * 3600).unwrap())
                - interval * readings_per_site as i32,
            interval,
            start_depth_m,
            sink_m_per_h: (record["final_depth_m"].as_f64().unwrap() - start_depth_m) / hours,
            dig_m3_per_h: args.dig_rate_m3_per_h.unwrap_or(replay_rate),
        }
    }

    /// The `k`-th reading of a site.
    fn reading(&self, chambers: &[String], k: u64, run: &str) -> Value {
        let hours = (self.interval * k as i32).as_seconds_f64() / 3600.0;
        let volume = self.dig_m3_per_h * hours;
        json!({
            "taken_at": (self.start + self.interval * k as i32).to_rfc3339(),
            "depth_m": self.start_depth_m + self.sink_m_per_h * hours,
            "tilt_ns_deg": 0.01,
            "tilt_ew_deg": -0.02,
            "chambers": chambers.iter().map(|id| json!({"id": id, "excavated_m3": volume})).collect::<Vec<_>>(),
            "client_id": format!("{run}-{k}"),
            "note": "load",
        })
    }
}

struct SiteLoad {
    id: String,
    next: AtomicU64,
    acked: Mutex<Vec<String>>,
}

/// Sends at `rate` per second (0: back to back) until `stop`, each request due at
/// its tick, the first `phase` (0 to 1) of a period after the start; `send` answers the request's outcome into the stats.
/// The CPU time (user + system) process `pid` has used, from `/proc/<pid>/stat`.
fn cpu_seconds(pid: u32) -> Option<f64> {
    let stat = std::fs::read_to_string(format!("/proc/{pid}/stat")).ok()?;
    // After the command name in brackets (which may hold spaces): state is field 3,
    // utime and stime fields 14 and 15, in clock ticks (USER_HZ, 100 on Linux).
    let fields: Vec<&str> = stat.rsplit_once(')')?.1.split_whitespace().collect();
    let ticks = |i: usize| fields.get(i - 3)?.parse::<f64>().ok();
    Some((ticks(14)? + ticks(15)?) / 100.0)
}

async fn paced<F, Fut>(
    rate: f64,
    phase: f64,
    stop: Arc<AtomicBool>,
    deadline: Instant,
    mut send: F,
) -> Stats
where
    F: FnMut(Instant) -> Fut,
    Fut: std::future::Future<Output = Option<Result<usize, String>>>,
{
    let mut stats = Stats::new();
    let mut ticks = (rate > 0.0).then(|| {
        // Each task starts at its own point of the period, as tablets and
        // dashboards do: not all at once.
        let period = Duration::from_secs_f64(1.0 / rate);
        let start = tokio::time::Instant::now() + period.mul_f64(phase);
        let mut i = tokio::time::interval_at(start, period);
        i.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Burst);
        i
    });
    while !stop.load(Ordering::Relaxed) && Instant::now() < deadline {
        let due = match &mut ticks {
            Some(t) => t.tick().await.into_std(),
            None => Instant::now(),
        };
        if Instant::now() >= deadline {
            break;
        }
        match send(due).await {
            None => break,
            Some(Ok(bytes)) => {
                stats.record(due);
                stats.ok += 1;
                stats.bytes += bytes as u64;
            }
            Some(Err(e)) => stats.error(e),
        }
    }
    stats
}

#[tokio::main]
async fn main() {
    let args = Args::parse();
    let target = start(&args);
    let client = reqwest::Client::builder()
        .pool_max_idle_per_host(args.posters + args.pollers)
        .timeout(Duration::from_secs(30))
        .build()
        .unwrap();
    let base = target.base(0);

    // Setup: tokens, sites, one reading each so every site has a prediction.
    let token = |role: &str| {
        let client = client.clone();
        let (base, admin, role) = (base.clone(), target.admin.clone(), role.to_string());
        async move {
            let r: Value = client
                .post(format!("{base}/api/v1/tokens"))
                .bearer_auth(admin)
                .json(&json!({"name": format!("load {role}"), "role": role}))
                .send()
                .await
                .expect("the server answers")
                .error_for_status()
                .expect("a token is issued")
                .json()
                .await
                .unwrap();
            r["token"].as_str().unwrap().to_string()
        }
    };
    let engineer = token("engineer").await;
    let viewer = token("viewer").await;
    let run = uuid::Uuid::new_v4().simple().to_string()[..8].to_string();
    let config = sb_case()["site"].clone();
    let chambers: Arc<Vec<String>> = Arc::new(
        config["chambers"]
            .as_array()
            .unwrap()
            .iter()
            .map(|c| c["id"].as_str().unwrap().to_string())
            .collect(),
    );
    // Enough room before now for every reading the run can post to a site: the
    // posters take a site each, so with more sites than posters only as many
    // sites as posters are posted to.
    let offered = if args.post_rate > 0.0 {
        (args.post_rate * args.duration_s * 1.2) as u64
    } else {
        args.max_readings
    };
    let posted_sites = args.sites.min(args.posters.max(1));
    let pace = Arc::new(Pace::of_case(
        &args,
        offered.min(args.max_readings) / posted_sites as u64 + 2,
    ));
    let mut sites = Vec::new();
    for i in 0..args.sites {
        let id = format!("load-{run}-{i:02}");
        client
            .post(format!("{base}/api/v1/sites?id={id}"))
            .bearer_auth(&target.admin)
            .json(&config)
            .send()
            .await
            .unwrap()
            .error_for_status()
            .expect("a site is created");
        let first = pace.reading(&chambers, 0, &id);
        client
            .post(format!("{base}/api/v1/sites/{id}/readings"))
            .bearer_auth(&engineer)
            .json(&first)
            .send()
            .await
            .unwrap()
            .error_for_status()
            .expect("the first reading is stored");
        sites.push(Arc::new(SiteLoad {
            id,
            next: AtomicU64::new(1),
            acked: Mutex::new(Vec::new()),
        }));
    }
    let memory_before = target.memory();
    let cpu_before = target.cpu_seconds();

    println!(
        "caisson-watch load: {} sites, {} posters at {} readings/s, {} pollers at {} polls/s, {:.0} s, on {}",
        args.sites,
        args.posters,
        rate_text(args.post_rate),
        args.pollers,
        rate_text(args.poll_rate),
        args.duration_s,
        target.bases.join(", ")
    );

    let stop = Arc::new(AtomicBool::new(false));
    let posted = Arc::new(AtomicU64::new(0));
    let began = Instant::now();
    let deadline = began + Duration::from_secs_f64(args.duration_s);
    let (posters_n, pollers_n) = (args.posters, args.pollers);
    let mut posters = Vec::new();
    for p in 0..args.posters {
        let site = sites[p % sites.len()].clone();
        let (client, base, token, chambers, pace) = (
            client.clone(),
            target.base(p),
            engineer.clone(),
            chambers.clone(),
            pace.clone(),
        );
        let (stop, posted, max) = (stop.clone(), posted.clone(), args.max_readings);
        let rate = args.post_rate / args.posters as f64;
        posters.push(tokio::spawn(async move {
            let url = format!("{base}/api/v1/sites/{}/readings", site.id);
            paced(
                rate,
                p as f64 / posters_n as f64,
                stop,
                deadline,
                move |_| {
                    let (client, url, token, site, chambers, posted, pace) = (
                        client.clone(),
                        url.clone(),
                        token.clone(),
                        site.clone(),
                        chambers.clone(),
                        posted.clone(),
                        pace.clone(),
                    );
                    async move {
                        if posted.fetch_add(1, Ordering::Relaxed) >= max {
                            return None;
                        }
                        let k = site.next.fetch_add(1, Ordering::Relaxed);
                        let body = pace.reading(&chambers, k, &site.id);
                        let client_id = body["client_id"].as_str().unwrap().to_string();
                        Some(
                            match client
                                .post(&url)
                                .bearer_auth(&token)
                                .json(&body)
                                .send()
                                .await
                            {
                                Ok(r) if r.status() == 201 => match r.bytes().await {
                                    Ok(b) => {
                                        site.acked.lock().await.push(client_id);
                                        Ok(b.len())
                                    }
                                    Err(e) => Err(format!("body: {e}")),
                                },
                                Ok(r) => Err(format!("HTTP {}", r.status().as_u16())),
                                Err(e) => Err(format!("transport: {e}")),
                            },
                        )
                    }
                },
            )
            .await
        }));
    }
    let mut pollers = Vec::new();
    for p in 0..args.pollers {
        let site = sites[p % sites.len()].clone();
        let (client, token, stop) = (client.clone(), viewer.clone(), stop.clone());
        // Another process than the site's posters, where there are several.
        let url = format!("{}/api/v1/sites/{}/prediction", target.base(p + 1), site.id);
        let rate = args.poll_rate / args.pollers as f64;
        let conditional = args.conditional;
        // The poller's last ETag, when it sends them.
        let etag: Arc<std::sync::Mutex<Option<String>>> = Arc::default();
        pollers.push(tokio::spawn(async move {
            paced(
                rate,
                p as f64 / pollers_n as f64,
                stop,
                deadline,
                move |_| {
                    let (client, url, token) = (client.clone(), url.clone(), token.clone());
                    let etag = etag.clone();
                    async move {
                        let mut request = client.get(&url).bearer_auth(&token);
                        let known = etag.lock().unwrap().clone();
                        if let Some(tag) = known.filter(|_| conditional) {
                            request = request.header("if-none-match", tag);
                        }
                        Some(match request.send().await {
                            Ok(r) if r.status() == 304 => Ok(0),
                            Ok(r) if r.status() == 200 => {
                                if let Some(tag) = r.headers().get("etag") {
                                    *etag.lock().unwrap() = tag.to_str().ok().map(String::from);
                                }
                                r.bytes()
                                    .await
                                    .map(|b| b.len())
                                    .map_err(|e| format!("body: {e}"))
                            }
                            Ok(r) => Err(format!("HTTP {}", r.status().as_u16())),
                            Err(e) => Err(format!("transport: {e}")),
                        })
                    }
                },
            )
            .await
        }));
    }
    // Samples the server's memory while the load runs.
    let sampler = {
        let (pids, stop) = (target.pids.clone(), stop.clone());
        tokio::spawn(async move {
            let mut peak = 0;
            while !stop.load(Ordering::Relaxed) {
                let now: u64 = pids
                    .iter()
                    .filter_map(|&p| Memory::of(p))
                    .map(|m| m.now_kib)
                    .sum();
                peak = peak.max(now);
                tokio::time::sleep(Duration::from_millis(100)).await;
            }
            peak
        })
    };

    let mut posts = Stats::new();
    for p in posters {
        posts.merge(p.await.unwrap());
    }
    let mut polls = Stats::new();
    for p in pollers {
        polls.merge(p.await.unwrap());
    }
    let elapsed = began.elapsed().as_secs_f64();
    stop.store(true, Ordering::Relaxed);
    let sampled_peak_kib = sampler.await.unwrap();
    let memory = target.memory();
    let cpu = target.cpu_seconds();

    // Every reading that got a 201 must be stored.
    let mut missing = 0;
    let mut acked_total = 0;
    for site in &sites {
        let stored: Vec<Value> = client
            .get(format!("{base}/api/v1/sites/{}/readings", site.id))
            .bearer_auth(&engineer)
            .send()
            .await
            .unwrap()
            .json()
            .await
            .unwrap();
        let stored: std::collections::HashSet<&str> = stored
            .iter()
            .filter_map(|r| r["client_id"].as_str())
            .collect();
        let acked = site.acked.lock().await;
        acked_total += acked.len();
        missing += acked
            .iter()
            .filter(|id| !stored.contains(id.as_str()))
            .count();
    }

    let post_rate = posts.ok as f64 / elapsed;
    let poll_rate = polls.ok as f64 / elapsed;
    println!(
        "posts: {} acknowledged in {elapsed:.1} s = {post_rate:.1} readings/s; latency ms p50 {:.2} p95 {:.2} p99 {:.2} max {:.2}; errors {} {:?}",
        posts.ok,
        posts.ms(0.50),
        posts.ms(0.95),
        posts.ms(0.99),
        posts.max_ms(),
        posts.error_count(),
        posts.errors
    );
    println!(
        "polls: {} answered = {poll_rate:.1} polls/s; latency ms p50 {:.2} p95 {:.2} p99 {:.2} max {:.2}; {:.1} KiB each; errors {} {:?}",
        polls.ok,
        polls.ms(0.50),
        polls.ms(0.95),
        polls.ms(0.99),
        polls.max_ms(),
        polls.bytes as f64 / polls.ok.max(1) as f64 / 1024.0,
        polls.error_count(),
        polls.errors
    );
    match (memory_before, memory) {
        (Some(before), Some(after)) => println!(
            "server RSS: {:.1} MB before the load, peak {:.1} MB (VmHWM; {:.1} MB sampled during the load), {:.1} MB at the end",
            mb(before.now_kib),
            mb(after.peak_kib),
            mb(sampled_peak_kib),
            mb(after.now_kib)
        ),
        _ => println!("server RSS: unknown (give --pid with --url)"),
    }
    if let (Some(before), Some(after)) = (cpu_before, cpu) {
        println!(
            "server CPU: {:.1} s in {elapsed:.1} s = {:.0} % of one core (user + system)",
            after - before,
            100.0 * (after - before) / elapsed
        );
    }
    println!(
        "durability: {} of {acked_total} acknowledged readings stored, {missing} missing",
        acked_total - missing
    );

    let mut missed = Vec::new();
    if post_rate < 300.0 {
        missed.push(format!("{post_rate:.1} readings/s < 300"));
    }
    if posts.ms(0.99) >= 100.0 {
        missed.push(format!("post p99 {:.1} ms ≥ 100", posts.ms(0.99)));
    }
    if args.poll_rate > 0.0 && poll_rate < 0.97 * args.poll_rate {
        missed.push(format!("{poll_rate:.0} polls/s < {}", args.poll_rate));
    }
    if posts.error_count() + polls.error_count() > 0 {
        missed.push("errors".into());
    }
    if missing > 0 {
        missed.push(format!("{missing} acknowledged readings missing"));
    }
    if let Some(m) = memory
        && mb(m.peak_kib) >= 100.0
    {
        missed.push(format!("RSS peak {:.1} MB ≥ 100", mb(m.peak_kib)));
    }
    if missed.is_empty() {
        println!("targets: all met");
    } else {
        println!("targets missed: {}", missed.join("; "));
    }
    for mut server in target.servers {
        let status = server.stop();
        if !status.success() {
            eprintln!("the server exited with {status}:\n{}", server.log_text());
        }
    }
    if args.check && !missed.is_empty() {
        std::process::exit(1);
    }
}

fn rate_text(rate: f64) -> String {
    if rate > 0.0 {
        format!("{rate}")
    } else {
        "full speed".into()
    }
}

fn mb(kib: u64) -> f64 {
    kib as f64 * 1024.0 / 1e6
}
