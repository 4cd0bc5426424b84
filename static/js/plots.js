// plots.js — the plotting helpers on uPlot (vendor/uplot): a live plot in a panel's box
// (sized to the box, redrawn with setData, named axes with units and tick labels written by
// format.js, a legend when it has more than one series, a cursor readout, zoom by dragging
// across it — double-click or the "zoomed" badge returns to following the run — shared by
// the plots of one group), and the marks the panels draw in uPlot's hooks: shaded spans,
// ticks, a strip, vertical and horizontal lines with labels, points, error bars, edge
// markers, heat-map cells. Imports uPlot and format.js only.
import uPlot from 'uplot';
import { tick, num } from './format.js';

const FAMILY = 'system-ui, -apple-system, "Segoe UI", Roboto, sans-serif';
// The plots' font size [px]: larger in the classroom view, for a projector.
export const fontPx = () => (document.body.classList.contains('classroom') ? 14 : 11);
const dpr = () => window.devicePixelRatio || 1;

// The range of the data with a margin of `pad` of its span on each side; a flat series gets
// a small span around its value; no data, [0, 1].
export function padRange(lo, hi, pad = 0.05) {
  if (lo == null || hi == null || !Number.isFinite(lo) || !Number.isFinite(hi)) return [0, 1];
  if (hi - lo <= 1e-9 * Math.max(Math.abs(lo), Math.abs(hi), 1e-300)) { const d = Math.abs(hi) * 0.01 + 1e-6; return [lo - d, hi + d]; }
  const p = pad * (hi - lo);
  return [lo - p, hi + p];
}

// A range that spans the 2nd–98th percentiles of the values with a margin, so that one
// outlier never flattens a panel (points beyond it are drawn on its edge by the panel).
export function robustRange(values) {
  const v = values.filter(Number.isFinite).sort((a, b) => a - b);
  if (!v.length) return [0, 1];
  const q = (p) => v[Math.min(v.length - 1, Math.max(0, Math.round(p * (v.length - 1))))];
  let [lo, hi] = [Math.min(0, q(0.02)), q(0.98)];
  if (hi - lo < 1e-6) hi = lo + 1e-3;
  const pad = 0.1 * (hi - lo);
  return [lo - pad, hi + pad];
}

// The smallest and largest finite value of an array, by a loop (spreading a long history into
// Math.min overflows the call stack)
export function extent(a) {
  let lo = Infinity, hi = -Infinity;
  for (const v of a) { if (v < lo) lo = v; if (v > hi) hi = v; }
  return [lo, hi];
}

// The first index of sorted `a` at or after `v`.
export function lowerBound(a, v) {
  let lo = 0, hi = a.length;
  while (lo < hi) { const m = (lo + hi) >> 1; if (a[m] < v) lo = m + 1; else hi = m; }
  return lo;
}

// y axis width from its longest tick label
function fitAxis(u, values, axisIdx, cycleNum) {
  const axis = u.axes[axisIdx];
  if (cycleNum > 1 && axis._size) return axis._size;
  let w = (axis.ticks && axis.ticks.show !== false ? axis.ticks.size : 0) + (axis.gap || 0);
  const longest = (values || []).reduce((a, v) => (v != null && String(v).length > a.length ? String(v) : a), '');
  if (longest) { u.ctx.font = axis.font[0]; w += u.ctx.measureText(longest).width / dpr(); }
  return Math.ceil(w) + 3;
}
const tickValues = (u, splits, axisIdx, space, incr) => splits.map((v) => tick(v, incr));

