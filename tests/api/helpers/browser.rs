//! Real headless Chromium for the tests of the web page, driven through WebDriver:
//! the `fantoccini` crate talking to Debian's `chromedriver` (package
//! `chromium-driver`), rather than through CDP. Debian ships chromedriver built
//! from the same sources as its `chromium`, so the two always match, and WebDriver
//! is a W3C protocol that a small, long-kept crate speaks over plain HTTP, whereas
//! the CDP crates pin protocol versions that drift from the browser's.
//!
//! Without Chromium the tests that use it fail, never skip: CI installs it (`.ci/run`).

use std::collections::BTreeMap;
use std::future::Future;
use std::net::TcpListener;
use std::os::unix::process::CommandExt;
use std::panic::AssertUnwindSafe;
use std::path::Path;
use std::process::{Command, Stdio};
use std::sync::OnceLock;
use std::time::{Duration, Instant};

use fantoccini::{Client, ClientBuilder, Locator};
use futures_util::FutureExt;
use serde_json::json;

use super::binary::CHROMIUM_FLAGS;

const CHROMIUM: &str = "/usr/bin/chromium";
const CHROMEDRIVER: &str = "chromedriver";
const WAIT: Duration = Duration::from_secs(30);
/// Wide enough for the two-column layout of a landscape tablet, tall enough for
/// the whole page in one screenshot.
const WINDOW: (u32, u32) = (1280, 1900);

/// Polls `probe` until it gives a value, failing after `WAIT`.
pub async fn wait_for<T>(what: &str, mut probe: impl AsyncFnMut() -> Option<T>) -> T {
    let deadline = Instant::now() + WAIT;
    loop {
        if let Some(value) = probe().await {
            return value;
        }
        assert!(Instant::now() < deadline, "timed out waiting for {what}");
        tokio::time::sleep(Duration::from_millis(200)).await;
    }
}

pub async fn wait_for_text(browser: &Client, css: &str, expected: &str) {
    let mut last = String::new();
    let found = tokio::time::timeout(WAIT, async {
        loop {
            if let Ok(el) = browser.find(Locator::Css(css)).await {
                last = el.text().await.unwrap_or_default();
                if last == expected {
                    return;
                }
            }
            tokio::time::sleep(Duration::from_millis(200)).await;
        }
    })
    .await;
    assert!(
        found.is_ok(),
        "{css}: wanted {expected:?}, last saw {last:?}"
    );
}

pub async fn text(browser: &Client, css: &str) -> String {
    browser
        .find(Locator::Css(css))
        .await
        .unwrap()
        .text()
        .await
        .unwrap()
}

pub async fn attr(browser: &Client, css: &str, name: &str) -> Option<String> {
    browser
        .find(Locator::Css(css))
        .await
        .ok()?
        .attr(name)
        .await
        .ok()?
}

pub async fn displayed(browser: &Client, css: &str) -> bool {
    let el = browser.find(Locator::Css(css)).await.unwrap();
    el.is_displayed().await.unwrap()
}

pub async fn type_into(browser: &Client, name: &str, keys: &str) {
    let css = format!("#reading-form [name={name:?}]");
    let el = browser.find(Locator::Css(&css)).await.unwrap();
    el.send_keys(keys).await.unwrap();
}

/// Clicks `css` once it is on the page: the page fills its parts by separate
/// fetches, so one part shown says nothing of another.
pub async fn click(browser: &Client, css: &str) {
    let el = wait_for(&format!("{css} on the page"), async || {
        browser.find(Locator::Css(css)).await.ok()
    })
    .await;
    el.click().await.unwrap();
}

/// Checks that `client_id` is one the page chose: a random (version 4) UUID.
#[track_caller]
pub fn assert_chosen_by_the_page(client_id: Option<&str>) {
    let id = client_id.expect("the page chose a client_id");
    let uuid = uuid::Uuid::parse_str(id).unwrap_or_else(|e| panic!("{id}: {e}"));
    assert_eq!(uuid.get_version(), Some(uuid::Version::Random), "{id}");
}

/// One test in the browser at a time: two at once on a two-core machine make the
/// waits flaky.
static ONE_BROWSER: tokio::sync::Mutex<()> = tokio::sync::Mutex::const_new(());

/// The run's browsers, one a language, each started by the first test that asks
/// for it and kept for the rest: a Chromium start costs seconds, a tab nothing.
/// Each test has a tab of its own on its own server's origin (a port of its own),
/// and leaves nothing behind there (`forget`).
static BROWSERS: std::sync::Mutex<BTreeMap<String, Client>> =
    std::sync::Mutex::new(BTreeMap::new());

/// Where the browsers' WebDriver connections live: a runtime of the run's, since
/// each test's own runtime ends with it.
fn sessions_runtime() -> &'static tokio::runtime::Runtime {
    static RUNTIME: OnceLock<tokio::runtime::Runtime> = OnceLock::new();
    RUNTIME.get_or_init(|| {
        tokio::runtime::Builder::new_multi_thread()
            .worker_threads(1)
            .enable_all()
            .build()
            .unwrap()
    })
}

