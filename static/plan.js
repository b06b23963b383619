// The caisson's plan: its outline and chambers where the site config puts them
// (`x_m` east, `y_m` north), each labelled with its excavated volume and the next
// shift's advice and filled by how far its digging is ahead of or behind the others.
// Drawn in the page at the pixel size it is shown at, so its text is as large as
// the page's; the site page and the shift report both draw it.

import { escape, fixed, levelText, t } from './common.js';

const SVG_NS = 'http://www.w3.org/2000/svg';
// Screen pixels: the labels' type, and the room kept round the outline for the
// north arrow and the side that is deeper.
const TEXT_PX = 13;
const LINE_PX = 14;
const MARGIN_PX = 40;
// Wider than this a plan tells no more: on an upright tablet it stays this size.
const MAX_WIDTH_PX = 640;
// Ahead or behind by this much soil level (m) or more is the fullest colour.
const FULL_AT_M = 0.5;
// Under this (m³), the advice is to hold the chamber this shift.
const HOLD_BELOW_M3 = 0.5;

/** The chambers' shapes in plan metres (y north), and the outline's. */
function layout(config) {
  const { chambers, caisson } = config;
  const r = caisson.outer_diameter_m / 2;
  const ring = chambers.filter((c) => c.blade_length_m > 0);
  const radii = ring.map((c) => Math.hypot(c.x_m, c.y_m));
  const mean = radii.reduce((a, b) => a + b, 0) / radii.length;
  const perimeter = caisson.outer_perimeter_m;
  const roundPerimeter = perimeter === undefined || Math.abs(perimeter - Math.PI * caisson.outer_diameter_m) <= 0.02 * perimeter;
  const onCircle = ring.length >= 3 && radii.every((x) => Math.abs(x - mean) <= 0.15 * r);
  return roundPerimeter && onCircle ? roundLayout(config, r) : gridLayout(chambers);
}

/** A round caisson: the chambers along the wall as sectors between their
 * neighbours' bearings (to the centre, or round a core of interior chambers drawn
 * as squares of their area where they are). */
function roundLayout(config, r) {
  const inner = config.caisson.inner_diameter_m / 2;
  const bearing = (c) => Math.atan2(c.y_m, c.x_m);
  const ring = config.chambers.filter((c) => c.blade_length_m > 0).sort((a, b) => bearing(a) - bearing(b));
  const interior = config.chambers.filter((c) => !(c.blade_length_m > 0));
  const area = (list) => list.reduce((sum, c) => sum + c.plan_area_m2, 0);
  const core = interior.length ? inner * Math.sqrt(area(interior) / (area(interior) + area(ring))) : 0;
  const shapes = new Map();
  ring.forEach((c, i) => {
    const a = bearing(c);
    const before = bearing(ring[(i + ring.length - 1) % ring.length]);
    const after = bearing(ring[(i + 1) % ring.length]);
    const gap = (x, y) => ((y - x) % (2 * Math.PI) + 2 * Math.PI) % (2 * Math.PI) || 2 * Math.PI;
    const from = a - gap(before, a) / 2;
    const to = a + gap(a, after) / 2;
    const mid = (from + to) / 2;
    const labelR = core + (inner - core) * 0.68;
    shapes.set(c.id, { path: sector(core, inner, from, to), label: [labelR * Math.cos(mid), labelR * Math.sin(mid)] });
  });
  for (const c of interior) {
    const s = Math.sqrt(c.plan_area_m2) / 2;
    shapes.set(c.id, { path: rect(c.x_m - s, c.y_m - s, c.x_m + s, c.y_m + s), label: [c.x_m, c.y_m] });
  }
  const outline = `${circle(r)} ${circle(inner)}`;
  return { shapes, outline, extent: [-r, -r, r, r], radius: r, round: true };
}

/** A rectangular caisson (2 × N chambers, or any grid): columns where the chambers'
 * `x_m` fall, rows where their `y_m` do; a cell's width from the columns' spacing and
 * its height from its area, so that blade points on the wall still make whole cells. */
