//! Sites and their config revisions. A config change adds a revision; the old
//! ones stay, since readings and predictions name the revision they were made with.

use chrono::{DateTime, FixedOffset};
use serde::{Deserialize, Serialize};
use utoipa::ToSchema;

use super::text::check_plain;
use caisson_model::band::FitUncertainty;
use caisson_model::{SiteConfig, ValidationError};

/// A site's id, as a request's path or a stored row gives it: a type apart from
/// the other ids and texts a use case takes, so that none is passed for it. Not
/// checked (an id that no site has is a 404 where it is looked up); a new site's
/// id is checked by [`check_id`].
#[derive(Clone, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
#[serde(transparent)]
pub struct SiteId(String);

impl SiteId {
    pub fn as_str(&self) -> &str {
        &self.0
    }
}

impl From<String> for SiteId {
    fn from(id: String) -> Self {
        Self(id)
    }
}

impl From<&str> for SiteId {
    fn from(id: &str) -> Self {
        Self(id.to_string())
    }
}

impl PartialEq<&str> for SiteId {
    fn eq(&self, other: &&str) -> bool {
        self.0 == *other
    }
}

impl From<SiteId> for String {
    fn from(id: SiteId) -> Self {
        id.0
    }
}

impl std::ops::Deref for SiteId {
    type Target = str;

    fn deref(&self) -> &str {
        &self.0
    }
}

/// As the text it is, so that messages naming a site read as before.
impl std::fmt::Debug for SiteId {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        self.0.fmt(f)
    }
}

impl std::fmt::Display for SiteId {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        self.0.fmt(f)
    }
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct Site {
    /// URL-safe: lowercase letters, digits and `-`.
    #[schema(value_type = String)]
    pub id: SiteId,
    /// The current config revision, 1 for a new site.
    pub revision: i64,
    pub created_at: DateTime<FixedOffset>,
    pub updated_at: DateTime<FixedOffset>,
    pub config: SiteConfig,
}

impl Site {
    /// A new site at revision 1.
    pub fn new(id: SiteId, config: SiteConfig, now: DateTime<FixedOffset>) -> Self {
        Self {
            id,
            revision: 1,
            created_at: now,
            updated_at: now,
            config,
        }
    }

    /// The site with `config` as its next revision.
    pub fn revised(&self, config: SiteConfig, now: DateTime<FixedOffset>) -> Self {
        Self {
            revision: self.revision + 1,
            updated_at: now,
            config,
            ..self.clone()
        }
    }
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct Revision {
    pub revision: i64,
    pub created_at: DateTime<FixedOffset>,
    pub config: SiteConfig,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct CalibrationResult {
    /// Multiplies `k_m·k_mp`.
    pub blade_factor: f64,
    /// Multiplies every layer's skin friction.
    pub friction_factor: f64,
    /// RMS depth misfit with the factors the site had (m).
    pub rms_before_m: f64,
    /// RMS depth misfit with the fitted factors (m).
    pub rms_after_m: f64,
    pub readings_used: usize,
    /// Readings far off the fit that the next reading does not confirm (a typing
    /// error, most likely): left out of the fit. Check and correct them.
    pub outliers: Vec<i64>,
    /// The site config revision that carries the fitted factors.
    pub site_revision: i64,
    /// How well the readings pin the factors down: what every later prediction's
    /// `band` is made from.
    pub uncertainty: FitUncertainty,
}

/// The texts of a site config that are stored as typed: its name and its layers'.
pub fn check_texts(config: &SiteConfig) -> Result<(), ValidationError> {
    check_plain("name", &config.name)?;
    for (i, layer) in config.soil.layers.iter().enumerate() {
        check_plain(&format!("soil.layers[{i}].name"), &layer.name)?;
    }
    Ok(())
}

pub fn check_id(id: &str) -> Result<(), ValidationError> {
    let ok = (1..=64).contains(&id.len())
        && id
            .bytes()
            .all(|b| b.is_ascii_lowercase() || b.is_ascii_digit() || b == b'-')
        && !id.starts_with('-');
    if ok {
        Ok(())
    } else {
        Err(ValidationError::new(
            "id",
            "must be 1 to 64 lowercase letters, digits or '-', not starting with '-'",
        ))
    }
}

/// `"SB pump station, Shanghai"` → `"sb-pump-station-shanghai"`, cut at a word
/// within 40 characters.
pub fn slug(name: &str) -> String {
    let mut out = String::new();
    for word in name
        .split(|c: char| !c.is_ascii_alphanumeric())
        .filter(|w| !w.is_empty())
    {
        if !out.is_empty() && out.len() + 1 + word.len() > 40 {
            break;
        }
        if !out.is_empty() {
            out.push('-');
        }
        out.extend(word.chars().take(40).map(|c| c.to_ascii_lowercase()));
    }
    if out.is_empty() { "site".into() } else { out }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_slug_keeps_whole_words_within_forty_characters() {
        assert_eq!(
            slug("SB pump station, Shanghai (idealised from the paper)"),
            "sb-pump-station-shanghai-idealised-from"
        );
        assert_eq!(slug("  ~~ "), "site");
    }
}
