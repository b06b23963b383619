// The shift report: one shift for the hand-over, from
// GET /api/v1/sites/{site}/report?shift=…, with the site's three charts. It takes
// the token the way the site page does, and prints on A4 from the browser.

import {
  alertText, api, ApiError, escape, explain, fixed, ksLevel, showSignIn, token, when, wireSignOut,
} from './common.js';

const siteId = decodeURIComponent(location.pathname.split('/')[2] ?? '');
const sitePath = `/sites/${encodeURIComponent(siteId)}`;
const $ = (id) => document.getElementById(id);

function status(text) {
  $('page-status').textContent = text;
  $('page-status').hidden = !text;
}

const sum = (values) => values.reduce((a, b) => a + b, 0);

/** The shift asked for in the URL, or else the one ending now. */
function shiftStart(site) {
  const asked = new URLSearchParams(location.search).get('shift');
  if (asked) return asked;
  const start = new Date(Date.now() - site.config.shift_hours * 3600e3);
  start.setSeconds(0, 0);
  return start.toISOString();
}

/** A row of chamber ids over a row of their volumes. */
function chamberTable(chambers, volumes, label) {
  const head = chambers.map((c) => `<th scope="col">${escape(c.id)}</th>`).join('');
  const cells = chambers.map((c) => `<td>${fixed(volumes[c.id] ?? 0, 1)}</td>`).join('');
  return `<thead><tr><th></th>${head}</tr></thead><tbody><tr><th scope="row">${label}</th>${cells}</tr></tbody>`;
}

function render(site, report) {
  const limits = site.config.alerts;
  $('report-site').textContent = report.site_name;
  $('report-shift').textContent = `Shift ${when(report.shift_start)} – ${when(report.shift_end)} (${site.config.shift_hours} h)`;
  document.title = `Shift report ${when(report.shift_start)}: ${report.site_name}`;

  const readings = report.readings;
  const first = readings[0];
  const last = readings[readings.length - 1];
  $('depth-gained').textContent = report.depth_gained_m === null ? '–' : `${fixed(report.depth_gained_m, 3)} m`;
  $('depth-range').textContent = last ? `to ${fixed(last.depth_m, 3)} m` : 'no reading in the shift';
  $('ks-range').textContent = report.ks_min === null ? '–' : `${fixed(report.ks_min, 3)} – ${fixed(report.ks_max, 3)}`;
  $('ks-range').dataset.level = report.ks_max === null ? '' : ksLevel(report.ks_max, limits).level;
  $('ks-limit').textContent = `limit ${limits.ks_high}`;
  $('reading-count').textContent = String(readings.length);
  $('reading-span').textContent = first ? `${when(first.taken_at)} – ${when(last.taken_at)}` : '';
  $('dug-total').textContent = `${fixed(sum(Object.values(report.excavated_m3)), 1)} m³`;
  $('excavation').innerHTML = chamberTable(site.config.chambers, report.excavated_m3, 'dug');

  const events = [
    ...report.alerts_raised.map((a) => ({ at: a.raised_at, text: `Raised: ${alertText(a)}` })),
    ...report.alerts_cleared.map((a) => ({ at: a.cleared_at, text: `Cleared: ${a.kind} at ${fixed(a.cleared_value, 3)}` })),
    ...report.alerts_acknowledged.map((a) => ({
      at: a.acknowledged.at, text: `Acknowledged: ${a.kind} (${a.level}) by ${a.acknowledged.by}: ${a.acknowledged.comment}`,
    })),
  ].sort((a, b) => Date.parse(a.at) - Date.parse(b.at));
  $('shift-alerts').innerHTML = events.length
    ? events.map((e) => `<li>${escape(when(e.at))}: ${escape(e.text)}</li>`).join('')
    : '<li>None raised or cleared.</li>';

  const p = report.prediction;
  if (p) {
    const end = p.simulation.final;
    const hours = sum(p.plan.steps.map((s) => s.hours));
    $('next-prediction').innerHTML = `From the latest reading (no. ${p.reading_id}, at ${fixed(p.state.depth_m, 3)} m), over ${fixed(hours, 0)} h at `
      + `${p.plan_source === 'override' ? 'the plan set' : `the rate of the last ${site.config.plan_lookback_h} h`}: `
      + `<strong id="next-depth">${fixed(end.depth_m, 2)} m</strong>, K<sub>s</sub> ${fixed(end.ks, 3)}`
      + (p.warnings.length ? `; ${escape(p.warnings.map((w) => w.message).join('; '))}` : '.');
    const a = p.advice;
    $('next-advice').innerHTML = a
      ? `Advice: dig <strong id="advice-total">${fixed(sum(Object.values(a.dig_m3)), 0)} m³</strong> to reach ${fixed(a.target_depth_m, 2)} m `
        + `(K<sub>s</sub> up to ${fixed(a.ks_max, 2)})${a.on_target ? '.' : ': it does not get there safely.'}`
      : 'No digging holds it at the planned depth: watch for a drop.';
    $('advice').innerHTML = a ? chamberTable(site.config.chambers, a.dig_m3, 'dig') : '';
  } else {
    $('next-prediction').textContent = 'No prediction: the site has no reading yet.';
  }

  $('readings').innerHTML = `<thead><tr><th scope="col">Taken</th><th scope="col">Depth (m)</th>
    <th scope="col">Tilt N–S (°)</th><th scope="col">Tilt E–W (°)</th><th scope="col">Dug, total (m³)</th>
    <th scope="col">K<sub>s</sub></th><th scope="col">Note</th></tr></thead><tbody>${readings.map((r) => `<tr>
      <td>${escape(when(r.taken_at))}</td><td>${fixed(r.depth_m, 3)}</td><td>${fixed(r.tilt_ns_deg, 3)}</td>
      <td>${fixed(r.tilt_ew_deg, 3)}</td><td>${fixed(r.excavated_m3_total, 1)}</td><td>${fixed(r.ks, 3)}</td>
      <td class="note">${escape(r.note ?? '')}</td></tr>`).join('')}</tbody>`;
  $('report-footer').textContent = `caisson-watch · site ${report.site} · printed ${when(new Date().toISOString())}`;
}

