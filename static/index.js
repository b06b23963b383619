// The site list: each site with its latest depth, K_s in its alarm colour, open
// alerts, the age of its latest reading and its last 72 h of depth; the worst first.

import {
  age, alertText, api, ApiError, chartPath, escape, explain, fixed, ksLevel, openAlerts, poll, showSignIn,
  startPage, t, signedIn, wireSignOut,
} from './common.js';

const POLL_MS = 30000;

// Sparklines as wide as a card shows them, in CSS pixels.
const SPARKLINE_PX = 240;
const LEVEL_RANK = { red: 2, amber: 1 };

async function summary(site) {
  const path = `/sites/${encodeURIComponent(site.id)}`;
  const [prediction, alerts] = await Promise.all([
    poll(`${path}/prediction`).catch((e) => {
      if (e instanceof ApiError && e.status === 404) return null; // no reading yet
      throw e;
    }),
    openAlerts(site.id),
  ]);
  const [reading, sparkline] = prediction
    ? await Promise.all([
      api(`${path}/readings/${prediction.reading_id}`),
      api(chartPath(path, 'sparkline.svg', { width: SPARKLINE_PX }), { accept: 'image/svg+xml' }).catch(() => ''),
    ])
    : [null, ''];
  const worst = Math.max(0, ...alerts.map((a) => LEVEL_RANK[a.level] ?? 0));
  return { site, prediction, reading, alerts, sparkline, worst };
}

/** The worst open alert first (red, amber, none), then the highest K_s, then by name. */
function worstFirst(a, b) {
  const ks = (s) => s.prediction?.current.ks ?? -Infinity;
  return b.worst - a.worst || ks(b) - ks(a) || a.site.config.name.localeCompare(b.site.config.name);
}

function item({ site, prediction, reading, alerts, sparkline }) {
  const ks = prediction && ksLevel(prediction.current.ks, site.config.alerts);
  const stale = reading && Date.now() - Date.parse(reading.taken_at) > site.config.alerts.stale_after_h * 3600e3;
  const values = prediction
    ? `<span class="value depth">${fixed(prediction.state.depth_m, 2)} m</span>
       <span class="value ks" data-level="${ks.level}">K_s ${fixed(prediction.current.ks, 3)}</span>
       <span class="when${stale ? ' stale' : ''}" data-stale="${stale}">${escape(age(reading.taken_at))}</span>
       <span class="count" data-open="${alerts.length}">${escape(t('sites.open_alerts', { n: alerts.length }))}</span>
       <span class="spark" aria-label="${escape(t('sites.sparkline'))}" role="img">${sparkline}</span>`
    : `<span class="when">${escape(t('now.no_reading'))}</span>`;
  const alertList = alerts.map((a) => `<li data-level="${escape(a.level)}">${escape(alertText(a))}</li>`).join('');
  return `<li data-site="${escape(site.id)}"><a class="site-card" href="/sites/${encodeURIComponent(site.id)}">
    <span class="name">${escape(site.config.name)}</span>${values}
    ${alertList ? `<ul class="alerts">${alertList}</ul>` : ''}</a></li>`;
}

async function refresh() {
  const statusLine = document.getElementById('page-status');
  try {
    const sites = await api('/sites');
    const summaries = await Promise.all(sites.map(summary));
    document.getElementById('sites').innerHTML = summaries.sort(worstFirst).map(item).join('');
    statusLine.textContent = sites.length ? '' : t('sites.none');
  } catch (e) {
    if (e instanceof ApiError && e.status === 401) showSignIn(explain(e));
    statusLine.textContent = explain(e);
  }
}

await startPage();
if (!signedIn()) {
  showSignIn(t('sign_in.hint'));
  document.getElementById('page-status').textContent = '';
} else {
  wireSignOut();
  refresh();
  setInterval(refresh, POLL_MS);
}
