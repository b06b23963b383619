// The site page: the latest reading, the predicted shift, open alerts, charts,
// and the reading form with its outbox for readings made while offline.

import {
  age, alertText, api, ApiError, el, escape, explain, fixed, kindName, ksLevel, levelName, levelText,
  Offline, poll, recordText, showSignIn, signedIn, startPage, t, when, who, wireSignOut, currentUser,
} from './common.js';
import { showChart } from './chart.js';
import { drawPlan } from './plan.js';
import { loadPractice } from './practice.js';
import { buildReading, cumulativeBase, formField, formFieldsOf, Outbox } from './reading.js';

const POLL_MS = 15000;
// How many of the latest readings are listed, each with "Correct".
const LATEST = 5;
// While readings wait, the outbox is retried this often (and when the browser
// says it is back online); `?retry_ms=` sooner (a test that waits for it).
const RETRY_MS = Math.max(100, Number(new URLSearchParams(location.search).get('retry_ms')) || 5000);

const siteId = decodeURIComponent(location.pathname.split('/')[2] ?? '');
const sitePath = `/sites/${encodeURIComponent(siteId)}`;
const outbox = new Outbox(siteId);
const $ = (id) => document.getElementById(id);

// What is shown now; `refresh` fetches only what changed.
let site = null;
let prediction = null;
let reading = null;
// The `taken_at` the form's next reading keeps: that of the reading it corrects.
let correcting = null;

function status(text) {
  $('page-status').textContent = text;
  $('page-status').hidden = !text;
}

function renderOutbox() {
  const items = outbox.items();
  const n = items.length;
  const pill = $('outbox-count');
  pill.hidden = n === 0;
  // Whose readings wait for them to sign in again.
  const others = [...new Set(items.map((i) => i.user).filter((u) => u && u !== currentUser()))];
  pill.textContent = [t('outbox.waiting', { n }), ...others.map((name) => t('outbox.typed_by', { name }))].join(' · ');
  if (site) renderTotals();
}

// --- The latest reading and the prediction ---------------------------------

function card(title, valueId, subId) {
  return `<div class="card"><h3>${escape(title)}</h3>
    <p class="big" id="${valueId}"></p><p class="sub" id="${subId}"></p></div>`;
}

function buildCards() {
  $('now').innerHTML = [
    card(t('now.depth'), 'current-depth', 'current-phase'),
    card(t('now.ks'), 'current-ks', 'current-ks-words'),
    `<div class="card predicted"><h3 id="predicted-title"></h3>
      <p class="big"><span id="predicted-depth"></span> <span class="range" id="predicted-band"
        title="${escape(t('now.band_hint'))}"></span></p>
      <p class="mid">K_s <span id="predicted-ks"></span></p>
      <p class="sub" id="predicted-ks-chance"></p>
      <p class="sub" id="predicted-plan"></p></div>`,
    `<div class="card"><h3>${escape(t('now.level_title'))}</h3>
      <p class="mid" id="level-ns"></p><p class="mid" id="level-ew"></p>
      <p class="sub">${escape(t('now.level_across', { d: fixed(site.config.caisson.outer_diameter_m, 1) }))}</p></div>`,
    `<div class="card"><h3>${escape(t('now.latest_title'))}</h3>
      <p class="mid" id="reading-age"></p><p class="sub" id="reading-when"></p></div>`,
    `<div class="card advice"><h3>${escape(t('now.advice_title'))}</h3>
      <p class="mid" id="advice-total"></p><p class="sub" id="advice-detail"></p></div>`,
  ].join('');
}

function freeingVolume(m3) {
  return m3 < 1 ? t('now.free_under_1') : t('now.free_about', { v: fixed(m3, 0) });
}

