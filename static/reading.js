// From what an engineer types on site to the reading API.md takes, and back.

import { t } from './i18n.js';

// The service's own limits (domain/reading.rs), checked here first so a mistake
// is shown next to its field before anything is sent.
const MAX_TILT_DEG = 10;
const MAX_NOTE_CHARS = 4000;

/** A number as typed on a tablet (a decimal comma too); null when empty, NaN when not a number. */
export function parseNumber(text) {
  const t = String(text ?? '').trim().replace(',', '.');
  if (t === '') return null;
  return /^[-+]?(\d+\.?\d*|\.\d+)$/.test(t) ? Number(t) : NaN;
}

/**
 * A level difference across the diameter (mm, positive when the first-named side
 * is deeper) as the tilt angle API.md means (positive when north, or east, is
 * deeper): the model's own `level difference = D·tan θ`, inverted.
 */
export function tiltDeg(levelDiffMm, diameterM) {
  return (Math.atan(levelDiffMm / 1000 / diameterM) * 180) / Math.PI;
}

/** Each chamber's cumulative volume the next reading adds to. */
export function cumulativeBase(site, prediction, waiting) {
  const base = {};
  for (const c of site.config.chambers) {
    base[c.id] = prediction?.state?.excavated_m3?.[c.id] ?? 0;
    // Readings still waiting to be sent count too: volumes only ever grow.
    for (const item of waiting) {
      const posted = item.reading.chambers.find((p) => p.id === c.id);
      if (posted) base[c.id] = Math.max(base[c.id], posted.excavated_m3);
    }
  }
  return base;
}

/** The deepest a reading may be: the design depth plus the caisson's height (m). */
function reach(site) {
  return site.config.caisson.design_depth_m + site.config.caisson.height_m;
}

/**
 * The reading for the form's `fields` ({depth_m, level_ns_mm, level_ew_mm, note,
 * and one entry per chamber id: this shift's volume}), or the errors by field name.
 * `now` is its `taken_at`: a correction keeps the time of the reading it replaces.
 */
export function buildReading(site, fields, base, now = new Date()) {
  const errors = {};
  const diameter = site.config.caisson.outer_diameter_m;
  const maxDepth = reach(site);
  const depth = parseNumber(fields.depth_m);
  if (depth === null) errors.depth_m = t('form.error.depth_missing');
  else if (!(depth >= 0 && depth <= maxDepth))
    errors.depth_m = t('form.error.depth_range', { max: maxDepth });
  const tilt = (name, label) => {
    const mm = parseNumber(fields[name]);
    if (mm === null) {
      errors[name] = t('form.error.level_missing', { label });
      return NaN;
    }
    const deg = tiltDeg(mm, diameter);
    if (!(Math.abs(deg) <= MAX_TILT_DEG)) {
      const maxMm = Math.floor(diameter * Math.tan((MAX_TILT_DEG * Math.PI) / 180) * 1000);
      errors[name] = t('form.error.level_range', { label, max: maxMm });
    }
    return deg;
  };
  const tiltNs = tilt('level_ns_mm', t('form.error.level_ns'));
  const tiltEw = tilt('level_ew_mm', t('form.error.level_ew'));
  const chambers = [];
  for (const c of site.config.chambers) {
    const dug = parseNumber(fields[c.id]);
    if (dug === null) continue; // left out: the chamber keeps its value
    if (!(dug >= 0)) {
      errors[c.id] = t('form.error.volume_negative', { chamber: c.id });
      continue;
    }
    // Rounded to a micro-m³ so 412.3 + 20.1 is stored as 432.4.
    const total = Math.round((base[c.id] + dug) * 1e6) / 1e6;
    const capacity = c.plan_area_m2 * maxDepth;
    if (total > capacity) {
      errors[c.id] = t('form.error.volume_capacity', { chamber: c.id, total, capacity: Math.floor(capacity) });
      continue;
    }
    chambers.push({ id: c.id, excavated_m3: total });
  }
  const note = String(fields.note ?? '').trim();
  if (note.length > MAX_NOTE_CHARS) errors.note = t('form.error.note_long', { max: MAX_NOTE_CHARS });
  if (Object.keys(errors).length) return { errors };
  const reading = {
    taken_at: rfc3339(now),
    depth_m: depth,
    tilt_ns_deg: tiltNs,
    tilt_ew_deg: tiltEw,
    chambers,
    client_id: uuid(),
  };
  if (note) reading.note = note;
  return { reading };
}

