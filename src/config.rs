//! How `caisson-watch serve` is configured: flags, each with an environment variable.

use std::path::PathBuf;
use std::time::Duration;

use ipnet::IpNet;
use openidconnect::{IssuerUrl, RedirectUrl};
use tokio_rustls::TlsAcceptor;
use tokio_rustls::rustls::ClientConfig;

use crate::domain::people::PasswordCost;
use crate::domain::secret::{SealError, SealKey};
use crate::domain::webhook::WebhookPolicy;
use crate::http::{Limits, tls};
use crate::service::{MqttFeed, OidcSettings};
use crate::worker::schedule::DEFAULT_RETRY_S;

pub const DEFAULT_ADDR: &str = "127.0.0.1:8080";
pub const DEFAULT_DB: &str = "caisson-watch.db";
const DEFAULT_BODY_LIMIT_BYTES: usize = 1 << 20;
/// A year of 10-minute readings of 16 chambers is about 10 MB of CSV.
const DEFAULT_IMPORT_LIMIT_BYTES: usize = 64 << 20;
const DEFAULT_REQUEST_TIMEOUT_S: f64 = 30.0;
const DEFAULT_HEADER_TIMEOUT_S: f64 = 10.0;
const DEFAULT_MAX_CONNECTIONS: usize = 4096;
pub const DEFAULT_DB_TIMEOUT_S: f64 = 5.0;
const DEFAULT_SHUTDOWN_TIMEOUT_S: f64 = 10.0;
/// What a write's answer may take past its deadline (the service's commit grace
/// and a margin) within the request timeout.
const WRITE_MARGIN_S: f64 = 3.0;
/// The page's files where this crate was built; an installed binary (the Docker
/// image) points `--static-dir` at its own copy.
pub const DEFAULT_STATIC_DIR: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/static");
const DEFAULT_WEBHOOK_TIMEOUT_S: f64 = 10.0;
const DEFAULT_STALE_CHECK_S: f64 = 60.0;

