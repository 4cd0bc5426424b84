// panels/seismogram.js — the "Seismogram" tab: the fault's seismogram (the bottom plate's
// normal force, % from its mean, the last 50 time units, failures shaded and micro-slips
// ticked; its scale follows the data, or is fixed — by default while a perturbation is on —
// so that a change of A or ω shows as a change of swing), its spectrogram (the server's
// windows as a heat map of log power, ω_ring and ω_AF dashed, the drive's ω while perturbed,
// the failures' starts ticked), and the song share around ω_ring (the windows of a perturbed
// fault apart: their share is the response at the drive, not a song). The spectrogram and
// its song share are the server's (GET /api/song): the page draws them and defines nothing.
// Imports model.js, plots.js, format.js, layout.js, dom.js and slip.js.
import { model, on, failureSpans, microSpans, failureStarts, SEIS_SPAN } from '../model.js';
import { LivePlot, robustRange, heat } from '../plots.js';
import { fixed, sci, num } from '../format.js';
import { registerPanel } from '../layout.js';
import { $ } from '../dom.js';
import { slipMarks, slipAt, perturbedSpans, FAILURE_EDGE, FAILURE_FILL, MICRO_TICK, STRIP } from './slip.js';

const PI = Math.PI;
const T_AXIS = { label: 't [time units]', name: 't', fmt: (v) => fixed(v, 2) };
const DRIVEN = '#e8893a';
// The fixed scale: ± this many times the perturbation's quasi-static swing (its oscillating
// force over the load: A/2 compressive, A sin), or the data's range when it is larger.
const FIXED_SWINGS = 8;
let seisPlot, sgramPlot, sharePlot;

// The seismogram's scale: `on` fixed (by default while a perturbation is on; a choice of the
// user holds until the perturbation is switched on or off), `range` [lo, hi] in % of the mean
// once taken and what it was taken from, `perturbed` the perturbation's state last seen.
const scale = { on: false, range: null, why: '', perturbed: null };

// The smallest 1, 2 or 5 × 10ⁿ at or above v.
function niceCeil(v) {
  const e = 10 ** Math.floor(Math.log10(v));
  return [1, 2, 5, 10].map((m) => m * e).find((x) => x >= v * (1 - 1e-9));
}

// The fixed range from the data drawn now and the perturbation on now.
function takeScale(ys) {
  const [lo, hi] = robustRange(ys);
  const p = model.lastFrame ? model.lastFrame.header.perturbation : null;
  const swing = p && p.enabled ? 100 * p.amplitude * (p.form === 'sin' ? 1 : 0.5) : 0;
  const half = niceCeil(Math.max(Math.abs(lo), Math.abs(hi), FIXED_SWINGS * swing, 1e-6));
  scale.range = [-half, half];
  scale.why = swing > 0 && FIXED_SWINGS * swing >= Math.max(Math.abs(lo), Math.abs(hi))
    ? `${FIXED_SWINGS} × the quasi-static swing at A = ${fixed(100 * p.amplitude, 1)} %`
    : 'the data\'s range when fixed';
}

function showScaleKey() {
  $('seis-fixed').checked = scale.on;
  const key = $('seis-scale-key');
  key.textContent = scale.on
    ? (scale.range ? `±${num(scale.range[1], 2)} %, ${scale.why}` : 'taken from the next frame')
    : 'the scale follows the data (its 2nd–98th percentiles)';
  key.title = scale.on ? 'in % of the mean; kept until unticked or the perturbation is switched on or off anew; samples beyond it are marked ▲▼ on the edge' : '';
}

// The perturbation switched on or off: the scale's default follows it.
function followPerturbation(enabled) {
  if (scale.perturbed === enabled) return;
  const first = scale.perturbed == null;
  scale.perturbed = enabled;
  if (first && !enabled) { showScaleKey(); return; }
  scale.on = enabled;
  scale.range = null;
  showScaleKey();
}

function drawSeismogram() {
  const s = model.seis;
  if (s.t.length < 2) { seisPlot.set([[0, 1], [null, null]], { marks: { empty: true } }); return; }
  const mean = s.f.reduce((a, b) => a + b, 0) / s.f.length;
  const ys = s.f.map((f) => 100 * (f / mean - 1));
  const t1 = s.t[s.t.length - 1];
  if (scale.on && !scale.range) { takeScale(ys); showScaleKey(); }
  const fixedRange = scale.on ? scale.range : null;
  seisPlot.set([s.t, ys], { window: [t1 - SEIS_SPAN, t1], marks: { yr: fixedRange || robustRange(ys), fixed: fixedRange, failures: failureSpans(), micro: microSpans() } });
}

