//! Alert channels beside webhooks (issue 31): the chat robots of DingTalk, WeCom
//! and Feishu, and SMS through an HTTP gateway. Each is a receiver of the same
//! outbox as webhooks (stored in the webhooks table, with its kind and settings):
//! retried, dead-lettered and listed as a webhook's deliveries are. This module is
//! what is stored of one, and what each is sent: the message and its signature.

use base64::Engine;
use base64::engine::general_purpose::STANDARD;
use chrono::{DateTime, FixedOffset};
use hmac::{Hmac, Mac};
use serde::{Deserialize, Serialize};
use sha2::Sha256;
use utoipa::ToSchema;

use super::alert::{AlertEvent, AlertKind, Change, Level};
use super::duty::minutes_of;
use super::i18n::{self, Lang};
use super::reading::checked_text;
use super::secret::SigningSecret;
use super::time;
use super::webhook::check_url;
use caisson_model::ValidationError;

/// Where a channel sends.
#[derive(
    Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, ToSchema, strum::EnumString,
)]
#[serde(rename_all = "snake_case")]
#[strum(serialize_all = "snake_case")]
pub enum ChannelKind {
    /// Email to `to`, through `--smtp-url` from `--smtp-from`.
    Email,
    /// A DingTalk group's custom robot, signed when it has a secret.
    Dingtalk,
    /// A WeCom (企业微信) group robot: its key is in its URL.
    Wecom,
    /// A Feishu (飞书) group's custom bot, signed when it has a secret.
    Feishu,
    /// An SMS gateway: `template` is the JSON body, with `{to}` and `{text}`.
    Sms,
}

/// A channel to register: `POST /sites/{site}/channels`.
#[derive(Debug, Clone, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct NewChannel {
    pub kind: ChannelKind,
    /// 1 to 100 characters, for people.
    pub name: String,
    /// The robot's or the gateway's address (none for email).
    #[serde(default)]
    pub url: Option<String>,
    /// DingTalk's `SEC…` or Feishu's signing secret; never answered.
    #[serde(default)]
    #[schema(value_type = Option<String>)]
    pub secret: Option<SigningSecret>,
    /// `sms`: the gateway's JSON body, with `{to}` and `{text}` placeholders.
    #[serde(default)]
    pub template: Option<String>,
    /// `email`: addresses it always goes to; `sms`: numbers; besides the people on
    /// duty (`PUT …/duty`).
    #[serde(default)]
    pub to: Vec<String>,
    /// Only these kinds are sent; all of them when absent.
    #[serde(default)]
    pub kinds: Option<Vec<AlertKind>>,
    /// Only events at these levels are sent; both when absent.
    #[serde(default)]
    pub levels: Option<Vec<Level>>,
    /// `email`: the previous day's report is emailed to `to` each day at this
    /// `HH:MM` on the duty's clock (UTC without a duty).
    #[serde(default)]
    pub daily_report_at: Option<String>,
}

/// What is stored of a channel besides its URL and secret, and answered.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct ChannelSettings {
    pub kind: ChannelKind,
    pub name: String,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub template: Option<String>,
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub to: Vec<String>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub levels: Option<Vec<Level>>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub daily_report_at: Option<String>,
    /// Whether it signs (its secret is never answered).
    pub signed: bool,
}

/// A registered channel.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct Channel {
    pub id: String,
    pub site: String,
    /// `null` for email.
    pub url: Option<String>,
    /// `null`: every kind.
    pub kinds: Option<Vec<AlertKind>>,
    #[serde(flatten)]
    pub settings: ChannelSettings,
    pub created_at: DateTime<FixedOffset>,
}

/// Longest name and template.
const MAX_NAME: usize = 100;
const MAX_TEMPLATE: usize = 4_000;

