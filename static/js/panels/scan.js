// panels/scan.js — the resonance scan: the "Resonance scan" panel (its ω range centred on
// ω_ring once known, its horizon suggested from this run's failures, start, cancel, status)
// and the "Resonance scan" tab (the time to each copy's next slip against ω, censoring shown
// per point and a warning when every copy was censored; Δ⟨θ⟩, Δσ and the normal-stress gain,
// each over its largest size). Imports model.js, wire.js, plots.js, format.js, layout.js and
// dom.js.
import { model, on, takeScan, failureStarts } from '../model.js';
import { api } from '../wire.js';
import { LivePlot, padRange } from '../plots.js';
import { fixed, num } from '../format.js';
import { registerPanel, showGroup } from '../layout.js';
import { $ } from '../dom.js';

const PI = Math.PI;
// the forms' colours and the ω axis, which the response meter's history shares
export const FORM_COLOURS = { compressive: '#1f77b4', sin: '#2ca02c' };
export const W_AXIS = { label: 'ω [π rad/time unit]', name: 'ω', fmt: (v) => `${fixed(v, 3)}π` };
const RESPONSES = [
  { name: 'Δ⟨θ⟩', get: (p) => p.d_theta, col: '#9467bd', unit: '°' },
  { name: 'Δσ', get: (p) => p.d_sigma || { mean: NaN, se: NaN }, col: '#17becf', unit: ' deg²' },
  { name: 'normal-stress gain', get: (p) => p.normal_gain || { mean: NaN, se: NaN }, col: '#e76f51', unit: '' },
];
const ok = (v) => v != null && Number.isFinite(v);
let timePlot, responsePlot, formsShown = null;

// Every copy, perturbed and not, reached the horizon without a slip.
export function allCensored(r) {
  const n = r.reference.length;
  return n > 0 && r.reference.every((o) => o.censored) && r.points.every((p) => p.censored === n);
}

function timeSpec(forms) {
  return {
    x: W_AXIS, y: { label: 'time to slip [time units]', range: (lo, hi, pl) => pl.marks.yr || null },
    series: [
      ...forms.map((f) => ({ label: f, color: FORM_COLOURS[f] || '#333' })),
      { label: 'unperturbed', color: '#7f7f7f', dash: [4, 3], width: 1.2 },
      { label: 'censored (▵: all)', color: '#7f7f7f', key: true },
    ],
    over: (p, m) => {
      if (m.empty) { p.banner('run one in the “Resonance scan” panel on the right'); return; }
      p.vline(m.af, '#d62728', { label: 'ω_AF', row: 0 });
      p.vline(m.ring, '#2a9d8f', { label: 'ω_ring', row: 1, dash: [4, 3] });
      if (m.censoredAny) {
        p.hline(m.horizon, '#b9c0c8', { dash: [2, 3] });
        p.text(`horizon ${num(m.horizon, 3)}`, p.b.left + p.b.width / 2, p.Y(m.horizon) - 3 * p.r, '#7f8790', { align: 'center' });
      }
      const showCensored = p.on('censored (▵: all)');
      m.forms.forEach((form, fi) => {
        if (!p.u.series[fi + 1].show) return;
        const col = FORM_COLOURS[form] || '#333';
        for (const q of m.pts.filter((x) => x.form === form)) {
          const x = q.omega / PI, mean = q.time_to_slip.mean, se = ok(q.time_to_slip.se) ? q.time_to_slip.se : 0;
          if (!ok(mean)) continue;
          const px = p.X(x), py = p.Y(mean);
          if (q.censored === m.n && showCensored) {
            // every copy censored: the time is at least the horizon
            p.triangle(px, py, true, col, true, 5);
          } else {
            p.errbar(x, mean - se, mean + se, col);
            p.ctx.beginPath(); p.ctx.arc(px, py, 3 * p.r, 0, 2 * PI); p.ctx.fillStyle = col; p.ctx.fill();
          }
          // the count beside the point, below it when the point is at the top
          if (q.censored > 0 && showCensored) {
            const high = py - (p.font + 6) * p.r < p.b.top;
            p.text(`${q.censored}/${m.n}`, px + 6 * p.r, high ? py + 4 * p.r : py - 4 * p.r, col, { bold: true, base: high ? 'top' : 'bottom' });
          }
        }
      });
      if (m.all) p.banner('every copy censored: raise the horizon', '#b45309');
    },
    readout: (u, idx) => {
      const m = timePlot.marks;
      if (m.empty) return null;
      const x = u.data[0][idx];
      const lines = [`ω = ${fixed(x, 3)}π`];
      for (const q of m.pts.filter((p) => Math.abs(p.omega / PI - x) < 1e-9)) {
        lines.push(`<span style="color:${FORM_COLOURS[q.form] || '#333'}">${q.form}: ${num(q.time_to_slip.mean, 3)} ± ${num(q.time_to_slip.se, 2)}` +
          (q.censored ? ` (${q.censored} of ${m.n} censored at ${num(m.horizon, 3)})` : '') + '</span>');
      }
      lines.push(`<span style="color:#7f7f7f">unperturbed: ${num(m.ref, 3)}${m.refCensored ? ` (${m.refCensored} of ${m.n} censored)` : ''}</span>`);
      return lines.join('<br>');
    },
  };
}

