//! Bearer tokens and roles (API.md, "Access").
//!
//! A stored token is `cw_<id>_<secret>`: the id finds its row, and only the SHA-256
//! of the whole token is kept, compared in constant time. The secret is 256 random
//! bits, so a fast hash is enough (nothing to brute-force, unlike a password).

use std::collections::BTreeSet;

use base64::Engine;
use base64::engine::general_purpose::URL_SAFE_NO_PAD;
use chrono::{DateTime, FixedOffset};
use serde::{Deserialize, Serialize};
use sha2::{Digest, Sha256};
use subtle::ConstantTimeEq;
use utoipa::ToSchema;

use super::actor::Actor;
use super::people::{EVERY_SITE, Roles, User, UserRef};
use super::text::check_plain;
use caisson_model::ValidationError;

/// Ordered: each role may do everything the ones before it may.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Serialize, Deserialize, ToSchema)]
#[serde(rename_all = "snake_case")]
#[derive(strum::EnumString, strum::AsRefStr, strum::Display)]
#[strum(serialize_all = "snake_case")]
pub enum Role {
    Viewer,
    /// Posts and corrects readings (a field crew).
    Surveyor,
    Engineer,
    Admin,
}

pub type TokenHash = [u8; 32];

/// Who made a request: `by`, who acts in its writes (the token's holder, the
/// environment's admin token, or a session's person), the person behind it if
/// any, and their roles per site.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Caller {
    pub by: Actor,
    pub user: Option<UserRef>,
    pub roles: Roles,
}

impl Caller {
    /// A token's roles: `role` on its sites, or on every site.
    pub fn of_token(
        by: Actor,
        user: Option<UserRef>,
        role: Role,
        sites: Option<Vec<String>>,
    ) -> Self {
        let roles = token_roles(role, sites);
        Self { by, user, roles }
    }

    /// A token's roles no stronger than its owner's roles now: on each site the
    /// lesser of the two, so a token outlives no lowering of its owner's.
    pub fn capped_by(self, owner: &Roles) -> Self {
        let sites: BTreeSet<&String> = self.roles.keys().chain(owner.keys()).collect();
        let roles = sites
            .into_iter()
            .filter_map(|site| {
                let role = role_on(&self.roles, site)?.min(role_on(owner, site)?);
                Some((site.clone(), role))
            })
            .collect();
        Self { roles, ..self }
    }

    /// The role on `site_id`: the better of its own and that of every site.
    pub fn role_on(&self, site_id: &str) -> Option<Role> {
        role_on(&self.roles, site_id)
    }

    /// Whether the caller reaches `site_id`'s paths.
    pub fn reaches(&self, site_id: &str) -> bool {
        self.role_on(site_id).is_some()
    }

    /// The role on every site, which the paths of no one site that need the admin
    /// role ask for.
    pub fn everywhere(&self) -> Option<Role> {
        self.roles.get(EVERY_SITE).copied()
    }

    /// The best role on any site, which the other paths of no one site ask for.
    pub fn best(&self) -> Option<Role> {
        self.roles.values().max().copied()
    }
}

/// A token's roles: `role` on its sites, or on every site.
fn token_roles(role: Role, sites: Option<Vec<String>>) -> Roles {
    match sites {
        Some(sites) => sites.into_iter().map(|s| (s, role)).collect(),
        None => Roles::from([(EVERY_SITE.to_string(), role)]),
    }
}

/// The role `roles` give on `site_id` (or on every site for `EVERY_SITE`): the
/// better of the site's own and that of every site.
fn role_on(roles: &Roles, site_id: &str) -> Option<Role> {
    roles.get(site_id).max(roles.get(EVERY_SITE)).copied()
}

/// A stored token as the caller check needs it.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct StoredToken {
    pub owner: Option<UserRef>,
    /// The owner's roles now, which cap the token's.
    pub owner_roles: Option<Roles>,
    pub role: Role,
    pub sites: Option<Vec<String>>,
    /// The SHA-256 of the whole token.
    pub hash: Vec<u8>,
}

