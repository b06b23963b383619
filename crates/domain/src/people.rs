//! People (API.md, "People"): users with argon2id passwords and roles per site,
//! and the sessions they sign in to.
//!
//! A session id is 256 random bits kept as its SHA-256, as a token's secret is;
//! a password is a person's choice, so it gets argon2id's cost.

use std::collections::BTreeMap;

use argon2::password_hash::rand_core::OsRng;
use argon2::password_hash::{PasswordHash, PasswordHasher, PasswordVerifier, SaltString};
use argon2::{Algorithm, Argon2, Params, Version};
use base64::Engine;
use base64::engine::general_purpose::URL_SAFE_NO_PAD;
use chrono::{DateTime, FixedOffset, TimeDelta};
use serde::{Deserialize, Serialize};
use utoipa::ToSchema;

use super::access::Role;
use super::site::check_id;
use super::text::check_plain;
use caisson_model::ValidationError;

/// The key of `Roles` that stands for every site.
pub const EVERY_SITE: &str = "*";

/// Roles per site: a site id, or `"*"` for every site, to a role.
pub type Roles = BTreeMap<String, Role>;

/// A session ends after this long without a request…
pub const SESSION_IDLE: TimeDelta = TimeDelta::hours(12);
/// …and this long after its sign-in, whatever.
pub const SESSION_MAX: TimeDelta = TimeDelta::days(7);
/// A session's last use is written at most this often.
pub const SESSION_TOUCH: TimeDelta = TimeDelta::minutes(1);

/// Who acted, as an audit entry and the records of alarms and readings name them.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize, ToSchema)]
pub struct UserRef {
    pub id: String,
    pub name: String,
}

/// A user as the API shows them (never their password).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct User {
    pub id: String,
    pub name: String,
    pub email: Option<String>,
    /// Site id (or `"*"`: every site) to role.
    #[schema(value_type = BTreeMap<String, Role>)]
    pub roles: Roles,
    pub created_at: DateTime<FixedOffset>,
    /// Who the user is at the sign-on provider; `null`: no single sign-on.
    #[serde(default)]
    pub oidc: Option<OidcLink>,
}

/// A user as an OpenID provider knows them: its subject, unique per issuer.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize, ToSchema)]
pub struct OidcLink {
    pub issuer: String,
    pub subject: String,
}

impl UserRef {
    /// Who acted, as people read it: the person's name, else `by` (a token's id,
    /// a feed).
    pub fn who<'a>(by: &'a str, user: Option<&'a UserRef>) -> &'a str {
        user.map_or(by, |u| &u.name)
    }
}

impl User {
    pub fn as_ref(&self) -> UserRef {
        UserRef {
            id: self.id.clone(),
            name: self.name.clone(),
        }
    }
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct NewUser {
    /// What they sign in with: 1 to 100 characters, no spaces at its ends.
    pub name: String,
    #[serde(default)]
    pub email: Option<String>,
    /// At least 8 characters; without one the user cannot sign in with a password.
    #[serde(default)]
    pub password: Option<String>,
    #[serde(default)]
    #[schema(value_type = BTreeMap<String, Role>)]
    pub roles: Roles,
    /// Their subject (`sub`) at the configured sign-on provider, with which they
    /// sign on (`--oidc-issuer`).
    #[serde(default)]
    pub oidc_subject: Option<String>,
}

/// What `PATCH /users/{id}` changes: each field given replaces the stored one.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct UserPatch {
    #[serde(default)]
    pub email: Option<String>,
    #[serde(default)]
    pub password: Option<String>,
    #[serde(default)]
    #[schema(value_type = Option<BTreeMap<String, Role>>)]
    pub roles: Option<Roles>,
    #[serde(default)]
    pub oidc_subject: Option<String>,
}

pub fn checked_name(name: &str) -> Result<&str, ValidationError> {
    let name = name.trim();
    check_plain("name", name)?;
    if name.is_empty() || name.chars().count() > 100 {
        return Err(ValidationError::new("name", "must be 1 to 100 characters"));
    }
    Ok(name)
}

pub fn check_email(email: &str) -> Result<(), ValidationError> {
    check_plain("email", email)?;
    if email.chars().count() > 254 || !email.contains('@') {
        return Err(ValidationError::new(
            "email",
            "must be an address with an @",
        ));
    }
    Ok(())
}