impl NewChannel {
    /// Checks it, naming the field at fault.
    pub fn validate(&self, allow_private: bool) -> Result<(), ValidationError> {
        let name = checked_text("name", &self.name)?;
        if name.trim().is_empty() || name.chars().count() > MAX_NAME {
            return Err(ValidationError::new("name", "1 to 100 characters"));
        }
        match (&self.url, self.kind) {
            (Some(_), ChannelKind::Email) => {
                return Err(ValidationError::new("url", "email goes through --smtp-url"));
            }
            (None, ChannelKind::Email) => {}
            (Some(url), _) => check_url(url, allow_private)?,
            (None, _) => return Err(ValidationError::new("url", "is needed")),
        }
        let signs = matches!(self.kind, ChannelKind::Dingtalk | ChannelKind::Feishu);
        if self.secret.is_some() && !signs {
            return Err(ValidationError::new(
                "secret",
                "only dingtalk and feishu robots sign",
            ));
        }
        match (self.kind, &self.template) {
            (ChannelKind::Sms, None) => {
                return Err(ValidationError::new("template", "an sms channel needs one"));
            }
            (ChannelKind::Sms, Some(template)) => {
                checked_text("template", template)?;
                let filled = fill(template, "+8613800000000", "text");
                if template.len() > MAX_TEMPLATE
                    || serde_json::from_str::<serde_json::Value>(&filled).is_err()
                {
                    return Err(ValidationError::new(
                        "template",
                        "a JSON body of at most 4000 bytes, with {to} and {text} inside strings",
                    ));
                }
            }
            (_, Some(_)) => {
                return Err(ValidationError::new(
                    "template",
                    "only an sms channel has one",
                ));
            }
            (_, None) => {}
        }
        match (self.kind, &self.daily_report_at) {
            (ChannelKind::Email, Some(at)) if minutes_of(at).is_none() => {
                return Err(ValidationError::new(
                    "daily_report_at",
                    "HH:MM, 00:00 to 23:59",
                ));
            }
            (ChannelKind::Email, _) | (_, None) => {}
            (_, Some(_)) => {
                return Err(ValidationError::new(
                    "daily_report_at",
                    "only an email channel sends the daily report",
                ));
            }
        }
        if self.kind == ChannelKind::Email {
            for (i, to) in self.to.iter().enumerate() {
                let ok = to.len() <= 254
                    && to.split_once('@').is_some_and(|(user, host)| {
                        !user.is_empty() && host.contains('.') && !host.contains('@')
                    })
                    && !to
                        .chars()
                        .any(|c| c.is_whitespace() || c.is_control() || "<>,;\"".contains(c));
                if !ok {
                    return Err(ValidationError::new(format!("to[{i}]"), "an email address"));
                }
            }
            return Ok(());
        }
        for (i, to) in self.to.iter().enumerate() {
            let ok = !to.is_empty()
                && to.len() <= 20
                && to
                    .chars()
                    .enumerate()
                    .all(|(k, c)| c.is_ascii_digit() || (k == 0 && c == '+'));
            if !ok {
                return Err(ValidationError::new(
                    format!("to[{i}]"),
                    "a phone number: digits, + first",
                ));
            }
        }
        Ok(())
    }

    /// Splits it into what is stored in the open and its secret.
    pub fn register(
        self,
        site: &str,
        at: DateTime<FixedOffset>,
    ) -> (Channel, Option<SigningSecret>) {
        let channel = Channel {
            id: format!("ch_{}", uuid::Uuid::new_v4().simple()),
            site: site.to_string(),
            url: self.url,
            kinds: self.kinds,
            settings: ChannelSettings {
                kind: self.kind,
                name: self.name,
                template: self.template,
                to: self.to,
                levels: self.levels,
                daily_report_at: self.daily_report_at,
                signed: self.secret.is_some(),
            },
            created_at: at,
        };
        (channel, self.secret)
    }
}