function responseSpec(forms) {
  const series = [];
  for (const form of forms) {
    for (const s of RESPONSES) series.push({ label: forms.length > 1 ? `${s.name} (${form})` : s.name, color: s.col, points: 5, dash: form === 'sin' ? [5, 3] : null });
    series.push({ label: forms.length > 1 ? `gain, unperturbed (${form})` : 'gain, unperturbed', color: '#e76f51', width: 1, dash: [2, 3] });
  }
  return {
    x: W_AXIS, y: { label: 'response [÷ its largest]', range: () => [-1.1, 1.1] },
    series,
    under: (p, m) => { if (!m.empty) p.hline(0, '#c8ced6'); },
    over: (p, m) => {
      if (m.empty) return;
      p.vline(m.af, '#d62728', { dash: [4, 3] });
      p.vline(m.ring, '#2a9d8f', { dash: [4, 3] });
      m.forms.forEach((form, fi) => {
        RESPONSES.forEach((s, si) => {
          if (!p.u.series[1 + fi * 4 + si].show) return;
          for (const q of m.pts.filter((x) => x.form === form)) {
            const { mean, se } = s.get(q);
            if (ok(mean) && ok(se)) p.errbar(q.omega / PI, (mean - se) / m.scale[si], (mean + se) / m.scale[si], s.col);
          }
        });
      });
    },
    readout: (u, idx) => {
      const m = responsePlot.marks;
      if (m.empty) return null;
      const x = u.data[0][idx];
      const lines = [`ω = ${fixed(x, 3)}π`];
      for (const q of m.pts.filter((p) => Math.abs(p.omega / PI - x) < 1e-9)) {
        for (const s of RESPONSES) {
          const { mean, se } = s.get(q);
          lines.push(`<span style="color:${s.col}">${s.name}${m.forms.length > 1 ? ` (${q.form})` : ''}: ${num(mean, 3)} ± ${num(se, 2)}${s.unit}</span>`);
        }
        if (q.normal_floor) lines.push(`<span style="color:#e76f51">gain unperturbed: ${num(q.normal_floor.mean, 3)}</span>`);
      }
      return lines.join('<br>');
    },
  };
}

