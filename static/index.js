// The site list: each site with its latest depth, K_s and open alerts.

import {
  age, alertText, api, ApiError, escape, explain, fixed, ksLevel, openAlerts, poll, showSignIn,
  startPage, t, token, wireSignOut,
} from './common.js';

const POLL_MS = 30000;

async function summary(site) {
  const path = `/sites/${encodeURIComponent(site.id)}`;
  const [prediction, alerts] = await Promise.all([
    poll(`${path}/prediction`).catch((e) => {
      if (e instanceof ApiError && e.status === 404) return null; // no reading yet
      throw e;
    }),
    openAlerts(site.id),
  ]);
  const reading = prediction && (await api(`${path}/readings/${prediction.reading_id}`));
  return { site, prediction, reading, alerts };
}

function item({ site, prediction, reading, alerts }) {
  const ks = prediction && ksLevel(prediction.current.ks, site.config.alerts);
  const values = prediction
    ? `<span class="value">${fixed(prediction.state.depth_m, 2)} m</span>
       <span class="value" data-level="${ks.level}">K_s ${fixed(prediction.current.ks, 3)}</span>
       <span class="when">${escape(age(reading.taken_at))}</span>`
    : `<span class="when">${escape(t('now.no_reading'))}</span>`;
  const alertList = alerts.map((a) => `<li data-level="${escape(a.level)}">${escape(alertText(a))}</li>`).join('');
  return `<li><a class="site-card" href="/sites/${encodeURIComponent(site.id)}">
    <span class="name">${escape(site.config.name)}</span>${values}
    ${alertList ? `<ul class="alerts">${alertList}</ul>` : ''}</a></li>`;
}

async function refresh() {
  const statusLine = document.getElementById('page-status');
  try {
    const sites = await api('/sites');
    const summaries = await Promise.all(sites.map(summary));
    document.getElementById('sites').innerHTML = summaries.map(item).join('');
    statusLine.textContent = sites.length ? '' : t('sites.none');
  } catch (e) {
    if (e instanceof ApiError && e.status === 401) showSignIn(explain(e));
    statusLine.textContent = explain(e);
  }
}

await startPage();
if (!token()) {
  showSignIn(t('sign_in.hint'));
  document.getElementById('page-status').textContent = '';
} else {
  wireSignOut();
  refresh();
  setInterval(refresh, POLL_MS);
}