/// What a message says beside its event: the site's latest state, where its
/// page is, and the language it is written in.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Context {
    pub depth_m: Option<f64>,
    pub ks: Option<f64>,
    /// The forecast depth at the shift's end.
    pub forecast_depth_m: Option<f64>,
    /// The site's page, from `--public-url`.
    pub page: Option<String>,
    /// The chat ids of the people on duty it goes to, for @mentions.
    pub mentions: Vec<String>,
    /// The site's (its duty's `lang`).
    pub lang: Lang,
}

fn metres(v: Option<f64>) -> String {
    v.map_or("–".into(), |v| format!("{v:.3} m"))
}

/// The decimals of a kind's value and limit, as the page shows them.
fn digits(kind: AlertKind) -> (usize, usize) {
    match kind {
        AlertKind::KsHigh | AlertKind::Tilt => (3, 2),
        AlertKind::Stale | AlertKind::TiltRate | AlertKind::Stuck => (1, 1),
        AlertKind::SuddenSinking | AlertKind::SinkingRate | AlertKind::Overshoot => (2, 2),
    }
}

/// The event in words of `lang`: where the alert stands against its level's
/// limit, or that it went back to amber or cleared, as the page words an alert.
fn event_text(event: &AlertEvent, lang: Lang) -> String {
    let (dv, dl) = digits(event.kind);
    let kind = i18n::kind_name(lang, event.kind);
    let (mut key, mut value, mut limit) = (
        format!("alert.text.{}", event.kind),
        event.value,
        event.limit,
    );
    match event.change {
        Change::Deescalated => key = "message.deescalated".into(),
        Change::Cleared => key = "message.cleared".into(),
        // Overshoot's value is the depth past the design depth (below 0: short of
        // it), its limit minus the margin: in words, how far short or past, and the margin.
        _ if event.kind == AlertKind::Overshoot => {
            if value >= 0.0 {
                key = "alert.text.overshoot_past".into();
            }
            (value, limit) = (value.abs(), -limit);
        }
        _ => {}
    }
    let unit = match event.change {
        Change::Deescalated | Change::Cleared => event.kind.unit(),
        _ => "",
    };
    let value = format!("{value:.dv$}{unit}");
    let limit = format!("{limit:.dl$}{unit}");
    let mut text = i18n::format(
        lang,
        &key,
        &[("kind", &kind), ("value", &value), ("limit", &limit)],
    );
    if let (Change::Acknowledged, Some(by)) = (event.change, event.acknowledged_by()) {
        let at = time::time_text(&event.at);
        let comment = event.comment.as_deref().unwrap_or("");
        text.push_str(&format!(
            "\n\n{}",
            i18n::format(
                lang,
                "alert.acknowledged_by",
                &[("by", &by), ("at", &at), ("comment", &comment)]
            )
        ));
    }
    text
}

/// The title: level, site, kind and what happened, as a subject line reads.
pub fn title(event: &AlertEvent, lang: Lang) -> String {
    i18n::format(
        lang,
        "message.title",
        &[
            ("level", &i18n::level_name(lang, event.level)),
            ("site", &event.site),
            ("kind", &i18n::kind_name(lang, event.kind)),
            (
                "change",
                &i18n::text(lang, &format!("message.{}", event.change.as_ref())).to_string(),
            ),
        ],
    )
}

/// The markdown body every robot gets: the event, the reading, `K_s`, the
/// forecast and a link to the page.
pub fn markdown(event: &AlertEvent, context: &Context) -> String {
    let lang = context.lang;
    let reading = event
        .reading_id
        .map_or("–".to_string(), |id| format!("#{id}"));
    let ks = context.ks.map_or("–".into(), |ks| format!("{ks:.3}"));
    let lines = [
        i18n::format(
            lang,
            "message.reading",
            &[("reading", &reading), ("depth", &metres(context.depth_m))],
        ),
        i18n::format(lang, "message.ks", &[("ks", &ks)]),
        i18n::format(
            lang,
            "message.forecast",
            &[("depth", &metres(context.forecast_depth_m))],
        ),
        i18n::format(lang, "message.at", &[("at", &time::time_text(&event.at))]),
    ];
    let mut text = format!(
        "### {}\n\n{}\n",
        title(event, lang),
        event_text(event, lang)
    );
    for line in lines {
        text.push_str(&format!("\n- {line}"));
    }
    if let Some(page) = &context.page {
        text.push_str(&format!(
            "\n\n[{}]({page})",
            i18n::text(lang, "message.open_page")
        ));
    }
    text
}