function renderNow() {
  const limits = site.config.alerts;
  const set = (id, text, level) => {
    $(id).textContent = text;
    if (level !== undefined) $(id).dataset.level = level;
  };
  if (!prediction) {
    set('current-depth', '–');
    set('reading-age', t('now.no_reading'));
    return;
  }
  const now = prediction.current;
  set('current-depth', `${fixed(prediction.state.depth_m, 2)} m`);
  set('current-phase', t(`now.phase.${now.phase}`));
  const ks = ksLevel(now.ks, limits);
  set('current-ks', fixed(now.ks, 3), ks.level);
  const toFree = now.excavation_to_breakaway_m3;
  const toFreeWords = toFree
    ? t('now.frees_it', { v: freeingVolume(Object.values(toFree).reduce((a, b) => a + b, 0)) }) : '';
  set('current-ks-words', now.stuck ? `${t('now.held')}${toFreeWords}` : ks.words);
  const amberDiff = limits.amber?.tilt ?? Infinity;
  const tiltLevel = (d) => (Math.abs(d) >= limits.max_level_diff_m ? 'bad' : Math.abs(d) >= amberDiff ? 'caution' : '');
  set('level-ns', levelText(t('now.axis_ns'), now.level_diff_ns_m, 'N', 'S'), tiltLevel(now.level_diff_ns_m));
  set('level-ew', levelText(t('now.axis_ew'), now.level_diff_ew_m, 'E', 'W'), tiltLevel(now.level_diff_ew_m));
  renderAge();
  const end = prediction.simulation.final;
  const hours = prediction.plan.steps.reduce((sum, s) => sum + s.hours, 0);
  set('predicted-title', t('now.end_of_shift', { h: fixed(hours, 0) }));
  set('predicted-depth', `${fixed(end.depth_m, 2)} m`);
  $('predicted-depth').dataset.readingId = prediction.reading_id;
  set('predicted-ks', fixed(end.ks, 3), ksLevel(end.ks, limits).level);
  renderBand(prediction.band, limits.ks_high);
  renderAdvice(prediction.advice);
  const warnings = prediction.warnings.map((w) => t('now.warning', { h: fixed(w.t_h, 1), what: warningText(w) }));
  set('predicted-plan', warnings.length ? warnings.join(' · ')
    : prediction.plan_source === 'override' ? t('now.plan_override')
      : prediction.forecast_source === 'depth_trend' ? t('now.plan_trend')
        : t('now.plan_rate', { h: site.config.plan_lookback_h }));
}

/** A warning of the predicted shift in words, from its kind and value. */
function warningText(w) {
  return t(`warning.${w.kind}`, { value: fixed(w.value, w.kind === 'ks_high' ? 3 : 2), limit: site.config.alerts.ks_high });
}

/** How sure the end of the shift is: "(14.50–14.58)" and the chance of K_s reaching its
 * limit; nothing until the site has a back-analysis. */
function renderBand(band, ksHigh) {
  $('predicted-band').textContent = band ? `(${fixed(band.p10_m, 2)}–${fixed(band.p90_m, 2)})` : '';
  $('predicted-band').title = band?.source === 'record'
    ? t('now.band_record', { n: band.scored_shifts }) : t('now.band_hint');
  const p = band?.p_ks_high;
  const chance = p === undefined ? '' : p < 0.01 ? t('now.chance_under_1') : p > 0.99 ? t('now.chance_over_99')
    : t('now.chance_percent', { p: fixed(p * 100, 0) });
  $('predicted-ks-chance').textContent = band ? t('now.chance', { limit: ksHigh, chance }) : '';
  $('predicted-ks-chance').dataset.level = p >= 0.1 ? 'caution' : '';
}

