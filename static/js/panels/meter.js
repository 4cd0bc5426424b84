// panels/meter.js — the response meter: the bottom plate's normal-stress gain at the
// perturbation's ω as every frame's `response` gives it (the server's lock-in over the last
// whole periods, ± its standard error, "N of 10 periods", the floor — the same lock-in on the
// fault run unperturbed — for comparison, "settling…" while the perturbation ramps or
// settles), in the perturbation panel and large in the classroom view (the reading on the 3D
// view, the history in the classroom's figure); and its history: the latest reading at each ω
// tried, per form, on the resonance scan's axes (ω in units of π, ω_ring and ω_AF marked), so
// that tuning ω across the resonance draws the resonance curve. A reading whose periods hold
// a failure is not added to the history; a new run starts the history again. Imports
// model.js, plots.js, format.js, layout.js, dom.js and panels/scan.js.
import { model, on } from '../model.js';
import { LivePlot } from '../plots.js';
import { fixed, num } from '../format.js';
import { isClassroom } from '../layout.js';
import { $ } from '../dom.js';
import { FORM_COLOURS, W_AXIS } from './scan.js';

const PI = Math.PI;
const FLOOR_COLOUR = '#8a949e';
const FORMS = ['compressive', 'sin'];
const ok = (v) => v != null && Number.isFinite(v);

// form:ω (to 0.001π) → the latest reading there {omega, form, amplitude, gain, se, floor,
// periods, wanted, t}; a reading at the same ω and form (another A, more periods) replaces it
const history = new Map();
let reading = null, held = '', plot = null, stale = true;

// The meter's state, for window.faultLab: the latest reading and the history, by ω.
export const meterState = () => ({ reading, history: [...history.values()].sort((a, b) => a.omega - b.omega) });

// The end of the latest failure (Infinity while one is under way; −Infinity: none).
function lastFailureEnd() {
  const sl = model.slips;
  if (sl.open && sl.open.failing) return Infinity;
  const f = sl.failures[sl.failures.length - 1];
  return f ? f.t_end : -Infinity;
}

const formName = (f) => (f === 'sin' ? 'sin' : 'compressive');

function showReading(h) {
  const r = h.response;
  const gain = $('meter-gain'), detail = $('meter-detail');
  $('meter-readout').classList.toggle('meter-off', !r);
  if (!r) {
    gain.textContent = '—';
    $('meter-note').classList.add('hidden');
    $('meter-state').textContent = h.perturbation.amplitude_now > 0 ? 'the perturbation is ramping off' : 'perturbation off';
    detail.textContent = 'switch the perturbation on: the gain at its ω shows here, and each ω tried adds a point below';
    return;
  }
  gain.textContent = r.gain == null ? '—' : `${num(r.gain, 3)}${ok(r.gain_se) ? ` ± ${num(r.gain_se, 2)}` : ''}`;
  const floor = r.floor == null
    ? 'floor: not yet (it needs the fault run unperturbed for a period)'
    : `floor ${num(r.floor, 2)} (unperturbed${r.floor_periods < r.periods_wanted ? `, ${r.floor_periods} periods` : ''})`;
  $('meter-state').textContent = `${r.settling ? 'settling…' : `${r.periods} of ${r.periods_wanted} periods`} · ${floor}`;
  detail.textContent = `at ω = ${fixed(r.omega / PI, 3)}π, A = ${fixed(100 * r.amplitude, 1)} % ${formName(r.form)}`;
  const failure = h.failing ? 'a failure is under way: not added to the curve'
    : (r.gain != null && !settledSince(h.t, r) ? 'a failure in these periods: not added to the curve' : '');
  $('meter-note').textContent = failure;
  $('meter-note').classList.toggle('hidden', !failure);
}

// The lock-in's periods are clear of failures.
function settledSince(t, r) {
  return t - lastFailureEnd() >= r.periods * 2 * PI / r.omega;
}

function take(h) {
  const r = h.response;
  reading = r ? { ...r, t: h.t } : null;
  if (!r || r.settling || !ok(r.gain) || h.failing || !settledSince(h.t, r)) return;
  const key = `${formName(r.form)}:${fixed(r.omega / PI, 3)}`;
  const point = { omega: r.omega, form: formName(r.form), amplitude: r.amplitude, gain: r.gain, se: r.gain_se, floor: r.floor, periods: r.periods, wanted: r.periods_wanted, t: h.t };
  const before = history.get(key);
  if (before && before.gain === point.gain && before.periods === point.periods && before.floor === point.floor && before.amplitude === point.amplitude) return;
  history.set(key, point);
  stale = true;
}

