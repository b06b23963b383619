//! The drop folder (API.md, "Feeds"): files put in `DIR/{site}/` are imported
//! once complete (unchanged for 2 s, or renamed from `NAME.part`), then moved to
//! `done/`, or to `failed/` beside `NAME.reason.json` and kept as rejected; what
//! a feed did is counted for `/metrics` and `/health`. Several processes may
//! watch one folder: each file is claimed by one of them (`Backend::claim`).

use std::collections::{BTreeMap, HashMap, HashSet};
use std::path::{Path, PathBuf};
use std::sync::Mutex;
use std::time::{Duration, Instant, SystemTime};

use chrono::{DateTime, FixedOffset};
use tokio_util::sync::CancellationToken;

use super::{Service, ServiceError, ServiceResult, load};
use caisson_domain::actor::Actor;
use caisson_domain::feed::{FeedSource, PAYLOAD_KEPT, Rejected};
use caisson_domain::import::{from_csv, from_toa5};
use caisson_domain::reading::ImportRow;
use caisson_domain::site::SiteId;
use caisson_domain::time::time_text;
use caisson_model::ValidationError;

/// A file unchanged this long is complete.
const SETTLED: Duration = Duration::from_secs(2);
/// How often the folder is looked at.
const SCAN: Duration = Duration::from_millis(500);
/// Who the audit trail says imported a dropped file.
const BY_FILE: &Actor = &Actor::service("feed:file");
const PART: &str = "part";

/// What the feeds did, for `/metrics` and `/health`.
#[derive(Debug, Default)]
pub struct FeedStatus {
    inner: Mutex<Counts>,
}

#[derive(Debug, Default, Clone)]
struct Counts {
    /// Files waiting in the drop folder; `None` without one.
    drop_dir_pending: Option<usize>,
    /// Whether the MQTT feed is connected, and since when; `None` without one.
    mqtt: Option<(bool, DateTime<FixedOffset>)>,
    /// Messages and files by feed and outcome.
    messages: BTreeMap<(&'static str, &'static str), u64>,
}

impl FeedStatus {
    fn counted(&self, feed: &'static str, outcome: &'static str) {
        let mut counts = self.inner.lock().expect("not poisoned");
        *counts.messages.entry((feed, outcome)).or_default() += 1;
    }

    fn pending(&self, pending: usize) {
        self.inner.lock().expect("not poisoned").drop_dir_pending = Some(pending);
    }

    pub(super) fn mqtt(&self, connected: bool, since: DateTime<FixedOffset>) {
        self.inner.lock().expect("not poisoned").mqtt = Some((connected, since));
    }

    /// Whether the MQTT feed is connected and since when, when there is one.
    pub fn mqtt_connected(&self) -> Option<(bool, DateTime<FixedOffset>)> {
        self.inner.lock().expect("not poisoned").mqtt
    }

    /// Files waiting in the drop folder, when there is one.
    pub fn drop_dir_pending(&self) -> Option<usize> {
        self.inner.lock().expect("not poisoned").drop_dir_pending
    }

    /// `(feed, outcome, count)` of every message and file counted so far.
    pub fn messages(&self) -> Vec<(&'static str, &'static str, u64)> {
        let counts = self.inner.lock().expect("not poisoned");
        counts
            .messages
            .iter()
            .map(|(&(feed, outcome), &n)| (feed, outcome, n))
            .collect()
    }
}

/// A file as last seen: its size and time, and since when it has not changed.
struct Seen {
    size: u64,
    modified: Option<SystemTime>,
    since: Instant,
}

impl Service {
    /// Watches `dir` until `cancel`: every complete file of a site's folder is
    /// imported as one CSV import (`*.csv`) or TOA5 file (`*.dat`). A file that
    /// cannot be imported for good is moved to `failed/` with its reason; one
    /// refused for a passing reason (the database) is tried again.
    pub async fn watch_drop_dir(self, dir: PathBuf, cancel: CancellationToken) {
        tracing::info!(dir = %dir.display(), "watching the drop folder");
        self.feeds.pending(0);
        let mut seen: HashMap<PathBuf, Seen> = HashMap::new();
        let mut parts: HashSet<PathBuf> = HashSet::new();
        loop {
            let now = self.clock.instant();
            let files = match complete_files(&dir, &mut seen, &mut parts, now) {
                Ok(files) => files,
                Err(e) => {
                    tracing::warn!(dir = %dir.display(), error = %e, "the drop folder cannot be read");
                    Vec::new()
                }
            };
            for (site, path) in files {
                if cancel.is_cancelled() {
                    return;
                }
                if self.take_file(&site, &path).await {
                    seen.remove(&path);
                }
            }
            self.feeds.pending(seen.len());
            tokio::select! {
                () = cancel.cancelled() => return,
                () = self.clock.sleep(SCAN) => {}
            }
        }
    }

