// panels/slip.js — the "Stick & slip" tab: top-plate x and μ_eff against time (failures
// shaded red, micro-slips as light ticks along the top, the perturbation's on periods in a
// yellow strip along the bottom), the pressure over the last 20 time units, and the list of
// failures (micro-slips too on request). In the classroom view x and μ_eff show the last few
// failure cycles. Imports model.js, plots.js, format.js, layout.js and dom.js.
import { model, lab, on, failureSpans, microSpans, failureStarts } from '../model.js';
import { LivePlot, lowerBound } from '../plots.js';
import { fixed, num } from '../format.js';
import { registerPanel, isClassroom } from '../layout.js';
import { $ } from '../dom.js';

export const FAILURE_FILL = 'rgba(214, 39, 40, 0.17)';
export const FAILURE_EDGE = 'rgba(214, 39, 40, 0.65)';
export const MICRO_TICK = 'rgba(214, 39, 40, 0.42)';
export const STRIP = '#e9b824';
const T_AXIS = { label: 't [time units]', name: 't', fmt: (v) => fixed(v, 1) };

// The legend's keys of the marks on x and μ_eff (switching one off hides its marks on both).
const KEYS = [
  { label: 'failure', color: FAILURE_EDGE, fill: FAILURE_FILL, key: true },
  { label: 'micro-slip', color: MICRO_TICK, key: true },
  { label: 'perturbation on', color: STRIP, fill: STRIP, key: true },
];

// The marks of the slips: failures shaded, micro-slips ticked along the top.
export function slipMarks(p, m, shown = (l) => p.on(l)) {
  if (shown('failure')) p.spans(m.failures || [], FAILURE_FILL);
  if (shown('micro-slip')) p.ticks((m.micro || []).map((s) => s.a), MICRO_TICK, 6);
}

// Where the slip under the cursor is, for the readout.
export function slipAt(t) {
  const f = failureSpans().find((s) => t >= s.a && (s.b == null || t <= s.b));
  if (f) return `<span class="readout-failure">in a failure from t = ${fixed(f.a, 1)}${f.b == null ? ' (under way)' : ` to ${fixed(f.b, 1)}`}</span>`;
  return '';
}

// The perturbation's on periods from the pressure history: where the applied pressure differs
// from the base (its oscillation passes through the base: gaps under 2 time units are bridged).
export function perturbedSpans() {
  const out = [], s = model.samples, base = model.basePressure;
  if (!base) return out;
  let open = null, last = null;
  for (let k = 0; k < s.t.length; k++) {
    const t = s.t[k];
    if (Math.abs(s.p[k] / base - 1) > 1e-9) {
      if (open != null && t - last > 2) { out.push({ a: open, b: last }); open = null; }
      if (open == null) open = t;
      last = t;
    }
  }
  if (open != null) out.push({ a: open, b: last });
  return out;
}

// The classroom view's window: from a little before the third latest failure to now (the
// last few stick-slip cycles); with fewer than two failures, the last 400 time units.
function classroomWindow() {
  const t = model.samples.t;
  if (t.length < 2) return null;
  const t0 = t[0], t1 = t[t.length - 1];
  const starts = failureStarts();
  let from;
  if (starts.length >= 2) {
    const gaps = [];
    for (let k = 1; k < starts.length; k++) gaps.push(starts[k] - starts[k - 1]);
    gaps.sort((a, b) => a - b);
    const median = gaps[Math.floor(gaps.length / 2)];
    from = starts[Math.max(0, starts.length - 3)] - 0.25 * median;
  } else {
    from = t1 - 400;
  }
  from = Math.min(from, t1 - 20);
  return from > t0 ? [from, t1] : null;
}

let xPlot, muPlot, pPlot;
let listShown = -1;

