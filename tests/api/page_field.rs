//! The tablet in the field (issue 22): the pages open offline from what one online
//! visit kept, a reading typed offline waits across reloads and is stored once, a
//! new release replaces the kept files, the pages speak Chinese, and HTTPS is
//! served directly. Offline is the server stopped: what the page shows then comes
//! from its service worker alone.

use std::collections::BTreeMap;
use std::path::Path;
use std::process::Command;

use caisson_watch::domain::access::Role;
use caisson_watch::service::DEMO_SITE_ID;
use fantoccini::{Client, Locator};
use reqwest::StatusCode;
use serde_json::json;

use crate::helpers::TestApp;
use crate::helpers::browser::{
    assert_chosen_by_the_page, click, displayed, text, type_into, wait_for, wait_for_text,
    with_browser, with_browser_speaking,
};
use crate::helpers::demo::{prediction, readings, site_page_url, site_page_url_retrying};
use crate::helpers::processes::BIN;

type Catalog = BTreeMap<String, String>;

// --- Offline ---------------------------------------------------------------------

#[tokio::test]
async fn after_one_online_visit_the_site_list_the_site_page_and_the_report_open_offline_with_the_banner()
 {
    let app = TestApp::start_with_demo().await;
    let engineer = app.token(Role::Engineer).await;
    let depth = format!("{:.2} m", prediction(&app).await.state.depth_m);
    let page = site_page_url(&app, &engineer);
    let (list, report) = (
        app.url("/"),
        app.url(&format!("/sites/{DEMO_SITE_ID}/report")),
    );
    with_browser(|browser| async move {
        browser.goto(&page).await.unwrap();
        wait_for_text(&browser, "#current-depth", &depth).await;
        visited_online(&browser).await;
        assert!(!displayed(&browser, "#connection").await);
        browser.goto(&list).await.unwrap();
        wait_for_sites(&browser).await;
        browser.goto(&report).await.unwrap();
        wait_for_report(&browser).await;
        browser.back().await.unwrap();
        browser.back().await.unwrap();
        wait_for_text(&browser, "#current-depth", &depth).await;

        let _down = app.stop().await;
        browser.refresh().await.unwrap();
        wait_for_text(&browser, "#current-depth", &depth).await;
        let banner = wait_for("the offline banner", async || {
            let shown = text(&browser, "#offline-banner").await;
            shown.contains("data of").then_some(shown)
        })
        .await;
        assert!(banner.starts_with("Offline since "), "{banner}");
        assert!(
            displayed(&browser, "#connection").await,
            "the bar says offline"
        );
        wait_for("the three charts kept", async || {
            let svgs = browser.find_all(Locator::Css("#charts svg")).await.ok()?;
            (svgs.len() == 3).then_some(())
        })
        .await;
        assert_ne!(text(&browser, "#latest-readings").await, "");
        assert_ne!(text(&browser, "#predicted-depth").await, "");

        // The list and the report too: a shift never asked for online shows the
        // last report kept.
        browser.goto(&list).await.unwrap();
        wait_for_sites(&browser).await;
        assert!(displayed(&browser, "#offline-banner").await);
        let earlier = (chrono::Utc::now() - chrono::TimeDelta::hours(1)).to_rfc3339();
        let query: String = url::form_urlencoded::Serializer::new(String::new())
            .append_pair("shift", &earlier)
            .finish();
        browser.goto(&format!("{report}?{query}")).await.unwrap();
        wait_for_report(&browser).await;
        assert!(text(&browser, "#offline-banner").await.contains("data of"));
    })
    .await;
}

async fn wait_for_sites(browser: &Client) {
    wait_for("the site list", async || {
        let sites = browser.find_all(Locator::Css("#sites li")).await.ok()?;
        (!sites.is_empty()).then_some(())
    })
    .await;
}

/// The report drawn whole, charts and all (`data-ready`).
async fn wait_for_report(browser: &Client) {
    wait_for("the report", async || {
        browser
            .find(Locator::Css("body[data-ready=true] #next-depth"))
            .await
            .ok()
    })
    .await;
}

