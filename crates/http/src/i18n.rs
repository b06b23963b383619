//! The language a request asks for, of the page's catalogs (`domain::i18n`).
//!
//! A chart takes `?lang=en|zh-CN`, else the best of its `Accept-Language`, else
//! English. An unknown `?lang` is refused (422 naming `lang`): a link that asks for
//! a language by name should learn it is not there; an `Accept-Language` names
//! what a browser would like, so one with nothing known falls back to English.

use axum::extract::FromRequestParts;
use axum::http::header::ACCEPT_LANGUAGE;
use axum::http::request::Parts;

use super::error::AppError;
pub use caisson_domain::i18n::{Lang, format, text};

/// `?lang` when given (refused when not a catalog's), else the best match of
/// `accept_language`, else English.
pub fn negotiate(
    query_lang: Option<&str>,
    accept_language: Option<&str>,
) -> Result<Lang, AppError> {
    if let Some(asked) = query_lang {
        return Lang::find(asked).ok_or_else(|| AppError::invalid("lang", Lang::known()));
    }
    Ok(accept_language
        .and_then(Lang::from_accept_language)
        .unwrap_or_else(Lang::default_lang))
}

/// The language a request asks for, as an extractor: `?lang`, then
/// `Accept-Language` (see `negotiate`).
pub struct Asked(pub Lang);

impl<S: Send + Sync> FromRequestParts<S> for Asked {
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
        negotiate(query_lang.as_deref(), accept).map(Asked)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_language_is_the_query_s_then_the_best_accepted_then_english() {
        let tag = |q: Option<&str>, h: Option<&str>| negotiate(q, h).map(Lang::tag);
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
}