/// An email's HTML part: the markdown's lines, escaped, with the page linked.
pub fn html(event: &AlertEvent, context: &Context) -> String {
    let lang = context.lang;
    let escape = |s: &str| {
        s.replace('&', "&amp;")
            .replace('<', "&lt;")
            .replace('>', "&gt;")
            .replace('"', "&quot;")
    };
    let colour = match event.level {
        Level::Red => "#c62828",
        Level::Amber => "#ef8f00",
    };
    let mut out = format!(
        "<!doctype html><html lang=\"{}\"><head><meta charset=\"utf-8\"></head><body>\
         <h2 style=\"color:{colour}\">{}</h2><p>{}</p><ul>",
        lang.tag(),
        escape(&title(event, lang)),
        escape(&event_text(event, lang))
    );
    for line in markdown(event, context)
        .lines()
        .filter_map(|l| l.strip_prefix("- "))
    {
        out.push_str(&format!("<li>{}</li>", escape(line)));
    }
    out.push_str("</ul>");
    if let Some(page) = &context.page {
        out.push_str(&format!(
            "<p><a href=\"{}\">{}</a></p>",
            escape(page),
            escape(i18n::text(lang, "message.open_page"))
        ));
    }
    out.push_str("</body></html>");
    out
}

/// The plain text an SMS carries.
pub fn short_text(event: &AlertEvent, lang: Lang) -> String {
    format!("{}: {}", title(event, lang), event_text(event, lang))
}

/// Whether `event` goes to a channel of `settings` (its kinds are the outbox's
/// filter; its levels are this).
pub fn wants(settings: &ChannelSettings, event: &AlertEvent) -> bool {
    settings
        .levels
        .as_ref()
        .is_none_or(|levels| levels.contains(&event.level))
}

/// `template` with `{to}` and `{text}` put in as JSON string contents.
pub fn fill(template: &str, to: &str, text: &str) -> String {
    let inside = |s: &str| {
        let quoted = serde_json::to_string(s).unwrap_or_default();
        quoted[1..quoted.len() - 1].to_string()
    };
    template
        .replace("{to}", &inside(to))
        .replace("{text}", &inside(text))
}

fn hmac_base64(key: &[u8], message: &[u8]) -> String {
    let mut mac = Hmac::<Sha256>::new_from_slice(key).expect("HMAC takes a key of any length");
    mac.update(message);
    STANDARD.encode(mac.finalize().into_bytes())
}

/// DingTalk's signature (its custom robot's security setting "加签"): the base64
/// of HMAC-SHA256 keyed by the secret over `"{timestamp_ms}\n{secret}"`; sent as
/// the URL's `timestamp` and `sign` (URL-encoded).
pub fn dingtalk_sign(secret: &str, timestamp_ms: i64) -> String {
    hmac_base64(
        secret.as_bytes(),
        format!("{timestamp_ms}\n{secret}").as_bytes(),
    )
}

/// Feishu's signature (its custom bot's "签名校验"): the base64 of HMAC-SHA256
/// keyed by `"{timestamp_s}\n{secret}"` over nothing; sent in the body with the
/// timestamp.
pub fn feishu_sign(secret: &str, timestamp_s: i64) -> String {
    hmac_base64(format!("{timestamp_s}\n{secret}").as_bytes(), b"")
}

