// panels/vibrations.js — the "Vibrations (Eq. 2)" tab: Ĉ(ω) of the latest replica (bars, with
// ω_AF, ω* and ω_ring marked), P(θ) of the backbone's velocities (θ from the z axis; the
// distribution before the perturbation as a dashed outline), σ(t) with the failures shaded,
// and Ĉ(t, ω_j) of the spectra along the run (the paper's Fig. 1; values beyond the axis drawn
// on its edge as open triangles). Imports model.js, plots.js, format.js, layout.js, dom.js
// and slip.js (the slip marks).
import { model, lab, on, failureSpans, microSpans, failureStarts } from '../model.js';
import { LivePlot, padRange, robustRange } from '../plots.js';
import { fixed, num } from '../format.js';
import { registerPanel } from '../layout.js';
import { $ } from '../dom.js';
import { slipMarks, slipAt } from './slip.js';

const PI = Math.PI;
const W_AXIS = { label: 'ω [π rad/time unit]', name: 'ω', fmt: (v) => `${fixed(v, 3)}π` };
const T_AXIS = { label: 't [time units]', name: 't', fmt: (v) => fixed(v, 1) };
const ALONG_COLOURS = ['#1f77b4', '#2ca02c', '#9467bd', '#d62728', '#17becf'];
let specPlot, thetaPlot, sigmaPlot, alongPlot;

function drawSpectrum() {
  const s = model.spectrum;
  if (!s) {
    specPlot.set([[0, 8], [null, null]], { window: [0, 8], marks: { empty: true } });
    return;
  }
  const xs = s.omega.map((w) => w / PI);
  specPlot.set([xs, s.c_hat], {
    window: [0, Math.min(8, xs[xs.length - 1])],
    marks: { lines: [
      { x: s.omega_af / PI, color: '#d62728', label: 'ω_AF' },
      { x: s.omega_star / PI, color: '#17becf', label: 'ω*' },
      ...(model.ring.omega == null ? [] : [{ x: model.ring.omega / PI, color: '#2a9d8f', label: 'ω_ring' }]),
    ] },
  });
  $('spec-note').title = `ω* is the largest bin after bin 0: Ĉ at ω = 0 (here ${fixed(s.c_hat[0], 2)}) holds the grains' drift over the window, not a vibration, and is left out of ω*. Bars drawn to 8π; bin width ${fixed(s.omega[1] / PI, 3)}π.`;
}

function drawTheta() {
  const f = model.lastFrame;
  if (!f) return;
  const a = f.header.angles;
  const xs = a.p_theta.map((_, i) => (i + 0.5) * a.bin_deg);
  const th = model.theta;
  const before = th.before && th.before.length === xs.length ? th.before : null;
  thetaPlot.set([xs, a.p_theta], { window: [0, 90], marks: { before, bin: a.bin_deg, top: Math.max(0.01, ...a.p_theta, ...(before || [])) * 1.1 } });
  thetaPlot.setLabels(['now', before ? `before the perturbation (t = ${fixed(th.beforeAt, 1)})` : 'before the perturbation (once switched on)']);
}

function drawAlong() {
  const al = model.along;
  if (!al || !al.points.length) {
    alongPlot.set([[0, 1], [null, null], [null, null], [null, null], [null, null], [null, null]], { marks: { empty: true } });
    return;
  }
  const pts = al.points;
  const labels = [...al.bins.map((j) => `j=${j}`), 'ω_AF', `ω* (j=${al.modal_bin})`];
  alongPlot.setLabels(labels);
  $('along-key').textContent = `${labels.slice(0, 3).join(', ')}, ω_AF, ω*` + (al.skipped ? `; ${al.skipped} skipped` : '');
  const wj = al.bins.map((j) => `${fixed(j * al.bin_width / PI, 2)}π`).join(', ');
  $('along-note').title = `The paper's Fig. 1 bins: ω_j = j·dω with j = ${al.bins.join(', ')} (${wj}; dω = ${fixed(al.bin_width / PI, 3)}π = 2π over the replica's window), beside the bin of ω_AF and the modal ω*. Dashed orange: the failures' starts.` +
    (al.skipped ? ` ${al.skipped} skipped: a replica falls due every 5 time units, and one due while the previous still runs is skipped (this machine's speed).` : '');
  const yr = robustRange(pts.flatMap((p) => p.c_hat));
  const xs = pts.map((p) => p.t);
  const t = model.samples.t;
  const window = padRange(Math.min(xs[0], t[0] ?? xs[0]), Math.max(xs[xs.length - 1], t[t.length - 1] ?? xs[0]), 0);
  // lines run to the axis's edge; the values beyond it are drawn there as open triangles
  const cols = [0, 1, 2, 3, 4].map((k) => pts.map((p) => (Number.isFinite(p.c_hat[k]) ? Math.min(yr[1], Math.max(yr[0], p.c_hat[k])) : null)));
  let clipped = 0;
  const beyond = [];
  pts.forEach((p) => p.c_hat.forEach((v, k) => { if (Number.isFinite(v) && (v < yr[0] || v > yr[1])) { clipped += 1; beyond.push({ t: p.t, up: v > yr[1], k }); } }));
  lab.alongClipped = clipped;
  alongPlot.set([xs, ...cols], { window, marks: { yr, beyond, starts: failureStarts(), raw: pts } });
}