// ▲ (▼) on the top (bottom) edge where samples lie beyond a fixed range, one every 6 px at most
function beyondMarks(p, m) {
  if (!m.fixed) return;
  const xs = p.u.data[0], ys = p.u.data[1], [lo, hi] = m.fixed;
  const step = 6 * p.r;
  let lastUp = -Infinity, lastDown = -Infinity;
  for (let k = 0; k < xs.length; k++) {
    const v = ys[k];
    if (v == null || (v <= hi && v >= lo)) continue;
    const px = p.X(xs[k]);
    if (v > hi && px - lastUp >= step) { p.triangle(px, p.b.top + 5 * p.r, true, '#3d6fb6', false, 4); lastUp = px; }
    if (v < lo && px - lastDown >= step) { p.triangle(px, p.b.top + p.b.height - 5 * p.r, false, '#3d6fb6', false, 4); lastDown = px; }
  }
}

// time × ω, log power over four decades below the panel's largest; ω_ring's and ω_AF's lines
function drawSpectrogram() {
  const song = model.song, ws = song ? song.windows : [];
  if (!ws.length) {
    sgramPlot.set([[0, 1], [null, null]], { marks: { empty: true } });
    sharePlot.set([[0, 1], [null, null], [null, null]], { marks: { empty: true } });
    // nothing of an earlier run stays in the captions
    $('sgram-key').innerHTML = model.ring.omega == null ? 'ω<sub>ring</sub> not known yet: knock the fault' : 'the first window comes 10 time units into the run';
    $('share-key').textContent = '–';
    return;
  }
  // the same span as the seismogram above: up to its latest sample (a window is centred half
  // a window before the latest sample it holds, so the newest 5 time units have none yet)
  const s = model.seis;
  const t1 = s.t.length ? s.t[s.t.length - 1] : ws[ws.length - 1].t;
  const window = [t1 - SEIS_SPAN, t1];
  const bins = ws[0].power.length;
  const wMax = (bins - 1) * song.d_omega / PI;
  let top = 0;
  for (const w of ws) for (const p of w.power) if (p > top) top = p;
  sgramPlot.set([ws.map((w) => w.t), ws.map(() => null)], {
    window,
    marks: { ws, top, wMax, dOmega: song.d_omega / PI, hop: song.hop, ring: song.omega_ring, af: model.lastFrame ? model.lastFrame.header.omega_af : null, drive: ws[ws.length - 1].driven_at, starts: failureStarts() },
  });
  const drive = ws[ws.length - 1].driven_at;
  $('sgram-key').innerHTML = (song.omega_ring == null
    ? 'ω<sub>ring</sub> not known yet: knock the fault'
    : `ω<sub>ring</sub> = ${fixed(song.omega_ring / PI, 3)}π (${song.omega_ring_source}) dashed white, ω<sub>AF</sub> red`) +
    (drive == null ? '' : `, the drive ${fixed(drive / PI, 2)}π yellow`);
  const withShare = ws.filter((x) => x.share != null);
  // a window of a perturbed fault: its share is the response at the drive
  const driven = (x) => x.driven_at != null;
  const strip = perturbedSpans().filter((sp) => sp.b >= window[0]);
  sharePlot.set([withShare.map((x) => x.t), withShare.map((x) => (driven(x) ? null : x.share)), withShare.map((x) => (driven(x) ? x.share : null))],
    { window, marks: { failures: failureSpans(), micro: microSpans(), strip, anyDriven: withShare.some(driven) } });
  const latest = ws[ws.length - 1];
  // the median share of the last 10 windows of either kind
  const medianOf = (list) => {
    const v = list.slice(-10).map((x) => x.share).sort((a, b) => a - b);
    return v.length ? { n: v.length, m: fixed(v[Math.floor(v.length / 2)], 2) } : null;
  };
  const alone = medianOf(withShare.filter((x) => !driven(x)));
  const median = alone ? `median of the last ${alone.n} windows left alone: ${alone.m}` : '';
  if (latest && driven(latest)) {
    // the forced power lies in the band (it raises the share) or outside it (it lowers it)
    const w = latest.driven_at, near = song.omega_ring != null && Math.abs(w - song.omega_ring) <= 0.15 * PI;
    const atDrive = medianOf(withShare.filter(driven));
    $('share-key').textContent = `perturbed at ${fixed(w / PI, 2)}π, ${near ? 'in' : 'outside'} the band: the response at the drive, not singing` +
      (atDrive ? ` (median of the last ${atDrive.n}: ${atDrive.m})` : '') + (median ? `; ${median}` : '');
  } else {
    $('share-key').textContent = median || (song.omega_ring == null ? 'needs ω_ring: knock the fault' : 'no window left alone yet');
  }
}

