// A chart of the service (crates/http/src/chart.rs) in a figure of the page: asked for at
// the width it is shown at, so its 15 px labels are 15 px on screen, and inlined, so
// that a finger or a pointer on it shows the value under it.

import { api, chartPath, fixed, t, when } from './common.js';

/** The figure's chart of `sitePath` (`fig.dataset.chart`), with `query`. */
export async function showChart(fig, sitePath, query = {}) {
  const style = getComputedStyle(fig);
  const width = Math.round(fig.clientWidth - parseFloat(style.paddingLeft) - parseFloat(style.paddingRight));
  const sized = width >= 240 ? { ...query, width: Math.min(width, 2400) } : query;
  fig.innerHTML = await api(chartPath(sitePath, fig.dataset.chart, sized), { accept: 'image/svg+xml' });
  fig.dataset.width = String(width);
  const svg = fig.querySelector('svg');
  if (svg?.dataset.plot) followPointer(fig, svg);
}

/** "x,y x,y …" as [[x, y], …]. */
function points(text) {
  return (text ?? '').split(' ').filter(Boolean).map((p) => p.split(',').map(Number));
}

/** Under the pointer (or a finger, which has no hover): a rule at the nearest point
 * in x, a dot on it, and its time (or volume) and value in words below the chart. */
function followPointer(fig, svg) {
  const [left, top, right, bottom] = svg.dataset.plot.split(' ').map(Number);
  const [x0, x1] = svg.dataset.x.split(' ').map(Number);
  const [yBottom, yTop] = svg.dataset.y.split(' ').map(Number);
  const measured = points(svg.dataset.measured).map((p) => [...p, false]);
  const predicted = points(svg.dataset.predicted).map((p) => [...p, true]);
  const band = points(svg.dataset.band);
  const all = [...measured, ...predicted];
  if (!all.length) return;
  const toPx = ([x, y]) => [left + ((x - x0) / (x1 - x0)) * (right - left), bottom - ((y - yBottom) / (yTop - yBottom)) * (bottom - top)];
  const ns = 'http://www.w3.org/2000/svg';
  const rule = document.createElementNS(ns, 'line');
  rule.setAttribute('class', 'cursor');
  const dot = document.createElementNS(ns, 'circle');
  dot.setAttribute('class', 'cursor');
  dot.setAttribute('r', '6');
  const readout = document.createElement('p');
  readout.className = 'readout';
  readout.setAttribute('aria-live', 'polite');
  fig.append(readout);
  const ks = fig.dataset.chart.startsWith('ks');
  const byVolume = fig.dataset.chart.startsWith('depth-excavation');
  const show = (ev) => {
    const box = svg.getBoundingClientRect();
    const px = ((ev.clientX - box.left) / box.width) * svg.viewBox.baseVal.width;
    if (px < left || px > right) return;
    const at = x0 + ((px - left) / (right - left)) * (x1 - x0);
    const nearest = all.reduce((best, p) => (Math.abs(p[0] - at) < Math.abs(best[0] - at) ? p : best));
    const [nx, ny] = toPx(nearest);
    rule.setAttribute('x1', nx);
    rule.setAttribute('x2', nx);
    rule.setAttribute('y1', top);
    rule.setAttribute('y2', bottom);
    dot.setAttribute('cx', nx);
    dot.setAttribute('cy', ny);
    svg.append(rule, dot);
    const where = byVolume ? `${fixed(nearest[0], 0)} m³` : when(new Date(nearest[0] * 1000).toISOString());
    const value = ks ? `K_s ${fixed(nearest[1], 3)}` : `${fixed(nearest[1], 2)} m`;
    // On the predicted shift, the band there too: a centimetre is a pixel or two.
    const spread = nearest[2] && band.length
      ? band.reduce((best, b) => (Math.abs(b[0] - nearest[0]) < Math.abs(best[0] - nearest[0]) ? b : best)) : null;
    readout.textContent = spread
      ? t('charts.value_band', { where, value, p10: fixed(spread[1], 3), p90: fixed(spread[2], 3) })
      : t(nearest[2] ? 'charts.value_predicted' : 'charts.value', { where, value });
  };
  svg.addEventListener('pointermove', show);
  svg.addEventListener('pointerdown', show);
}