    /// Imports one complete file and moves it; `false` when it stays to be tried
    /// again.
    async fn take_file(&self, site: &SiteId, path: &Path) -> bool {
        let name = path.file_name().unwrap_or_default().to_string_lossy();
        // Processes watching one folder (on one PostgreSQL database) take turns
        // at a file: the one holding its claim imports and moves it before it
        // lets go, so another finds it held, or gone once it is let go.
        let _claim = match self.store.claim(&format!("drop:{site}/{name}")).await {
            Ok(Some(claim)) => claim,
            Ok(None) => return false,
            Err(e) => {
                tracing::warn!(file = %path.display(), error = %e, "a dropped file waits for the database");
                return false;
            }
        };
        if !path.exists() {
            return true;
        }
        let outcome = self.import_file(site, path).await;
        let head = head_of(path).await;
        let reason = match self
            .settle(FeedSource::File, Some(site), &name, &head, outcome)
            .await
        {
            Ok(reason) => reason,
            Err(e) => {
                tracing::warn!(file = %path.display(), error = %e, "a dropped file waits for the database");
                return false;
            }
        };
        let folder = if reason.is_none() { "done" } else { "failed" };
        match (&reason, move_to(path, folder, reason.as_ref())) {
            (_, Err(e)) => {
                tracing::error!(file = %path.display(), error = %e, "a dropped file cannot be moved");
            }
            (None, Ok(())) => tracing::info!(file = %path.display(), "dropped file imported"),
            (Some(_), Ok(())) => {
                tracing::info!(file = %path.display(), "dropped file moved to failed/")
            }
        }
        true
    }

    /// Ends a feed's try at a message or file (`payload`, from `origin`):
    /// `Ok(None)` stored; `Ok(Some(error))` refused for good, kept as rejected
    /// (when its site exists) and counted; `Err` refused for a passing reason
    /// (the database), to be tried again.
    pub(super) async fn settle(
        &self,
        source: FeedSource,
        site: Option<&SiteId>,
        origin: &str,
        payload: &[u8],
        outcome: ServiceResult<()>,
    ) -> ServiceResult<Option<serde_json::Value>> {
        let feed: &'static str = source.into();
        let e = match outcome {
            Ok(()) => {
                self.feeds.counted(feed, "stored");
                return Ok(None);
            }
            Err(e) if passing(&e) => return Err(e),
            Err(e) => e,
        };
        let error = refusal(&e);
        let rejected = Rejected::new(self.clock.now(), source, origin, error.clone(), payload);
        let mut tx = self.store.write().await?;
        // A folder or topic of no site has nowhere to be listed: the log has it.
        if let Some(site_id) = site
            && tx.site_exists(site_id).await?
        {
            tx.record_rejected(site_id, &rejected).await?;
            tx.commit().await?;
        }
        let site = site.map(SiteId::as_str);
        tracing::warn!(site, origin, error = %e, "a feed's {feed} is rejected");
        self.feeds.counted(feed, "rejected");
        Ok(Some(error))
    }

    /// The site's latest `limit` rejected messages and files, newest first.
    pub async fn rejected(&self, site_id: &SiteId, limit: u32) -> ServiceResult<Vec<Rejected>> {
        let mut conn = self.store.read().await?;
        let site = load(&mut *conn, site_id).await?;
        Ok(conn.rejected(&site.id, limit).await?)
    }

    async fn import_file(&self, site_id: &SiteId, path: &Path) -> Result<(), ServiceError> {
        let config = self.site(site_id).await?.config;
        let toa5 = path.extension().is_some_and(|e| e == "dat");
        let mapping = match toa5 {
            true => Some(config.feeds.and_then(|f| f.toa5).ok_or_else(|| {
                ValidationError::new("feeds.toa5", "the site config maps no TOA5 columns")
            })?),
            false => None,
        };
        // Parsed as it is read, on a thread that may block: the file's text is
        // never held whole beside its rows, and the async threads go on.
        let file = std::fs::File::open(path).map_err(|e| ServiceError::Internal(e.into()))?;
        let parsed = tokio::task::spawn_blocking(move || {
            let text = std::io::BufReader::with_capacity(1 << 16, file);
            match &mapping {
                Some(mapping) => from_toa5(text, mapping),
                None => from_csv(text),
            }
        })
        .await
        .map_err(|e| ServiceError::Internal(e.into()))?;
        let mut rows: Vec<ImportRow> = parsed?;
        // The same content dropped again stores nothing new: a row without a
        // client_id is known by its site and time.
        for row in &mut rows {
            let r = &mut row.reading;
            if r.client_id.is_none() {
                let utc = r.taken_at.with_timezone(&chrono::Utc).fixed_offset();
                r.client_id = Some(format!("file:{}", time_text(&utc)));
            }
        }
        self.import_readings(site_id, rows, BY_FILE, None).await?;
        Ok(())
    }
}