export function init() {
  seisPlot = new LivePlot($('plot-seis'), {
    x: T_AXIS, y: { label: 'ΔF [% of its mean]', range: (lo, hi, pl) => pl.marks.yr || null },
    series: [
      { label: 'ΔF', color: '#3d6fb6', unit: '%', width: 1.2, fmt: (v) => num(v, 3) },
      { label: 'failure', color: FAILURE_EDGE, fill: FAILURE_FILL, key: true },
      { label: 'micro-slip', color: MICRO_TICK, key: true },
    ],
    under: slipMarks,
    over: (p, m) => { if (m.empty) p.banner('the seismogram comes with the frames of a running fault'); else beyondMarks(p, m); },
    readout: (u, idx) => {
      const t = u.data[0][idx];
      return t == null ? null : `t = ${fixed(t, 2)}<br>ΔF = ${num(u.data[1][idx], 3)} % of the mean${slipAt(t) ? '<br>' + slipAt(t) : ''}`;
    },
  });
  sgramPlot = new LivePlot($('plot-sgram'), {
    x: T_AXIS, y: { label: 'ω [π rad/time unit]', range: (lo, hi, pl) => [0, pl.marks.wMax || 4] }, grid: false,
    series: [{ label: 'power', color: '#000', key: true }],
    under: (p, m) => {
      if (m.empty) return;
      const { ctx, X, Y, r } = p;
      for (const w of m.ws) {
        const x0 = X(w.t - m.hop / 2), x1 = X(w.t + m.hop / 2);
        for (let k = 0; k < w.power.length; k++) {
          const v = m.top > 0 && w.power[k] > 0 ? Math.max(0, 1 + Math.log10(w.power[k] / m.top) / 4) : 0;
          ctx.fillStyle = heat(v);
          const y0 = Y((k + 0.5) * m.dOmega), y1 = Y((k - 0.5) * m.dOmega);
          ctx.fillRect(x0, y0, x1 - x0 + 0.5 * r, y1 - y0 + 0.5 * r);
        }
      }
    },
    over: (p, m) => {
      if (m.empty) { p.banner('the spectrogram follows a running fault (windows of 10 time units)'); return; }
      const line = (om, col, label, dx) => {
        if (om == null || om / PI > m.wMax) return;
        p.hline(om / PI, col, { dash: [5, 3], width: 1.2 });
        p.text(label, p.b.left + (3 + dx) * p.r, p.Y(om / PI) - 2 * p.r, col);
      };
      line(m.ring, '#ffffff', 'ω_ring', 0);
      line(m.af, '#ff6b6b', 'ω_AF (Eq. 1)', 50);
      line(m.drive, '#f4d35e', 'drive', 130);
      p.ticks(m.starts, '#e8893a', 6, 1.5);
    },
    readout: (u, idx, left, top) => {
      const m = sgramPlot.marks;
      if (m.empty || !m.ws[idx]) return null;
      const w = m.ws[idx], om = u.posToVal(top, 'y');
      const k = Math.round(om / m.dOmega);
      const pw = w.power[k];
      if (pw == null) return null;
      return `window at t = ${fixed(w.t, 1)}<br>ω = ${fixed(k * m.dOmega, 2)}π<br>power ${sci(pw, 1)} load²${m.top > 0 && pw > 0 ? `, ${fixed(10 * Math.log10(pw / m.top), 0)} dB of the largest` : ''}`;
    },
  });
  sharePlot = new LivePlot($('plot-share'), {
    x: T_AXIS, y: { label: 'song share [–]', range: () => [0, 1] },
    series: [
      { label: 'left alone', color: '#2a9d8f', points: 3, fmt: (v) => fixed(v, 2) },
      { label: 'perturbed: at the drive', color: DRIVEN, points: 3, fmt: (v) => fixed(v, 2) },
    ],
    under: (p, m) => {
      slipMarks(p, m);
      p.spans(m.strip || [], STRIP, { top: (p.b.height / p.r) - 5, height: 5 });
    },
    over: (p, m) => {
      if (m.empty) { p.banner('needs the spectrogram and ω_ring'); return; }
      p.hline(0.5, '#7f7f7f', { dash: [4, 3] });
      p.text(m.anyDriven ? 'sings above (left alone)' : 'sings above', p.b.left + 3 * p.r, p.Y(0.5) - 2 * p.r, '#59636e');
    },
  });
  $('seis-fixed').onchange = (e) => {
    scale.on = e.target.checked; scale.range = null;
    showScaleKey();
    model.dirty = true;
  };
  showScaleKey();
  on('frame', (f) => followPerturbation(!!f.header.perturbation.enabled));
  on('song', () => { model.dirty = true; });
  registerPanel('seis', () => { drawSeismogram(); drawSpectrogram(); });
}