// What the panels' hooks draw with: canvas pixels of values, the plot area, and marks.
function painter(u) {
  const ctx = u.ctx, b = u.bbox, r = dpr();
  const X = (v) => u.valToPos(v, 'x', true);
  const Y = (v, sc = 'y') => u.valToPos(v, sc, true);
  const xmin = u.scales.x.min, xmax = u.scales.x.max;
  const p = {
    u, ctx, b, r, X, Y, font: fontPx(),
    // whether the series (or key) of this label is switched on in the legend
    on(label) { const s = u.series.find((x) => x.label === label); return !s || s.show !== false; },
    // shaded spans [{a, b}] from a to b (b null: to the right edge), full height or a band
    spans(list, fill, { minPx = 1.5, top = 0, height = null } = {}) {
      ctx.fillStyle = fill;
      for (const sp of list) {
        const a = Math.max(xmin, sp.a), e = Math.min(xmax, sp.b == null ? xmax : sp.b);
        if (e < a) continue;
        const x0 = X(a), w = Math.max(minPx * r, X(e) - x0);
        ctx.fillRect(x0, b.top + top * r, w, height == null ? b.height : height * r);
      }
    },
    // short vertical ticks at xs, from the top edge down `len` px
    ticks(xs, color, len = 6, width = 1) {
      ctx.strokeStyle = color; ctx.lineWidth = width * r; ctx.setLineDash([]);
      ctx.beginPath();
      for (const x of xs) {
        if (x < xmin || x > xmax) continue;
        const px = Math.round(X(x)) + 0.5;
        ctx.moveTo(px, b.top); ctx.lineTo(px, b.top + len * r);
      }
      ctx.stroke();
    },
    vline(x, color, { label = null, row = 0, dash = null, width = 1.5 } = {}) {
      if (x == null || x < xmin || x > xmax) return;
      const px = X(x);
      ctx.strokeStyle = color; ctx.lineWidth = width * r; ctx.setLineDash(dash ? dash.map((d) => d * r) : []);
      ctx.beginPath(); ctx.moveTo(px, b.top); ctx.lineTo(px, b.top + b.height); ctx.stroke();
      ctx.setLineDash([]);
      if (label) {
        ctx.font = `${p.font * r}px ${FAMILY}`; ctx.fillStyle = color; ctx.textBaseline = 'top';
        const w = ctx.measureText(label).width;
        const right = px + 3 * r + w > b.left + b.width;
        ctx.textAlign = right ? 'right' : 'left';
        ctx.fillText(label, right ? px - 3 * r : px + 3 * r, b.top + (2 + row * (p.font + 2)) * r);
      }
    },
    hline(y, color, { dash = null, width = 1, sc = 'y' } = {}) {
      if (y == null || !Number.isFinite(y)) return;
      const py = Y(y, sc);
      ctx.strokeStyle = color; ctx.lineWidth = width * r; ctx.setLineDash(dash ? dash.map((d) => d * r) : []);
      ctx.beginPath(); ctx.moveTo(b.left, py); ctx.lineTo(b.left + b.width, py); ctx.stroke();
      ctx.setLineDash([]);
    },
    // a vertical error bar from lo to hi at x
    errbar(x, lo, hi, color, sc = 'y') {
      if (![x, lo, hi].every(Number.isFinite)) return;
      const px = X(x), cap = 3 * r;
      ctx.strokeStyle = color; ctx.lineWidth = 1.2 * r; ctx.setLineDash([]);
      ctx.beginPath();
      ctx.moveTo(px, Y(lo, sc)); ctx.lineTo(px, Y(hi, sc));
      ctx.moveTo(px - cap, Y(lo, sc)); ctx.lineTo(px + cap, Y(lo, sc));
      ctx.moveTo(px - cap, Y(hi, sc)); ctx.lineTo(px + cap, Y(hi, sc));
      ctx.stroke();
    },
    // a triangle at canvas pixel (px, py) pointing up or down, open or filled
    triangle(px, py, up, color, open = true, size = 4) {
      const s = size * r, d = up ? -1 : 1;
      ctx.beginPath(); ctx.moveTo(px, py + d * s); ctx.lineTo(px - s, py - d * s); ctx.lineTo(px + s, py - d * s); ctx.closePath();
      ctx.lineWidth = 1.3 * r; ctx.setLineDash([]);
      if (open) { ctx.fillStyle = '#fff'; ctx.fill(); ctx.strokeStyle = color; ctx.stroke(); } else { ctx.fillStyle = color; ctx.fill(); }
    },
    text(str, px, py, color, { align = 'left', base = 'bottom', bold = false } = {}) {
      ctx.font = `${bold ? '600 ' : ''}${p.font * r}px ${FAMILY}`; ctx.fillStyle = color; ctx.textAlign = align; ctx.textBaseline = base;
      ctx.fillText(str, px, py);
    },
    // a message across the plot area (no data yet, a warning), on as many lines as it needs
    banner(str, color = '#59636e') {
      ctx.font = `${p.font * r}px ${FAMILY}`; ctx.textAlign = 'center'; ctx.textBaseline = 'middle';
      const lines = [];
      for (const w of str.split(' ')) {
        const last = lines[lines.length - 1];
        if (last != null && ctx.measureText(last + ' ' + w).width < b.width - 12 * r) lines[lines.length - 1] = last + ' ' + w;
        else lines.push(w);
      }
      const lh = (p.font + 3) * r, y0 = b.top + b.height / 2 - (lines.length - 1) * lh / 2;
      lines.forEach((l, k) => {
        const w = ctx.measureText(l).width;
        ctx.fillStyle = 'rgba(255, 255, 255, 0.85)'; ctx.fillRect(b.left + b.width / 2 - w / 2 - 3 * r, y0 + k * lh - lh / 2, w + 6 * r, lh);
        ctx.fillStyle = color; ctx.fillText(l, b.left + b.width / 2, y0 + k * lh);
      });
    },
  };
  return p;
}