/** The model's advice: how much to dig per chamber to sink at the planned rate, levelled. */
function renderAdvice(advice) {
  if (!advice) {
    $('advice-total').textContent = '–';
    $('advice-detail').textContent = t('advice.none');
    return;
  }
  const volumes = site.config.chambers.map((c) => [c.id, advice.dig_m3[c.id] ?? 0]);
  const total = volumes.reduce((sum, [, v]) => sum + v, 0);
  $('advice-total').textContent = `${fixed(total, 0)} m³ → ${fixed(advice.target_depth_m, 2)} m`;
  $('advice-total').dataset.level = advice.on_target ? '' : 'caution';
  const perChamber = volumes.map(([id, v]) => `${id} ${fixed(v, 0)}`).join(' · ');
  $('advice-detail').textContent = advice.on_target
    ? perChamber
    : t('advice.unsafe', { ks: fixed(advice.ks_max, 2), chambers: perChamber });
}

function renderAge() {
  if (!reading || !$('reading-age')) return;
  const staleMs = site.config.alerts.stale_after_h * 3600e3;
  const stale = Date.now() - Date.parse(reading.taken_at) > staleMs;
  $('reading-age').textContent = age(reading.taken_at);
  $('reading-age').dataset.level = stale ? 'caution' : '';
  const at = when(reading.taken_at);
  $('reading-when').textContent = reading.note ? `${at} · ${reading.note}` : at;
}

// --- Alerts: open ones across the top, silences, and who did what -------------

/** Each open alert in its level's colour, who acknowledged it or an Acknowledge
 * button, and the silences that hold now. */
function renderAlerts(alerts, silences) {
  const box = $('alerts');
  // A comment being typed survives the poll.
  if (box.querySelector('form')) return;
  const items = alerts.map((a) => {
    const li = el('li', { 'data-level': a.level, 'data-alert-id': a.id },
      el('span', { class: 'what' }, `${levelName(a.level)} · ${alertText(a)}`));
    if (a.acknowledged) {
      const { at, comment } = a.acknowledged;
      li.append(el('span', { class: 'ack' }, t('alert.acknowledged_by', { by: who(a.acknowledged), at: when(at), comment })));
    } else {
      const button = el('button', { type: 'button', class: 'acknowledge' }, t('alert.acknowledge'));
      button.addEventListener('click', () => askComment(li, a));
      li.append(button);
    }
    return li;
  });
  const held = silences.map((s) => el('li', { class: 'silence' },
    t('alert.silenced', { until: when(s.until), by: who(s), kinds: s.kinds ? s.kinds.map(kindName).join(t('app.list_separator')) : t('alert.every_kind'), reason: s.reason })));
  box.replaceChildren(...(items.length ? [el('ul', {}, ...items)] : []),
    ...(held.length ? [el('ul', { class: 'silences' }, ...held)] : []));
  box.hidden = items.length + held.length === 0;
}

/** "Acknowledge": a comment, then the alert is acknowledged under this token. */
function askComment(li, a) {
  if (li.querySelector('form')) return;
  const input = el('input', { name: 'comment', maxlength: 500, required: true,
    placeholder: t('alert.comment_placeholder'), 'aria-label': t('alert.comment') });
  const cancel = el('button', { type: 'button' }, t('app.cancel'));
  const form = el('form', { class: 'ack-form' }, input, el('button', { type: 'submit' }, t('alert.acknowledge')), cancel);
  li.append(form);
  input.focus();
  cancel.addEventListener('click', () => form.remove());
  form.addEventListener('submit', async (ev) => {
    ev.preventDefault();
    const comment = input.value.trim();
    if (!comment) return;
    try {
      await api(`${sitePath}/alerts/${a.id}/ack`, { method: 'POST', body: { comment } });
    } catch (e) {
      form.append(el('span', { class: 'why' }, t('alert.not_acknowledged', { why: explain(e) })));
      return;
    }
    form.remove();
    await loadAlerts();
  });
}

const HISTORY = 20;
const HISTORY_ACTIONS = new Set(['alert.acknowledged', 'silence.created', 'silence.ended']);

/** The site's alerts raised and cleared, and who acknowledged or silenced them,
 * newest first. */
