//! Real headless Chromium for the tests of the web page, driven through WebDriver:
//! the `fantoccini` crate talking to Debian's `chromedriver` (package
//! `chromium-driver`), rather than through CDP. Debian ships chromedriver built
//! from the same sources as its `chromium`, so the two always match, and WebDriver
//! is a W3C protocol that a small, long-kept crate speaks over plain HTTP, whereas
//! the CDP crates pin protocol versions that drift from the browser's.
//!
//! Without Chromium the tests that use it fail, never skip: CI installs it (`.ci/run`).

use std::future::Future;
use std::net::TcpListener;
use std::panic::AssertUnwindSafe;
use std::path::Path;
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use fantoccini::{Client, ClientBuilder, Locator};
use futures_util::FutureExt;
use serde_json::json;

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

/// One Chromium at a time: two at once on a two-core machine make the waits flaky.
static ONE_BROWSER: tokio::sync::Mutex<()> = tokio::sync::Mutex::const_new(());

/// Runs `test` against a fresh headless Chromium, which is closed afterwards even
/// when the test fails (its panic is passed on then).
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
    let browser = Browser::start(lang).await;
    let outcome = AssertUnwindSafe(test(browser.client.clone()))
        .catch_unwind()
        .await;
    browser.client.clone().close().await.ok();
    drop(browser);
    if let Err(panic) = outcome {
        std::panic::resume_unwind(panic);
    }
}

struct Browser {
    client: Client,
    driver: Child,
    _profile: tempfile::TempDir,
}

impl Browser {
    async fn start(lang: &str) -> Self {
        assert!(
            Path::new(CHROMIUM).exists(),
            "{CHROMIUM} is missing: apt-get install -y chromium chromium-driver"
        );
        let port = TcpListener::bind("127.0.0.1:0")
            .unwrap()
            .local_addr()
            .unwrap()
            .port();
        let driver = Command::new(CHROMEDRIVER)
            .arg(format!("--port={port}"))
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .spawn()
            .unwrap_or_else(|e| {
                panic!("cannot start {CHROMEDRIVER} ({e}): apt-get install -y chromium-driver")
            });
        let profile = tempfile::tempdir().unwrap();
        let capabilities = json!({
            "browserName": "chrome",
            "goog:chromeOptions": {
                "binary": CHROMIUM,
                // Without the networking flags Chromium hangs on a closed network,
                // reaching for Google's services.
                "args": [
                    "--headless", "--no-sandbox", "--disable-gpu", "--disable-quic",
                    "--no-first-run", "--disable-background-networking",
                    "--disable-component-update", "--disable-sync",
                    format!("--user-data-dir={}", profile.path().display()),
                    format!("--window-size={},{}", WINDOW.0, WINDOW.1),
                    format!("--lang={lang}"),
                ],
                "prefs": { "intl.accept_languages": lang },
            },
        });
        let capabilities = capabilities.as_object().unwrap().clone();
        let url = format!("http://127.0.0.1:{port}");
        // chromedriver takes a moment to listen.
        let client = wait_for("chromedriver", async || {
            ClientBuilder::new(hyper_util::client::legacy::connect::HttpConnector::new())
                .capabilities(capabilities.clone())
                .connect(&url)
                .await
                .ok()
        })
        .await;
        client.set_window_size(WINDOW.0, WINDOW.1).await.unwrap();
        Self {
            client,
            driver,
            _profile: profile,
        }
    }
}

impl Drop for Browser {
    fn drop(&mut self) {
        self.driver.kill().ok();
        self.driver.wait().ok();
    }
}