/// The robot's JSON body for `event` (`dingtalk`, `wecom`, `feishu`).
pub fn robot_body(kind: ChannelKind, event: &AlertEvent, context: &Context) -> serde_json::Value {
    let mut text = markdown(event, context);
    let title = title(event, context.lang);
    // Each robot's own mention syntax, as its markdown documents it.
    let mention = |id: &String| match kind {
        ChannelKind::Dingtalk => format!("@{id}"),
        ChannelKind::Wecom => format!("<@{id}>"),
        _ => format!("<at id={id}></at>"),
    };
    if !context.mentions.is_empty() {
        let all: Vec<String> = context.mentions.iter().map(mention).collect();
        text.push_str(&format!("\n\n{}", all.join(" ")));
    }
    match kind {
        ChannelKind::Dingtalk => serde_json::json!({
            "msgtype": "markdown",
            "markdown": {"title": title, "text": text},
            "at": {"atUserIds": context.mentions, "isAtAll": false},
        }),
        ChannelKind::Wecom => serde_json::json!({
            "msgtype": "markdown",
            "markdown": {"content": text},
        }),
        ChannelKind::Feishu | ChannelKind::Sms | ChannelKind::Email => serde_json::json!({
            "msg_type": "interactive",
            "card": {
                "header": {
                    "title": {"tag": "plain_text", "content": title},
                    "template": match event.level { Level::Red => "red", Level::Amber => "orange" },
                },
                "elements": [{"tag": "markdown", "content": text}],
            },
        }),
    }
}

/// Whether a robot's 2xx answer says it took the message: DingTalk and WeCom
/// answer `errcode` 0, Feishu `code` 0 (an answer without either is taken).
pub fn robot_accepted(answer: &str) -> Result<(), String> {
    let Ok(json) = serde_json::from_str::<serde_json::Value>(answer) else {
        return Ok(());
    };
    let code = json
        .get("errcode")
        .or_else(|| json.get("code"))
        .or_else(|| json.get("StatusCode"))
        .and_then(|c| c.as_i64());
    match code {
        None | Some(0) => Ok(()),
        Some(code) => {
            let message = ["errmsg", "msg", "StatusMessage"]
                .iter()
                .find_map(|k| json.get(*k).and_then(|m| m.as_str()))
                .unwrap_or("");
            Err(format!("the robot refused it: code {code} {message}"))
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    // Computed independently, as each platform's documentation shows it (Python):
    // base64.b64encode(hmac.new(b"SECabc", b"1700000000000\nSECabc",
    //   hashlib.sha256).digest())
    #[test]
    fn dingtalk_signs_timestamp_and_secret_keyed_by_the_secret() {
        assert_eq!(
            dingtalk_sign("SECabc", 1_700_000_000_000),
            "jcUpW0QmtKduN03n4JqQ0PBosVjqnM8gU7fIIvsDmCM="
        );
    }

    // base64.b64encode(hmac.new(b"1700000000\nsecret", b"", hashlib.sha256).digest())
    #[test]
    fn feishu_signs_nothing_keyed_by_timestamp_and_secret() {
        assert_eq!(
            feishu_sign("secret", 1_700_000_000),
            "fiWS2+gh28DOydAv7hzONH/mDn9+b1Y4Y5ivXWXy8vA="
        );
    }

    #[test]
    fn a_template_gets_its_values_as_json_string_contents() {
        let filled = fill(
            r#"{"phone": "{to}", "msg": "{text}"}"#,
            "+86138",
            "a \"b\"\nc",
        );
        let json: serde_json::Value = serde_json::from_str(&filled).unwrap();
        assert_eq!(json["msg"], "a \"b\"\nc");
        assert_eq!(json["phone"], "+86138");
    }

    #[test]
    fn a_robot_answer_with_a_code_other_than_0_is_a_failure() {
        assert_eq!(robot_accepted(r#"{"errcode":0,"errmsg":"ok"}"#), Ok(()));
        assert!(robot_accepted(r#"{"errcode":310000,"errmsg":"sign not match"}"#).is_err());
        assert!(robot_accepted(r#"{"code":19021,"msg":"sign match fail"}"#).is_err());
        assert_eq!(robot_accepted("ok"), Ok(()));
    }
}