function gridLayout(chambers) {
  const xs = clusters(chambers.map((c) => c.x_m));
  const ys = clusters(chambers.map((c) => c.y_m));
  // Each column as wide as halfway to its neighbours on both sides (`alone` if none).
  const widthOf = (values, alone) => values.map((v, i) => {
    if (values.length === 1) return alone;
    const left = i > 0 ? v - values[i - 1] : values[i + 1] - v;
    const right = i < values.length - 1 ? values[i + 1] - v : v - values[i - 1];
    return (left + right) / 2;
  });
  const meanArea = chambers.reduce((s, c) => s + c.plan_area_m2, 0) / chambers.length;
  const colWidth = widthOf(xs, Math.sqrt(meanArea));
  const col = (c) => nearest(xs, c.x_m);
  const row = (c) => nearest(ys, c.y_m);
  // A row as high as its chambers' areas over their columns' widths.
  const rowHeight = ys.map((_, j) => {
    const inRow = chambers.filter((c) => row(c) === j);
    return inRow.reduce((s, c) => s + c.plan_area_m2 / colWidth[col(c)], 0) / inRow.length;
  });
  const total = rowHeight.reduce((a, b) => a + b, 0);
  const centreY = (ys[0] + ys[ys.length - 1]) / 2;
  const rowBottom = rowHeight.map((_, j) => centreY - total / 2 + rowHeight.slice(0, j).reduce((a, b) => a + b, 0));
  const colLeft = xs.map((x, i) => x - colWidth[i] / 2);
  const shapes = new Map();
  for (const c of chambers) {
    const [i, j] = [col(c), row(c)];
    const [x0, y0] = [colLeft[i], rowBottom[j]];
    const [x1, y1] = [x0 + colWidth[i], y0 + rowHeight[j]];
    shapes.set(c.id, { path: rect(x0, y0, x1, y1), label: [(x0 + x1) / 2, (y0 + y1) / 2] });
  }
  const extent = [colLeft[0], centreY - total / 2, colLeft[xs.length - 1] + colWidth[xs.length - 1], centreY + total / 2];
  return { shapes, outline: rect(...extent), extent, round: false };
}

/** The distinct values among `values`, those within 5 % of their mean spacing
 * taken as one (a survey's centroids are not exact). */
function clusters(values) {
  const sorted = [...values].sort((a, b) => a - b);
  const span = sorted[sorted.length - 1] - sorted[0];
  const tolerance = Math.max(0.05 * span / Math.max(1, sorted.length - 1), 0.01);
  const groups = [];
  for (const v of sorted) {
    const last = groups[groups.length - 1];
    if (last && v - last[last.length - 1] <= tolerance) last.push(v);
    else groups.push([v]);
  }
  return groups.map((g) => g.reduce((a, b) => a + b, 0) / g.length);
}

function nearest(values, v) {
  let best = 0;
  values.forEach((x, i) => {
    if (Math.abs(x - v) < Math.abs(values[best] - v)) best = i;
  });
  return best;
}

// Paths in plan metres, y north: the SVG flips y once, for all of them.
function rect(x0, y0, x1, y1) {
  return `M${x0} ${y0}H${x1}V${y1}H${x0}Z`;
}

function circle(r) {
  return `M${-r} 0A${r} ${r} 0 1 0 ${r} 0A${r} ${r} 0 1 0 ${-r} 0Z`;
}

function sector(r0, r1, from, to) {
  const at = (r, a) => `${r * Math.cos(a)} ${r * Math.sin(a)}`;
  const large = to - from > Math.PI ? 1 : 0;
  const outer = `M${at(r1, from)}A${r1} ${r1} 0 ${large} 1 ${at(r1, to)}`;
  return r0 > 0
    ? `${outer}L${at(r0, to)}A${r0} ${r0} 0 ${large} 0 ${at(r0, from)}Z`
    : `${outer}L0 0Z`;
}