/// Runs `test` in a fresh tab of the run's headless Chromium, which is closed
/// afterwards even when the test fails (its panic is passed on then).
pub async fn with_browser<F: Future<Output = ()>>(test: impl FnOnce(Client) -> F) {
    with_browser_speaking("en-US", test).await;
}

/// `with_browser` with `lang` as the browser's language (`navigator.languages`
/// and `Accept-Language`).
pub async fn with_browser_speaking<F: Future<Output = ()>>(
    lang: &str,
    test: impl FnOnce(Client) -> F,
) {
    let _one = ONE_BROWSER.lock().await;
    let browser = browser_speaking(lang).await;
    let first = browser.window().await.unwrap();
    let tab = browser.new_window(true).await.unwrap().handle;
    browser.switch_to_window(tab).await.unwrap();
    browser.set_window_size(WINDOW.0, WINDOW.1).await.unwrap();
    let outcome = AssertUnwindSafe(test(browser.clone())).catch_unwind().await;
    forget(&browser).await;
    browser.close_window().await.ok();
    browser.switch_to_window(first).await.unwrap();
    if let Err(panic) = outcome {
        std::panic::resume_unwind(panic);
    }
}

/// The run's Chromium speaking `lang`, started at the first ask.
async fn browser_speaking(lang: &str) -> Client {
    if let Some(client) = BROWSERS.lock().unwrap().get(lang) {
        return client.clone();
    }
    // Started on a thread of its own (nothing the test serves is asked meanwhile),
    // so that its connection is the sessions' runtime's.
    let started = lang.to_string();
    let client = std::thread::spawn(move || sessions_runtime().block_on(start_browser(&started)))
        .join()
        .unwrap_or_else(|panic| std::panic::resume_unwind(panic));
    BROWSERS
        .lock()
        .unwrap()
        .insert(lang.to_string(), client.clone());
    client
}

/// What the test's origin kept (storage, service worker, caches, cookies), so a
/// later server on the same port finds none of it; a prompt left open is dismissed.
async fn forget(browser: &Client) {
    browser.dismiss_alert().await.ok();
    browser
        .execute_async(
            "const done = arguments[arguments.length - 1];
             (async () => {
               localStorage.clear();
               sessionStorage.clear();
               for (const r of await navigator.serviceWorker.getRegistrations()) await r.unregister();
               for (const name of await caches.keys()) await caches.delete(name);
             })().then(() => done(true), (e) => done(String(e)));",
            vec![],
        )
        .await
        .ok();
    browser.delete_all_cookies().await.ok();
}

/// A headless Chromium through a chromedriver of its own, kept until the test
/// binary ends: a watcher then ends both (nothing drops a static).
#[expect(
    clippy::zombie_processes,
    reason = "chromedriver and its watcher outlive the test binary, which never waits for them"
)]
async fn start_browser(lang: &str) -> Client {
    assert!(
        Path::new(CHROMIUM).exists(),
        "{CHROMIUM} is missing: apt-get install -y chromium chromium-driver"
    );
    let port = TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port();
    // A process group of its own, Chromium's processes with it, for the watcher.
    let driver = Command::new(CHROMEDRIVER)
        .arg(format!("--port={port}"))
        .process_group(0)
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .unwrap_or_else(|e| {
            panic!("cannot start {CHROMEDRIVER} ({e}): apt-get install -y chromium-driver")
        });
    let profile = tempfile::tempdir().unwrap().keep();
    let watch = format!(
        "while kill -0 {run} 2>/dev/null; do sleep 0.2; done; kill -- -{group}; sleep 1; \
         kill -9 -- -{group} 2>/dev/null; rm -rf '{profile}'",
        run = std::process::id(),
        group = driver.id(),
        profile = profile.display(),
    );
    Command::new("sh")
        .args(["-c", &watch])
        .stdin(Stdio::null())
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    let capabilities = json!({
        "browserName": "chrome",
        "goog:chromeOptions": {
            "binary": CHROMIUM,
            "args": CHROMIUM_FLAGS.map(String::from).into_iter().chain([
                format!("--user-data-dir={}", profile.display()),
                format!("--window-size={},{}", WINDOW.0, WINDOW.1),
                format!("--lang={lang}"),
            ]).collect::<Vec<_>>(),
            "prefs": { "intl.accept_languages": lang },
        },
    });
    let capabilities = capabilities.as_object().unwrap().clone();
    let url = format!("http://127.0.0.1:{port}");
    // chromedriver takes a moment to listen.
    wait_for("chromedriver", async || {
        ClientBuilder::new(hyper_util::client::legacy::connect::HttpConnector::new())
            .capabilities(capabilities.clone())
            .connect(&url)
            .await
            .ok()
    })
    .await
}