#[tokio::test]
async fn a_reading_typed_offline_is_kept_across_a_reload_and_stored_once_when_the_server_is_back() {
    let app = TestApp::start_with_demo().await;
    let engineer = app.token(Role::Engineer).await;
    let depth = format!("{:.2} m", prediction(&app).await.state.depth_m);
    let page = site_page_url_retrying(&app, &engineer);
    with_browser(|browser| async move {
        browser.goto(&page).await.unwrap();
        wait_for_text(&browser, "#current-depth", &depth).await;
        visited_online(&browser).await;

        let down = app.stop().await;
        browser.refresh().await.unwrap();
        wait_for_text(&browser, "#current-depth", &depth).await;
        type_into(&browser, "depth_m", "14.5").await;
        type_into(&browser, "level_ns_mm", "0").await;
        type_into(&browser, "level_ew_mm", "2").await;
        type_into(&browser, "note", "typed in a dead spot").await;
        click(&browser, "#reading-form button[type=submit]").await;
        wait_for_text(&browser, "#outbox-count", "Waiting to send: 1").await;
        browser.refresh().await.unwrap();
        wait_for_text(&browser, "#current-depth", &depth).await;
        wait_for_text(&browser, "#outbox-count", "Waiting to send: 1").await;

        let app = down.start_again().await;
        wait_for("the kept reading stored", async || {
            let stored = readings(&app).await;
            (!displayed(&browser, "#outbox-count").await
                && stored
                    .iter()
                    .any(|r| r.note.as_deref() == Some("typed in a dead spot")))
            .then_some(())
        })
        .await;
        // Nothing is sent twice: the page's outbox, which it retries every 200 ms
        // here, holds nothing more.
        let key = format!("caisson-watch.outbox.{DEMO_SITE_ID}");
        let kept = browser
            .execute(
                "return localStorage.getItem(arguments[0]);",
                vec![json!(key)],
            )
            .await
            .unwrap();
        assert_eq!(kept, json!("[]"), "left in the outbox");
        let stored: Vec<_> = readings(&app)
            .await
            .into_iter()
            .filter(|r| r.note.as_deref() == Some("typed in a dead spot"))
            .collect();
        assert_eq!(stored.len(), 1, "stored once");
        assert_eq!(stored[0].depth_m, 14.5);
        assert_chosen_by_the_page(stored[0].client_id.as_deref());
    })
    .await;
}

#[tokio::test]
async fn a_new_release_s_static_file_replaces_the_kept_one_at_the_next_online_visit() {
    let files = tempfile::tempdir().unwrap();
    copy_dir(
        Path::new(caisson_watch::config::DEFAULT_STATIC_DIR),
        files.path(),
    );
    let static_dir = files.path().to_path_buf();
    let app = TestApp::start_with(|c| {
        c.static_dir = static_dir;
        c.no_demo = false;
    })
    .await;
    let engineer = app.token(Role::Engineer).await;
    let page = site_page_url(&app, &engineer);
    let kept_files = async |browser: &Client| -> Vec<String> {
        let names = browser
            .execute("return caches.keys();", vec![])
            .await
            .unwrap();
        let names: Vec<String> = serde_json::from_value(names).unwrap();
        names
            .into_iter()
            .filter(|n| n.starts_with("caisson-watch-static-"))
            .collect()
    };
    with_browser(|browser| async move {
        browser.goto(&page).await.unwrap();
        wait_for_text(&browser, "#reading-title", "New reading").await;
        visited_online(&browser).await;
        let first = kept_files(&browser).await;
        assert_eq!(first.len(), 1, "{first:?}");

        // The next release: one word of the catalog changed, the server restarted.
        let down = app.stop().await;
        let en = files.path().join("i18n/en.json");
        let catalog = std::fs::read_to_string(&en).unwrap();
        let changed = catalog.replace("\"New reading\"", "\"New reading, release 2\"");
        assert_ne!(catalog, changed);
        std::fs::write(&en, changed).unwrap();
        let _app = down.start_again().await;

        browser.refresh().await.unwrap();
        wait_for_text(&browser, "#reading-title", "New reading, release 2").await;
        let now = wait_for("the old release's files dropped", async || {
            let kept = kept_files(&browser).await;
            (kept.len() == 1).then_some(kept)
        })
        .await;
        assert_ne!(now, first, "a new version");
    })
    .await;
}

