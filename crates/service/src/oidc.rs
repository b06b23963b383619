//! Single sign-on with OpenID Connect (API.md, "People"): the authorization code
//! flow with PKCE against a provider found by discovery, its ID token checked
//! against the provider's keys (fetched again for a key id not seen yet, so that
//! rotated keys work), and the user found by the provider's subject.

use std::borrow::Cow;
use std::collections::HashMap;
use std::future::Future;
use std::pin::Pin;
use std::sync::{Arc, Mutex, RwLock};
use std::time::{Duration, Instant};

use backon::{BackoffBuilder, ExponentialBuilder};
use openidconnect::core::{
    CoreAuthenticationFlow, CoreClient, CoreIdTokenClaims, CoreProviderMetadata,
};
use openidconnect::{
    AsyncHttpClient, AuthorizationCode, ClaimsVerificationError, ClientId, ClientSecret, CsrfToken,
    HttpRequest, HttpResponse, IssuerUrl, JsonWebKeySet, Nonce, PkceCodeChallenge,
    PkceCodeVerifier, RedirectUrl, RequestTokenError, Scope, SignatureVerificationError,
    TokenResponse,
};
use tokio_util::sync::CancellationToken;

use super::{Service, ServiceError};
use caisson_domain::actor::Actor;
use caisson_domain::audit::{Action, AuditEntry};
use caisson_domain::people::{NewSession, OidcLink, Roles, SignedOn, User, roles_of_claim};
use caisson_domain::time::SharedClock;

/// How long a sign-on begun may take to come back from the provider.
const PENDING_FOR: Duration = Duration::from_secs(600);
/// Sign-ons begun and not come back that are kept at most: a flood of starts
/// cannot grow the map without bound (the oldest go first).
const PENDING_MOST: usize = 10_000;
/// What one request to the provider may take.
const PROVIDER_TIMEOUT: Duration = Duration::from_secs(10);
/// Discovery retried after a failure, waiting twice as long each time up to this.
const DISCOVERY_BACKOFF_MOST: Duration = Duration::from_secs(60);
/// From 1 s, doubling up to `DISCOVERY_BACKOFF_MOST`, for as long as it takes.
const DISCOVERY_RETRIES: ExponentialBuilder = ExponentialBuilder::new()
    .with_min_delay(Duration::from_secs(1))
    .with_max_delay(DISCOVERY_BACKOFF_MOST)
    .without_max_times();
/// Who a user made on their first sign-on is made by, in the audit trail.
const SIGN_ON_BY: &Actor = &Actor::service("oidc");

/// `--oidc-*`, as the service needs them.
#[derive(Debug, Clone)]
pub struct OidcSettings {
    pub issuer: IssuerUrl,
    pub client_id: String,
    /// None for a public client (PKCE alone).
    pub client_secret: Option<String>,
    /// Where the provider sends the browser back; `None`: from each request's host.
    pub redirect_url: Option<RedirectUrl>,
    /// A verified address of one of these makes a user (no role) on first sign-on.
    pub email_domains: Vec<String>,
    /// The provider as the page's button names it.
    pub provider_name: String,
    /// The ID token's claim whose roles a user made on first sign-on gets.
    pub roles_claim: Option<String>,
}

/// Why a sign-on did not sign anyone in; each says what to do.
#[derive(Debug, thiserror::Error)]
pub enum SignOnError {
    #[error("single sign-on is not configured here")]
    NotConfigured,
    /// The provider did not answer (or not in time): try again later.
    #[error("the sign-on provider cannot be reached: {0}")]
    Unreachable(String),
    /// What came back is not a sign-on this service began, or the provider said no.
    #[error("{0}")]
    Bad(String),
    /// The provider vouched for no one we let in.
    #[error("{0}")]
    Refused(String),
    #[error(transparent)]
    Service(#[from] ServiceError),
}

impl From<caisson_store::StoreError> for SignOnError {
    fn from(e: caisson_store::StoreError) -> Self {
        Self::Service(e.into())
    }
}

/// A sign-on begun: what its return must match, kept here only (single use).
struct Pending {
    nonce: Nonce,
    verifier: PkceCodeVerifier,
    redirect: RedirectUrl,
    at: Instant,
}

/// The provider's HTTP through our reqwest, never following a redirect (which
/// could be steered to another host).
#[derive(Clone)]
struct ProviderHttp(reqwest::Client);

#[derive(Debug, thiserror::Error)]
#[error("{0}")]
struct HttpError(String);

impl<'c> AsyncHttpClient<'c> for ProviderHttp {
    type Error = HttpError;
    type Future = Pin<Box<dyn Future<Output = Result<HttpResponse, HttpError>> + Send + 'c>>;

