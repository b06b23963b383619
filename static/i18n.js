// The page's words and formats: one catalog per language in i18n/ (listed in
// i18n/languages.json), chosen from the switch on the page (remembered), else from
// the browser's languages, else English. Numbers, dates and times by Intl.

const LANG_KEY = 'caisson-watch.lang';
const DEFAULT = 'en';

async function load(path) {
  const res = await fetch(path);
  if (!res.ok) throw new Error(`${path}: HTTP ${res.status}`);
  return res.json();
}

/** `wanted` (BCP 47 tags, preferred first) against the `offered` tags: an exact
 * match, else the first offered one of the same language (zh-Hans → zh-CN). */
export function negotiate(wanted, offered) {
  const lower = offered.map((tag) => tag.toLowerCase());
  for (const tag of wanted) {
    const exact = lower.indexOf(String(tag).toLowerCase());
    if (exact >= 0) return offered[exact];
    const primary = String(tag).toLowerCase().split('-')[0];
    const same = lower.findIndex((o) => o.split('-')[0] === primary);
    if (same >= 0) return offered[same];
  }
  return DEFAULT;
}

/** Tag → the language's own name, e.g. {"en": "English", "zh-CN": "简体中文"}. */
export const languages = await load('/static/i18n/languages.json');
const offered = Object.keys(languages);
const chosen = localStorage.getItem(LANG_KEY);
export const lang = offered.includes(chosen) ? chosen : negotiate(navigator.languages ?? [navigator.language], offered);
const catalog = await load(`/static/i18n/${lang}.json`);
// A key missing from a new catalog reads in English rather than as its key.
const fallback = lang === DEFAULT ? catalog : await load(`/static/i18n/${DEFAULT}.json`).catch(() => ({}));
document.documentElement.lang = lang;

/** The text of `key`, with each `{name}` replaced by `params[name]`. */
export function t(key, params = {}) {
  const text = catalog[key] ?? fallback[key] ?? key;
  return text.replace(/\{(\w+)\}/g, (whole, name) => (name in params ? String(params[name]) : whole));
}

/** Whether the catalog has `key` (say, an error code the page may not know). */
export function has(key) {
  return key in catalog || key in fallback;
}

const numberFormats = new Map();

/** `v` with `digits` decimals in the page's language; "–" when not a number.
 * No grouping: depths and volumes are read digit by digit against a survey book. */
export function num(v, digits) {
  if (!Number.isFinite(v)) return '–';
  let format = numberFormats.get(digits);
  if (!format) {
    format = new Intl.NumberFormat(lang, { minimumFractionDigits: digits, maximumFractionDigits: digits, useGrouping: false });
    numberFormats.set(digits, format);
  }
  return format.format(v);
}

const dateTimeFormat = new Intl.DateTimeFormat(lang, { dateStyle: 'medium', timeStyle: 'short' });
const timeFormat = new Intl.DateTimeFormat(lang, { timeStyle: 'short' });

/** A date and time, "14 Dec 2025, 03:12" or "2025年12月14日 03:12". */
export function dateTime(iso) {
  return dateTimeFormat.format(new Date(iso));
}

/** The time alone when it is today, else the date and time. */
export function clock(iso) {
  const d = new Date(iso);
  return d.toDateString() === new Date().toDateString() ? timeFormat.format(d) : dateTimeFormat.format(d);
}

/** Fills every `data-i18n` element's text and every `data-i18n-<attr>` attribute
 * from the catalog, then adds the language switch to the bar. */
export function translatePage() {
  for (const node of document.querySelectorAll('[data-i18n]')) node.textContent = t(node.dataset.i18n);
  for (const node of document.querySelectorAll('*')) {
    for (const name of node.getAttributeNames()) {
      if (name.startsWith('data-i18n-')) node.setAttribute(name.slice('data-i18n-'.length), t(node.getAttribute(name)));
    }
  }
  const bar = document.querySelector('header.bar');
  if (!bar || document.getElementById('lang')) return;
  const select = document.createElement('select');
  select.id = 'lang';
  select.setAttribute('aria-label', t('app.language'));
  for (const [tag, name] of Object.entries(languages)) {
    const option = new Option(name, tag, tag === lang, tag === lang);
    option.lang = tag;
    select.append(option);
  }
  select.addEventListener('change', () => {
    localStorage.setItem(LANG_KEY, select.value);
    location.reload();
  });
  bar.append(select);
}