#[derive(Debug, Clone, clap::Args)]
pub struct Config {
    /// Address to listen on (port 0 picks a free one).
    #[arg(long, env = "CAISSON_WATCH_ADDR", default_value = DEFAULT_ADDR)]
    pub addr: String,
    /// SQLite file (created and migrated when absent), a `sqlite:` URL, or a
    /// PostgreSQL database as `postgres://user:password@host/name` (migrated at start).
    #[arg(long, env = "CAISSON_WATCH_DB", default_value = DEFAULT_DB)]
    pub db: String,
    /// A token accepted as admin besides the stored ones, for automation.
    #[arg(long, env = "CAISSON_WATCH_ADMIN_TOKEN", hide_env_values = true)]
    pub admin_token: Option<String>,
    /// On the first start on an empty database, make only the admin token, not
    /// the demo site.
    #[arg(long, env = "CAISSON_WATCH_NO_DEMO")]
    pub no_demo: bool,
    /// Largest request body accepted (bytes).
    #[arg(long, env = "CAISSON_WATCH_BODY_LIMIT_BYTES", default_value_t = DEFAULT_BODY_LIMIT_BYTES)]
    pub body_limit_bytes: usize,
    /// Largest CSV import accepted (bytes), read as it arrives; other bodies keep
    /// `--body-limit-bytes`.
    #[arg(long, env = "CAISSON_WATCH_IMPORT_LIMIT_BYTES", default_value_t = DEFAULT_IMPORT_LIMIT_BYTES)]
    pub import_limit_bytes: usize,
    /// A request still unanswered after this many seconds gets a 503.
    #[arg(long, env = "CAISSON_WATCH_REQUEST_TIMEOUT_S", value_parser = positive_seconds,
          default_value_t = DEFAULT_REQUEST_TIMEOUT_S)]
    pub request_timeout_s: f64,
    /// A client that has not sent its request headers within this many seconds is dropped.
    #[arg(long, env = "CAISSON_WATCH_HEADER_TIMEOUT_S", value_parser = positive_seconds,
          default_value_t = DEFAULT_HEADER_TIMEOUT_S)]
    pub header_timeout_s: f64,
    /// How long a request waits for a database connection (PostgreSQL) before it
    /// is answered 503 `database_unavailable`; also the start's wait for the database.
    #[arg(long, env = "CAISSON_WATCH_DB_TIMEOUT_S", value_parser = positive_seconds,
          default_value_t = DEFAULT_DB_TIMEOUT_S)]
    pub db_timeout_s: f64,
    /// A write of a site (a reading, a void, a config, a plan) not committed within
    /// this many seconds is rolled back and answered 503; at most (and by default)
    /// the request timeout less 3 s, so it is answered before the request times out.
    #[arg(long, env = "CAISSON_WATCH_WRITE_TIMEOUT_S", value_parser = positive_seconds)]
    pub write_timeout_s: Option<f64>,
    /// After SIGTERM, how long requests in flight may take to finish before their
    /// connections are dropped.
    #[arg(long, env = "CAISSON_WATCH_SHUTDOWN_TIMEOUT_S", value_parser = positive_seconds,
          default_value_t = DEFAULT_SHUTDOWN_TIMEOUT_S)]
    pub shutdown_timeout_s: f64,
    /// Connections served at once; more wait to be accepted.
    #[arg(long, env = "CAISSON_WATCH_MAX_CONNECTIONS", default_value_t = DEFAULT_MAX_CONNECTIONS)]
    pub max_connections: usize,
    /// Runs of the model at once (predictions, back-analyses, simulations); more
    /// wait in turn. Default: one per core.
    #[arg(long, env = "CAISSON_WATCH_MODEL_RUNS")]
    pub model_runs: Option<usize>,
    /// Log lines as human-readable text or as JSON objects.
    #[arg(long, env = "CAISSON_WATCH_LOG_FORMAT", value_enum, default_value_t = LogFormat::Text)]
    pub log_format: LogFormat,
    /// Folder of the web page's files (HTML, CSS, JS).
    #[arg(long, env = "CAISSON_WATCH_STATIC_DIR", default_value = DEFAULT_STATIC_DIR)]
    pub static_dir: PathBuf,
    /// A proxy (an address or a CIDR range; repeat, or separate with commas) whose
    /// `X-Forwarded-For` names the client for the failed-authentication limit.
    /// From anyone else the header is ignored.
    #[arg(long = "trusted-proxy", env = "CAISSON_WATCH_TRUSTED_PROXY", value_delimiter = ',',
          value_parser = address_or_range)]
    pub trusted_proxies: Vec<IpNet>,
    /// PEM certificate chain to serve HTTPS with (with `--tls-key`; without both,
    /// plain HTTP).
    #[arg(
        long,
        env = "CAISSON_WATCH_TLS_CERT",
        value_name = "FILE",
        requires = "tls_key"
    )]
    pub tls_cert: Option<PathBuf>,
    /// PEM private key of `--tls-cert`.
    #[arg(
        long,
        env = "CAISSON_WATCH_TLS_KEY",
        value_name = "FILE",
        requires = "tls_cert"
    )]
    pub tls_key: Option<PathBuf>,
    /// A folder whose `{site}/` folders take files of readings (`*.csv` in the
    /// import's format, `*.dat` Campbell TOA5), imported once complete.
    #[arg(long, env = "CAISSON_WATCH_DROP_DIR", value_name = "DIR")]
    pub drop_dir: Option<PathBuf>,
    /// Hash passwords with a cheap argon2id setting (1 MiB, one pass) instead of
    /// the crate's defaults: for tests only, never for a service people use.
    #[arg(long, env = "CAISSON_WATCH_LOW_PASSWORD_COST")]
    pub low_password_cost: bool,
    #[command(flatten)]
    pub mqtt: MqttSettings,
    #[command(flatten)]
    pub alerts: AlertSettings,
    #[command(flatten)]
    pub oidc: OidcArgs,
}

/// The environment variable of the sign-on client's secret: never a flag, which
/// `ps` would show.
pub const OIDC_CLIENT_SECRET_ENV: &str = "CAISSON_WATCH_OIDC_CLIENT_SECRET";

