// Shared by the site list and the site page: the token, API calls, sign-in,
// alerts and the formatting both pages use.

const TOKEN_KEY = 'caisson-watch.token';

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

/** The server answered with an error: `{status, code, message, field}`. */
export class ApiError extends Error {
  constructor(status, detail) {
    super(detail.message ?? `HTTP ${status}`);
    this.status = status;
    this.code = detail.code;
    this.field = detail.field;
  }
}

/** No answer at all: the network or the server is down. */
export class Offline extends Error {}

// The last answer of each polled path with its ETag: the next poll sends the tag
// and an unchanged prediction comes back as a 304 with no body.
const polled = new Map();

/** `api` for a GET that is polled: the same answer, cheaper when nothing changed. */
export function poll(path) {
  return api(path, { conditional: true });
}

export async function api(path, { method = 'GET', body, accept = 'application/json', conditional = false } = {}) {
  const headers = { Authorization: `Bearer ${token()}`, Accept: accept };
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
    throw new Offline(e.message);
  }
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

// The sign-in form, shown when there is no token or the server refuses it.
export function showSignIn(message) {
  const box = document.getElementById('sign-in');
  box.hidden = false;
  box.innerHTML = `
    <form class="panel">
      <h2>Sign in</h2>
      <p>${escape(message)}</p>
      <div class="field">
        <label for="token-input">Access token</label>
        <input id="token-input" name="token" type="password" autocomplete="off" required>
      </div>
      <button type="submit" class="primary">Sign in</button>
    </form>`;
  box.querySelector('form').addEventListener('submit', (ev) => {
    ev.preventDefault();
    const value = box.querySelector('input').value.trim();
    if (value) {
      localStorage.setItem(TOKEN_KEY, value);
      location.reload();
    }
  });
}

export function wireSignOut(beforeSignOut = () => true) {
  const button = document.getElementById('sign-out');
  button.hidden = !localStorage.getItem(TOKEN_KEY);
  button.addEventListener('click', () => {
    if (!beforeSignOut()) return;
    localStorage.removeItem(TOKEN_KEY);
    location.reload();
  });
}

/** The message for an error of `api`, and whether it needs a new sign-in. */
export function explain(e) {
  if (e instanceof Offline) return 'No connection to the server; retrying.';
  if (e instanceof ApiError && e.status === 401) return 'The server does not accept this token.';
  if (e instanceof ApiError && e.status === 403) return `This token may not do that: ${e.message}.`;
  if (e instanceof ApiError && e.code === 'storage_full') return "The server's disk is full (tell whoever runs it); nothing was stored, retrying.";
  if (e instanceof ApiError && e.code === 'outcome_unknown') return 'The server may have stored it; it is sent again under the same id to make sure.';
  if (e instanceof ApiError && e.code === 'database_unavailable') return "The server's database is unavailable; nothing was stored, retrying.";
  return e.message;
}

const ALERT_KINDS = { ks_high: 'K_s high', sudden_sinking: 'Sudden sinking', tilt: 'Tilt', stale: 'No reading' };

/** The site's open alerts, newest first. */
export async function openAlerts(site) {
  return (await api(`/sites/${encodeURIComponent(site)}/alerts`)).open;
}

export function alertText(a) {
  return `${ALERT_KINDS[a.kind] ?? a.kind}: ${a.message}`;
}

export function kindName(kind) {
  return ALERT_KINDS[kind] ?? kind;
}

export function fixed(v, digits) {
  return Number.isFinite(v) ? v.toFixed(digits) : '–';
}

/** "12 min ago", in words a glance takes in. */
export function age(iso, now = Date.now()) {
  const min = Math.floor((now - Date.parse(iso)) / 60000);
  if (min < 1) return 'just now';
  if (min < 60) return `${min} min ago`;
  const h = Math.floor(min / 60);
  if (h < 48) return `${h} h ${min % 60} min ago`;
  return `${Math.floor(h / 24)} days ago`;
}

/** K_s against the site's levels (`alerts.amber.ks_high`, `alerts.ks_high`): green
 * below amber, amber, red. Below 1 is the normal state of a caisson in stick-slip
 * creep, not a warning. */
export function ksLevel(ks, alerts) {
  if (!Number.isFinite(ks)) return { level: '', words: '' };
  const red = alerts.ks_high;
  const amber = alerts.amber?.ks_high;
  if (ks >= red) return { level: 'bad', words: `at or above the limit ${red}: may sink suddenly` };
  if (amber !== undefined && ks >= amber) return { level: 'caution', words: `at or above amber ${amber}: watch and prepare` };
  return { level: 'good', words: amber !== undefined ? `below amber ${amber}` : `below the limit ${red}` };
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

/** "14 Dec, 03:12", for the times of an alert's history. */
export function when(iso) {
  return new Date(iso).toLocaleString([], { dateStyle: 'medium', timeStyle: 'short' });
}

/** Text made safe for markup, attribute values in quotes included. */
export function escape(text) {
  const entities = { '&': '&amp;', '<': '&lt;', '>': '&gt;', '"': '&quot;', "'": '&#39;' };
  return String(text ?? '').replace(/[&<>"']/g, (c) => entities[c]);
}