pub fn hash(token: &str) -> TokenHash {
    Sha256::digest(token.as_bytes()).into()
}

/// Whether `stored` is the hash of the token whose hash is `presented`, in constant time.
pub fn hash_matches(stored: &[u8], presented: &TokenHash) -> bool {
    bool::from(stored.ct_eq(presented.as_slice()))
}

/// The id part of a presented `cw_<id>_<secret>` token, which finds its row.
pub fn token_id(token: &str) -> Option<&str> {
    token
        .strip_prefix("cw_")
        .and_then(|t| t.split_once('_'))
        .map(|(id, _)| id)
}

/// A new token; `token` is shown once and then only its hash exists.
pub struct Issued {
    pub id: String,
    pub token: String,
    pub created_at: DateTime<FixedOffset>,
}

impl Issued {
    pub fn new(created_at: DateTime<FixedOffset>) -> Self {
        let id = uuid::Uuid::new_v4().simple().to_string();
        let secret: [u8; 32] = rand::random();
        let token = format!("cw_{id}_{}", URL_SAFE_NO_PAD.encode(secret));
        Self {
            id,
            token,
            created_at,
        }
    }
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct NewToken {
    /// Who or what holds it ("tablet 3", "dashboard").
    pub name: String,
    pub role: Role,
    /// The only sites it reaches (a site's tablet); every site when absent. Such a
    /// token is refused (403) on every other site's paths, and on the paths of no
    /// one site that need the admin role (tokens, new sites).
    #[serde(default)]
    pub sites: Option<Vec<String>>,
    /// The id of the user it acts for; by default whoever creates it. It dies
    /// with its owner.
    #[serde(default)]
    pub owner: Option<String>,
}

impl NewToken {
    /// The name as it is kept: trimmed, 1 to 200 characters.
    pub fn checked_name(&self) -> Result<&str, ValidationError> {
        let name = self.name.trim();
        check_plain("name", name)?;
        if name.is_empty() || name.chars().count() > 200 {
            return Err(ValidationError::new("name", "must be 1 to 200 characters"));
        }
        Ok(name)
    }

    /// Refused (422 `role`) when it would be stronger than `owner` on any site it
    /// reaches: an admin cannot mint through a viewer's name what the viewer
    /// could not do.
    pub fn check_within(
        &self,
        sites: &Option<Vec<String>>,
        owner: &User,
    ) -> Result<(), ValidationError> {
        for site in token_roles(self.role, sites.clone()).keys() {
            let place = match site.as_str() {
                EVERY_SITE => "every site".to_string(),
                site => format!("site {site:?}"),
            };
            match role_on(&owner.roles, site) {
                Some(theirs) if theirs >= self.role => {}
                Some(theirs) => {
                    return Err(ValidationError::new(
                        "role",
                        format!(
                            "{} is above its owner {:?}'s role on {place}, {theirs}",
                            self.role, owner.name
                        ),
                    ));
                }
                None => {
                    return Err(ValidationError::new(
                        "role",
                        format!("its owner {:?} has no role on {place}", owner.name),
                    ));
                }
            }
        }
        Ok(())
    }