/// Single sign-on with OpenID Connect (API.md, "People"); none without `--oidc-issuer`.
#[derive(Debug, Clone, Default, clap::Args)]
pub struct OidcArgs {
    /// The OpenID provider's issuer URL, whose `/.well-known/openid-configuration`
    /// is read at the start (and again until it answers).
    #[arg(
        id = "oidc_issuer",
        long = "oidc-issuer",
        env = "CAISSON_WATCH_OIDC_ISSUER",
        value_name = "URL",
        requires = "oidc_client_id"
    )]
    pub issuer: Option<String>,
    /// Our client id at the provider; ID tokens for any other audience are refused.
    /// Its secret, if it has one, is in CAISSON_WATCH_OIDC_CLIENT_SECRET.
    #[arg(
        id = "oidc_client_id",
        long = "oidc-client-id",
        env = "CAISSON_WATCH_OIDC_CLIENT_ID",
        value_name = "ID",
        requires = "oidc_issuer"
    )]
    pub client_id: Option<String>,
    /// Where the provider sends the browser back, as registered there. Default:
    /// `{--public-url}/login/oidc/callback`, else that path on the request's host.
    #[arg(
        id = "oidc_redirect_url",
        long = "oidc-redirect-url",
        env = "CAISSON_WATCH_OIDC_REDIRECT_URL",
        value_name = "URL"
    )]
    pub redirect_url: Option<String>,
    /// A domain (repeat, or separate with commas) whose people, by an address the
    /// provider has verified, are made users with no role on their first sign-on.
    /// Without one, only users an admin gave an `oidc_subject` sign on.
    #[arg(
        id = "oidc_email_domains",
        long = "oidc-email-domain",
        env = "CAISSON_WATCH_OIDC_EMAIL_DOMAIN",
        value_delimiter = ',',
        value_name = "DOMAIN"
    )]
    pub email_domains: Vec<String>,
    /// The provider's name on the page's "Sign in with …" button (default: the
    /// issuer's host).
    #[arg(
        id = "oidc_provider_name",
        long = "oidc-provider-name",
        env = "CAISSON_WATCH_OIDC_PROVIDER_NAME",
        value_name = "NAME"
    )]
    pub provider_name: Option<String>,
    /// An ID token claim that gives a user made on first sign-on their roles: a
    /// role on every site (`"engineer"`) or an object of site id (or `"*"`) to
    /// role. With it, the provider giving a newcomer a role is enough to make them.
    #[arg(
        id = "oidc_roles_claim",
        long = "oidc-roles-claim",
        env = "CAISSON_WATCH_OIDC_ROLES_CLAIM",
        value_name = "CLAIM"
    )]
    pub roles_claim: Option<String>,
    /// The client's secret: `OIDC_CLIENT_SECRET_ENV` when this is `None` (never a
    /// flag; a test sets it here).
    #[arg(skip)]
    pub client_secret: Option<String>,
}

impl OidcArgs {
    /// The client's secret, if it has one.
    pub fn client_secret(&self) -> Option<String> {
        self.client_secret
            .clone()
            .or_else(|| std::env::var(OIDC_CLIENT_SECRET_ENV).ok())
            .filter(|s| !s.is_empty())
    }

    /// The sign-on settings, `None` without `--oidc-issuer`; a URL that will not
    /// do is an error naming its flag.
    pub fn settings(&self, public_url: Option<&str>) -> anyhow::Result<Option<OidcSettings>> {
        let (Some(issuer), Some(client_id)) = (&self.issuer, &self.client_id) else {
            return Ok(None);
        };
        let issuer = IssuerUrl::new(issuer.clone())
            .map_err(|e| anyhow::anyhow!("--oidc-issuer {issuer:?}: {e}"))?;
        let redirect = match (&self.redirect_url, public_url) {
            (Some(url), _) => Some(url.clone()),
            (None, Some(public)) => Some(format!(
                "{}{}",
                public.trim_end_matches('/'),
                crate::http::OIDC_CALLBACK
            )),
            (None, None) => None,
        };
        let redirect_url = redirect
            .map(|url| {
                RedirectUrl::new(url.clone())
                    .map_err(|e| anyhow::anyhow!("--oidc-redirect-url {url:?}: {e}"))
            })
            .transpose()?;
        let provider_name = self
            .provider_name
            .clone()
            .or_else(|| issuer.url().host_str().map(str::to_string))
            .unwrap_or_else(|| issuer.to_string());
        Ok(Some(OidcSettings {
            issuer,
            client_id: client_id.clone(),
            client_secret: self.client_secret(),
            redirect_url,
            email_domains: self
                .email_domains
                .iter()
                .map(|d| d.trim().trim_start_matches('@').to_string())
                .filter(|d| !d.is_empty())
                .collect(),
            provider_name,
            roles_claim: self.roles_claim.clone().filter(|c| !c.is_empty()),
        }))
    }
}