function spec() {
  return {
    x: W_AXIS,
    y: { label: 'gain [–]', range: (lo, hi, pl) => pl.marks.yr || [0, 2] },
    series: [
      ...FORMS.map((f) => ({ label: f, color: FORM_COLOURS[f], points: 5, spanGaps: true, width: 1.2, dash: f === 'sin' ? [5, 3] : null })),
      { label: 'floor', color: FLOOR_COLOUR, points: 4, spanGaps: true, width: 1, dash: [2, 3] },
    ],
    under: (p, m) => {
      if (m.empty) return;
      p.hline(1, '#c8ced6', { dash: [3, 3] });
    },
    over: (p, m) => {
      if (m.af != null) p.vline(m.af, '#d62728', { label: 'ω_AF', row: 0, dash: [4, 3], width: 1.2 });
      if (m.ring != null) p.vline(m.ring, '#2a9d8f', { label: 'ω_ring', row: 1, dash: [4, 3], width: 1.2 });
      if (m.empty) { p.banner('switch the perturbation on: each ω tried adds its gain here'); return; }
      FORMS.forEach((f, fi) => {
        if (!p.u.series[fi + 1].show) return;
        for (const q of m.pts.filter((x) => x.form === f)) {
          const x = q.omega / PI;
          if (ok(q.se)) p.errbar(x, q.gain - q.se, q.gain + q.se, FORM_COLOURS[f]);
          // a reading of fewer periods than the meter's whole lock-in: an open point
          if (q.periods < q.wanted) {
            p.ctx.beginPath(); p.ctx.arc(p.X(x), p.Y(q.gain), 3 * p.r, 0, 2 * PI);
            p.ctx.fillStyle = '#fff'; p.ctx.fill(); p.ctx.lineWidth = 1.3 * p.r; p.ctx.strokeStyle = FORM_COLOURS[f]; p.ctx.stroke();
          }
        }
      });
      // the reading now, ringed
      const c = m.current;
      if (c && ok(c.gain) && p.u.series[FORMS.indexOf(c.form) + 1].show) {
        p.ctx.beginPath(); p.ctx.arc(p.X(c.omega / PI), p.Y(c.gain), 6.5 * p.r, 0, 2 * PI);
        p.ctx.lineWidth = 1.5 * p.r; p.ctx.strokeStyle = '#e8893a'; p.ctx.setLineDash([]); p.ctx.stroke();
      }
    },
    readout: (u, idx) => {
      const m = plot.marks;
      if (m.empty) return null;
      const x = u.data[0][idx];
      if (x == null) return null;
      const lines = [`ω = ${fixed(x, 3)}π`];
      for (const q of m.pts.filter((p) => Math.abs(p.omega / PI - x) < 5e-4)) {
        lines.push(`<span style="color:${FORM_COLOURS[q.form]}">${q.form}, A = ${fixed(100 * q.amplitude, 1)} %: gain ${num(q.gain, 3)}${ok(q.se) ? ` ± ${num(q.se, 2)}` : ''} (${q.periods} of ${q.wanted} periods, t = ${fixed(q.t, 0)})</span>`);
        if (ok(q.floor)) lines.push(`<span style="color:${FLOOR_COLOUR}">floor ${num(q.floor, 2)}</span>`);
      }
      return lines.join('<br>');
    },
  };
}

function draw() {
  stale = false;
  const af = model.lastFrame ? model.lastFrame.header.omega_af / PI : null;
  const ring = model.ring.omega == null ? null : model.ring.omega / PI;
  const pts = meterState().history;
  const cur = reading && ok(reading.gain) ? { omega: reading.omega, form: formName(reading.form), gain: reading.gain } : null;
  // the slider's span, wider where a point, ω_AF or ω_ring is beyond it
  const xsAll = [0.2, 4, ...pts.map((q) => q.omega / PI), ...(af == null ? [] : [af]), ...(ring == null ? [] : [ring])];
  const window = [Math.min(...xsAll), Math.max(...xsAll)];
  if (!pts.length) {
    plot.set([window, [null, null], [null, null], [null, null]], { window, marks: { empty: true, af, ring, yr: [0, 2] } });
    return;
  }
  const xs = [...new Set(pts.map((q) => Number(fixed(q.omega / PI, 3))))].sort((a, b) => a - b);
  // the value of the latest reading at x that has one
  const at = (x, get) => {
    const q = pts.filter((p) => Math.abs(p.omega / PI - x) < 5e-4 && ok(get(p))).sort((a, b) => a.t - b.t);
    return q.length ? get(q[q.length - 1]) : null;
  };
  const cols = FORMS.map((f) => xs.map((x) => at(x, (q) => (q.form === f ? q.gain : null))));
  cols.push(xs.map((x) => at(x, (q) => q.floor)));
  const tops = pts.flatMap((q) => [q.gain + (ok(q.se) ? q.se : 0), ok(q.floor) ? q.floor : 0]).filter(ok);
  // headroom above the largest for the lines' labels
  const yr = [0, Math.max(1.2, ...tops) * 1.3];
  plot.set([xs, ...cols], { window, marks: { pts, af, ring, current: cur, yr } });
  const n = pts.length;
  $('meter-key').textContent = `${n} ω tried: the latest reading at each (hollow: fewer than ${pts[0].wanted} periods); 1 = the load carried quasi-statically; floor: the same lock-in on the fault run unperturbed`;
}

// Where the meter is: in the perturbation panel, or in the classroom view its reading large
// on the 3D view and its history in the classroom's figure beside x and μ_eff.
function place() {
  const room = isClassroom();
  const [readout, hist] = [$('meter-readout'), $('meter-history')];
  const [rHome, hHome] = room ? [$('class-meter'), $('meter-figure')] : [$('meter'), $('meter')];
  if (readout.parentElement !== rHome) rHome.appendChild(readout);
  if (hist.parentElement !== hHome) hHome.appendChild(hist);
  $('class-meter').classList.toggle('hidden', !room);
  requestAnimationFrame(draw);
}

export function init() {
  plot = new LivePlot($('plot-meter'), spec());
  on('frame', (f) => {
    const h = f.header;
    take(h);
    showReading(h);
    // the reading now is ringed on the history: redraw when it moves
    const now = reading ? `${reading.omega}:${reading.gain}` : '';
    if (now !== held) { held = now; stale = true; }
  });
  on('run', () => { history.clear(); reading = null; stale = true; $('meter-key').textContent = 'the latest reading at each ω tried on this run'; });
  on('ring', () => { stale = true; });
  on('layout', place);
  setInterval(() => { if (stale) draw(); }, 250);
}