function draw() {
  const r = model.scan && model.scan.result;
  if (!r || !r.points.length) {
    if (formsShown !== '') { formsShown = ''; timePlot.respec(timeSpec(['compressive'])); responsePlot.respec(responseSpec(['compressive'])); }
    timePlot.set([[0, 1], [null, null], [null, null]], { marks: { empty: true } });
    responsePlot.set([[0, 1], [null, null], [null, null], [null, null], [null, null]], { marks: { empty: true } });
    $('scan-key').textContent = 'run one in the “Resonance scan” panel on the right';
    $('scan-response-key').textContent = '–';
    return;
  }
  const forms = r.options.forms;
  if (formsShown !== forms.join()) { formsShown = forms.join(); timePlot.respec(timeSpec(forms)); responsePlot.respec(responseSpec(forms)); }
  const pts = r.points, n = r.reference.length;
  const xs = [...new Set(pts.map((p) => p.omega / PI))].sort((a, b) => a - b);
  const at = (form, x, get) => { const q = pts.find((p) => p.form === form && Math.abs(p.omega / PI - x) < 1e-9); const v = q ? get(q) : null; return ok(v) ? v : null; };
  const refT = r.reference.map((o) => o.time_to_slip);
  const ref = refT.reduce((a, b) => a + b, 0) / Math.max(1, refT.length);
  const refCensored = r.reference.filter((o) => o.censored).length;
  const af = r.omega_af / PI, ring = r.omega_ring == null ? null : r.omega_ring / PI;
  const window = padRange(Math.min(...xs, af, ring ?? af), Math.max(...xs, af, ring ?? af));
  const horizon = r.options.horizon;
  const censoredAny = refCensored > 0 || pts.some((p) => p.censored > 0);
  const tops = pts.map((p) => p.time_to_slip.mean + (ok(p.time_to_slip.se) ? p.time_to_slip.se : 0)).filter(ok);
  // the axis from the data (the horizon only where a copy was censored at it)
  const yr = [0, Math.max(...tops, ref, censoredAny ? horizon : 0, 1e-9) * 1.08];
  const all = allCensored(r);
  timePlot.set([xs, ...forms.map((f) => xs.map((x) => at(f, x, (q) => q.time_to_slip.mean))), xs.map(() => ref)],
    { window, marks: { pts, forms, n, ref, refCensored, af, ring, horizon, censoredAny, yr, all } });
  const col = (f) => `<b style="color:${FORM_COLOURS[f] || '#333'}">${f}</b>`;
  $('scan-key').innerHTML = forms.map(col).join(' · ') +
    ` · <span style="color:#7f7f7f">unperturbed ${num(ref, 3)}${refCensored ? ` (${refCensored}/${n} censored)` : ''}</span>` +
    ` · <b style="color:#d62728">ω_AF (Eq. 1) ${fixed(af, 2)}π</b>` +
    (ring == null ? '' : ` · <b style="color:#2a9d8f">ω_ring (measured) ${fixed(ring, 2)}π</b>`) +
    ` · ${n} states; k/n: copies censored (no slip of either class within the horizon, ${num(horizon, 3)})` +
    (all ? ' · <b class="warn">every copy reached the horizon without a slip of either class: these times are the horizon, not a response — raise the horizon</b>' : '');
  // the responses, each over its largest size (their units differ)
  const scale = RESPONSES.map((s) => Math.max(1e-12, ...pts.map((p) => Math.abs(s.get(p).mean)).filter(ok)));
  const cols = [];
  for (const f of forms) {
    RESPONSES.forEach((s, si) => cols.push(xs.map((x) => { const v = at(f, x, (q) => s.get(q).mean); return v == null ? null : v / scale[si]; })));
    cols.push(xs.map((x) => { const v = at(f, x, (q) => q.normal_floor && q.normal_floor.mean); return v == null ? null : v / scale[2]; }));
  }
  responsePlot.set([xs, ...cols], { window, marks: { pts, forms, af, ring, scale } });
  $('scan-response-key').innerHTML = RESPONSES.map((s, si) => `<b style="color:${s.col}">${s.name}</b> (largest ${num(scale[si], 3)}${s.unit})`).join(' · ') +
    ' · gain: the bottom\'s normal-force amplitude at ω over the pressure\'s oscillating force (1: carried quasi-statically; dotted: without the perturbation)';
}

function showStatus() {
  const s = model.scan;
  $('scan-cancel').disabled = !(s && s.running);
  $('scan-start').disabled = !!(s && s.running);
  if (!s) { $('scan-status').textContent = 'no scan yet'; return; }
  if (s.running) $('scan-status').textContent = `scan ${s.id}: ${s.done} / ${s.total} copies…`;
  else if (s.result) {
    $('scan-status').innerHTML = `scan ${s.id} done (${s.total} copies, from t = ${fixed(s.started_at, 1)})` +
      (allCensored(s.result) ? ' — <b class="warn">every copy reached the horizon without a slip of either class: raise the horizon</b>' : '');
  } else $('scan-status').textContent = `scan ${s.id}: ${s.ended}`;
}