/** Each chamber's soil level against the mean of them all (m, positive when dug
 * deeper than the others): V/A, since chambers differ in area. */
function aheadOf(config, excavated) {
  const level = new Map(config.chambers.map((c) => [c.id, (excavated?.[c.id] ?? 0) / c.plan_area_m2]));
  const mean = [...level.values()].reduce((a, b) => a + b, 0) / level.size;
  return new Map([...level].map(([id, v]) => [id, v - mean]));
}

/** Light fills that keep the labels readable: blue ahead, orange behind. */
function fill(ahead) {
  const k = Math.min(1, Math.abs(ahead) / FULL_AT_M);
  const [r, g, b] = ahead >= 0 ? [33, 102, 172] : [214, 96, 0];
  const mix = (c) => Math.round(255 + (c - 255) * 0.65 * k);
  return `rgb(${mix(r)} ${mix(g)} ${mix(b)})`;
}

function signed(v, digits) {
  const text = fixed(Math.abs(v), digits);
  return Number(text.replace(',', '.')) === 0 ? text : `${v > 0 ? '+' : '−'}${text}`;
}

/** The plan of `site` at `prediction`'s state into `box` (a figure), as wide as the
 * box (up to `MAX_WIDTH_PX`); `onTap(id, advice_m3)` when a chamber is tapped. */
export function drawPlan(box, site, prediction, { onTap } = {}) {
  const config = site.config;
  const plan = layout(config);
  const [x0, y0, x1, y1] = plan.extent;
  const style = getComputedStyle(box);
  const inside = box.clientWidth - parseFloat(style.paddingLeft) - parseFloat(style.paddingRight);
  const w = Math.max(240, Math.min(MAX_WIDTH_PX, Math.round(inside)));
  const scale = (w - 2 * MARGIN_PX) / (x1 - x0);
  const h = Math.round((y1 - y0) * scale + 2 * MARGIN_PX);
  // Plan metres to pixels, north up.
  const px = (x, y) => [MARGIN_PX + (x - x0) * scale, MARGIN_PX + (y1 - y) * scale];
  const transform = `matrix(${scale} 0 0 ${-scale} ${MARGIN_PX - x0 * scale} ${MARGIN_PX + y1 * scale})`;
  const excavated = prediction?.state?.excavated_m3 ?? {};
  const dig = prediction?.advice?.dig_m3;
  const ahead = aheadOf(config, excavated);
  const cells = config.chambers.map((c) => {
    const shape = plan.shapes.get(c.id);
    const v = excavated[c.id] ?? 0;
    const d = ahead.get(c.id);
    const advice = dig === undefined ? '' : (dig[c.id] ?? 0) < HOLD_BELOW_M3 ? t('plan.hold') : t('plan.dig', { v: fixed(dig[c.id], 0) });
    const [lx, ly] = px(...shape.label);
    // Ahead or behind in figures only where it is (colour is never the only sign).
    const level = signed(d, 2);
    const lines = [[c.id, 'id'], [fixed(v, 0), 'volume'], [/[1-9]/.test(level) ? level : '', 'ahead'], [advice, 'advice']]
      .filter(([text]) => text);
    const top = ly - ((lines.length - 1) * LINE_PX) / 2;
    const label = lines.map(([text, kind], i) => `<text x="${lx}" y="${top + i * LINE_PX}" class="${kind}">${escape(text)}</text>`).join('');
    const title = t('plan.chamber_title', { id: c.id, v: fixed(v, 1), ahead: signed(d, 2), advice: advice || '–' });
    return `<g data-chamber="${escape(c.id)}" data-advice-m3="${dig?.[c.id] ?? ''}" tabindex="0" role="button" aria-label="${escape(title)}">
      <title>${escape(title)}</title>
      <path d="${shape.path}" transform="${transform}" fill="${fill(d)}" vector-effect="non-scaling-stroke"/>${label}</g>`;
  }).join('');
  // North at the top corner away from the side that is deeper, whose mark is there.
  const westDeeper = (prediction?.current?.level_diff_ew_m ?? 0) < 0;
  const [nx, ny] = westDeeper ? [w - MARGIN_PX, MARGIN_PX] : px(x0, y1);
  const north = `<g class="north" aria-hidden="true"><path d="M${nx - 8} ${ny + 4}L${nx} ${ny - 22}L${nx + 8} ${ny + 4}Z"/>
    <text x="${nx + 14}" y="${ny - 6}">${escape(t('plan.north'))}</text></g>`;
  box.innerHTML = `<svg xmlns="${SVG_NS}" class="plan" data-reading-id="${prediction?.reading_id ?? ''}" viewBox="0 0 ${w} ${h}" width="${w}" height="${h}" role="group"
      aria-label="${escape(t('plan.label'))}">
    <path class="outline" d="${plan.outline}" transform="${transform}" fill-rule="evenodd" vector-effect="non-scaling-stroke"/>
    ${cells}${deeperMark(prediction, plan, px, scale, [w, h])}${north}</svg>
    <figcaption>${escape(caption(prediction))}</figcaption>`;
  for (const g of box.querySelectorAll('[data-chamber]')) {
    const tap = () => onTap?.(g.dataset.chamber, g.dataset.adviceM3 === '' ? null : Number(g.dataset.adviceM3));
    g.addEventListener('click', tap);
    g.addEventListener('keydown', (ev) => {
      if (ev.key === 'Enter' || ev.key === ' ') {
        ev.preventDefault();
        tap();
      }
    });
  }
}

