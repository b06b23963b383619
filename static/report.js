// The shift report: one shift for the hand-over, from
// GET /api/v1/sites/{site}/report?shift=…, with the site's three charts. It takes
// the token the way the site page does, and prints on A4 from the browser.

import {
  alertText, api, ApiError, el, escape, explain, fixed, kindName, ksLevel, levelName, recordText, showSignIn,
  startPage, t, signedIn, when, who, wireSignOut,
} from './common.js';
import { showChart } from './chart.js';
import { drawPlan } from './plan.js';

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
  $('report-shift').textContent = t('report.shift', { from: when(report.shift_start), to: when(report.shift_end), h: site.config.shift_hours });
  document.title = t('report.doc_title', { from: when(report.shift_start), name: report.site_name });

  const readings = report.readings;
  const first = readings[0];
  const last = readings[readings.length - 1];
  $('depth-gained').textContent = report.depth_gained_m === null ? '–' : `${fixed(report.depth_gained_m, 3)} m`;
  $('depth-range').textContent = last ? t('report.to_depth', { depth: fixed(last.depth_m, 3) }) : t('report.no_reading');
  $('ks-range').textContent = report.ks_min === null ? '–' : `${fixed(report.ks_min, 3)} – ${fixed(report.ks_max, 3)}`;
  $('ks-range').dataset.level = report.ks_max === null ? '' : ksLevel(report.ks_max, limits).level;
  $('ks-limit').textContent = t('report.ks_limit', { limit: limits.ks_high });
  $('reading-count').textContent = fixed(readings.length, 0);
  $('reading-span').textContent = first ? `${when(first.taken_at)} – ${when(last.taken_at)}` : '';
  $('dug-total').textContent = `${fixed(sum(Object.values(report.excavated_m3)), 1)} m³`;
  $('excavation').innerHTML = chamberTable(site.config.chambers, report.excavated_m3, escape(t('report.row_dug')));

  const events = [
    ...report.alerts_raised.map((a) => ({ at: a.raised_at, text: t('report.alert_raised', { what: alertText(a) }) })),
    ...report.alerts_cleared.map((a) => ({
      at: a.cleared_at, text: t('report.alert_cleared', { kind: kindName(a.kind), value: fixed(a.cleared_value, 3) }),
    })),
    ...report.alerts_acknowledged.map((a) => ({
      at: a.acknowledged.at,
      text: t('report.alert_acknowledged', {
        kind: kindName(a.kind), level: levelName(a.level), by: who(a.acknowledged), comment: a.acknowledged.comment,
      }),
    })),
  ].sort((a, b) => Date.parse(a.at) - Date.parse(b.at));
  $('shift-alerts').innerHTML = events.length
    ? events.map((e) => `<li>${escape(when(e.at))}: ${escape(e.text)}</li>`).join('')
    : `<li>${escape(t('report.no_alerts'))}</li>`;

  const p = report.prediction;
  if (p) {
    const end = p.simulation.final;
    const hours = sum(p.plan.steps.map((s) => s.hours));
    const plan = p.plan_source === 'override' ? t('report.plan_set') : t('report.plan_rate', { h: site.config.plan_lookback_h });
    const warnings = p.warnings.map((w) => t(`warning.${w.kind}`, { value: fixed(w.value, w.kind === 'ks_high' ? 3 : 2), limit: limits.ks_high }));
    $('next-prediction').replaceChildren(
      t('report.next_from', { id: p.reading_id, depth: fixed(p.state.depth_m, 3), h: fixed(hours, 0), plan }),
      el('strong', { id: 'next-depth' }, `${fixed(end.depth_m, 2)} m`),
      t('report.next_ks', { ks: fixed(end.ks, 3) }),
      warnings.length ? t('report.next_warnings', { warnings: warnings.join(t('app.list_separator')) }) : t('report.next_end'),
    );
    const a = p.advice;
    if (a) {
      $('next-advice').replaceChildren(
        t('report.advice_dig'),
        el('strong', { id: 'advice-total' }, `${fixed(sum(Object.values(a.dig_m3)), 0)} m³`),
        t(a.on_target ? 'report.advice_reach' : 'report.advice_unsafe', { depth: fixed(a.target_depth_m, 2), ks: fixed(a.ks_max, 2) }),
      );
    } else {
      $('next-advice').textContent = t('advice.none');
    }
    $('advice').innerHTML = a ? chamberTable(site.config.chambers, a.dig_m3, escape(t('report.row_dig'))) : '';
    $('forecast-record').textContent = `${t('record.title')}: ${recordText(report.forecast_record)}`;
  } else {
    $('next-prediction').textContent = t('report.no_prediction');
  }

  const heads = ['taken', 'depth', 'tilt_ns', 'tilt_ew', 'dug_total', 'ks', 'note']
    .map((k) => `<th scope="col">${escape(t(`report.col.${k}`))}</th>`).join('');
  $('readings').innerHTML = `<thead><tr>${heads}</tr></thead><tbody>${readings.map((r) => `<tr>
      <td>${escape(when(r.taken_at))}</td><td>${fixed(r.depth_m, 3)}</td><td>${fixed(r.tilt_ns_deg, 3)}</td>
      <td>${fixed(r.tilt_ew_deg, 3)}</td><td>${fixed(r.excavated_m3_total, 1)}</td><td>${fixed(r.ks, 3)}</td>
      <td class="note">${escape(r.note ?? '')}</td></tr>`).join('')}</tbody>`;
  $('report-footer').textContent = t('report.footer', { site: report.site, at: when(new Date().toISOString()) });
}


/** The site's charts from the shift's start on (all of the excavation chart). */
async function loadCharts(report) {
  const hours = Math.max(1, Math.ceil((Date.now() - Date.parse(report.shift_start)) / 3600e3));
  await Promise.all([...document.querySelectorAll('.charts figure')].map(async (fig) => {
    const query = 'timed' in fig.dataset ? { hours } : {};
    try {
      await showChart(fig, sitePath, query);
    } catch (e) {
      fig.textContent = t('charts.unavailable', { why: explain(e) });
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
    // Once shown, so that it is drawn at the width it has.
    drawPlan($('plan'), site, report.prediction);
    status('');
    await loadCharts(report);
    // For automated checks (and printing): everything is drawn.
    document.body.dataset.ready = 'true';
  } catch (e) {
    if (e instanceof ApiError && e.status === 401) showSignIn(explain(e));
    status(explain(e));
  }
}

await startPage();
if (!signedIn()) {
  showSignIn(t('sign_in.hint'));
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
