//! A real OpenID provider on loopback (`oidc_provider.py`, on Authlib and joserfc):
//! discovery, keys it rotates, the code flow with PKCE, and ID tokens for
//! another audience when told.

use std::io::{BufRead, BufReader};
use std::process::{Child, Command, Stdio};

use caisson_watch::config::Config;
use serde_json::json;

use super::python::python_with;

pub const CLIENT_ID: &str = "caisson-watch-test";
const CLIENT_SECRET: &str = "provider-test-secret";
pub const PROVIDER_NAME: &str = "Test provider";

pub struct Provider {
    child: Child,
    pub issuer: String,
    client: reqwest::Client,
}

impl Provider {
    pub fn start() -> Self {
        let script = concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/tests/api/helpers/oidc_provider.py"
        );
        let mut child = Command::new(python_with("authlib", "authlib"))
            .args([script, CLIENT_ID, CLIENT_SECRET])
            .stdout(Stdio::piped())
            .spawn()
            .expect("the provider starts");
        let mut port = String::new();
        BufReader::new(child.stdout.take().unwrap())
            .read_line(&mut port)
            .unwrap();
        assert!(!port.trim().is_empty(), "the provider printed no port");
        Self {
            child,
            issuer: format!("http://127.0.0.1:{}", port.trim()),
            client: reqwest::Client::new(),
        }
    }

    /// Our service signs on with this provider: `configure` of `TestApp::start_with`.
    pub fn configure(&self, config: &mut Config) {
        configure_issuer(config, &self.issuer);
    }

    async fn admin(&self, what: &str, body: serde_json::Value) {
        let res = self
            .client
            .post(format!("{}/admin/{what}", self.issuer))
            .json(&body)
            .send()
            .await
            .unwrap();
        assert!(res.status().is_success(), "{what}: {}", res.status());
    }

    /// Registers our callback (known once our service listens).
    pub async fn register_redirect(&self, uri: &str) {
        self.admin("redirect", json!({ "redirect_uri": uri })).await;
    }

    /// A new signing key; the old one is gone from the JWKS.
    pub async fn rotate_key(&self) {
        self.admin("rotate", json!({})).await;
    }

    /// The `aud` of the next ID tokens (`None`: our client's id).
    pub async fn set_audience(&self, audience: Option<&str>) {
        self.admin("audience", json!({ "audience": audience }))
            .await;
    }
}

/// Sign-on with the provider at `issuer` (which may be down).
pub fn configure_issuer(config: &mut Config, issuer: &str) {
    config.oidc.issuer = Some(issuer.into());
    config.oidc.client_id = Some(CLIENT_ID.into());
    config.oidc.client_secret = Some(CLIENT_SECRET.into());
    config.oidc.provider_name = Some(PROVIDER_NAME.into());
}

impl Drop for Provider {
    fn drop(&mut self) {
        self.child.kill().ok();
        self.child.wait().ok();
    }
}