    fn call(&'c self, request: HttpRequest) -> Self::Future {
        Box::pin(async move {
            let request = reqwest::Request::try_from(request).map_err(|e| HttpError(chain(&e)))?;
            let response = self
                .0
                .execute(request)
                .await
                .map_err(|e| HttpError(chain(&e)))?;
            let mut answer = openidconnect::http::Response::builder().status(response.status());
            for (name, value) in response.headers() {
                answer = answer.header(name, value);
            }
            let body = response.bytes().await.map_err(|e| HttpError(chain(&e)))?;
            answer
                .body(body.to_vec())
                .map_err(|e| HttpError(e.to_string()))
        })
    }
}

/// An error with its causes, which reqwest's and the crate's own keep apart.
fn chain(e: &dyn std::error::Error) -> String {
    let mut text = e.to_string();
    let mut source = e.source();
    while let Some(cause) = source {
        text.push_str(": ");
        text.push_str(&cause.to_string());
        source = cause.source();
    }
    text
}

/// The claim `name` of an ID token already verified: its payload read as JSON,
/// for a claim the crate's standard claims do not hold.
fn claim_of(id_token: &str, name: &str) -> Option<serde_json::Value> {
    use base64::Engine;
    let payload = id_token.split('.').nth(1)?;
    let json = base64::engine::general_purpose::URL_SAFE_NO_PAD
        .decode(payload.trim_end_matches('='))
        .ok()?;
    let mut claims: serde_json::Map<String, serde_json::Value> =
        serde_json::from_slice(&json).ok()?;
    claims.remove(name)
}

/// The sign-on provider: its discovered metadata and keys, and the sign-ons begun.
pub struct Oidc {
    settings: OidcSettings,
    http: ProviderHttp,
    provider: RwLock<Option<CoreProviderMetadata>>,
    pending: Mutex<HashMap<String, Pending>>,
    /// What a sign-on's age and the waits between discoveries are read on.
    clock: SharedClock,
}

impl Oidc {
    pub fn new(settings: OidcSettings, clock: SharedClock) -> anyhow::Result<Self> {
        let http = reqwest::Client::builder()
            .redirect(reqwest::redirect::Policy::none())
            .timeout(PROVIDER_TIMEOUT)
            .build()?;
        Ok(Self {
            settings,
            http: ProviderHttp(http),
            provider: RwLock::new(None),
            pending: Mutex::default(),
            clock,
        })
    }

    pub fn provider_name(&self) -> &str {
        &self.settings.provider_name
    }

    pub fn issuer(&self) -> &str {
        self.settings.issuer.as_str()
    }

    /// The provider's metadata and keys, found now.
    async fn discover(&self) -> Result<CoreProviderMetadata, SignOnError> {
        let found = CoreProviderMetadata::discover_async(self.settings.issuer.clone(), &self.http)
            .await
            .map_err(|e| SignOnError::Unreachable(chain(&e)))?;
        *self.provider.write().unwrap_or_else(|p| p.into_inner()) = Some(found.clone());
        Ok(found)
    }

    /// The provider's metadata as discovered, or discovered now if it has not been.
    async fn metadata(&self) -> Result<CoreProviderMetadata, SignOnError> {
        let known = self
            .provider
            .read()
            .unwrap_or_else(|p| p.into_inner())
            .clone();
        match known {
            Some(metadata) => Ok(metadata),
            None => self.discover().await,
        }
    }

    /// Discovers the provider at the start, and again after each failure with a
    /// growing wait: a provider down at the start stops nothing else.
    pub async fn discover_in_background(self: Arc<Self>, cancel: CancellationToken) {
        let mut waits = DISCOVERY_RETRIES.build();
        loop {
            let wait = waits.next().unwrap_or(DISCOVERY_BACKOFF_MOST);
            match self.discover().await {
                Ok(_) => {
                    tracing::info!(issuer = %self.issuer(), "sign-on provider discovered");
                    return;
                }
                Err(e) => tracing::warn!(error = %e, retry_s = wait.as_secs(),
                    "sign-on provider not discovered"),
            }
            tokio::select! {
                () = self.clock.sleep(wait) => {}
                () = cancel.cancelled() => return,
            }
        }
    }