/// Whether a refusal passes: the database is unavailable or full, or a commit's
/// outcome is unknown (a retry stores nothing twice).
pub(super) fn passing(e: &ServiceError) -> bool {
    matches!(
        e,
        ServiceError::Unavailable(_) | ServiceError::StorageFull | ServiceError::OutcomeUnknown
    )
}

/// The first [`PAYLOAD_KEPT`] bytes of a file (none when it cannot be read).
async fn head_of(path: &Path) -> Vec<u8> {
    use tokio::io::AsyncReadExt;
    let mut head = Vec::new();
    if let Ok(file) = tokio::fs::File::open(path).await {
        let _ = file.take(PAYLOAD_KEPT as u64).read_to_end(&mut head).await;
    }
    head
}

/// The error a POST would have had: `{"code", "message", "field"?}`.
fn refusal(e: &ServiceError) -> serde_json::Value {
    let (code, field) = match e {
        ServiceError::Invalid { field, .. } => ("invalid", field.clone()),
        ServiceError::NotFound(_) => ("not_found", None),
        ServiceError::ClientIdReused(_) => ("client_id_reused", None),
        ServiceError::Conflict(_) | ServiceError::Stale(_) => ("conflict", None),
        _ => ("internal", None),
    };
    let mut error = serde_json::json!({"code": code, "message": e.to_string()});
    if let Some(field) = field {
        error["field"] = field.into();
    }
    error
}

/// Moves `path` into `folder` beside it (made when absent), with its reason.
fn move_to(path: &Path, folder: &str, error: Option<&serde_json::Value>) -> std::io::Result<()> {
    let parent = path.parent().unwrap_or(Path::new("."));
    let name = path.file_name().unwrap_or_default();
    let into = parent.join(folder);
    std::fs::create_dir_all(&into)?;
    if let Some(error) = error {
        let mut reason_name = name.to_os_string();
        reason_name.push(".reason.json");
        let reason = serde_json::json!({ "error": error });
        std::fs::write(into.join(reason_name), serde_json::to_vec_pretty(&reason)?)?;
    }
    std::fs::rename(path, into.join(name))
}

/// The files of each site's folder that are complete now: unchanged for
/// [`SETTLED`], or renamed from `NAME.part` since the last look. `seen` keeps
/// the files still growing.
fn complete_files(
    dir: &Path,
    seen: &mut HashMap<PathBuf, Seen>,
    parts: &mut HashSet<PathBuf>,
    now: Instant,
) -> std::io::Result<Vec<(SiteId, PathBuf)>> {
    let mut complete = Vec::new();
    let mut present = HashSet::new();
    let mut parts_now = HashSet::new();
    for site in std::fs::read_dir(dir)? {
        let site = site?;
        if !site.file_type()?.is_dir() {
            continue;
        }
        let Some(site_id) = site.file_name().to_str().map(SiteId::from) else {
            continue;
        };
        for file in std::fs::read_dir(site.path())? {
            let file = file?;
            let path = file.path();
            let meta = file.metadata()?;
            if !meta.is_file() {
                continue;
            }
            let ext = path
                .extension()
                .and_then(|e| e.to_str())
                .unwrap_or_default();
            if ext == PART {
                parts_now.insert(path.with_extension(""));
                continue;
            }
            if ext != "csv" && ext != "dat" {
                continue;
            }
            present.insert(path.clone());
            let (size, modified) = (meta.len(), meta.modified().ok());
            let renamed = parts.contains(&path);
            let entry = seen.entry(path.clone()).or_insert(Seen {
                size,
                modified,
                since: now,
            });
            if (entry.size, entry.modified) != (size, modified) {
                *entry = Seen {
                    size,
                    modified,
                    since: now,
                };
            }
            if renamed || now.duration_since(entry.since) >= SETTLED {
                complete.push((site_id.clone(), path));
            }
        }
    }
    seen.retain(|path, _| present.contains(path));
    *parts = parts_now;
    Ok(complete)
}