/// The MQTT feed (API.md, "Feeds"); none without `--mqtt-url`.
#[derive(Debug, Clone, Default, clap::Args)]
pub struct MqttSettings {
    /// The broker: `mqtt://[user:password@]host[:port]` (1883), or `mqtts://…`
    /// (8883) for TLS.
    #[arg(
        long = "mqtt-url",
        env = "CAISSON_WATCH_MQTT_URL",
        value_name = "URL",
        hide_env_values = true
    )]
    pub url: Option<url::Url>,
    /// PEM certificates of the CA that signed the broker's (`mqtts://`); the
    /// system's roots without it.
    #[arg(long = "mqtt-ca", env = "CAISSON_WATCH_MQTT_CA", value_name = "FILE")]
    pub ca: Option<PathBuf>,
    /// Topics are `{prefix}/{site}/readings`.
    #[arg(
        long = "mqtt-prefix",
        env = "CAISSON_WATCH_MQTT_PREFIX",
        default_value = "caisson"
    )]
    pub prefix: String,
    /// The persistent session's client id: one per process.
    #[arg(
        long = "mqtt-client-id",
        env = "CAISSON_WATCH_MQTT_CLIENT_ID",
        default_value = "caisson-watch"
    )]
    pub client_id: String,
    /// Processes serving one PostgreSQL database share the subscription under
    /// this group (`$share/GROUP/…`), so that each message is stored once.
    #[arg(
        long = "mqtt-share",
        env = "CAISSON_WATCH_MQTT_SHARE",
        value_name = "GROUP"
    )]
    pub share: Option<String>,
}

impl MqttSettings {
    /// The feed `--mqtt-url` names, `None` without it; a URL or CA file that
    /// will not do is an error naming its flag.
    pub fn feed(&self, max_bytes: usize) -> anyhow::Result<Option<MqttFeed>> {
        let Some(url) = &self.url else {
            return Ok(None);
        };
        let (tls, default_port) = match url.scheme() {
            "mqtt" => (false, 1883),
            "mqtts" => (true, 8883),
            other => anyhow::bail!("--mqtt-url: {other}:// is neither mqtt:// nor mqtts://"),
        };
        let host = url
            .host_str()
            .filter(|h| !h.is_empty())
            .ok_or_else(|| anyhow::anyhow!("--mqtt-url names no host"))?;
        let decoded = |text: &str| {
            percent_encoding::percent_decode_str(text)
                .decode_utf8()
                .map(|t| t.into_owned())
                .map_err(|_| anyhow::anyhow!("--mqtt-url: its user or password is not UTF-8"))
        };
        let credentials = match (url.username(), url.password()) {
            ("", None) => None,
            (user, password) => Some((decoded(user)?, decoded(password.unwrap_or(""))?)),
        };
        if !tls && self.ca.is_some() {
            anyhow::bail!("--mqtt-ca needs an mqtts:// --mqtt-url");
        }
        if self.prefix.is_empty() || self.prefix.contains(['+', '#']) {
            anyhow::bail!(
                "--mqtt-prefix {:?}: a topic prefix without + or #",
                self.prefix
            );
        }
        Ok(Some(MqttFeed {
            host: host.trim_matches(['[', ']']).to_string(),
            port: url.port().unwrap_or(default_port),
            tls: if tls {
                Some(mqtt_tls(self.ca.as_deref())?)
            } else {
                None
            },
            credentials,
            prefix: self.prefix.clone(),
            client_id: self.client_id.clone(),
            share: self.share.clone(),
            max_bytes,
        }))
    }
}