#[tokio::test]
async fn the_service_worker_is_served_at_the_root_with_this_release_s_files_and_the_pages_link_the_manifest()
 {
    let app = TestApp::start().await;
    let worker = app
        .send(reqwest::Method::GET, "/sw.js", None, None, None)
        .await;
    assert_eq!(worker.status, StatusCode::OK);
    assert!(
        worker.headers["content-type"]
            .to_str()
            .unwrap()
            .starts_with("text/javascript")
    );
    assert_eq!(worker.headers["cache-control"], "no-cache");
    assert!(
        worker
            .body
            .contains(&format!("const VERSION = '{}-", env!("CARGO_PKG_VERSION")))
    );
    assert!(
        !worker.body.contains("__CAISSON_WATCH"),
        "every mark filled"
    );
    for file in [
        "/static/site.js",
        "/static/i18n/zh-CN.json",
        "/static/icons/icon-192.png",
    ] {
        assert!(worker.body.contains(&format!("\"{file}\"")), "{file} kept");
    }
    assert!(!worker.body.contains("\"/static/sw.js\""));

    let manifest = app
        .send(
            reqwest::Method::GET,
            "/static/manifest.webmanifest",
            None,
            None,
            None,
        )
        .await;
    assert_eq!(manifest.status, StatusCode::OK);
    let manifest: serde_json::Value = serde_json::from_str(&manifest.body).unwrap();
    assert_eq!(manifest["display"], "standalone");
    assert!(manifest["theme_color"].is_string());
    for icon in manifest["icons"].as_array().unwrap() {
        let src = icon["src"].as_str().unwrap();
        let reply = app.send(reqwest::Method::GET, src, None, None, None).await;
        assert_eq!(reply.status, StatusCode::OK, "{src}");
    }
    for page in ["/", "/sites/any", "/sites/any/report"] {
        let html = app.send(reqwest::Method::GET, page, None, None, None).await;
        assert!(
            html.body
                .contains(r#"<link rel="manifest" href="/static/manifest.webmanifest">"#),
            "{page}"
        );
    }
}

#[tokio::test]
async fn signing_out_after_a_confirmation_clears_the_token_the_kept_answers_and_the_unsent_readings()
 {
    let app = TestApp::start_with_demo().await;
    let engineer = app.token(Role::Engineer).await;
    let depth = format!("{:.2} m", prediction(&app).await.state.depth_m);
    let page = site_page_url(&app, &engineer);
    // `None` while the page reloads.
    let kept = async |browser: &Client| -> Option<serde_json::Value> {
        browser
            .execute(
                "const keys = Object.keys(localStorage).filter((k) => k !== 'caisson-watch.lang');
                 return caches.has('caisson-watch-api').then((api) => ({ keys, api }));",
                vec![],
            )
            .await
            .ok()
    };
    with_browser(|browser| async move {
        browser.goto(&page).await.unwrap();
        wait_for_text(&browser, "#current-depth", &depth).await;
        visited_online(&browser).await;
        let _down = app.stop().await;
        type_into(&browser, "depth_m", "14.5").await;
        type_into(&browser, "level_ns_mm", "0").await;
        type_into(&browser, "level_ew_mm", "0").await;
        click(&browser, "#reading-form button[type=submit]").await;
        wait_for_text(&browser, "#outbox-count", "Waiting to send: 1").await;
        let before = kept(&browser).await.unwrap();
        assert_eq!(before["api"], json!(true), "{before}");

        // Declined: nothing is lost.
        click(&browser, "#sign-out").await;
        let asked = browser.get_alert_text().await.unwrap();
        assert!(asked.contains("1 reading(s)"), "{asked}");
        browser.dismiss_alert().await.unwrap();
        assert_eq!(kept(&browser).await, Some(before));

        click(&browser, "#sign-out").await;
        browser.accept_alert().await.unwrap();
        wait_for("everything the tablet kept cleared", async || {
            let now = kept(&browser).await?;
            (now["keys"] == json!([]) && now["api"] == json!(false)).then_some(())
        })
        .await;
    })
    .await;
}

// --- Languages --------------------------------------------------------------------

#[tokio::test]
async fn every_key_of_the_english_catalog_is_in_the_chinese_one_and_the_other_way_round() {
    let app = TestApp::start().await;
    let en = catalog(&app, "en").await;
    let zh = catalog(&app, "zh-CN").await;
    let missing: Vec<&String> = en.keys().filter(|k| !zh.contains_key(*k)).collect();
    let extra: Vec<&String> = zh.keys().filter(|k| !en.contains_key(*k)).collect();
    assert!(missing.is_empty(), "zh-CN lacks {missing:?}");
    assert!(extra.is_empty(), "en lacks {extra:?}");
    // Every error code the page may meet is explained in both.
    for code in [
        "malformed_json",
        "invalid",
        "unauthorized",
        "forbidden",
        "too_many_requests",
        "not_found",
        "conflict",
        "client_id_reused",
        "payload_too_large",
        "internal",
        "service_unavailable",
        "offline",
    ] {
        let key = format!("error.{code}");
        assert!(en.contains_key(&key) && zh[&key] != en[&key], "{key}");
    }
}

#[tokio::test]
async fn the_site_page_and_the_report_in_a_chinese_browser_show_no_english_word_and_the_switch_to_english_is_remembered()
 {
    let app = TestApp::start_with_demo().await;
    let engineer = app.token(Role::Engineer).await;
    let en = catalog(&app, "en").await;
    let zh = catalog(&app, "zh-CN").await;
    let page = site_page_url(&app, &engineer);
    let report = app.url(&format!("/sites/{DEMO_SITE_ID}/report"));
    with_browser_speaking("zh-CN", |browser| async move {
        browser.goto(&page).await.unwrap();
        wait_for_text(&browser, "#reading-title", &zh["form.title"]).await;
        wait_for("the latest readings and the alert history", async || {
            let filled = !text(&browser, "#latest-readings").await.is_empty()
                && !text(&browser, "#alert-history").await.is_empty()
                && !text(&browser, "#advice-total").await.is_empty();
            filled.then_some(())
        })
        .await;
        let lang = browser
            .execute("return document.documentElement.lang;", vec![])
            .await
            .unwrap();
        assert_eq!(lang, json!("zh-CN"));
        let english = english_shown(&browser, &en).await;
        assert!(
            english.is_empty(),
            "English on the Chinese page: {english:?}"
        );
        browser.goto(&report).await.unwrap();
        wait_for_report(&browser).await;
        let english = english_shown(&browser, &en).await;
        assert!(
            english.is_empty(),
            "English in the Chinese report: {english:?}"
        );
        browser.back().await.unwrap();
        wait_for_text(&browser, "#reading-title", &zh["form.title"]).await;

        // The switch: English, kept across a reload.
        click(&browser, "#lang").await;
        browser
            .find(Locator::Css("#lang option[value='en']"))
            .await
            .unwrap()
            .click()
            .await
            .unwrap();
        wait_for_text(&browser, "#reading-title", "New reading").await;
        browser.refresh().await.unwrap();
        wait_for_text(&browser, "#reading-title", "New reading").await;
    })
    .await;
}

// --- The demo ---------------------------------------------------------------------

#[tokio::test]
async fn the_demo_site_is_back_analysed_so_its_prediction_has_a_band_from_the_first_start() {
    let app = TestApp::start_with_demo().await;
    let band = prediction(&app).await.band.expect("a band on the demo");
    assert!(band.p10_m <= band.p90_m, "{band:?}");
}

// --- HTTPS ------------------------------------------------------------------------

#[tokio::test]
async fn https_is_served_with_the_given_certificate_to_a_client_that_trusts_it() {
    let dir = tempfile::tempdir().unwrap();
    let made = rcgen::generate_simple_self_signed(vec!["localhost".to_string()]).unwrap();
    let cert_pem = made.cert.pem();
    let (cert, key) = (dir.path().join("cert.pem"), dir.path().join("key.pem"));
    std::fs::write(&cert, &cert_pem).unwrap();
    std::fs::write(&key, made.signing_key.serialize_pem()).unwrap();
    let app = TestApp::start_with(|c| {
        c.tls_cert = Some(cert);
        c.tls_key = Some(key);
    })
    .await;
    let url = format!("https://localhost:{}/api/v1/health", app.addr.port());
    let trusting = reqwest::Client::builder()
        .add_root_certificate(reqwest::Certificate::from_pem(cert_pem.as_bytes()).unwrap())
        .resolve("localhost", app.addr)
        .build()
        .unwrap();
    let reply = trusting.get(&url).send().await.unwrap();
    assert_eq!(reply.status(), StatusCode::OK);
    let page = trusting
        .get(format!("https://localhost:{}/", app.addr.port()))
        .send()
        .await
        .unwrap();
    assert!(page.text().await.unwrap().contains("/static/index.js"));

    let untrusting = reqwest::Client::builder()
        .resolve("localhost", app.addr)
        .build()
        .unwrap();
    let refused = untrusting
        .get(&url)
        .send()
        .await
        .expect_err("an unknown certificate is refused");
    assert!(
        refused.is_connect()
            && format!("{refused:?}").contains("InvalidCertificate(UnknownIssuer)"),
        "{refused:?}"
    );
    let plain = reqwest::get(format!("http://{}/api/v1/health", app.addr))
        .await
        .expect_err("no plain HTTP on the HTTPS port");
    // What comes back is a TLS alert, not HTTP, or nothing at all.
    let plain = format!("{plain:?}");
    assert!(
        plain.contains("Parse(Version)") || plain.contains("IncompleteMessage"),
        "{plain}"
    );
    // The server still answers after those.
    assert_eq!(
        trusting.get(&url).send().await.unwrap().status(),
        StatusCode::OK
    );
}

#[test]
fn a_certificate_without_its_key_or_a_file_that_is_not_pem_stops_the_start_naming_the_flag() {
    let dir = tempfile::tempdir().unwrap();
    let bad = dir.path().join("bad.pem");
    std::fs::write(&bad, "not a certificate").unwrap();
    let db = dir.path().join("db.sqlite");
    let start = |args: &[&str]| {
        let out = Command::new(BIN)
            .arg("serve")
            .args(["--addr", "127.0.0.1:0", "--db"])
            .arg(&db)
            .args(args)
            .env_remove("CAISSON_WATCH_TLS_CERT")
            .env_remove("CAISSON_WATCH_TLS_KEY")
            .output()
            .unwrap();
        assert!(!out.status.success(), "{args:?} started");
        String::from_utf8_lossy(&out.stderr).into_owned()
    };
    let bad = bad.to_str().unwrap();
    let alone = start(&["--tls-cert", bad]);
    assert!(alone.contains("--tls-key"), "{alone}");
    let key_alone = start(&["--tls-key", bad]);
    assert!(key_alone.contains("--tls-cert"), "{key_alone}");
    let not_pem = start(&["--tls-cert", bad, "--tls-key", bad]);
    assert!(
        not_pem.contains(&format!("--tls-cert {bad}")) && not_pem.contains("PEM"),
        "{not_pem}"
    );
    assert!(!db.exists(), "stopped before the database was opened");
}

#[tokio::test]
async fn a_chart_speaks_the_language_of_its_lang_or_else_of_the_accept_language() {
    let app = TestApp::start_with_demo().await;
    let viewer = app.token(Role::Viewer).await;
    let chart = format!("/api/v1/sites/{DEMO_SITE_ID}/charts/ks-time.svg");
    let zh = app.get(&viewer, &format!("{chart}?lang=zh-CN")).await;
    assert_eq!(zh.status, StatusCode::OK, "{}", zh.body);
    assert!(zh.body.contains("下沉系数 K_s–时间曲线"), "{}", zh.body);
    assert!(zh.body.contains("本班预测"), "the legend in Chinese");
    assert!(!zh.body.contains("against time") && !zh.body.contains("predicted shift"));
    let asked = reqwest::Client::new()
        .get(app.url(&chart))
        .bearer_auth(&viewer)
        .header("accept-language", "fr;q=0.9, zh-Hans;q=0.8, en;q=0.5")
        .send()
        .await
        .unwrap()
        .text()
        .await
        .unwrap();
    assert!(asked.contains("下沉系数"), "zh-Hans is the Chinese catalog");
    let plain = app.get(&viewer, &chart).await;
    assert!(plain.body.contains("Sinking coefficient K_s against time"));
    let unknown = app.get(&viewer, &format!("{chart}?lang=fr")).await;
    let error = unknown.error(StatusCode::UNPROCESSABLE_ENTITY);
    assert_eq!(error.field.as_deref(), Some("lang"), "{error:?}");
}

// --- Helpers ------------------------------------------------------------------------

/// Waits until the service worker controls the page and keeps its answers: what
/// "one online visit" means.
async fn visited_online(browser: &Client) {
    wait_for("the service worker to keep the page's answers", async || {
        let kept = browser
            .execute(
                "if (!navigator.serviceWorker.controller) return false;
                 return caches.open('caisson-watch-api').then((c) => c.keys())
                   .then((keys) => keys.filter((r) => /prediction|charts/.test(r.url)).length >= 4);",
                vec![],
            )
            .await
            .ok()?;
        (kept == json!(true)).then_some(())
    })
    .await;
}

/// The English catalog's words that the page shows, as text or as a label read
/// aloud (symbols such as `K_s` are no words), its charts' words included.
async fn english_shown(browser: &Client, en: &Catalog) -> Vec<String> {
    let shown = browser
        .execute(
            "const labels = [...document.querySelectorAll('[aria-label], [placeholder], [title]')]
               .flatMap((e) => ['aria-label', 'placeholder', 'title'].map((a) => e.getAttribute(a)));
             return [document.title, document.body.innerText, ...labels].filter(Boolean).join('\\n');",
            vec![],
        )
        .await
        .unwrap();
    let shown = shown.as_str().unwrap();
    en.values()
        .flat_map(|value| literal_parts(value))
        .filter(|part| shown.contains(part))
        .map(str::to_string)
        .collect()
}

async fn catalog(app: &TestApp, lang: &str) -> Catalog {
    let path = format!("/static/i18n/{lang}.json");
    let reply = app
        .send(reqwest::Method::GET, &path, None, None, None)
        .await;
    assert_eq!(reply.status, StatusCode::OK, "{path}");
    serde_json::from_str(&reply.body).unwrap()
}

/// The words of a catalog's text between its `{placeholders}` that a reader would
/// take for English: parts with a word of three letters or more.
fn literal_parts(text: &str) -> Vec<&str> {
    text.split(['{', '}'])
        .step_by(2)
        .map(str::trim)
        .filter(|part| {
            part.split(|c: char| !c.is_ascii_alphabetic())
                .any(|word| word.len() >= 3)
        })
        .collect()
}

fn copy_dir(from: &Path, to: &Path) {
    std::fs::create_dir_all(to).unwrap();
    for entry in std::fs::read_dir(from).unwrap() {
        let entry = entry.unwrap();
        let target = to.join(entry.file_name());
        if entry.file_type().unwrap().is_dir() {
            copy_dir(&entry.path(), &target);
        } else {
            std::fs::copy(entry.path(), target).unwrap();
        }
    }
}