/**
 * The form's fields for a stored (or refused) reading, to correct it: level
 * differences from its tilts, and each chamber it posted as the volume that brings
 * `base` to its total.
 */
export function formFieldsOf(site, reading, base) {
  const diameter = site.config.caisson.outer_diameter_m;
  const mm = (deg) => String(Math.round(Math.tan((deg * Math.PI) / 180) * diameter * 1000 * 10) / 10);
  const fields = {
    depth_m: String(reading.depth_m),
    level_ns_mm: mm(reading.tilt_ns_deg),
    level_ew_mm: mm(reading.tilt_ew_deg),
    note: reading.note ?? '',
  };
  for (const c of reading.chambers) {
    fields[c.id] = String(Math.round((c.excavated_m3 - (base[c.id] ?? 0)) * 1e6) / 1e6);
  }
  return fields;
}

/** The form field a server's 422 `field` is about, if any. */
export function formField(apiField, reading) {
  const names = { depth_m: 'depth_m', tilt_ns_deg: 'level_ns_mm', tilt_ew_deg: 'level_ew_mm', note: 'note' };
  if (names[apiField]) return names[apiField];
  const m = /^chambers\[(\d+)\]/.exec(apiField ?? '');
  return m ? reading.chambers[Number(m[1])]?.id : undefined;
}

/** The tablet's local time with its offset, as a surveyor would read the clock. */
export function rfc3339(d) {
  const offset = -d.getTimezoneOffset();
  const pad = (n) => String(Math.floor(Math.abs(n))).padStart(2, '0');
  const local = new Date(d.getTime() + offset * 60000).toISOString().slice(0, 19);
  return `${local}${offset >= 0 ? '+' : '-'}${pad(offset / 60)}:${pad(offset % 60)}`;
}

// crypto.randomUUID exists only in secure contexts, and a site tablet often
// reaches the service over plain http on the site network.
function uuid() {
  const b = crypto.getRandomValues(new Uint8Array(16));
  b[6] = (b[6] & 0x0f) | 0x40;
  b[8] = (b[8] & 0x3f) | 0x80;
  const h = [...b].map((x) => x.toString(16).padStart(2, '0')).join('');
  return `${h.slice(0, 8)}-${h.slice(8, 12)}-${h.slice(12, 16)}-${h.slice(16, 20)}-${h.slice(20)}`;
}

/** Readings saved on this tablet and not yet accepted by the server, oldest first,
 * in local storage: they survive a reload and a browser restart, and leave only
 * when the server has them, or at sign-out after a confirmation (common.js). */
export class Outbox {
  constructor(site) {
    this.key = `caisson-watch.outbox.${site}`;
  }

  items() {
    try {
      return JSON.parse(localStorage.getItem(this.key)) ?? [];
    } catch {
      return [];
    }
  }

  /** `item`: {reading, fields}; the fields give a refused reading back to the form. */
  add(item) {
    localStorage.setItem(this.key, JSON.stringify([...this.items(), item]));
  }

  remove(clientId) {
    const rest = this.items().filter((i) => i.reading.client_id !== clientId);
    localStorage.setItem(this.key, JSON.stringify(rest));
  }

  /** Readings the server refused for good, kept until fixed or discarded, oldest first. */
  refused() {
    try {
      return JSON.parse(localStorage.getItem(`${this.key}.refused`)) ?? [];
    } catch {
      return [];
    }
  }

  /** Moves `item` out of the queue into the refused list, with the server's reason. */
  refuse(item, error) {
    const refused = [...this.refused(), { ...item, error: { code: error.code, message: error.message, field: error.field } }];
    localStorage.setItem(`${this.key}.refused`, JSON.stringify(refused));
    this.remove(item.reading.client_id);
  }

  /** Takes a refused reading off the list (fixed in the form, or discarded). */
  dropRefused(clientId) {
    const rest = this.refused().filter((i) => i.reading.client_id !== clientId);
    localStorage.setItem(`${this.key}.refused`, JSON.stringify(rest));
  }
}