/// A provider's subject: 1 to 255 characters (OpenID Connect Core, 2).
pub fn check_subject(subject: &str) -> Result<(), ValidationError> {
    check_plain("oidc_subject", subject)?;
    if subject.is_empty() || subject.len() > 255 {
        return Err(ValidationError::new(
            "oidc_subject",
            "must be 1 to 255 bytes",
        ));
    }
    Ok(())
}

/// Who the sign-on provider vouches for, from an ID token it signed.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct SignedOn {
    pub link: OidcLink,
    pub email: Option<String>,
    pub email_verified: bool,
    /// What `--oidc-roles-claim` gives them; `None` without that claim.
    pub roles: Option<Roles>,
}

impl SignedOn {
    /// The name of a user made on their first sign-on: their address, when the
    /// provider vouches for it and its domain is one of `domains`, or when the
    /// provider gives them roles (their subject if it names no address); `None`:
    /// no user is made for them.
    pub fn joins_as(&self, domains: &[String]) -> Option<&str> {
        let vouched = self.email.as_deref().filter(|_| self.email_verified);
        let of_domain = vouched.filter(|email| {
            email
                .rsplit_once('@')
                .is_some_and(|(_, domain)| domains.iter().any(|d| d.eq_ignore_ascii_case(domain)))
        });
        match (&self.roles, of_domain) {
            (_, Some(email)) => Some(email),
            (Some(roles), None) if !roles.is_empty() => {
                Some(self.email.as_deref().unwrap_or(&self.link.subject))
            }
            _ => None,
        }
    }
}

/// The roles a provider's claim gives: a role on every site (`"engineer"`), or
/// site id (or `"*"`) to role (`{"sb-pump-station": "surveyor"}`).
pub fn roles_of_claim(claim: &serde_json::Value) -> Result<Roles, ValidationError> {
    let refused = || {
        ValidationError::new(
            "roles_claim",
            "must be a role, or an object of site id (or \"*\") to role",
        )
    };
    let roles = match claim {
        serde_json::Value::String(_) => Roles::from([(
            EVERY_SITE.to_string(),
            serde_json::from_value(claim.clone()).map_err(|_| refused())?,
        )]),
        serde_json::Value::Object(_) => {
            serde_json::from_value(claim.clone()).map_err(|_| refused())?
        }
        _ => return Err(refused()),
    };
    check_roles(&roles)?;
    Ok(roles)
}

pub fn check_password(password: &str) -> Result<(), ValidationError> {
    let n = password.chars().count();
    if !(8..=1024).contains(&n) {
        return Err(ValidationError::new(
            "password",
            "must be 8 to 1024 characters",
        ));
    }
    Ok(())
}

/// Each key `"*"` or a well-formed site id (whether the site exists is the
/// service's to check).
pub fn check_roles(roles: &Roles) -> Result<(), ValidationError> {
    for site in roles.keys().filter(|k| *k != EVERY_SITE) {
        check_id(site)
            .map_err(|e| ValidationError::new("roles", format!("{site:?}: {}", e.message)))?;
    }
    Ok(())
}

/// The argon2id cost passwords are hashed with.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum PasswordCost {
    /// The crate's defaults (19 MiB, two passes): production.
    Default,
    /// 1 MiB, one pass: for tests only, where hundreds of sign-ins run.
    Low,
}

#[derive(Clone)]
pub struct Passwords {
    argon2: Argon2<'static>,
    /// Verified against when no user has the name, so that a name's existence
    /// does not show in the time of an answer.
    decoy: String,
}

impl Passwords {
    pub fn new(cost: PasswordCost) -> Self {
        let params = match cost {
            PasswordCost::Default => Params::default(),
            PasswordCost::Low => Params::new(1024, 1, 1, None).unwrap_or_default(),
        };
        let argon2 = Argon2::new(Algorithm::Argon2id, Version::V0x13, params);
        let mut passwords = Self {
            argon2,
            decoy: String::new(),
        };
        // Should it fail (it does not for these fixed lengths), a check without a
        // user is merely quicker.
        passwords.decoy = passwords.hash("decoy password").unwrap_or_default();
        passwords
    }

    /// The PHC string of `password` with a new salt.
    pub fn hash(&self, password: &str) -> Result<String, argon2::password_hash::Error> {
        let salt = SaltString::generate(&mut OsRng);
        Ok(self
            .argon2
            .hash_password(password.as_bytes(), &salt)?
            .to_string())
    }