export function init() {
  specPlot = new LivePlot($('plot-spec'), {
    x: W_AXIS, y: { label: 'Ĉ(ω) [–]', range: () => (model.spectrum ? [Math.min(0, ...model.spectrum.c_hat), Math.max(0.02, ...model.spectrum.c_hat) * 1.1] : [0, 1]) },
    series: [{ label: 'Ĉ', color: '#2ca02c', bars: true, fmt: (v) => fixed(v, 4) }],
    over: (p, m) => {
      if (m.empty) { p.banner('no spectrum yet: “Run a replica spectrum now” (Simulation panel)'); return; }
      (m.lines || []).forEach((l, k) => p.vline(l.x, l.color, { label: l.label, row: k }));
    },
  });
  thetaPlot = new LivePlot($('plot-theta'), {
    x: { label: 'θ from the z axis [°]', name: 'θ', fmt: (v) => `${fixed(v, 1)}°` },
    y: { label: 'P(θ) [–]', range: (lo, hi, pl) => [0, pl.marks.top || 0.1] },
    series: [
      { label: 'now', color: '#8c564b', bars: true, fmt: (v) => fixed(v, 3) },
      { label: 'before the perturbation', color: '#4a5560', dash: [4, 2], key: true },
    ],
    over: (p, m) => {
      if (!m.before || !p.on('before the perturbation')) return;
      const { ctx, X, Y, r } = p, hw = m.bin / 2;
      ctx.strokeStyle = '#4a5560'; ctx.lineWidth = 1.5 * r; ctx.setLineDash([4 * r, 2 * r]);
      ctx.beginPath();
      m.before.forEach((v, i) => {
        const c = (i + 0.5) * m.bin, py = Y(Math.max(v, 0));
        if (i === 0) ctx.moveTo(X(c - hw), Y(0));
        ctx.lineTo(X(c - hw), py); ctx.lineTo(X(c + hw), py);
        if (i === m.before.length - 1) ctx.lineTo(X(c + hw), Y(0));
      });
      ctx.stroke(); ctx.setLineDash([]);
    },
    readout: (u, idx) => {
      const x = u.data[0][idx], v = u.data[1][idx], bin = thetaPlot.marks.bin || 5, b = thetaPlot.marks.before;
      if (x == null) return null;
      return `θ = ${fixed(x - bin / 2, 0)}–${fixed(x + bin / 2, 0)}° from z<br>P = ${fixed(v, 3)}${b ? `<br>before: ${fixed(b[idx], 3)}` : ''}`;
    },
  });
  sigmaPlot = new LivePlot($('plot-sigma'), {
    x: T_AXIS, y: { label: 'σ [deg²]' },
    series: [{ label: 'σ', color: '#e377c2', unit: 'deg²', fmt: (v) => num(v, 4) }],
    under: slipMarks,
    readout: (u, idx) => {
      const t = u.data[0][idx];
      return t == null ? null : `t = ${fixed(t, 1)}<br>σ = ${num(u.data[1][idx], 4)} deg²${slipAt(t) ? '<br>' + slipAt(t) : ''}`;
    },
  });
  alongPlot = new LivePlot($('plot-along'), {
    x: T_AXIS, y: { label: 'Ĉ [–]', range: (lo, hi, pl) => pl.marks.yr || null },
    series: ['j=20', 'j=28', 'j=36', 'ω_AF', 'ω*'].map((label, k) => ({ label, color: ALONG_COLOURS[k], width: 1.2, points: 4 })),
    under: (p, m) => {
      if (m.empty) return;
      for (const t of m.starts || []) p.vline(t, '#e8893a', { dash: [4, 3], width: 1 });
    },
    over: (p, m) => {
      if (m.empty) { p.banner('switch on “spectra along the run” (Simulation panel)'); return; }
      for (const o of m.beyond || []) {
        if (!p.u.series[o.k + 1].show) continue;
        p.triangle(p.X(o.t), o.up ? p.b.top + 5 * p.r : p.b.top + p.b.height - 5 * p.r, o.up, ALONG_COLOURS[o.k]);
      }
    },
    readout: (u, idx) => {
      const pts = alongPlot.marks.raw;
      if (!pts || !pts[idx]) return null;
      const p = pts[idx];
      return `replica at t = ${fixed(p.t, 1)}<br>` + p.c_hat.map((v, k) => `<span style="color:${ALONG_COLOURS[k]}">${u.series[k + 1].label}: ${fixed(v, 4)}</span>`).join('<br>');
    },
  });
  on('spectrum', () => { model.dirty = true; });
  registerPanel('vib', () => {
    drawSpectrum();
    drawTheta();
    const g = model.sigma;
    sigmaPlot.set([g.t, g.s], { marks: { failures: failureSpans(), micro: microSpans() } });
    drawAlong();
  });
}
