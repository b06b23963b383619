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

export async function api(path, { method = 'GET', body, accept = 'application/json' } = {}) {
  const headers = { Authorization: `Bearer ${token()}`, Accept: accept };
  if (body !== undefined) headers['Content-Type'] = 'application/json';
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
  if (!res.ok) {
    const detail = await res.json().then((b) => b.error ?? {}, () => ({}));
    throw new ApiError(res.status, detail);
  }
  return accept === 'application/json' ? res.json() : res.text();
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

/** K_s against 1 (below it the caisson stops) and the site's `alerts.ks_high`. */
export function ksLevel(ks, high) {
  if (!Number.isFinite(ks)) return { level: '', words: '' };
  if (ks >= high) return { level: 'bad', words: `at or above the limit ${high}: may sink suddenly` };
  if (ks < 1) return { level: 'caution', words: 'below 1: not sinking' };
  return { level: 'good', words: `between 1 and the limit ${high}` };
}

/** Text made safe for markup, attribute values in quotes included. */
export function escape(text) {
  const entities = { '&': '&amp;', '<': '&lt;', '>': '&gt;', '"': '&quot;', "'": '&#39;' };
  return String(text ?? '').replace(/[&<>"']/g, (c) => entities[c]);
}