function draw() {
  const s = model.samples, t = s.t;
  const strip = perturbedSpans();
  lab.perturbedSpans = strip.length;
  const marks = { failures: failureSpans(), micro: microSpans(), strip };
  const window = isClassroom() ? classroomWindow() : null;
  xPlot.set([t, s.x], { marks, window });
  muPlot.set([t, s.mu], { marks, window });
  if (!isClassroom()) {
    // the pressure over the last 20 time units (its oscillation is fast)
    const k0 = Math.max(0, t.length - 200);
    pPlot.set([t.slice(k0), s.p.slice(k0)]);
    drawList();
  }
}

function drawList() {
  const micro = $('slips-micro').checked;
  const version = model.slips.version * 2 + (micro ? 1 : 0);
  if (version === listShown) return;
  listShown = version;
  const sl = model.slips;
  const rows = [];
  const open = sl.open;
  if (open && open.failing) rows.push(`<tr class="open"><td>${fixed(open.t, 1)}</td><td colspan="5">a failure under way…</td></tr>`);
  else if (open && micro) rows.push(`<tr class="open micro"><td>${fixed(open.t, 1)}</td><td colspan="5">slipping (not a failure so far)…</td></tr>`);
  const list = micro ? sl.failures.concat(sl.micro).sort((a, b) => a.t_start - b.t_start) : sl.failures;
  for (const x of list.slice(-100).reverse()) {
    const m = x.class !== 'failure';
    rows.push(`<tr${m ? ' class="micro" title="a micro-slip"' : ''}><td>${fixed(x.t_start, 1)}${m ? ' <i>micro</i>' : ''}</td><td>${fixed(x.duration, 2)}</td><td>${fixed(x.dx, 3)}</td>` +
      `<td>${fixed(x.v_max, 3)}</td><td>${fixed(x.d_mu, 4)}</td><td>${x.mu_start == null ? '—' : fixed(x.mu_start, 4)}</td></tr>`);
  }
  $('slip-rows').innerHTML = rows.join('');
  const nf = sl.failureCount + (open && open.failing ? 1 : 0);
  $('slips-key').textContent = nf ? `${nf} since the start state, newest first` : 'none yet';
  const nm = sl.microCount;
  $('micro-key').textContent = `(${nm} since the start state${micro ? `; listed lighter, the latest ${sl.micro.length} the page holds` : ''})`;
}

export function init() {
  const xSpec = (label, color, unit, fmt) => ({
    x: T_AXIS, y: { label, fmt }, group: 'slip',
    series: [{ label: label.split(' [')[0], color, unit, fmt }, ...KEYS],
    under: (p, m) => {
      slipMarks(p, m, (l) => shownKey(l));
      if (shownKey('perturbation on')) p.spans(m.strip || [], STRIP, { top: (p.b.height / p.r) - 5, height: 5 });
    },
    readout: (u, idx) => {
      const tt = u.data[0][idx], v = u.data[1][idx];
      if (tt == null) return null;
      return `t = ${fixed(tt, 1)}<br><span style="color:${color}">${label.split(' [')[0]} = ${fmt(v)}${unit ? ' ' + unit : ''}</span>${slipAt(tt) ? '<br>' + slipAt(tt) : ''}`;
    },
  });
  // the keys are on the x plot's legend; μ_eff follows them
  const shownKey = (l) => !xPlot || !xPlot.u || xPlot.u.series.find((s) => s.label === l)?.show !== false;
  xPlot = new LivePlot($('plot-x'), { ...xSpec('x [d]', '#1f77b4', 'd', (v) => num(v, 5)), onToggle: () => muPlot.u && muPlot.u.redraw() });
  const muSpec = xSpec('μ_eff [–]', '#9467bd', '', (v) => fixed(v, 4));
  muSpec.series = [muSpec.series[0]];
  muPlot = new LivePlot($('plot-mu'), muSpec);
  pPlot = new LivePlot($('plot-p'), {
    x: T_AXIS, y: { label: 'p [kₘ/d]', fmt: (v) => fixed(v, 4) },
    series: [{ label: 'p', color: '#ff7f0e', unit: 'kₘ/d', fmt: (v) => fixed(v, 4) }],
  });
  $('slips-micro').onchange = () => { model.dirty = true; };
  on('slips', () => { model.dirty = true; });
  registerPanel('slip', draw);
}