const zoomGroups = new Map();
// every plot by its element's id (what the page's console and tests can read)
export const plotsById = new Map();

// One plot in the element `el` (which the panel's layout sizes). spec:
//   x: {label, name, fmt}, y: {label, range(lo, hi) → [a, b] | null, fmt, minSize} — minSize:
//     the y axis at least this many font sizes wide (plots stacked on one time axis align),
//   series: [{label, color, width, dash, points, bars, fill, unit, key, spanGaps}] — a `key`
//     is a legend entry only (for marks the hooks draw; switching it off in the legend hides
//     them); `spanGaps` draws the line across missing values,
//   under(p, marks), over(p, marks): drawn below and above the series (p: the painter),
//   readout(u, idx, left, top): the cursor's readout (HTML), by default x and each series,
//   grid: false for none (a heat map),
//   group: plots that share the cursor and the zoom,
//   legend: false for none where a plot has more than one series (another plot's serves),
//   onToggle(): a series or key was switched on or off in the legend.
export class LivePlot {
  constructor(el, spec) {
    this.el = el; this.spec = spec;
    this.u = null; this.zoom = null; this.window = null; this.marks = {}; this.data = null; this.font = 0; this.refits = 0;
    el.classList.add('plot');
    plotsById.set(el.id, this);
    if (spec.group) {
      if (!zoomGroups.has(spec.group)) zoomGroups.set(spec.group, []);
      zoomGroups.get(spec.group).push(this);
    }
    new ResizeObserver(() => { if (this.u && this.shown()) this.fit(); }).observe(el);
  }

  // what is drawn now: the scales' ranges and the zoom
  state() {
    const u = this.u, leg = u && u.root.querySelector('.u-legend');
    return { size: u ? [u.width, u.height] : null, box: [this.el.clientWidth, this.el.clientHeight], legend: leg ? leg.offsetHeight : 0, x: u ? [u.scales.x.min, u.scales.x.max] : null, y: u ? [u.scales.y.min, u.scales.y.max] : null, zoom: this.zoom, points: this.data ? this.data[0].length : 0 };
  }

  shown() { return this.el.offsetParent !== null && this.el.clientWidth > 20 && this.el.clientHeight > 20; }

  // data: [xs, ys…] (the keys' empty columns are added here); o.window: the x range shown
  // unless the user has zoomed; o.marks: what the hooks draw.
  set(data, o = {}) {
    const n = data[0].length;
    const blank = this.blank && this.blank.length === n ? this.blank : (this.blank = new Array(n).fill(null));
    const cols = [data[0]];
    let k = 1;
    for (const s of this.spec.series) cols.push(s.key ? blank : data[k++]);
    this.data = cols;
    this.window = o.window || null;
    this.marks = o.marks || {};
    if (!this.shown()) return;
    if (!this.u || this.font !== fontPx()) this.create();
    this.fit();
    this.u.setData(this.data);
  }

  xRange(lo, hi) {
    if (this.zoom) return this.zoom.slice();
    if (this.window) return this.window.slice();
    if (lo == null || !Number.isFinite(lo) || !Number.isFinite(hi)) return [0, 1];
    if (this.spec.x.pad) return padRange(lo, hi, this.spec.x.pad);
    return hi > lo ? [lo, hi] : [lo - 1, hi + 1];
  }