    fn client(
        &self,
        metadata: CoreProviderMetadata,
    ) -> CoreClient<
        openidconnect::EndpointSet,
        openidconnect::EndpointNotSet,
        openidconnect::EndpointNotSet,
        openidconnect::EndpointNotSet,
        openidconnect::EndpointMaybeSet,
        openidconnect::EndpointMaybeSet,
    > {
        CoreClient::from_provider_metadata(
            metadata,
            ClientId::new(self.settings.client_id.clone()),
            self.settings.client_secret.clone().map(ClientSecret::new),
        )
    }

    /// The provider's address to send the browser to, and the state that its
    /// return carries (the caller binds it to the browser too).
    pub async fn begin(
        &self,
        request_redirect: RedirectUrl,
    ) -> Result<(url::Url, String), SignOnError> {
        let metadata = self.metadata().await?;
        let redirect = self
            .settings
            .redirect_url
            .clone()
            .unwrap_or(request_redirect);
        let (challenge, verifier) = PkceCodeChallenge::new_random_sha256();
        let (url, state, nonce) = self
            .client(metadata)
            .authorize_url(
                CoreAuthenticationFlow::AuthorizationCode,
                CsrfToken::new_random,
                Nonce::new_random,
            )
            .add_scope(Scope::new("email".into()))
            .add_scope(Scope::new("profile".into()))
            .set_pkce_challenge(challenge)
            .set_redirect_uri(Cow::Owned(redirect.clone()))
            .url();
        let mut pending = self.pending.lock().unwrap_or_else(|p| p.into_inner());
        let now = self.clock.instant();
        pending.retain(|_, p| now.duration_since(p.at) < PENDING_FOR);
        if pending.len() >= PENDING_MOST
            && let Some(oldest) = pending
                .iter()
                .min_by_key(|(_, p)| p.at)
                .map(|(k, _)| k.clone())
        {
            pending.remove(&oldest);
        }
        pending.insert(
            state.secret().clone(),
            Pending {
                nonce,
                verifier,
                redirect,
                at: now,
            },
        );
        Ok((url, state.secret().clone()))
    }

    /// The sign-on begun under `state`, taken: a state comes back once.
    fn take(&self, state: &str) -> Result<Pending, SignOnError> {
        let taken = self
            .pending
            .lock()
            .unwrap_or_else(|p| p.into_inner())
            .remove(state);
        taken
            .filter(|p| self.clock.instant().duration_since(p.at) < PENDING_FOR)
            .ok_or_else(|| {
                SignOnError::Bad(
                    "this sign-on is not one begun here, or it has been used or has expired: \
                     sign on again"
                        .into(),
                )
            })
    }

    /// Who the provider vouches for: the code exchanged (with the PKCE verifier)
    /// and its ID token checked (signature, issuer, audience, expiry, nonce).
    pub async fn finish(&self, state: &str, code: &str) -> Result<SignedOn, SignOnError> {
        let pending = self.take(state)?;
        let metadata = self.metadata().await?;
        let client = self.client(metadata.clone());
        let response = client
            .exchange_code(AuthorizationCode::new(code.to_string()))
            .map_err(|e| SignOnError::Unreachable(chain(&e)))?
            .set_pkce_verifier(pending.verifier)
            .set_redirect_uri(Cow::Owned(pending.redirect))
            .request_async(&self.http)
            .await
            .map_err(|e| match e {
                RequestTokenError::ServerResponse(refusal) => {
                    SignOnError::Bad(format!("the sign-on provider refused the code: {refusal}"))
                }
                RequestTokenError::Request(e) => SignOnError::Unreachable(chain(&e)),
                other => SignOnError::Unreachable(chain(&other)),
            })?;
        let id_token = response
            .id_token()
            .ok_or_else(|| SignOnError::Refused("the sign-on provider sent no ID token".into()))?;
        let checked = id_token
            .claims(&client.id_token_verifier(), &pending.nonce)
            .cloned();
        let claims = match checked {
            Err(ClaimsVerificationError::SignatureVerification(
                SignatureVerificationError::NoMatchingKey,
            )) => {
                let client = self.client(self.fetch_keys(metadata).await?);
                id_token
                    .claims(&client.id_token_verifier(), &pending.nonce)
                    .cloned()
            }
            checked => checked,
        }
        .map_err(|e| {
            SignOnError::Refused(format!("the provider's ID token is refused: {}", chain(&e)))
        })?;
        let roles = match &self.settings.roles_claim {
            Some(name) => claim_of(&id_token.to_string(), name)
                .map(|claim| roles_of_claim(&claim))
                .transpose()
                .map_err(|e| {
                    SignOnError::Refused(format!("the provider's claim {name:?}: {}", e.message))
                })?,
            None => None,
        };
        Ok(self.signed_on(&claims, roles))
    }