/// How alert webhooks are delivered and how often silence is checked.
#[derive(Debug, Clone, clap::Args)]
pub struct AlertSettings {
    /// Seconds to wait before each retry of a failed webhook delivery, comma-separated;
    /// each is jittered by ±20 %, and the delivery has failed after the last retry.
    #[arg(long = "webhook-retry-s", env = "CAISSON_WATCH_WEBHOOK_RETRY_S",
          value_delimiter = ',', value_parser = positive_seconds,
          default_values_t = DEFAULT_RETRY_S)]
    pub webhook_retry_s: Vec<f64>,
    /// A webhook receiver that has not answered within this many seconds has failed that try.
    #[arg(long, env = "CAISSON_WATCH_WEBHOOK_TIMEOUT_S", value_parser = positive_seconds,
          default_value_t = DEFAULT_WEBHOOK_TIMEOUT_S)]
    pub webhook_timeout_s: f64,
    /// Deliver alerts to loopback, private, link-local and other non-public
    /// addresses too: for receivers on the site's own network, and tests.
    #[arg(long, env = "CAISSON_WATCH_WEBHOOK_ALLOW_PRIVATE")]
    pub webhook_allow_private: bool,
    /// Key that webhook secrets are stored encrypted under: the base64 of 32 bytes
    /// (`openssl rand -base64 32`). Without it they are stored as given.
    #[arg(long, env = "CAISSON_WATCH_SECRET_KEY", hide_env_values = true)]
    pub secret_key: Option<String>,
    /// How often (s) every site is checked for a latest reading older than its
    /// `alerts.stale_after_h`.
    #[arg(long, env = "CAISSON_WATCH_STALE_CHECK_S", value_parser = positive_seconds,
          default_value_t = DEFAULT_STALE_CHECK_S)]
    pub stale_check_s: f64,
    /// The service's address as users reach it (`https://watch.example.com`), for
    /// the links in alert messages.
    #[arg(long, env = "CAISSON_WATCH_PUBLIC_URL")]
    pub public_url: Option<String>,
    /// The SMTP server alert email goes through: `smtp://[user:pass@]host[:port]`
    /// (STARTTLS when offered) or `smtps://…` (TLS).
    #[arg(
        long,
        env = "CAISSON_WATCH_SMTP_URL",
        requires = "smtp_from",
        hide_env_values = true
    )]
    pub smtp_url: Option<String>,
    /// The address alert email is from.
    #[arg(long, env = "CAISSON_WATCH_SMTP_FROM")]
    pub smtp_from: Option<String>,
}

impl Default for AlertSettings {
    fn default() -> Self {
        Self {
            webhook_retry_s: DEFAULT_RETRY_S.to_vec(),
            webhook_timeout_s: DEFAULT_WEBHOOK_TIMEOUT_S,
            webhook_allow_private: false,
            secret_key: None,
            stale_check_s: DEFAULT_STALE_CHECK_S,
            public_url: None,
            smtp_url: None,
            smtp_from: None,
        }
    }
}

impl AlertSettings {
    pub fn webhook_timeout(&self) -> Duration {
        Duration::from_secs_f64(self.webhook_timeout_s)
    }

    pub fn stale_check(&self) -> Duration {
        Duration::from_secs_f64(self.stale_check_s)
    }

    /// Where alerts may go and how secrets are kept; a bad key is refused at start.
    pub fn webhook_policy(&self) -> Result<WebhookPolicy, SealError> {
        Ok(WebhookPolicy {
            allow_private: self.webhook_allow_private,
            seal_key: self
                .secret_key
                .as_deref()
                .filter(|k| !k.is_empty())
                .map(SealKey::from_base64)
                .transpose()?,
        })
    }
}

/// The TLS of `mqtts://`: the broker's certificate signed by the CA in `ca`,
/// or one the system trusts.
fn mqtt_tls(ca: Option<&std::path::Path>) -> anyhow::Result<std::sync::Arc<ClientConfig>> {
    use tokio_rustls::rustls::pki_types::CertificateDer;
    use tokio_rustls::rustls::pki_types::pem::PemObject;
    use tokio_rustls::rustls::{RootCertStore, crypto};
    let builder = ClientConfig::builder_with_provider(std::sync::Arc::new(
        crypto::aws_lc_rs::default_provider(),
    ))
    .with_safe_default_protocol_versions()?;
    let config = match ca {
        Some(ca) => {
            let mut roots = RootCertStore::empty();
            let certs = CertificateDer::pem_file_iter(ca)
                .and_then(Iterator::collect::<Result<Vec<_>, _>>)
                .map_err(|e| anyhow::anyhow!("--mqtt-ca {}: {e}", ca.display()))?;
            let (added, _) = roots.add_parsable_certificates(certs);
            if added == 0 {
                anyhow::bail!("--mqtt-ca {}: no certificate in it", ca.display());
            }
            builder.with_root_certificates(roots).with_no_client_auth()
        }
        None => {
            use rustls_platform_verifier::BuilderVerifierExt;
            builder.with_platform_verifier()?.with_no_client_auth()
        }
    };
    Ok(std::sync::Arc::new(config))
}