/** The site's charts from the shift's start on (all of the excavation chart). */
async function loadCharts(report) {
  const hours = Math.max(1, Math.ceil((Date.now() - Date.parse(report.shift_start)) / 3600e3));
  await Promise.all([...document.querySelectorAll('.charts figure')].map(async (fig) => {
    const query = 'timed' in fig.dataset ? `?hours=${hours}` : '';
    try {
      fig.innerHTML = await api(`${sitePath}/charts/${fig.dataset.chart}${query}`, { accept: 'image/svg+xml' });
    } catch (e) {
      fig.textContent = `Chart unavailable: ${explain(e)}`;
    }
  }));
}

async function load() {
  try {
    const site = await api(sitePath);
    $('site-link').href = sitePath;
    const start = shiftStart(site);
    // Shown as local time in the picker; sent with its offset.
    const local = new Date(Date.parse(start) - new Date().getTimezoneOffset() * 60e3);
    $('shift-start').value = local.toISOString().slice(0, 16);
    const report = await api(`${sitePath}/report?shift=${encodeURIComponent(start)}`);
    render(site, report);
    $('report').hidden = false;
    status('');
    await loadCharts(report);
    // For automated checks (and printing): everything is drawn.
    document.body.dataset.ready = 'true';
  } catch (e) {
    if (e instanceof ApiError && e.status === 401) showSignIn(explain(e));
    status(explain(e));
  }
}

if (!token()) {
  showSignIn('Open the login link you were given, or paste your access token.');
  status('');
} else {
  wireSignOut();
  $('print').addEventListener('click', () => print());
  $('shift-form').addEventListener('submit', (ev) => {
    ev.preventDefault();
    const start = new Date($('shift-start').value);
    location.search = `?shift=${encodeURIComponent(start.toISOString())}`;
  });
  load();
}