    /// The provider's keys fetched again, as a key id not known yet asks.
    async fn fetch_keys(
        &self,
        mut metadata: CoreProviderMetadata,
    ) -> Result<CoreProviderMetadata, SignOnError> {
        let keys = JsonWebKeySet::fetch_async(metadata.jwks_uri(), &self.http)
            .await
            .map_err(|e| SignOnError::Unreachable(chain(&e)))?;
        metadata = metadata.set_jwks(keys);
        *self.provider.write().unwrap_or_else(|p| p.into_inner()) = Some(metadata.clone());
        tracing::info!(issuer = %self.issuer(), "sign-on provider's keys fetched again");
        Ok(metadata)
    }

    fn signed_on(&self, claims: &CoreIdTokenClaims, roles: Option<Roles>) -> SignedOn {
        SignedOn {
            link: OidcLink {
                issuer: claims.issuer().as_str().to_string(),
                subject: claims.subject().as_str().to_string(),
            },
            email: claims.email().map(|e| e.as_str().to_string()),
            email_verified: claims.email_verified() == Some(true),
            roles,
        }
    }
}

impl Service {
    pub fn with_oidc(mut self, oidc: Arc<Oidc>) -> Self {
        self.oidc = Some(oidc);
        self
    }

    pub fn oidc(&self) -> Result<&Arc<Oidc>, SignOnError> {
        self.oidc.as_ref().ok_or(SignOnError::NotConfigured)
    }

    /// A session for the user the provider vouches for, made on their first
    /// sign-on if their verified address is of an allowed domain or the
    /// provider's roles claim gives them a role.
    pub async fn sign_on(&self, signed_on: SignedOn) -> Result<(NewSession, User), SignOnError> {
        let oidc = self.oidc()?;
        let found = self
            .store
            .read()
            .await?
            .user_by_subject(&signed_on.link)
            .await?;
        let user = match found {
            Some(user) => user,
            None => match signed_on.joins_as(&oidc.settings.email_domains) {
                Some(name) => self.join(name, &signed_on).await?,
                None => {
                    return Err(SignOnError::Refused(format!(
                        "no user here signs on as {:?} of {}: an admin gives a user this \
                         oidc_subject",
                        signed_on.link.subject, signed_on.link.issuer
                    )));
                }
            },
        };
        let session = self.open_session(&user.id).await?;
        tracing::info!(user = %user.id, "signed on");
        Ok((session, user))
    }

    /// A user made on their first sign-on, with the roles the provider's claim
    /// gives them (none without it).
    async fn join(&self, name: &str, signed_on: &SignedOn) -> Result<User, SignOnError> {
        let user = User {
            id: uuid::Uuid::new_v4().simple().to_string(),
            name: name.to_string(),
            email: signed_on.email.clone(),
            roles: signed_on.roles.clone().unwrap_or_default(),
            created_at: self.clock.now(),
            oidc: Some(signed_on.link.clone()),
        };
        let (service, made) = (self.clone(), user.clone());
        self.detached(async move {
            let mut tx = service.store.write().await?;
            super::people::check_sites(&mut *tx, &made.roles).await?;
            super::people::insert_user(&mut *tx, &made, None).await?;
            let roles = serde_json::to_string(&made.roles).map_err(anyhow::Error::from)?;
            let entry = AuditEntry::new(
                made.created_at,
                SIGN_ON_BY,
                Action::UserCreated,
                &made.id,
                format!("{} {roles} on first sign-on", made.name),
            );
            tx.record_audit(None, &entry).await?;
            tx.commit().await?;
            Ok(())
        })
        .await?;
        tracing::info!(user = %user.id, "user made on first sign-on");
        Ok(user)
    }
}