  yRange(lo, hi) {
    const own = this.spec.y.range ? this.spec.y.range(lo, hi, this) : null;
    if (own) return own;
    return padRange(lo, hi, 0.05);
  }

  create() {
    if (this.u) { this.u.destroy(); this.u = null; }
    const fs = fontPx(), s = this.spec;
    this.font = fs;
    const font = `${fs}px ${FAMILY}`;
    const axis = {
      font, labelFont: font, stroke: '#3a4550',
      grid: { show: s.grid !== false, stroke: '#edf0f3', width: 1 }, ticks: { stroke: '#c8ced6', width: 1, size: 3 }, values: tickValues,
    };
    const series = [{ label: s.x.name || 'x' }];
    for (const d of s.series) {
      const one = { label: d.label, stroke: d.color, width: d.width ?? 1.5, show: d.show !== false };
      if (d.dash) one.dash = d.dash;
      if (d.fill) one.fill = d.fill;
      if (d.key) { one.paths = () => null; one.points = { show: false }; one.width = d.width ?? 2; }
      else if (d.bars) { one.paths = uPlot.paths.bars({ size: [0.85, Infinity], align: 0 }); one.fill = d.color; one.points = { show: false }; }
      // a line of a single sample shows it as a point
      else one.points = d.points ? { show: true, size: d.points === true ? 5 : d.points, fill: d.color } : { show: (u) => u.data[0].length < 3, size: 5, fill: d.color };
      if (d.scale) one.scale = d.scale;
      if (d.spanGaps) one.spanGaps = true;
      series.push(one);
    }
    const legend = s.legend !== false && s.series.length > 1;
    const scales = {
      x: { time: false, auto: true, range: (u, lo, hi) => this.xRange(lo, hi) },
      y: { auto: true, range: (u, lo, hi) => this.yRange(lo, hi) },
    };
    for (const [k, sc] of Object.entries(s.scales || {})) scales[k] = sc;
    const axes = [
      { ...axis, label: s.x.label, labelSize: fs + 3, labelGap: 0, gap: 2, size: fs + 7, space: 6 * fs },
      { ...axis, label: s.y.label, labelSize: fs + 4, labelGap: 0, gap: 3, space: 2.6 * fs,
        size: s.y.minSize ? (u, v, i, c) => Math.max(s.y.minSize * fs, fitAxis(u, v, i, c)) : fitAxis },
    ];
    for (const a of s.axes || []) axes.push({ ...axis, labelSize: fs + 4, labelGap: 0, gap: 3, size: fitAxis, space: 2.6 * fs, ...a });
    const hooks = {
      drawClear: [(u) => this.paint(u, s.under)],
      draw: [(u) => this.paint(u, s.over)],
      setSelect: [(u) => this.selected(u)],
      setCursor: [(u) => this.readout(u)],
      setSeries: [() => { if (s.onToggle) s.onToggle(); }],
      setSize: [() => { if (this.refits < 3) requestAnimationFrame(() => this.fit(this.refits + 1)); }],
    };
    const opts = {
      width: Math.max(50, this.el.clientWidth), height: Math.max(40, this.el.clientHeight - (legend ? fs + 10 : 0)),
      series, axes, scales, hooks, padding: [8, 16, 0, 0],
      legend: { show: legend, live: false },
      cursor: { drag: { x: true, y: false, setScale: false }, points: { size: 5 }, ...(s.group ? { sync: { key: s.group } } : {}) },
    };
    this.u = new uPlot(opts, this.data, this.el);
    this.tip = document.createElement('div');
    this.tip.className = 'plot-readout';
    this.u.over.appendChild(this.tip);
    this.badge = document.createElement('button');
    this.badge.className = 'plot-zoomed hidden';
    this.badge.type = 'button';
    this.badge.textContent = 'zoomed · show all';
    this.badge.title = 'drag across a plot to zoom into its time; double-click it, or press this, to return';
    this.badge.onclick = () => this.setZoom(null, true);
    this.u.root.querySelector('.u-wrap').appendChild(this.badge);
    this.u.over.addEventListener('dblclick', () => this.setZoom(null, true));
    this.showBadge();
  }