/// Seconds that a `Duration` can hold and a timer can wait.
fn positive_seconds(text: &str) -> Result<f64, String> {
    match text.trim().parse::<f64>() {
        Ok(s) if s > 0.0 && s < 1e9 => Ok(s),
        _ => Err(format!("{text:?} is not a positive number of seconds")),
    }
}

/// `10.0.0.0/8`, or one address as its own range.
fn address_or_range(text: &str) -> Result<IpNet, String> {
    let text = text.trim();
    text.parse::<IpNet>()
        .or_else(|_| text.parse::<std::net::IpAddr>().map(IpNet::from))
        .map_err(|_| format!("{text:?} is neither an address nor a CIDR range"))
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum LogFormat {
    Text,
    Json,
}

impl Config {
    /// The defaults of every flag, with the database at `db`.
    pub fn with_db(db: impl Into<String>) -> Self {
        Self {
            addr: DEFAULT_ADDR.into(),
            db: db.into(),
            admin_token: None,
            no_demo: false,
            body_limit_bytes: DEFAULT_BODY_LIMIT_BYTES,
            import_limit_bytes: DEFAULT_IMPORT_LIMIT_BYTES,
            request_timeout_s: DEFAULT_REQUEST_TIMEOUT_S,
            header_timeout_s: DEFAULT_HEADER_TIMEOUT_S,
            max_connections: DEFAULT_MAX_CONNECTIONS,
            db_timeout_s: DEFAULT_DB_TIMEOUT_S,
            write_timeout_s: None,
            shutdown_timeout_s: DEFAULT_SHUTDOWN_TIMEOUT_S,
            model_runs: None,
            log_format: LogFormat::Text,
            static_dir: DEFAULT_STATIC_DIR.into(),
            trusted_proxies: Vec::new(),
            tls_cert: None,
            tls_key: None,
            drop_dir: None,
            low_password_cost: false,
            mqtt: MqttSettings {
                prefix: "caisson".into(),
                client_id: "caisson-watch".into(),
                ..MqttSettings::default()
            },
            alerts: AlertSettings::default(),
            oidc: OidcArgs::default(),
        }
    }

    pub fn password_cost(&self) -> PasswordCost {
        if self.low_password_cost {
            PasswordCost::Low
        } else {
            PasswordCost::Default
        }
    }

    pub fn model_runs(&self) -> usize {
        self.model_runs.unwrap_or_else(|| {
            std::thread::available_parallelism().map_or(2, std::num::NonZero::get)
        })
    }

    pub fn request_timeout(&self) -> Duration {
        Duration::from_secs_f64(self.request_timeout_s)
    }

    pub fn db_timeout(&self) -> Duration {
        Duration::from_secs_f64(self.db_timeout_s)
    }

    /// `--write-timeout-s`, kept far enough under the request timeout that a
    /// write answers before the request times out (whose 503 could not say
    /// whether it was stored).
    pub fn write_timeout(&self) -> Duration {
        let most = (self.request_timeout_s - WRITE_MARGIN_S).max(0.5);
        Duration::from_secs_f64(self.write_timeout_s.map_or(most, |s| s.min(most)))
    }

    /// The TLS acceptor of `--tls-cert` and `--tls-key`, `None` for plain HTTP;
    /// one without the other, or a file that is not PEM, is an error naming it.
    pub fn tls(&self) -> anyhow::Result<Option<TlsAcceptor>> {
        match (&self.tls_cert, &self.tls_key) {
            (Some(cert), Some(key)) => tls::acceptor(cert, key).map(Some),
            (None, None) => Ok(None),
            (Some(_), None) => anyhow::bail!("--tls-cert needs --tls-key (its private key)"),
            (None, Some(_)) => anyhow::bail!("--tls-key needs --tls-cert (its certificate)"),
        }
    }

    pub fn limits(&self) -> Limits {
        Limits {
            header_timeout: Duration::from_secs_f64(self.header_timeout_s),
            max_connections: self.max_connections.max(1),
            shutdown_timeout: Duration::from_secs_f64(self.shutdown_timeout_s),
        }
    }
}
