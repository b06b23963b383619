// Shared by the site list, the site page and the shift report: the token, API
// calls, sign-in and sign-out, the offline banner, the service worker, alerts and
// the formatting the pages use.

import { clock, dateTime, has, lang, num, t, translatePage } from './i18n.js';

export { dateTime as when, lang, num as fixed, t };

const TOKEN_KEY = 'caisson-watch.token';
// Who is signed in with a session cookie (their name), and the CSRF token their
// writes carry (API.md, "People").
const USER_KEY = 'caisson-watch.user';
const CSRF_KEY = 'caisson-watch.csrf';
// When the page last lost the server (ISO), kept across reloads while offline.
const OFFLINE_KEY = 'caisson-watch.offline-since';
// Everything the tablet keeps for the signed-in user starts with this (the
// language choice does not, and survives a sign-out).
const USER_PREFIXES = [TOKEN_KEY, USER_KEY, CSRF_KEY, OFFLINE_KEY, 'caisson-watch.outbox.'];
// Of the service worker (sw.js): cached API answers.
const API_CACHE = 'caisson-watch-api';

// A `#token=...` in the URL (the login link the service prints) is kept in local
// storage and taken out of the address bar, so it is neither bookmarked nor
// left on screen; the fragment never reaches the server.
export function token() {
  const m = /(?:^#|&)token=([^&]*)/.exec(location.hash);
  if (m) {
    localStorage.setItem(TOKEN_KEY, decodeURIComponent(m[1]));
    history.replaceState(null, '', location.pathname + location.search);
  }
  return localStorage.getItem(TOKEN_KEY);
}

/** The name of the person signed in with a session, or null (a token, or no one). */
export function currentUser() {
  return token() ? null : localStorage.getItem(USER_KEY);
}

/** Whether the tablet holds a token or a session to ask the server with. */
export function signedIn() {
  return Boolean(token() || localStorage.getItem(USER_KEY));
}

/** The server answered with an error: `{status, code, message, field}`. */
export class ApiError extends Error {
  constructor(status, detail) {
    super(detail.message ?? '');
    this.status = status;
    this.code = detail.code;
    this.field = detail.field;
  }
}

/** No answer at all: the network or the server is down, and nothing kept. */
export class Offline extends Error {}

// --- Offline: the banner, and what the service worker answered from its cache ---

// The oldest time among the answers shown from the cache since the last answer
// from the server.
let dataOf = null;

function markOffline(cachedAt) {
  if (!localStorage.getItem(OFFLINE_KEY)) localStorage.setItem(OFFLINE_KEY, new Date().toISOString());
  if (cachedAt && (!dataOf || Date.parse(cachedAt) < Date.parse(dataOf))) dataOf = cachedAt;
  renderConnection();
}

function markOnline() {
  localStorage.removeItem(OFFLINE_KEY);
  dataOf = null;
  renderConnection();
}

export function isOffline() {
  return Boolean(localStorage.getItem(OFFLINE_KEY));
}

/** "Offline since 10:42, data of 10:40" across the top, and the bar's pill. */
function renderConnection() {
  const since = localStorage.getItem(OFFLINE_KEY);
  const pill = document.getElementById('connection');
  if (pill) pill.hidden = !since;
  let banner = document.getElementById('offline-banner');
  if (!banner && since) {
    banner = document.createElement('p');
    banner.id = 'offline-banner';
    banner.className = 'offline-banner';
    banner.setAttribute('role', 'status');
    document.querySelector('main').prepend(banner);
  }
  if (!banner) return;
  banner.hidden = !since;
  if (since) {
    banner.textContent = dataOf
      ? t('offline.banner_data', { since: clock(since), data: clock(dataOf) })
      : t('offline.banner', { since: clock(since) });
  }
}

// The last answer of each polled path with its ETag: the next poll sends the tag
// and an unchanged prediction comes back as a 304 with no body.
const polled = new Map();

/** `api` for a GET that is polled: the same answer, cheaper when nothing changed. */
export function poll(path) {
  return api(path, { conditional: true });
}

export async function api(path, { method = 'GET', body, accept = 'application/json', conditional = false } = {}) {
  const headers = { Accept: accept };
  // A token when one is kept; else the session's cookie goes by itself, and a
  // write carries the session's CSRF token.
  if (token()) headers.Authorization = `Bearer ${token()}`;
  else if (method !== 'GET') headers['X-CSRF-Token'] = localStorage.getItem(CSRF_KEY) ?? '';
  if (body !== undefined) headers['Content-Type'] = 'application/json';
  const kept = conditional ? polled.get(path) : undefined;
  if (kept) headers['If-None-Match'] = kept.etag;
  let res;
  try {
    res = await fetch(`/api/v1${path}`, {
      method,
      headers,
      body: body === undefined ? undefined : JSON.stringify(body),
      cache: 'no-store',
    });
  } catch (e) {
    markOffline(null);
    throw new Offline(e.message);
  }
  // Set by the service worker on an answer it kept from an earlier visit.
  const cachedAt = res.headers.get('X-Cached-At');
  if (cachedAt) markOffline(cachedAt);
  else markOnline();
  // With `no-store` the browser hands the 304 over as it is.
  if (res.status === 304 && kept) return kept.body;
  if (!res.ok) {
    const detail = await res.json().then((b) => b.error ?? {}, () => ({}));
    throw new ApiError(res.status, detail);
  }
  const answer = await (accept === 'application/json' ? res.json() : res.text());
  const etag = res.headers.get('ETag');
  if (conditional && etag) polled.set(path, { etag, body: answer });
  return answer;
}

/** The catalog's words, a service worker, the offline banner: what every page
 * does first. Resolves once the worker controls the page (or after a few seconds
 * without one), so that the first visit's answers are kept for offline use. */
export async function startPage() {
  translatePage();
  renderConnection();
  await adoptSignOn();
  if (!('serviceWorker' in navigator)) return;
  const hadController = Boolean(navigator.serviceWorker.controller);
  // A new release's worker takes over: the page reloads onto its files.
  navigator.serviceWorker.addEventListener('controllerchange', () => {
    if (hadController) location.reload();
  });
  try {
    await navigator.serviceWorker.register('/sw.js', { scope: '/' });
  } catch (e) {
    console.warn('no service worker:', e);
    return;
  }
  if (hadController) return;
  await new Promise((resolve) => {
    navigator.serviceWorker.addEventListener('controllerchange', resolve, { once: true });
    setTimeout(resolve, 5000);
  });
}

// The sign-in form, shown when no one is signed in, the server refuses who is, or
// someone else takes the tablet over: a name and a password, or else a token.
// Signing in as someone else keeps the readings waiting to be sent, each with
// who typed it.
export function showSignIn(message) {
  const box = document.getElementById('sign-in');
  // Shown already (a poll or a retry refused again): what is being typed stays.
  if (!box.hidden && box.querySelector('form')) {
    box.querySelector('form p').textContent = message;
    return;
  }
  box.hidden = false;
  box.innerHTML = `
    <form class="panel">
      <h2>${escape(t('sign_in.title'))}</h2>
      <p>${escape(message)}</p>
      <div class="field">
        <label for="name-input">${escape(t('sign_in.name'))}</label>
        <input id="name-input" name="name" autocomplete="username">
      </div>
      <div class="field">
        <label for="password-input">${escape(t('sign_in.password'))}</label>
        <input id="password-input" name="password" type="password" autocomplete="current-password">
      </div>
      <div class="field">
        <label for="token-input">${escape(t('sign_in.token'))}</label>
        <input id="token-input" name="token" type="password" autocomplete="off">
      </div>
      <p class="sign-in-error" role="alert"></p>
      <button type="submit" class="primary">${escape(t('sign_in.submit'))}</button>
      <p class="sign-on" hidden><a class="button" id="sign-on"></a></p>
    </form>`;
  offerSignOn(box);
  box.querySelector('form').addEventListener('submit', async (ev) => {
    ev.preventDefault();
    const value = (name) => box.querySelector(`[name=${name}]`).value.trim();
    try {
      if (value('name')) await signInAs(value('name'), box.querySelector('[name=password]').value);
      else if (value('token')) localStorage.setItem(TOKEN_KEY, value('token'));
      else return;
      location.reload();
    } catch (e) {
      box.querySelector('.sign-in-error').textContent = explain(e);
    }
  });
}

/** "Sign in with <provider>" beside the name and password, when the server has
 * single sign-on (API.md, "People"). */
async function offerSignOn(box) {
  let options;
  try {
    // Not through `api`: whether the server has sign-on is no data to mark the
    // tablet offline by (a sign-out offline leaves nothing kept behind).
    const res = await fetch('/api/v1/session/sign-on', {
      headers: { Accept: 'application/json' },
      cache: 'no-store',
    });
    if (!res.ok) return;
    options = await res.json();
  } catch {
    return;
  }
  if (!options.oidc) return;
  const link = box.querySelector('#sign-on');
  link.href = options.oidc.url;
  link.textContent = t('sign_in.with_provider', { name: options.oidc.name });
  link.parentElement.hidden = false;
}

/** Back from the sign-on provider (`/#signed-on`): the session's cookie is set,
 * and who it is and its CSRF token are kept as after a password. */
async function adoptSignOn() {
  if (!/(?:^#|&)signed-on\b/.test(location.hash)) return;
  history.replaceState(null, '', location.pathname + location.search);
  try {
    await keepSession();
  } catch (e) {
    console.warn('no session after the sign-on:', e);
  }
}

/** Signs in to a session and keeps who it is and its CSRF token; a kept token
 * gives way to the person. */
async function signInAs(name, password) {
  const res = await fetch('/api/v1/session', {
    method: 'POST',
    headers: { 'Content-Type': 'application/json', Accept: 'application/json' },
    body: JSON.stringify({ name, password }),
    cache: 'no-store',
  });
  if (!res.ok) {
    const detail = await res.json().then((b) => b.error ?? {}, () => ({}));
    throw new ApiError(res.status, detail);
  }
  await keepSession();
}

/** Keeps who the session's cookie signs in and its CSRF token; a kept token
 * gives way to the person. */
async function keepSession() {
  localStorage.removeItem(TOKEN_KEY);
  const session = await api('/session');
  localStorage.setItem(USER_KEY, session.user.name);
  localStorage.setItem(CSRF_KEY, session.csrf_token);
}

/** "Change user": another person signs in on this tablet; nothing it keeps is lost. */
export function wireSwitchUser() {
  const button = document.getElementById('switch-user');
  if (!button) return;
  const who = currentUser();
  button.hidden = !signedIn();
  button.textContent = who ? t('sign_in.switch_from', { name: who }) : t('sign_in.switch');
  button.addEventListener('click', () => showSignIn(t('sign_in.switch_hint')));
}

/** Readings kept on this tablet and never stored by the server, over all sites:
 * waiting to be sent, or refused and not yet fixed. */
function unsentReadings() {
  let n = 0;
  for (const key of Object.keys(localStorage)) {
    if (!key.startsWith('caisson-watch.outbox.')) continue;
    try {
      n += (JSON.parse(localStorage.getItem(key)) ?? []).length;
    } catch {
      // Unreadable: nothing that could be sent.
    }
  }
  return n;
}

/** Sign out clears what the tablet keeps for its user: the token, the readings
 * not sent (after a confirmation naming how many), the answers kept for offline
 * use. The page's own files and the language choice stay. */
export function wireSignOut() {
  wireSwitchUser();
  const button = document.getElementById('sign-out');
  button.hidden = !signedIn();
  button.addEventListener('click', async () => {
    const n = unsentReadings();
    if (n > 0 && !confirm(t('sign_out.confirm_unsent', { n }))) return;
    // The session ends on the server too; offline, its cookie is cleared by expiry.
    if (currentUser()) await api('/session', { method: 'DELETE' }).catch(() => {});
    for (const key of Object.keys(localStorage)) {
      if (USER_PREFIXES.some((prefix) => key.startsWith(prefix))) localStorage.removeItem(key);
    }
    if ('caches' in window) await caches.delete(API_CACHE);
    location.reload();
  });
}

/** The message for an error of `api`: its code explained in the page's language. */
export function explain(e) {
  if (e instanceof Offline) return t('error.offline');
  if (e instanceof ApiError) {
    const key = `error.${e.code}`;
    const words = has(key) ? t(key) : t('error.other', { status: e.status });
    const located = e.field ? t('error.with_field', { words, field: e.field }) : words;
    // The server's own detail (in English) says what to fix: the limit, the value.
    return e.message ? t('error.with_detail', { words: located, detail: e.message }) : located;
  }
  return t('error.page', { message: e.message });
}

/** The site's open alerts, newest first. */
export async function openAlerts(site) {
  return (await api(`/sites/${encodeURIComponent(site)}/alerts`)).open;
}

/** A window of the forecast record in words: "Last 30 shifts: ±5.1 cm; same as last
 * shift ±6.0 cm; band held 25 of 30". */
export function recordText(w) {
  if (w.scored === 0) return t('record.none');
  const cm = (m) => num(m * 100, 1);
  const held = w.banded ? t('record.band_held', { held: Math.round(w.band_coverage * w.banded), banded: w.banded }) : '';
  return t('record.summary', { n: w.scored, mae: cm(w.mae_m), persistence: cm(w.persistence_mae_m) }) + held;
}

/** Who did an act (an acknowledgement, a silence, a void, an audit entry): the
 * person's name, else its `by` (a token of no one, a feed). */
export function who(act) {
  return act.user ? act.user.name : act.by;
}

export function kindName(kind) {
  return has(`alert.kind.${kind}`) ? t(`alert.kind.${kind}`) : kind;
}

// Decimals of an alert's value and limit, as the server writes them in its messages.
const ALERT_DIGITS = {
  ks_high: [3, 2], sudden_sinking: [2, 2], tilt: [3, 2], stale: [1, 1],
  sinking_rate: [2, 2], tilt_rate: [1, 1], stuck: [1, 1], overshoot: [2, 2],
};

/** An open alert in words: its kind, where it stands and its level's limit. */
export function alertText(a) {
  const [valueDigits, limitDigits] = ALERT_DIGITS[a.kind] ?? [3, 2];
  let [key, value, limit] = [a.kind, a.level_value, a.limit];
  // overshoot's value is the depth past the design depth (below 0: short of it),
  // its limit minus the margin: in words, how far short (or past) and the margin.
  if (a.kind === 'overshoot') {
    [key, value, limit] = [value >= 0 ? 'overshoot_past' : 'overshoot', Math.abs(value), -limit];
  }
  return t(`alert.text.${key}`, {
    kind: kindName(a.kind), value: num(value, valueDigits), limit: num(limit, limitDigits),
  });
}

export function levelName(level) {
  return t(`alert.level.${level}`);
}

/** "12 min ago", in words a glance takes in. */
export function age(iso, now = Date.now()) {
  const min = Math.floor((now - Date.parse(iso)) / 60000);
  if (min < 1) return t('age.now');
  if (min < 60) return t('age.min', { min });
  const h = Math.floor(min / 60);
  if (h < 48) return t('age.h_min', { h, min: min % 60 });
  return t('age.days', { days: Math.floor(h / 24) });
}

/** "N−S 12 mm, N deeper" for a level difference (m) positive when `deeper` is. */
export function levelText(axis, diffM, deeper, other) {
  const mm = Math.round(diffM * 1000);
  return mm === 0 ? t('now.level_zero', { axis })
    : t('now.level_diff', { axis, mm: num(Math.abs(mm), 0), side: t(`now.side.${mm > 0 ? deeper : other}`) });
}

/** K_s against the site's levels (`alerts.amber.ks_high`, `alerts.ks_high`): green
 * below amber, amber, red. Below 1 is the normal state of a caisson in stick-slip
 * creep, not a warning. */
export function ksLevel(ks, alerts) {
  if (!Number.isFinite(ks)) return { level: '', words: '' };
  const red = alerts.ks_high;
  const amber = alerts.amber?.ks_high;
  if (ks >= red) return { level: 'bad', words: t('ks.red', { limit: red }) };
  if (amber !== undefined && ks >= amber) return { level: 'caution', words: t('ks.amber', { limit: amber }) };
  return { level: 'good', words: amber !== undefined ? t('ks.below_amber', { limit: amber }) : t('ks.below_red', { limit: red }) };
}

/** An element with `attrs` and `children` (strings become text): no markup from data. */
export function el(tag, attrs = {}, ...children) {
  const node = document.createElement(tag);
  for (const [name, value] of Object.entries(attrs)) {
    if (value !== undefined && value !== null && value !== false) node.setAttribute(name, value === true ? '' : value);
  }
  node.append(...children.filter((c) => c !== undefined && c !== null));
  return node;
}

/** A chart's path with the page's language, so its words are the page's. */
export function chartPath(sitePath, chart, query = {}) {
  const params = new URLSearchParams({ ...query, lang });
  return `${sitePath}/charts/${chart}?${params}`;
}

/** Text made safe for markup, attribute values in quotes included. */
export function escape(text) {
  const entities = { '&': '&amp;', '<': '&lt;', '>': '&gt;', '"': '&quot;', "'": '&#39;' };
  return String(text ?? '').replace(/[&<>"']/g, (c) => entities[c]);
}
