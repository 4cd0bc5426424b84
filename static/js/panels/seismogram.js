// panels/seismogram.js — the "Seismogram" tab: the fault's seismogram (the bottom plate's
// normal force, % from its mean, the last 50 time units, failures shaded and micro-slips
// ticked), its spectrogram (the server's windows as a heat map of log power, ω_ring and ω_AF
// dashed, the failures' starts ticked), and the song share around ω_ring. The spectrogram
// and its song share are the server's (GET /api/song): the page draws them and defines
// nothing. Imports model.js, plots.js, format.js, layout.js, dom.js and slip.js.
import { model, on, failureSpans, microSpans, failureStarts, SEIS_SPAN } from '../model.js';
import { LivePlot, robustRange, heat } from '../plots.js';
import { fixed, sci, num } from '../format.js';
import { registerPanel } from '../layout.js';
import { $ } from '../dom.js';
import { slipMarks, slipAt, FAILURE_EDGE, FAILURE_FILL, MICRO_TICK } from './slip.js';

const PI = Math.PI;
const T_AXIS = { label: 't [time units]', name: 't', fmt: (v) => fixed(v, 2) };
let seisPlot, sgramPlot, sharePlot;

function drawSeismogram() {
  const s = model.seis;
  if (s.t.length < 2) { seisPlot.set([[0, 1], [null, null]], { marks: { empty: true } }); return; }
  const mean = s.f.reduce((a, b) => a + b, 0) / s.f.length;
  const ys = s.f.map((f) => 100 * (f / mean - 1));
  const t1 = s.t[s.t.length - 1];
  seisPlot.set([s.t, ys], { window: [t1 - SEIS_SPAN, t1], marks: { yr: robustRange(ys), failures: failureSpans(), micro: microSpans() } });
}

// time × ω, log power over four decades below the panel's largest; ω_ring's and ω_AF's lines
function drawSpectrogram() {
  const song = model.song, ws = song ? song.windows : [];
  if (!ws.length) {
    sgramPlot.set([[0, 1], [null, null]], { marks: { empty: true } });
    sharePlot.set([[0, 1], [null, null]], { marks: { empty: true } });
    return;
  }
  const t1 = ws[ws.length - 1].t;
  const window = [t1 - SEIS_SPAN, t1];
  const bins = ws[0].power.length;
  const wMax = (bins - 1) * song.d_omega / PI;
  let top = 0;
  for (const w of ws) for (const p of w.power) if (p > top) top = p;
  sgramPlot.set([ws.map((w) => w.t), ws.map(() => null)], {
    window,
    marks: { ws, top, wMax, dOmega: song.d_omega / PI, hop: song.hop, ring: song.omega_ring, af: model.lastFrame ? model.lastFrame.header.omega_af : null, starts: failureStarts() },
  });
  $('sgram-key').innerHTML = song.omega_ring == null
    ? 'ω<sub>ring</sub> not known yet: knock the fault'
    : `ω<sub>ring</sub> = ${fixed(song.omega_ring / PI, 3)}π (${song.omega_ring_source}) dashed white, ω<sub>AF</sub> red`;
  const withShare = ws.filter((x) => x.share != null);
  sharePlot.set([withShare.map((x) => x.t), withShare.map((x) => x.share)], { window, marks: { failures: failureSpans(), micro: microSpans() } });
  const shares = withShare.slice(-10).map((x) => x.share).sort((a, b) => a - b);
  $('share-key').textContent = shares.length
    ? `median of the last ${shares.length}: ${fixed(shares[Math.floor(shares.length / 2)], 2)}`
    : 'needs ω_ring: knock the fault';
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
    over: (p, m) => { if (m.empty) p.banner('the seismogram comes with the frames of a running fault'); },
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
      p.ticks(m.starts, '#e8893a', 6, 1.5);
    },
    readout: (u, idx, left, top) => {
      const m = sgramPlot.marks;
      if (m.empty || !m.ws[idx]) return null;
      const w = m.ws[idx], om = u.posToVal(top, 'y');
      const k = Math.round(om / m.dOmega);
      const pw = w.power[k];
      if (pw == null) return null;
      return `window at t = ${fixed(w.t, 1)}<br>ω = ${fixed(k * m.dOmega, 2)}π<br>power ${sci(pw, 1)} load² (${m.top > 0 && pw > 0 ? fixed(10 * Math.log10(pw / m.top), 0) + ' dB of the largest' : 'none'})`;
    },
  });
  sharePlot = new LivePlot($('plot-share'), {
    x: T_AXIS, y: { label: 'song share [–]', range: () => [0, 1] },
    series: [{ label: 'share', color: '#2a9d8f', points: 3, fmt: (v) => fixed(v, 2) }],
    under: slipMarks,
    over: (p, m) => {
      if (m.empty) { p.banner('needs the spectrogram and ω_ring'); return; }
      p.hline(0.5, '#7f7f7f', { dash: [4, 3] });
      p.text('sings above', p.b.left + 3 * p.r, p.Y(0.5) - 2 * p.r, '#59636e');
    },
  });
  on('song', () => { model.dirty = true; });
  registerPanel('seis', () => { drawSeismogram(); drawSpectrogram(); });
}
