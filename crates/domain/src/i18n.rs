//! The words of the page's languages for what the service writes itself (charts,
//! the daily report, alert messages): the catalogs of `static/i18n/` (one per
//! language, the page's own, embedded by `build.rs`), parsed once.

use std::collections::HashMap;
use std::fmt::Display;
use std::sync::LazyLock;

use serde::{Deserialize, Deserializer, Serialize, Serializer};

use super::alert::{AlertKind, Level};

include!(concat!(env!("OUT_DIR"), "/catalogs.rs"));

const DEFAULT: &str = "en";

/// Each language's tag and its key → text, as `CATALOGS` lists them.
static PARSED: LazyLock<Vec<(&'static str, HashMap<String, String>)>> = LazyLock::new(|| {
    CATALOGS
        .iter()
        .map(|(tag, json)| {
            // A broken catalog reads as English rather than stopping the service;
            // the unit tests below read every catalog.
            let words = serde_json::from_str(json).unwrap_or_else(|e| {
                tracing::error!(lang = tag, error = %e, "unreadable catalog");
                HashMap::new()
            });
            (*tag, words)
        })
        .collect()
});

/// A language of the catalogs; as JSON, its tag (`"en"`, `"zh-CN"`).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Lang(usize);

impl Lang {
    /// The tag of its catalog, `en` or `zh-CN`.
    pub fn tag(self) -> &'static str {
        PARSED[self.0].0
    }

    /// The catalog of `tag` (any case).
    pub fn find(tag: &str) -> Option<Self> {
        PARSED
            .iter()
            .position(|(t, _)| t.eq_ignore_ascii_case(tag))
            .map(Self)
    }

    pub fn default_lang() -> Self {
        Self::find(DEFAULT).unwrap_or(Self(0))
    }

    /// The tags of every catalog, for an answer refusing another.
    pub fn known() -> String {
        let known: Vec<&str> = PARSED.iter().map(|(t, _)| *t).collect();
        format!("must be one of {}", known.join(", "))
    }

    /// The catalog the header's ranges prefer most (by q-value, then order): an
    /// exact tag, else a catalog of the same primary language (`zh`, `zh-Hans`
    /// → `zh-CN`).
    pub fn from_accept_language(header: &str) -> Option<Self> {
        let mut ranges: Vec<(&str, f32)> = header
            .split(',')
            .filter_map(|item| {
                let mut parts = item.split(';').map(str::trim);
                let tag = parts.next().filter(|t| !t.is_empty())?;
                let q = parts
                    .find_map(|p| p.strip_prefix("q="))
                    .map_or(Some(1.0), |q| q.parse::<f32>().ok())?;
                (q > 0.0 && q.is_finite()).then_some((tag, q))
            })
            .collect();
        // Stable: ranges of equal weight keep the header's order.
        ranges.sort_by(|a, b| b.1.total_cmp(&a.1));
        ranges.iter().find_map(|(tag, _)| {
            Self::find(tag).or_else(|| {
                let primary = tag.split('-').next()?;
                PARSED
                    .iter()
                    .position(|(t, _)| {
                        t.split('-')
                            .next()
                            .is_some_and(|p| p.eq_ignore_ascii_case(primary))
                    })
                    .map(Self)
            })
        })
    }
}

impl Default for Lang {
    fn default() -> Self {
        Self::default_lang()
    }
}

impl Serialize for Lang {
    fn serialize<S: Serializer>(&self, serializer: S) -> Result<S::Ok, S::Error> {
        serializer.serialize_str(self.tag())
    }
}

impl<'de> Deserialize<'de> for Lang {
    fn deserialize<D: Deserializer<'de>>(deserializer: D) -> Result<Self, D::Error> {
        let tag = String::deserialize(deserializer)?;
        Self::find(&tag).ok_or_else(|| serde::de::Error::custom(Self::known()))
    }
}

/// The text of `key` in `lang`, else in English, else the key itself (a key
/// missing from a new catalog shows, rather than failing what it is in).
pub fn text(lang: Lang, key: &str) -> &str {
    let words = |l: Lang| PARSED.get(l.0).and_then(|(_, w)| w.get(key));
    words(lang)
        .or_else(|| words(Lang::default_lang()))
        .map_or(key, String::as_str)
}

/// `text` with each `{name}` replaced by its value in `args`.
pub fn format(lang: Lang, key: &str, args: &[(&str, &dyn Display)]) -> String {
    let mut out = text(lang, key).to_string();
    for (name, value) in args {
        out = out.replace(&format!("{{{name}}}"), &value.to_string());
    }
    out
}

/// An alert kind's name in `lang`.
pub fn kind_name(lang: Lang, kind: AlertKind) -> String {
    text(lang, &format!("alert.kind.{kind}")).to_string()
}

/// A level's name in `lang`.
pub fn level_name(lang: Lang, level: Level) -> String {
    text(lang, &format!("alert.level.{level}")).to_string()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn keys(tag: &str) -> Vec<&String> {
        let (_, words) = &PARSED[Lang::find(tag).expect("a catalog").0];
        let mut keys: Vec<&String> = words.keys().collect();
        keys.sort();
        keys
    }

    #[test]
    fn every_catalog_parses_and_has_the_keys_of_the_english_one_and_no_other() {
        let english = keys("en");
        assert!(english.len() > 100, "{}", english.len());
        for (tag, json) in CATALOGS {
            if let Err(e) = serde_json::from_str::<HashMap<String, String>>(json) {
                panic!("{tag} is not a catalog of strings: {e}");
            }
            let these = keys(tag);
            let missing: Vec<_> = english.iter().filter(|k| !these.contains(k)).collect();
            let extra: Vec<_> = these.iter().filter(|k| !english.contains(k)).collect();
            assert!(missing.is_empty(), "{tag} lacks {missing:?}");
            assert!(extra.is_empty(), "{tag} has keys English lacks: {extra:?}");
        }
        assert_eq!(Lang::find("zh-CN").map(Lang::tag), Some("zh-CN"));
    }

    #[test]
    fn the_page_lists_exactly_the_embedded_catalogs() {
        let listed: HashMap<String, String> =
            serde_json::from_str(include_str!("../../../static/i18n/languages.json")).unwrap();
        let mut listed: Vec<&str> = listed.keys().map(String::as_str).collect();
        listed.sort_unstable();
        let embedded: Vec<&str> = CATALOGS.iter().map(|(tag, _)| *tag).collect();
        assert_eq!(listed, embedded);
    }

    #[test]
    fn a_language_is_its_tag_in_json_and_an_unknown_one_is_refused() {
        let zh: Lang = serde_json::from_str("\"zh-cn\"").unwrap();
        assert_eq!(serde_json::to_string(&zh).unwrap(), "\"zh-CN\"");
        let refused = serde_json::from_str::<Lang>("\"fr\"").unwrap_err();
        assert!(refused.to_string().contains("en, zh-CN"), "{refused}");
    }

    #[test]
    fn words_read_in_their_language_with_their_values() {
        let zh = Lang::find("zh-CN").unwrap();
        let en = Lang::default_lang();
        assert_eq!(text(en, "chart.depth_time.title"), "Depth against time");
        assert_ne!(text(zh, "chart.depth_time.title"), "Depth against time");
        assert_eq!(text(zh, "no.such.key"), "no.such.key");
        assert_eq!(
            format(en, "chart.limit.ks_high", &[("limit", &1.25)]),
            "K_s high limit 1.25"
        );
        assert_eq!(
            format(zh, "chart.limit.design_depth", &[("depth", &22.7)]),
            "设计下沉深度 22.7 m"
        );
    }
}