// The scan's horizon follows this run's failures until the user sets one: 1.5 × the median
// time between failure starts (a stick state lies somewhere in its stick phase, so its
// unperturbed copy slips within one interval, and half an interval more leaves room for a
// perturbation that delays it), within the server's 20–200. Before three failures, 1.5 × the
// time between slips of the run's model in the study, else 30.
let horizonTouched = false;
function suggestHorizon() {
  if (horizonTouched) return;
  const starts = failureStarts();
  const gaps = [];
  for (let k = 1; k < starts.length; k++) gaps.push(starts[k] - starts[k - 1]);
  const note = $('scan-horizon-note');
  if (gaps.length < 2) {
    const m = model.presets.find((q) => q.name === model.presetModel);
    const rate = m && m.failures_per_1000;
    if (rate) {
      const interval = 1000 / rate;
      const h = Math.min(200, Math.max(20, Math.round(1.5 * interval)));
      $('scan-horizon').value = String(h);
      note.innerHTML = `horizon ${h}: 1.5 × the mean time between failures of ${model.presetModel}'s model from its shipped state (${fixed(interval, 0)}: ${rate} per 1000 time units, docs/model.md)` +
        (1.5 * interval > 200 ? ', capped at 200: <b class="warn">most copies will reach the horizon without a slip</b>' : '') + '; 1.5 × this run\'s time between failures once it has had three';
      return;
    }
    $('scan-horizon').value = '30';
    note.textContent = 'horizon 30 until this run has had three failures; then 1.5 × the median time between them';
    return;
  }
  gaps.sort((a, b) => a - b);
  const median = gaps.length % 2 ? gaps[(gaps.length - 1) / 2] : 0.5 * (gaps[gaps.length / 2 - 1] + gaps[gaps.length / 2]);
  const h = Math.min(200, Math.max(20, Math.round(1.5 * median)));
  $('scan-horizon').value = String(h);
  note.textContent = `horizon ${h}: 1.5 × the median time between this run's ${starts.length} failures (${fixed(median, 1)})` +
    (1.5 * median > 200 ? ', capped at 200: expect copies censored at the horizon' : '');
}

export function init() {
  timePlot = new LivePlot($('plot-scan'), timeSpec(['compressive']));
  responsePlot = new LivePlot($('plot-scan-response'), responseSpec(['compressive']));
  $('scan-horizon').addEventListener('input', () => {
    horizonTouched = true;
    $('scan-horizon-note').textContent = 'horizon set by hand';
  });
  $('scan-start').onclick = async () => {
    const num_ = (id) => Number($(id).value);
    const req = { omega_from: num_('scan-from'), omega_to: num_('scan-to'), omegas: num_('scan-n'), states: num_('scan-states'), horizon: num_('scan-horizon') };
    req.window = Math.min(10, req.horizon);
    try {
      takeScan(await api('POST', 'scan', req));
      showStatus();
      showGroup('scan', true);
    } catch (e) { $('scan-status').textContent = e.message; }
  };
  $('scan-cancel').onclick = async () => {
    try { takeScan(await api('DELETE', 'scan')); showStatus(); } catch (e) { $('scan-status').textContent = e.message; }
  };
  on('scan', showStatus);
  on('run', showStatus);
  // anew when the failures' starts change (a micro-slip changes nothing), a run starts, or
  // the presets' rates arrive
  let basis = null;
  on('slips', () => {
    const starts = failureStarts(), key = `${starts.length}:${starts[starts.length - 1]}`;
    if (key !== basis) { basis = key; suggestHorizon(); }
  });
  on('run', () => { basis = null; suggestHorizon(); });
  on('presets', suggestHorizon);
  // the scan's defaults centre on the measured frequency: 0.4 … 2 ω_ring
  on('ring', ({ before }) => {
    const w = model.ring.omega;
    if (w != null && w !== before) {
      $('scan-from').value = (0.4 * w / PI).toFixed(2);
      $('scan-to').value = (2 * w / PI).toFixed(2);
    }
  });
  registerPanel('scan', draw);
}
