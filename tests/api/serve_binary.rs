//! The binary started as `cargo run --release` starts it: no command, defaults,
//! in a fresh directory. It seeds the demo (not under `--no-demo`), prints the login
//! URL, and stops on SIGTERM.

use std::io::{BufRead, BufReader};
use std::process::{Child, Command, Stdio};

use serde_json::Value;

use crate::helpers::processes::{self, BIN, NO_DEMO};

#[test]
fn serve_is_the_default_on_127_0_0_1_8080_with_a_local_database_file() {
    let out = Command::new(BIN)
        .args(["serve", "--help"])
        .output()
        .unwrap();
    let help = String::from_utf8(out.stdout).unwrap();
    for expected in [
        "[default: 127.0.0.1:8080]",
        "[env: CAISSON_WATCH_ADDR=",
        "[default: caisson-watch.db]",
        "[env: CAISSON_WATCH_DB=",
        "CAISSON_WATCH_ADMIN_TOKEN",
        "[env: CAISSON_WATCH_NO_DEMO=",
    ] {
        assert!(help.contains(expected), "{expected} in\n{help}");
    }
    let out = Command::new(BIN).arg("--help").output().unwrap();
    let help = String::from_utf8(out.stdout).unwrap();
    assert!(
        help.contains("--addr"),
        "the top level takes serve's options:\n{help}"
    );
}

#[tokio::test]
async fn the_binary_without_a_command_serves_the_demo_and_prints_the_login_url() {
    let dir = tempfile::tempdir().unwrap();
    // Port 0 instead of 8080, so the test never collides with a running service.
    let mut child = Command::new(BIN)
        .current_dir(dir.path())
        .env("CAISSON_WATCH_ADDR", "127.0.0.1:0")
        .env_remove("CAISSON_WATCH_DB")
        .env_remove("CAISSON_WATCH_ADMIN_TOKEN")
        .env_remove("CAISSON_WATCH_NO_DEMO")
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let (said, base, token, password) = login_of(&mut child);
    assert!(
        said.starts_with("caisson-watch: demo site seeded;"),
        "{said}"
    );
    assert!(base.starts_with("http://127.0.0.1:"), "{base}");
    assert!(dir.path().join("caisson-watch.db").exists());

    let client = reqwest::Client::new();
    let get = |path: &str| {
        client
            .get(format!("{base}{path}"))
            .bearer_auth(&token)
            .send()
    };
    let health = get("/api/v1/health").await.unwrap();
    assert_eq!(health.status(), 200);
    // The admin user's password, shown once, signs in (hashed at the real cost).
    let signed_in = client
        .post(format!("{base}/api/v1/session"))
        .json(&serde_json::json!({"name": "admin", "password": password}))
        .send()
        .await
        .unwrap();
    assert_eq!(signed_in.status(), 204);
    let sites: Value = get("/api/v1/sites").await.unwrap().json().await.unwrap();
    assert_eq!(sites[0]["id"], "sb-pump-station");
    let prediction = get("/api/v1/sites/sb-pump-station/prediction")
        .await
        .unwrap();
    assert_eq!(prediction.status(), 200);

    let term = Command::new("kill")
        .args(["-TERM", &child.id().to_string()])
        .status()
        .unwrap();
    assert!(term.success());
    let status = child.wait().unwrap();
    assert!(status.success(), "a graceful stop exits 0: {status}");
    let mut logs = String::new();
    std::io::Read::read_to_string(&mut child.stderr.take().unwrap(), &mut logs).unwrap();
    assert!(logs.contains("stopped"), "{logs}");
}

/// The first line `serve` prints on a first start, and the base URL and token of
/// the login URL in it; and the admin user's password, from the line after.
fn login_of(child: &mut Child) -> (String, String, String, String) {
    let (mut line, mut user_line) = (String::new(), String::new());
    let mut out = BufReader::new(child.stdout.as_mut().unwrap());
    out.read_line(&mut line).unwrap();
    out.read_line(&mut user_line).unwrap();
    let password = user_line
        .split_once(", password ")
        .and_then(|(_, rest)| rest.split_whitespace().next())
        .unwrap_or_else(|| panic!("no admin password in {user_line:?}"));
    let url = line
        .split_whitespace()
        .find(|w| w.starts_with("http://"))
        .unwrap_or_else(|| panic!("no login URL in {line:?}"));
    let (base, token) = url.split_once("/#token=").unwrap();
    (
        line.clone(),
        base.to_string(),
        token.to_string(),
        password.to_string(),
    )
}

#[tokio::test]
async fn under_no_demo_the_first_start_makes_the_admin_token_and_no_site() {
    let dir = tempfile::tempdir().unwrap();
    let mut child = Command::new(BIN)
        .args(["serve", "--no-demo", "--addr", "127.0.0.1:0", "--db"])
        .arg(dir.path().join("caisson-watch.db"))
        .env_remove("CAISSON_WATCH_ADMIN_TOKEN")
        .stdout(Stdio::piped())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    let (said, base, token, _) = login_of(&mut child);
    assert!(said.starts_with("caisson-watch: first start;"), "{said}");
    let client = reqwest::Client::new();
    let sites: Vec<Value> = processes::get(&client, format!("{base}/api/v1/sites"), &token).await;
    assert_eq!(sites.len(), 0);
    child.kill().unwrap();
    child.wait().unwrap();
}

/// The debug log of a server with the admin token `admin`, after a GET of
/// `path_and_query` with it.
async fn debug_log_of_a_get(admin: &'static str, path_and_query: String) -> String {
    use crate::helpers::binary::Server;
    let dir = tempfile::tempdir().unwrap();
    let db = dir.path().join("t.db");
    let server = tokio::task::spawn_blocking(move || {
        Server::start_with(
            std::path::Path::new(BIN),
            &db,
            "127.0.0.1:0",
            admin,
            &[("RUST_LOG", "debug"), NO_DEMO],
        )
    })
    .await
    .unwrap();
    let answer = reqwest::Client::new()
        .get(server.url(&path_and_query))
        .bearer_auth(admin)
        .send()
        .await
        .unwrap();
    assert_eq!(answer.status(), 200);
    // The request's lines are written as it is answered.
    tokio::time::sleep(std::time::Duration::from_millis(200)).await;
    server.log_text()
}

#[tokio::test]
async fn a_token_sent_in_a_query_string_is_masked_in_the_debug_log() {
    let admin = "cw_admin_secret-never-logged";
    let logs = debug_log_of_a_get(admin, format!("/api/v1/sites?token={admin}&limit=1")).await;
    assert!(logs.contains("token=***"), "the request is logged: {logs}");
    assert!(!logs.contains("secret-never-logged"), "{logs}");
}

#[tokio::test]
async fn bearer_and_auth_in_a_query_string_and_the_admin_token_under_any_name_are_masked_in_the_debug_log()
 {
    // Not `cw_`-shaped: CAISSON_WATCH_ADMIN_TOKEN may be anything.
    let admin = "plain-admin-never-logged";
    let logs = debug_log_of_a_get(
        admin,
        format!("/api/v1/sites?bearer=b-never-logged&auth=a-never-logged&q={admin}&limit=1"),
    )
    .await;
    assert!(
        logs.contains("bearer=***&auth=***&q=***&limit=1"),
        "the request is logged: {logs}"
    );
    assert!(!logs.contains("never-logged"), "{logs}");
}