    /// Whether `password` is the one `stored` was made of; `None`: no user, or one
    /// without a password (checked against the decoy all the same).
    pub fn verify(&self, stored: Option<&str>, password: &str) -> bool {
        let stored_hash = stored.unwrap_or(&self.decoy);
        let matches = PasswordHash::new(stored_hash)
            .is_ok_and(|h| self.argon2.verify_password(password.as_bytes(), &h).is_ok());
        matches && stored.is_some()
    }
}

/// A new session: `secret` goes into the cookie and the CSRF token is read back
/// by the page; only the secret's hash is stored.
pub struct NewSession {
    pub secret: String,
    pub csrf: String,
}

fn random_text() -> String {
    URL_SAFE_NO_PAD.encode(rand::random::<[u8; 32]>())
}

impl NewSession {
    pub fn new() -> Self {
        Self {
            secret: random_text(),
            csrf: random_text(),
        }
    }
}

impl Default for NewSession {
    fn default() -> Self {
        Self::new()
    }
}

/// A stored session, as a request's check needs it.
#[derive(Debug, Clone, PartialEq)]
pub struct StoredSession {
    pub user: User,
    pub csrf: String,
    pub created_at: DateTime<FixedOffset>,
    pub last_seen_at: DateTime<FixedOffset>,
}

impl StoredSession {
    pub fn live_at(&self, now: DateTime<FixedOffset>) -> bool {
        now - self.last_seen_at < SESSION_IDLE && now - self.created_at < SESSION_MAX
    }
}

/// `GET /session`: who is signed in, and the token their writes carry.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct SessionInfo {
    pub user: User,
    /// Send as `X-CSRF-Token` with every write made with the session's cookie.
    pub csrf_token: String,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct SignIn {
    pub name: String,
    pub password: String,
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_password_verifies_and_another_does_not() {
        let passwords = Passwords::new(PasswordCost::Low);
        let stored = passwords.hash("correct horse").unwrap();
        assert!(stored.starts_with("$argon2id$"));
        assert!(passwords.verify(Some(&stored), "correct horse"));
        assert!(!passwords.verify(Some(&stored), "wrong horse"));
        assert!(!passwords.verify(None, "decoy password"));
    }

    #[test]
    fn only_a_vouched_address_of_an_allowed_domain_joins() {
        let signed_on = |email: &str, email_verified| SignedOn {
            link: OidcLink {
                issuer: "https://id.example.com".into(),
                subject: "s1".into(),
            },
            email: Some(email.into()),
            email_verified,
            roles: None,
        };
        let domains = ["example.com".to_string()];
        assert_eq!(
            signed_on("ann@Example.com", true).joins_as(&domains),
            Some("ann@Example.com")
        );
        assert_eq!(signed_on("ann@example.com", false).joins_as(&domains), None);
        assert_eq!(signed_on("ann@example.org", true).joins_as(&domains), None);
        assert_eq!(signed_on("ann@example.com", true).joins_as(&[]), None);
        let given = SignedOn {
            roles: Some(roles_of_claim(&serde_json::json!("engineer")).unwrap()),
            ..signed_on("bob@example.org", false)
        };
        assert_eq!(given.joins_as(&domains), Some("bob@example.org"));
    }

    #[test]
    fn a_roles_claim_is_a_role_everywhere_or_roles_per_site() {
        use serde_json::json;
        assert_eq!(
            roles_of_claim(&json!("viewer")).unwrap(),
            Roles::from([("*".to_string(), Role::Viewer)])
        );
        assert_eq!(
            roles_of_claim(&json!({"site-a": "surveyor"})).unwrap(),
            Roles::from([("site-a".to_string(), Role::Surveyor)])
        );
        for wrong in [
            json!("root"),
            json!(["viewer"]),
            json!({"bad id!": "viewer"}),
        ] {
            assert!(roles_of_claim(&wrong).is_err(), "{wrong}");
        }
    }

    #[test]
    fn roles_name_every_site_or_a_site_id() {
        let mut roles = Roles::new();
        roles.insert("*".into(), Role::Viewer);
        roles.insert("site-a".into(), Role::Surveyor);
        assert_eq!(check_roles(&roles), Ok(()));
        roles.insert("Bad Site".into(), Role::Admin);
        assert_eq!(check_roles(&roles).unwrap_err().field, "roles");
    }
}