function renderHistory(alerts, audit) {
  const events = [...alerts.open, ...alerts.recent].flatMap((a) => [
    { at: a.raised_at, text: t('history.raised', { kind: kindName(a.kind), value: fixed(a.raised_value, 3) }) },
    ...(a.cleared_at ? [{ at: a.cleared_at, text: t('history.cleared', { kind: kindName(a.kind), level: levelName(a.level) }) }] : []),
  ]).concat(audit.filter((e) => HISTORY_ACTIONS.has(e.action))
    .map((e) => ({ at: e.at, text: t('history.audit', { action: e.action, by: who(e), detail: e.detail }) })));
  events.sort((a, b) => Date.parse(b.at) - Date.parse(a.at));
  const shown = events.slice(0, HISTORY)
    .map((e) => el('li', {}, el('span', { class: 'when' }, when(e.at)), ' ', e.text));
  $('alert-history').replaceChildren(...(shown.length ? shown : [el('li', {}, t('history.none'))]));
}

async function loadAlerts() {
  const [alerts, silences, audit] = await Promise.all([
    api(`${sitePath}/alerts`), api(`${sitePath}/silences`), api(`${sitePath}/audit?limit=200`),
  ]);
  renderAlerts(alerts.open, silences);
  renderHistory(alerts, audit);
}

/** The record of the site's forecasts: its latest 30 scored shifts in words, and
 * the chart of its latest 100. */
async function loadRecord() {
  const record = await api(`${sitePath}/forecast-skill`);
  $('forecast-record-text').textContent = recordText(record.windows[1]);
  await showChart(document.querySelector('#record figure'), sitePath, {});
}

// --- The caisson's plan ------------------------------------------------------------

function renderPlan() {
  drawPlan($('plan'), site, prediction, { onTap: putAdvice });
}

/** A chamber tapped on the plan: its advised volume (to the m³ the plan shows) into
 * its field, selected so that typing replaces it. */
function putAdvice(id, adviceM3) {
  const input = $(`f-${id}`);
  if (!input) return;
  if (adviceM3 !== null) input.value = fixed(adviceM3, 0);
  input.focus();
  input.select();
}

function showRecord() {
  loadRecord().catch((e) => { if (!(e instanceof Offline)) $('forecast-record-text').textContent = explain(e); });
}

// The time charts' span: the last few days show the shift; all shows the sinking.
let chartHours = '72';

async function loadCharts() {
  await Promise.all([...document.querySelectorAll('#charts figure')].map(async (fig) => {
    const query = 'timed' in fig.dataset && chartHours ? { hours: chartHours } : {};
    try {
      await showChart(fig, sitePath, query);
    } catch (e) {
      if (!(e instanceof Offline)) fig.textContent = t('charts.unavailable', { why: explain(e) });
    }
  }));
}

// --- Polling -----------------------------------------------------------------

async function refresh() {
  try {
    if (!site) await loadSite();
    const next = await poll(`${sitePath}/prediction`).catch((e) => {
      if (e instanceof ApiError && e.status === 404) return null; // no reading yet
      throw e;
    });
    if (next && next.site_revision !== site.revision) await loadSite();
    const changed = next?.reading_id !== prediction?.reading_id || next?.computed_at !== prediction?.computed_at;
    if (next && next.reading_id !== reading?.id) reading = await api(`${sitePath}/readings/${next.reading_id}`);
    prediction = next;
    renderNow();
    renderTotals();
    if (changed) renderPlan();
    if (changed) {
      loadCharts();
      showRecord();
      loadLatest();
    }
    await loadAlerts();
    status('');
  } catch (e) {
    if (e instanceof ApiError && e.status === 401) showSignIn(explain(e));
    status(explain(e));
  }
}

async function loadSite() {
  const chambersBefore = site?.config.chambers.map((c) => c.id).join();
  site = await api(sitePath);
  document.title = t('site.page_title', { name: site.config.name });
  // The report of the shift ending now; the report page offers others.
  $('report-link').href = `${sitePath}/report`;
  $('site-name').textContent = site.config.name;
  buildCards();
  // A new config revision keeps what is being typed unless the chambers changed.
  if (site.config.chambers.map((c) => c.id).join() !== chambersBefore) buildForm();
  renderPlan();
}

