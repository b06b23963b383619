//! The words of the charts in the page's languages: the catalogs of `static/i18n/`
//! (one per language, the page's own, embedded by `build.rs`), parsed once, and the
//! language a request asks for.
//!
//! A chart takes `?lang=en|zh-CN`, else the best of its `Accept-Language`, else
//! English. An unknown `?lang` is refused (422 naming `lang`): a link that asks for
//! a language by name should learn it is not there; an `Accept-Language` names
//! what a browser would like, so one with nothing known falls back to English.

use std::collections::HashMap;
use std::fmt::Display;
use std::sync::LazyLock;

use axum::extract::FromRequestParts;
use axum::http::header::ACCEPT_LANGUAGE;
use axum::http::request::Parts;

use super::error::AppError;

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

/// A language of the catalogs.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Lang(usize);

impl Lang {
    /// The tag of its catalog, `en` or `zh-CN`.
    pub fn tag(self) -> &'static str {
        PARSED[self.0].0
    }

    fn find(tag: &str) -> Option<Self> {
        PARSED
            .iter()
            .position(|(t, _)| t.eq_ignore_ascii_case(tag))
            .map(Self)
    }

    pub fn default_lang() -> Self {
        Self::find(DEFAULT).unwrap_or(Self(0))
    }

    /// `?lang` when given (refused when not a catalog's), else the best match of
    /// `accept_language`, else English.
    pub fn negotiate(
        query_lang: Option<&str>,
        accept_language: Option<&str>,
    ) -> Result<Self, AppError> {
        if let Some(asked) = query_lang {
            return Self::find(asked).ok_or_else(|| {
                let known: Vec<&str> = PARSED.iter().map(|(t, _)| *t).collect();
                AppError::invalid("lang", format!("must be one of {}", known.join(", ")))
            });
        }
        Ok(accept_language
            .and_then(Self::from_accept_language)
            .unwrap_or_else(Self::default_lang))
    }

    /// The catalog the header's ranges prefer most (by q-value, then order): an
    /// exact tag, else a catalog of the same primary language (`zh`, `zh-Hans`
    /// → `zh-CN`).
    fn from_accept_language(header: &str) -> Option<Self> {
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

/// The text of `key` in `lang`, else in English, else the key itself (a key
/// missing from a new catalog shows, rather than failing the chart).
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

/// From a request: `?lang`, then `Accept-Language` (see `Lang::negotiate`).
impl<S: Send + Sync> FromRequestParts<S> for Lang {
    type Rejection = AppError;

    async fn from_request_parts(parts: &mut Parts, _: &S) -> Result<Self, Self::Rejection> {
        let query_lang = parts.uri.query().and_then(|q| {
            url::form_urlencoded::parse(q.as_bytes())
                .find(|(name, _)| name == "lang")
                .map(|(_, value)| value.into_owned())
        });
        let accept = parts
            .headers
            .get(ACCEPT_LANGUAGE)
            .and_then(|v| v.to_str().ok());
        Self::negotiate(query_lang.as_deref(), accept)
    }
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
            serde_json::from_str(include_str!("../../static/i18n/languages.json")).unwrap();
        let mut listed: Vec<&str> = listed.keys().map(String::as_str).collect();
        listed.sort_unstable();
        let embedded: Vec<&str> = CATALOGS.iter().map(|(tag, _)| *tag).collect();
        assert_eq!(listed, embedded);
    }

    #[test]
    fn the_language_is_the_query_s_then_the_best_accepted_then_english() {
        let tag = |q: Option<&str>, h: Option<&str>| Lang::negotiate(q, h).map(Lang::tag);
        assert_eq!(tag(Some("zh-CN"), Some("en")).unwrap(), "zh-CN");
        assert_eq!(tag(Some("zh-cn"), None).unwrap(), "zh-CN");
        assert_eq!(
            tag(None, Some("fr;q=0.9, zh-Hans;q=0.8, en;q=0.5")).unwrap(),
            "zh-CN"
        );
        assert_eq!(tag(None, Some("zh-TW, en;q=0.9")).unwrap(), "zh-CN");
        assert_eq!(tag(None, Some("en-GB;q=0.9, zh-CN")).unwrap(), "zh-CN");
        assert_eq!(tag(None, Some("zh;q=0, en-US")).unwrap(), "en");
        assert_eq!(tag(None, Some("fr, de;q=x, ;;,")).unwrap(), "en");
        assert_eq!(tag(None, None).unwrap(), "en");
        let refused = tag(Some("fr"), Some("zh-CN")).unwrap_err();
        assert!(matches!(refused, AppError::Invalid { field: Some(ref f), .. } if f == "lang"));
    }

    #[test]
    fn a_chart_s_words_read_in_its_language_with_their_values() {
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