    /// The sites as they are kept: sorted, each once, at least one when given.
    pub fn checked_sites(&self) -> Result<Option<Vec<String>>, ValidationError> {
        let Some(sites) = &self.sites else {
            return Ok(None);
        };
        let mut sites = sites.clone();
        sites.sort();
        sites.dedup();
        if sites.is_empty() {
            return Err(ValidationError::new(
                "sites",
                "must name at least one site (leave it out for every site)",
            ));
        }
        Ok(Some(sites))
    }
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct CreatedToken {
    pub id: String,
    pub name: String,
    pub role: Role,
    /// The only sites it reaches; `null`: every site.
    pub sites: Option<Vec<String>>,
    pub created_at: DateTime<FixedOffset>,
    pub owner: Option<UserRef>,
    /// The bearer token; shown only in this answer.
    pub token: String,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct TokenInfo {
    pub id: String,
    pub name: String,
    pub role: Role,
    /// The only sites it reaches; `null`: every site.
    pub sites: Option<Vec<String>>,
    pub created_at: DateTime<FixedOffset>,
    pub revoked_at: Option<DateTime<FixedOffset>>,
    /// The user it acts for; `null` for one made before users or by the
    /// environment's admin token.
    pub owner: Option<UserRef>,
    /// Its latest use, to the minute; `null` if never used.
    pub last_used_at: Option<DateTime<FixedOffset>>,
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_role_reads_back_from_its_text() {
        for role in [Role::Viewer, Role::Surveyor, Role::Engineer, Role::Admin] {
            assert_eq!(role.as_ref().parse::<Role>(), Ok(role));
        }
        assert_eq!(
            "root".parse::<Role>(),
            Err(strum::ParseError::VariantNotFound)
        );
    }

    fn roles(pairs: &[(&str, Role)]) -> Roles {
        pairs.iter().map(|(s, r)| (s.to_string(), *r)).collect()
    }

    #[test]
    fn a_token_is_no_stronger_on_any_site_than_its_owner() {
        use Role::*;
        let owner = roles(&[("*", Viewer), ("a", Engineer)]);
        let everywhere = Caller::of_token(Actor::token("t"), None, Admin, None).capped_by(&owner);
        assert_eq!(everywhere.role_on("a"), Some(Engineer));
        assert_eq!(everywhere.role_on("b"), Some(Viewer));
        assert_eq!(everywhere.everywhere(), Some(Viewer));
        // A token of some sites stays of them, at the lesser role there.
        let of_b = Caller::of_token(Actor::token("t"), None, Surveyor, Some(vec!["b".into()]));
        let of_b = of_b.capped_by(&owner);
        assert_eq!((of_b.role_on("b"), of_b.role_on("a")), (Some(Viewer), None));
        // An owner of one site only: the token reaches that site alone.
        let capped = Caller::of_token(Actor::token("t"), None, Engineer, None)
            .capped_by(&roles(&[("a", Surveyor)]));
        assert_eq!(capped.roles, roles(&[("a", Surveyor)]));
    }

    #[test]
    fn a_token_above_its_owner_is_refused_naming_its_role() {
        let owner = User {
            id: "u".into(),
            name: "wang".into(),
            email: None,
            roles: roles(&[("*", Role::Viewer), ("a", Role::Engineer)]),
            oidc: None,
            created_at: chrono::Utc::now().fixed_offset(),
        };
        let asked = |role, sites: Option<&[&str]>| NewToken {
            name: "tablet".into(),
            role,
            sites: sites.map(|s| s.iter().map(|s| s.to_string()).collect()),
            owner: None,
        };
        let within = |role, sites: Option<&[&str]>| {
            let new = asked(role, sites);
            new.check_within(&new.sites, &owner).map_err(|e| e.field)
        };
        assert_eq!(within(Role::Engineer, Some(&["a"])), Ok(()));
        assert_eq!(within(Role::Viewer, None), Ok(()));
        assert_eq!(within(Role::Engineer, None), Err("role".into()));
        assert_eq!(
            within(Role::Surveyor, Some(&["a", "b"])),
            Err("role".into())
        );
    }

    #[test]
    fn a_token_is_found_by_its_id_and_matched_by_its_hash() {
        let issued = Issued::new(chrono::Utc::now().fixed_offset());
        assert_eq!(token_id(&issued.token), Some(issued.id.as_str()));
        let stored = hash(&issued.token);
        assert!(hash_matches(&stored, &hash(&issued.token)));
        assert!(!hash_matches(&stored, &hash("cw_x_y")));
        assert_eq!(token_id("not-a-token"), None);
    }
}