// --- The reading form ----------------------------------------------------------

function field(name, label, hint, extra = '') {
  return `<div class="field" data-field="${escape(name)}">
    <label for="f-${escape(name)}">${escape(label)}</label>
    ${hint ? `<small>${escape(hint)}</small>` : ''}
    <div class="input-row"><input id="f-${escape(name)}" name="${escape(name)}" inputmode="decimal"
      autocomplete="off" enterkeyhint="next">${extra}</div>
    <p class="error" id="f-${escape(name)}-error"></p></div>`;
}

// Tablets' decimal keypads often have no minus key: a button flips the sign.
const SIGN_BUTTON = () => `<button type="button" class="flip" aria-label="${escape(t('form.flip_sign'))}">±</button>`;

function buildForm() {
  const chambers = site.config.chambers.map((c) => `<div class="field chamber" data-field="${escape(c.id)}">
      <label for="f-${escape(c.id)}">${escape(c.id)}</label>
      <input id="f-${escape(c.id)}" name="${escape(c.id)}" inputmode="decimal" autocomplete="off">
      <small class="total" id="f-${escape(c.id)}-total"></small>
      <p class="error" id="f-${escape(c.id)}-error"></p></div>`).join('');
  $('form-slot').innerHTML = `<form id="reading-form" novalidate>
    ${field('depth_m', t('form.depth'), '')}
    ${field('level_ns_mm', t('form.level_ns'), t('form.level_ns_hint'), SIGN_BUTTON())}
    ${field('level_ew_mm', t('form.level_ew'), t('form.level_ew_hint'), SIGN_BUTTON())}
    <fieldset><legend>${escape(t('form.dug'))}</legend>
      <small>${escape(t('form.dug_hint'))}</small>
      <div class="chambers">${chambers}</div></fieldset>
    <div class="field" data-field="note"><label for="f-note">${escape(t('form.note'))}</label>
      <textarea id="f-note" name="note" rows="2"></textarea><p class="error" id="f-note-error"></p></div>
    <button type="submit" class="primary">${escape(t('form.save'))}</button>
    <p id="form-status" role="status"></p>
  </form>`;
  const form = $('reading-form');
  form.addEventListener('submit', (ev) => {
    ev.preventDefault();
    submit(form);
  });
  for (const button of form.querySelectorAll('.flip')) {
    button.addEventListener('click', () => {
      const input = button.previousElementSibling;
      const v = input.value.trim();
      input.value = v.startsWith('-') ? v.slice(1) : v ? `-${v}` : '-';
      input.focus();
    });
  }
}

function renderTotals() {
  if (!$('reading-form')) return;
  const base = cumulativeBase(site, prediction, outbox.items());
  for (const c of site.config.chambers) $(`f-${c.id}-total`).textContent = t('form.total', { v: fixed(base[c.id], 1) });
}

function showErrors(errors) {
  for (const el of document.querySelectorAll('#reading-form .field')) {
    const message = errors[el.dataset.field] ?? '';
    el.classList.toggle('invalid', Boolean(message));
    el.querySelector('.error').textContent = message;
  }
  const first = Object.keys(errors)[0];
  if (first) $(`f-${first}`)?.focus();
}

function formStatus(text, level = '') {
  $('form-status').textContent = text;
  $('form-status').dataset.level = level;
}

function submit(form) {
  const fields = Object.fromEntries(new FormData(form));
  const base = cumulativeBase(site, prediction, outbox.items());
  const takenAt = correcting ? new Date(correcting) : new Date();
  const { reading: built, errors } = buildReading(site, fields, base, takenAt);
  showErrors(errors ?? {});
  if (errors) {
    formStatus(t('form.not_saved'), 'bad');
    return;
  }
  // Kept on the tablet before anything is sent: a dropped connection loses nothing.
  outbox.add({ reading: built, fields, user: currentUser() });
  correcting = null;
  form.reset();
  formStatus(t('form.saved_sending'));
  renderOutbox();
  flush();
}