  // the plot's size: the box less the legend's height. uPlot applies a new size a moment later
  // (and the legend may wrap differently at the new width): its setSize hook fits again,
  // a few times at most.
  fit(again = 0) {
    const u = this.u;
    if (!u) return;
    const leg = u.root.querySelector('.u-legend');
    const lh = leg ? leg.offsetHeight : 0;
    const w = Math.max(50, this.el.clientWidth), h = Math.max(40, this.el.clientHeight - lh);
    if (u.width === w && u.height === h) return;
    this.refits = again;
    u.setSize({ width: w, height: h });
  }

  paint(u, fn) {
    if (!fn) return;
    const p = painter(u);
    p.ctx.save();
    p.ctx.beginPath(); p.ctx.rect(p.b.left, p.b.top, p.b.width, p.b.height); p.ctx.clip();
    try { fn(p, this.marks); } finally { p.ctx.restore(); }
  }

  selected(u) {
    const sel = u.select;
    if (!(sel.width > 3)) return;
    const a = u.posToVal(sel.left, 'x'), b = u.posToVal(sel.left + sel.width, 'x');
    u.setSelect({ left: 0, top: 0, width: 0, height: 0 }, false);
    this.setZoom([a, b], true);
  }

  setZoom(z, shared) {
    this.zoom = z;
    if (this.u && this.data) this.u.setData(this.data);
    this.showBadge();
    if (shared && this.spec.group) for (const o of zoomGroups.get(this.spec.group)) if (o !== this) o.setZoom(z, false);
  }

  // another spec (other series): the plot is made anew at its next set()
  respec(spec) {
    this.spec = spec;
    if (this.u) { this.u.destroy(); this.u = null; }
  }

  // new labels for the series (the legend's too)
  setLabels(labels) {
    labels.forEach((l, k) => { if (this.spec.series[k]) this.spec.series[k].label = l; });
    if (!this.u) return;
    const rows = this.u.root.querySelectorAll('.u-legend .u-series .u-label');
    labels.forEach((l, k) => {
      const s = this.u.series[k + 1];
      if (!s || s.label === l) return;
      s.label = l;
      if (rows[k]) rows[k].textContent = l;
    });
  }

  showBadge() { if (this.badge) this.badge.classList.toggle('hidden', !this.zoom); }

  readout(u) {
    const { idx, left, top } = u.cursor;
    if (idx == null || left == null || left < 0) { this.tip.style.display = 'none'; return; }
    const html = this.spec.readout ? this.spec.readout(u, idx, left, top) : this.defaultReadout(u, idx);
    if (!html) { this.tip.style.display = 'none'; return; }
    this.tip.innerHTML = html;
    this.tip.style.maxWidth = `${Math.max(120, this.el.clientWidth - 4)}px`;
    this.tip.style.display = 'block';
    // beside the cursor, on the side with room; it may reach over the axes, not past the box
    const W = u.over.clientWidth, H = u.over.clientHeight, tw = this.tip.offsetWidth, th = this.tip.offsetHeight;
    const lo = -u.over.offsetLeft, hi = this.el.clientWidth - u.over.offsetLeft - tw;
    const want = left + 12 + tw <= W ? left + 12 : left - 12 - tw;
    this.tip.style.left = `${Math.max(lo, Math.min(hi, want))}px`;
    this.tip.style.top = `${Math.max(-u.over.offsetTop, Math.min(H - th, top - th - 6))}px`;
  }

  defaultReadout(u, idx) {
    const s = this.spec, fx = s.x.fmt || ((v) => num(v, 4));
    const x = u.data[0][idx];
    if (x == null) return null;
    const parts = [`${s.x.name || 'x'} = ${fx(x)}`];
    s.series.forEach((d, k) => {
      if (d.key || !u.series[k + 1].show) return;
      const v = u.data[k + 1][idx];
      if (v == null || !Number.isFinite(v)) return;
      parts.push(`<span style="color:${d.color}">${d.label} = ${(d.fmt || s.y.fmt || ((w) => num(w, 4)))(v)}${d.unit ? ' ' + d.unit : ''}</span>`);
    });
    return parts.join('<br>');
  }
}

// Colours of a heat map's cells: v in [0, 1] from dark blue to yellow.
export const heat = (v) => `hsl(${240 - 200 * v}, 80%, ${12 + 50 * v}%)`;