/** A dot on the outline where it is deepest, with by how much (the level
 * difference along the steepest line across it). */
function deeperMark(prediction, plan, px, scale, [w, h]) {
  const now = prediction?.current;
  if (!now) return '';
  const [ns, ew] = [now.level_diff_ns_m, now.level_diff_ew_m];
  const mm = Math.round(Math.hypot(ns, ew) * 1000);
  if (mm === 0) return '';
  const [ux, uy] = [ew, ns].map((v) => v / Math.hypot(ns, ew));
  const [x0, y0, x1, y1] = plan.extent;
  const centre = [(x0 + x1) / 2, (y0 + y1) / 2];
  // To the outline: the circle's radius, or the rectangle's nearer side.
  const reach = plan.round ? plan.radius
    : Math.min(...[[ux, (x1 - x0) / 2], [uy, (y1 - y0) / 2]].filter(([u]) => Math.abs(u) > 1e-9).map(([u, half]) => half / Math.abs(u)));
  const [dx, dy] = px(centre[0] + ux * reach, centre[1] + uy * reach);
  const gap = 10 / scale;
  const [ax, ay] = px(centre[0] + ux * (reach + gap), centre[1] + uy * (reach + gap));
  // Beside the dot, away from the outline, and kept inside the drawing.
  const words = t('plan.deeper', { mm: fixed(mm, 0) });
  const half = (words.length * TEXT_PX * 0.6) / 2;
  const cx = ux > 0.3 ? ax + half : ux < -0.3 ? ax - half : ax;
  const tx = Math.min(Math.max(cx, half + 2), w - half - 2);
  const ty = Math.min(Math.max(ay, TEXT_PX), h - TEXT_PX);
  return `<g class="deeper"><circle cx="${dx}" cy="${dy}" r="6"/>
    <text x="${tx}" y="${ty}">${escape(words)}</text></g>`;
}

/** The cutting edge's depth, and which sides are deeper and by how much. */
function caption(prediction) {
  if (!prediction) return t('now.no_reading');
  const now = prediction.current;
  return [
    t('plan.edge_depth', { depth: fixed(prediction.state.depth_m, 2) }),
    levelText(t('now.axis_ns'), now.level_diff_ns_m, 'N', 'S'),
    levelText(t('now.axis_ew'), now.level_diff_ew_m, 'E', 'W'),
    t('plan.legend'),
  ].join(' · ');
}