let flushing = false;

async function flush() {
  if (flushing) return;
  flushing = true;
  let sent = 0;
  let refused = 0;
  try {
    for (const item of outbox.items()) {
      // Sent as the one who typed it: another person's reading waits for them.
      if (item.user && item.user !== currentUser()) continue;
      try {
        await api(`${sitePath}/readings`, { method: 'POST', body: item.reading });
        outbox.remove(item.reading.client_id);
        sent += 1;
      } catch (e) {
        // Kept for later: no answer, a server fault, or a token that may not post
        // yet. A person's rights gone (403) refuse their reading, visibly.
        const forbiddenToToken = e.status === 403 && !item.user;
        if (e instanceof Offline || !(e instanceof ApiError) || e.status >= 500 || forbiddenToToken || [401, 408, 429].includes(e.status)) {
          formStatus(t('form.not_sent_yet', { why: explain(e) }), 'caution');
          if (e.status === 401) showSignIn(explain(e));
          break;
        }
        // Refused for good: out of the queue, so it holds up no other, and kept in
        // the refused list, with the server's reason, until fixed or discarded.
        outbox.refuse(item, e);
        refused += 1;
        formStatus(t('form.refused', { why: explain(e) }), 'bad');
      }
    }
  } finally {
    flushing = false;
    renderOutbox();
    // Only when it grew, so a list being tapped is not drawn anew under the finger.
    if (refused) renderRefused();
  }
  if (sent) {
    formStatus(sent === 1 ? t('form.sent_one') : t('form.sent_many', { n: sent }), 'good');
    await refresh();
  }
}

/** Puts `fields` into the form; the next reading keeps the time `takenAt`. */
function fillForm(fields, takenAt) {
  const form = $('reading-form');
  form.reset();
  for (const [name, value] of Object.entries(fields)) {
    if (form.elements[name]) form.elements[name].value = value;
  }
  correcting = takenAt;
}

/** A refused reading back in the form, with the server's reason next to its field. */
function restore(item, e) {
  // A time the server refused is not kept: the form's next reading is taken now.
  fillForm(item.fields, e.field === 'taken_at' ? null : item.reading.taken_at);
  const name = formField(e.field, item.reading);
  if (name) showErrors({ [name]: `${$(`f-${name}`).labels[0].textContent}: ${explainRefusal(e)}` });
  formStatus(t('form.fix_again', { why: explainRefusal(e) }), 'bad');
}

/** A refused reading's reason, kept as {code, field} on the tablet. */
function explainRefusal(error) {
  return explain(new ApiError(422, error));
}

function readingText(r) {
  return `${when(r.taken_at)} · ${fixed(r.depth_m, 2)} m${r.note ? ` · ${r.note}` : ''}`;
}

function renderRefused() {
  const refused = outbox.refused();
  $('refused').hidden = refused.length === 0;
  $('refused-list').innerHTML = refused.map((item) => `<li data-client-id="${escape(item.reading.client_id)}">
      <span class="what">${escape(readingText(item.reading))}${item.user ? ` (${escape(item.user)})` : ''}</span>
      <button type="button" data-act="fix">${escape(t('refused.fix'))}</button>
      <button type="button" data-act="discard">${escape(t('refused.discard'))}</button>
      <span class="why">${escape(explainRefusal(item.error))}</span></li>`).join('');
  for (const li of $('refused-list').children) {
    const item = refused.find((i) => i.reading.client_id === li.dataset.clientId);
    li.querySelector('[data-act=fix]').addEventListener('click', () => {
      outbox.dropRefused(item.reading.client_id);
      restore(item, item.error);
      renderRefused();
    });
    li.querySelector('[data-act=discard]').addEventListener('click', () => {
      if (!confirm(t('refused.confirm_discard'))) return;
      outbox.dropRefused(item.reading.client_id);
      renderRefused();
    });
  }
}

