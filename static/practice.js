// Alarm channels and the duty roster on the site page, for a token that may
// manage them (an admin's: the channels answer it; the section stays hidden
// otherwise): each channel with what it gets and its last delivery's state, one
// added or removed, and the roster's shifts and people edited.

import { api, ApiError, el, explain, kindName, levelName, t } from './common.js';
import { languages } from './i18n.js';

const KINDS = ['email', 'dingtalk', 'wecom', 'feishu', 'sms'];
const $ = (id) => document.getElementById(id);

/** A person as one line of a shift's list: `name, email, phone, mention`. */
function personLine(p) {
  return [p.name, p.email ?? '', p.phone ?? '', p.mention ?? ''].join(', ').replace(/(, )+$/, '');
}

function personOf(line) {
  const [name, email, phone, mention] = line.split(',').map((s) => s.trim());
  const person = { name };
  if (email) person.email = email;
  if (phone) person.phone = phone;
  if (mention) person.mention = mention;
  return person;
}

function channelItem(sitePath, c, last) {
  const gets = [
    c.kinds ? (c.kinds.length ? c.kinds.map(kindName).join(t('app.list_separator')) : t('practice.report_only')) : t('alert.every_kind'),
    c.levels ? c.levels.map(levelName).join(t('app.list_separator')) : '',
    c.daily_report_at ? t('practice.daily_at', { at: c.daily_report_at }) : '',
  ].filter(Boolean).join(' · ');
  const state = last ? t(`practice.delivery.${last.status}`) : t('practice.delivery.none');
  const remove = el('button', { type: 'button', class: 'remove' }, t('practice.remove'));
  const li = el('li', { 'data-channel-id': c.id, 'data-kind': c.kind },
    el('span', { class: 'what' }, `${t(`practice.kind.${c.kind}`)} · ${c.name}`), ' ',
    el('span', { class: 'gets' }, gets), ' ',
    el('span', { class: 'state', 'data-status': last?.status ?? '' }, state), ' ', remove);
  remove.addEventListener('click', async () => {
    try {
      await api(`${sitePath}/channels/${encodeURIComponent(c.id)}`, { method: 'DELETE' });
    } catch (e) {
      li.append(el('span', { class: 'why' }, explain(e)));
      return;
    }
    await loadPractice(sitePath);
  });
  return li;
}

function input(name, label, attrs = {}) {
  return el('label', {}, label, el('input', { name, ...attrs }));
}

function addForm(sitePath) {
  const kind = el('select', { name: 'kind' }, ...KINDS.map((k) => el('option', { value: k }, t(`practice.kind.${k}`))));
  const form = el('form', { id: 'channel-form', class: 'practice-form' },
    el('label', {}, t('practice.field.kind'), kind),
    input('name', t('practice.field.name'), { required: true, maxlength: 100 }),
    input('url', t('practice.field.url')),
    input('to', t('practice.field.to')),
    input('secret', t('practice.field.secret'), { type: 'password', autocomplete: 'off' }),
    input('template', t('practice.field.template')),
    input('daily_report_at', t('practice.field.daily_report_at'), { placeholder: 'HH:MM' }),
    el('button', { type: 'submit' }, t('practice.add')),
    el('span', { class: 'why', id: 'channel-why' }));
  form.addEventListener('submit', async (ev) => {
    ev.preventDefault();
    const value = (n) => form.elements[n].value.trim();
    const body = { kind: value('kind'), name: value('name') };
    for (const n of ['url', 'secret', 'template', 'daily_report_at']) if (value(n)) body[n] = value(n);
    if (value('to')) body.to = value('to').split(',').map((s) => s.trim()).filter(Boolean);
    try {
      await api(`${sitePath}/channels`, { method: 'POST', body });
    } catch (e) {
      $('channel-why').textContent = explain(e);
      return;
    }
    await loadPractice(sitePath);
  });
  return form;
}

function shiftRow(shift = { name: '', starts: '', people: [] }) {
  const remove = el('button', { type: 'button', class: 'remove' }, t('practice.remove'));
  const row = el('fieldset', { class: 'shift' },
    input('shift-name', t('practice.field.shift'), { value: shift.name, required: true }),
    input('starts', t('practice.field.starts'), { value: shift.starts, placeholder: 'HH:MM', required: true }),
    el('label', {}, t('practice.field.people'),
      el('textarea', { name: 'people', rows: 3, placeholder: t('practice.people_hint') }, shift.people.map(personLine).join('\n'))),
    remove);
  remove.addEventListener('click', () => row.remove());
  return row;
}

function dutyForm(sitePath, duty) {
  const shifts = el('div', { id: 'shifts' }, ...(duty?.shifts ?? [undefined]).map(shiftRow));
  // The languages by their own names, as the page's switch offers them.
  const lang = el('select', { name: 'lang' }, ...Object.entries(languages).map(([tag, name]) =>
    el('option', { value: tag, selected: (duty?.lang ?? 'en') === tag }, name)));
  const more = el('button', { type: 'button' }, t('practice.add_shift'));
  more.addEventListener('click', () => shifts.append(shiftRow()));
  const form = el('form', { id: 'duty-form', class: 'practice-form' },
    input('utc_offset', t('practice.field.utc_offset'), { value: duty?.utc_offset ?? '+08:00', required: true }),
    input('escalate_after_min', t('practice.field.escalate'), { value: duty?.escalate_after_min ?? 30, type: 'number', min: 1 }),
    el('label', {}, t('practice.field.lang'), lang),
    shifts, more,
    el('button', { type: 'submit' }, t('practice.save_duty')),
    el('span', { class: 'why', id: 'duty-why', role: 'status' }));
  form.addEventListener('submit', async (ev) => {
    ev.preventDefault();
    const body = {
      utc_offset: form.elements.utc_offset.value.trim(),
      escalate_after_min: Number(form.elements.escalate_after_min.value),
      lang: form.elements.lang.value,
      shifts: [...shifts.querySelectorAll('.shift')].map((row) => ({
        name: row.querySelector('[name=shift-name]').value.trim(),
        starts: row.querySelector('[name=starts]').value.trim(),
        people: row.querySelector('[name=people]').value.split('\n').map((l) => l.trim()).filter(Boolean).map(personOf),
      })),
    };
    try {
      await api(`${sitePath}/duty`, { method: 'PUT', body });
    } catch (e) {
      $('duty-why').textContent = explain(e);
      return;
    }
    $('duty-why').textContent = t('practice.duty_saved');
  });
  return form;
}

/** Shows the section when the token may manage the site's channels. */
export async function loadPractice(sitePath) {
  let channels;
  try {
    channels = await api(`${sitePath}/channels`);
  } catch (e) {
    if (e instanceof ApiError && e.status === 403) return;
    throw e;
  }
  const [deliveries, duty] = await Promise.all([
    api(`${sitePath}/deliveries`),
    api(`${sitePath}/duty`).catch((e) => {
      if (e instanceof ApiError && e.status === 404) return null;
      throw e;
    }),
  ]);
  // Newest first: the first of each channel's is its last.
  const last = (id) => deliveries.find((d) => d.webhook_id === id);
  const items = channels.map((c) => channelItem(sitePath, c, last(c.id)));
  $('channels').replaceChildren(...(items.length ? items : [el('li', {}, t('practice.no_channels'))]));
  $('channel-slot').replaceChildren(addForm(sitePath));
  // The roster being edited survives a reload of the channels.
  if (!$('duty-form')) $('duty-slot').replaceChildren(dutyForm(sitePath, duty));
  $('practice').hidden = false;
}