// --- The latest readings, each one correctable ----------------------------------

async function loadLatest() {
  try {
    const latest = await api(`${sitePath}/readings?last=${LATEST}`);
    renderLatest(latest.reverse());
  } catch (e) {
    if (!(e instanceof Offline)) $('latest-readings').textContent = explain(e);
  }
}

function renderLatest(latest) {
  $('latest-readings').innerHTML = latest.map((r) => `<li data-reading-id="${r.id}" class="${r.void ? 'void' : ''}">
      <span class="what">${escape(readingText(r))}</span>
      ${r.void ? `<span class="why">${escape(t('latest.void', { reason: r.void.reason, by: who(r.void) }))}</span>`
    : `<button type="button" class="correct">${escape(t('latest.correct'))}</button>`}</li>`).join('');
  for (const li of $('latest-readings').children) {
    li.querySelector('.correct')?.addEventListener('click', () => askWhy(li, latest.find((r) => String(r.id) === li.dataset.readingId)));
  }
}

/** "Correct": the reason first; the reading is voided, then back in the form to fix. */
function askWhy(li, r) {
  if (li.querySelector('form')) return;
  li.insertAdjacentHTML('beforeend', `<form class="void-form">
      <input name="reason" maxlength="500" placeholder="${escape(t('latest.reason_placeholder'))}" aria-label="${escape(t('latest.reason'))}" required>
      <button type="submit">${escape(t('latest.void_button'))}</button><button type="button" data-act="cancel">${escape(t('app.cancel'))}</button></form>`);
  const form = li.querySelector('form');
  form.elements.reason.focus();
  form.querySelector('[data-act=cancel]').addEventListener('click', () => form.remove());
  form.addEventListener('submit', async (ev) => {
    ev.preventDefault();
    const reason = form.elements.reason.value.trim();
    if (!reason) return;
    try {
      await api(`${sitePath}/readings/${r.id}/void`, { method: 'POST', body: { reason } });
    } catch (e) {
      formStatus(t('latest.not_voided', { why: explain(e) }), 'bad');
      return;
    }
    await refresh();
    fillForm(formFieldsOf(site, r, cumulativeBase(site, prediction, outbox.items())), r.taken_at);
    formStatus(t('latest.voided'), 'caution');
    $('f-depth_m').focus();
  });
}

// --- Start -----------------------------------------------------------------------

await startPage();
if (!signedIn()) {
  showSignIn(t('sign_in.hint'));
  status('');
} else {
  wireSignOut();
  renderOutbox();
  renderRefused();
  for (const button of document.querySelectorAll('.chart-range button')) {
    button.addEventListener('click', () => {
      chartHours = button.dataset.hours;
      for (const b of document.querySelectorAll('.chart-range button')) b.setAttribute('aria-pressed', String(b === button));
      loadCharts();
    });
  }
  refresh().then(flush);
  // Offline or refused, the section stays hidden: it is for managing, not watching.
  loadPractice(sitePath).catch(() => {});
  setInterval(refresh, POLL_MS);
  setInterval(() => outbox.items().length && flush(), RETRY_MS);
  setInterval(renderAge, 30000);
  // The plan and the charts are drawn to the width shown: again when that changes
  // (a tablet turned).
  const redrawn = (id, draw) => {
    let drawnWidth = $(id).clientWidth;
    new ResizeObserver(() => {
      const width = $(id).clientWidth;
      if (site && Math.abs(width - drawnWidth) > 8) {
        drawnWidth = width;
        draw();
      }
    }).observe($(id));
  };
  redrawn('plan', renderPlan);
  redrawn('charts', loadCharts);
  redrawn('record', showRecord);
  addEventListener('online', flush);
}
